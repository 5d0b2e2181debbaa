// The shear-warp renderer's own tests: Beer-Lambert through an oblique slab (the opacity
// correction for the sheared spacing), every principal axis against the raycaster, views
// either side of an axis switch, threads, its classification orders, the size of its
// traversal structures, and every mode against the reference raycast on the real scans
// (skipped without ../shared/data or mricron-data).
#include "MniStudy.h"
#include "RenderScenes.h"

#include <sparse/Exceptions.h>
#include <sparse/RenderSession.h>
#include <sparse/io/ScanReader.h>
#include <sparse/shearwarp/ShearWarp.h>

#include <cmath>
#include <filesystem>
#include <iostream>
#include <optional>

using namespace sparse;
using namespace sparse::test;
using sparse::shearwarp::ShearWarp;

namespace {

/// @a scene orthographic, rendered by a new shear-warp renderer.
Image shearWarp(const Study& study, Scene scene, bool threaded = true)
{
    scene.renderer = "shearwarp";
    scene.camera.orthographic = true;
    ShearWarp r;
    r.setThreaded(threaded);
    return r.render(study, scene);
}

/// The phantom's fusion scene, orthographic, at azimuth @a azimuth.
Scene orthoPhantom(FusionMode mode, double azimuth)
{
    Scene s = phantomScene();
    s.camera.orthographic = true;
    s.camera.azimuth = azimuth;
    s.fusion = mrPet(mode, {0.5f, 0.5f});
    return s;
}

} // namespace

TEST(ShearWarp, ObliqueSlabFollowsBeerLambertWithTheShearedSpacing)
{
    // The slab of the conformance suite (20 mm along y) seen 30 degrees off its normal: one
    // sample per slice, the slices 1 / cos(30) mm apart along the ray, and the path through
    // the slab 20 / cos(30) mm. Without the correction the opacity would follow 20 samples of
    // the 1 mm opacity.
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-60, -10, -60), openvdb::Coord(59, 9, 59)), 1.0f);
    const float a = 0.05f;
    Scene s = slabScene(a, 1.0);
    const double theta = 30.0 * M_PI / 180.0;
    s.camera.eye = openvdb::Vec3d(100.0 * std::sin(theta), -100.0 * std::cos(theta), 0.0);
    const Image img = shearWarp(study, s);
    const double sigma = -std::log(1.0 - a);
    const double expected = 1.0 - std::exp(-sigma * 20.0 / std::cos(theta));
    EXPECT_NEAR(img.rgba(32, 32)[3], expected, 0.01);
    EXPECT_GT(std::abs(img.rgba(32, 32)[3] - (1.0 - std::pow(1.0 - a, 20.0))), 0.05);
}

TEST(ShearWarp, EveryPrincipalAxisAgreesWithTheRaycaster)
{
    // Views along (near) x, y and z, each a different principal axis of the phantom's MR
    // lattice, against the orthographic raycast at step 0.25: the bilinear slices and the
    // warp blur a little, nothing is mirrored or shifted. Measured: 30.5 to 32.0 dB at 96x96.
    for (double elevation : {0.0, 80.0}) {
        for (double azimuth : {10.0, 100.0}) {
            if (elevation > 0.0 && azimuth > 10.0) continue;
            Scene s = defaultScene();
            s.modality = "MR";
            s.width = s.height = 96;
            s.camera.orthographic = true;
            s.camera.azimuth = azimuth;
            s.camera.elevation = elevation;
            const Image sw = shearWarp(phantomStudy(), s);
            const Image rc = renderWith("raycast", phantomStudy(), s, 0.25);
            ASSERT_GT(meanAlpha(rc), 0.05);
            EXPECT_GT(psnr(sw, rc), 28.0) << "azimuth " << azimuth << ", elevation " << elevation;
            EXPECT_NEAR(meanAlpha(sw), meanAlpha(rc), 0.02);
        }
    }
}

TEST(ShearWarp, SamplesLieNoMoreThanTheStepApartAndTheSlicesShowNoRings)
{
    // Colin27's forehead seen 40 degrees off the principal axis: the slices lie 1.31 voxels
    // apart along a ray. One sample per slice (step 2, Lacroute's) shows them as concentric
    // rings on the skin; at the default step 0.5 the sweep takes three samples per slice
    // interval, and the image comes near the raycast at step 0.25. Measured at 128x128 (linear
    // RGB): 32.8 dB one per slice, 41.5 dB at step 0.5 (512x512 sRGB: 33.8 and 36.1).
    const std::string ch2 = "/usr/share/mricron/templates/ch2.nii.gz";
    if (!std::filesystem::exists(ch2)) GTEST_SKIP() << "skipped: " << ch2 << " is absent (Debian's mricron-data)";
    Study study;
    io::ConversionOptions o;
    o.name = "T1";
    o.kind = ModalityKind::MR;
    study.add(io::readScan(ch2, o));
    Scene s = defaultScene();
    s.modality = "T1";
    s.width = s.height = 128;
    s.camera.orthographic = true;
    s.camera.azimuth = 40.0;
    s.camera.elevation = 20.0;
    s.renderer = "shearwarp";
    RenderStats perSlice, dense;
    s.settings.step = 2.0;
    const Image classic = ShearWarp().render(study, s, &perSlice);
    s.settings.step = 0.5;
    const Image sampled = ShearWarp().render(study, s, &dense);
    const Image rc = renderWith("raycast", study, s, 0.25);
    ASSERT_GT(meanAlpha(rc), 0.1);
    // Three per slice interval, fewer where a ray stops at the skin (measured 2.80).
    const double ratio = double(dense.samples) / double(perSlice.samples);
    EXPECT_GT(ratio, 2.5);
    EXPECT_LE(ratio, 3.0);
    const double before = psnr(classic, rc), after = psnr(sampled, rc);
    EXPECT_GT(after, 39.0);
    EXPECT_GT(after, before + 5.0) << before << " dB one sample per slice, " << after << " dB at step 0.5";
    EXPECT_NEAR(meanAlpha(sampled), meanAlpha(rc), 0.01);
}

TEST(ShearWarp, ViewsEitherSideOfAnAxisSwitchAgree)
{
    // At azimuth 45 the principal axis turns from y to x. The step from 44 to 46 degrees
    // (across the switch) changes the image no more than the step from 42 to 44 (one axis).
    // Measured: mf 33.4 dB across against 33.5 within, cf 33.4 against 33.3.
    for (FusionMode mode : {FusionMode::Material, FusionMode::Colour}) {
        const Image a = shearWarp(phantomStudy(), orthoPhantom(mode, 42.0));
        const Image b = shearWarp(phantomStudy(), orthoPhantom(mode, 44.0));
        const Image c = shearWarp(phantomStudy(), orthoPhantom(mode, 46.0));
        const double across = psnr(b, c), within = psnr(a, b);
        EXPECT_GT(across, within - 1.5) << fusionModeName(mode) << ": " << across << " vs " << within << " dB";
        EXPECT_GT(across, 25.0) << fusionModeName(mode);
    }
}

TEST(ShearWarp, ThreadedEqualsSerialInEveryModeAndAxis)
{
    ShearWarp threaded, serial;
    serial.setThreaded(false);
    for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                            FusionMode::Colour}) {
        for (double azimuth : {20.0, 70.0}) {
            Scene s = orthoPhantom(mode, azimuth);
            s.renderer = "shearwarp";
            const Image a = threaded.render(phantomStudy(), s);
            EXPECT_TRUE(a.identical(serial.render(phantomStudy(), s))) << fusionModeName(mode) << " " << azimuth;
            EXPECT_GT(meanAlpha(a), 0.05);
        }
    }
}

TEST(ShearWarp, CutawaysOnTheRecordsBoxFaceAgreeWithTheRaycaster)
{
    // A clip plane with normal +z through the Colin27 T1, and a crop box that keeps its upper
    // part, from the anterior and left views: the leaves that the mask's dilation adds on the
    // cut face hold visible voxels on the records' box, and a pixel reads the voxel just
    // outside it (read from another row's leaves, or before the first row: a segfault, in
    // every mode). pf and cf on T1 + AAL + SPECT too where ../shared/data is present.
    const Study& mni = mniStudy();
    Study t1;
    if (mni.modalities().empty()) {
        const std::string ch2 = "/usr/share/mricron/templates/ch2.nii.gz";
        if (!std::filesystem::exists(ch2)) GTEST_SKIP() << "skipped: " << ch2 << " is absent (Debian's mricron-data)";
        io::ConversionOptions o;
        o.name = "T1";
        o.kind = ModalityKind::MR;
        t1.add(io::readScan(ch2, o));
    }
    const Study& study = mni.modalities().empty() ? t1 : mni;
    std::vector<std::optional<FusionMode>> modes = {std::nullopt};
    if (!mni.modalities().empty()) {
        for (FusionMode m : {FusionMode::Property, FusionMode::Colour}) modes.push_back(m);
    } else {
        std::cout << "skipped: the fused modes (../shared/data is absent)\n";
    }
    for (int cut = 0; cut < 2; ++cut) {
        for (const char* view : {"anterior", "left"}) {
            for (const auto& mode : modes) {
                Scene s = defaultScene();
                s.modality = "T1";
                if (mode) s.fusion = mniFusion(*mode);
                s.width = s.height = 64;
                s.camera.orthographic = true;
                s.camera.view = view;
                pipeline::ClipRegion region;
                if (cut == 0) region.addPlane(openvdb::Vec3d(0.0), openvdb::Vec3d(0, 0, 1));
                else region.addBox(openvdb::Vec3d(-500.0, -500.0, 10.0), openvdb::Vec3d(500.0));
                s.clip = {region};
                const std::string what = std::string(cut == 0 ? "plane" : "crop box") + ", " + view + ", " +
                                         (mode ? fusionModeName(*mode) : std::string("T1"));
                const Image sw = shearWarp(study, s);
                const Image rc = renderWith("raycast", study, s, 0.25);
                ASSERT_GT(meanAlpha(rc), 0.05) << what;
                EXPECT_GT(psnr(sw, rc), 21.0) << what;  // measured: 22.8 dB at least
                EXPECT_NEAR(meanAlpha(sw), meanAlpha(rc), 0.03) << what;
            }
        }
    }
}

TEST(ShearWarp, ModelsAgreeWithPostClassification)
{
    // mf and sf read the session's pre-classified materials, cf its pre-shaded colours;
    // "classification": "post" reads the values instead, as the full pipeline does.
    // Classifying before interpolating differs at the functions' edges. Measured: mf 40.8,
    // sf 42.0, cf 29.9 dB.
    auto session = [](FusionMode mode, bool post) {
        Scene s = orthoPhantom(mode, 35.0);
        s.renderer = "shearwarp";
        s.pipeline = Scene::Pipeline::Intermediate;
        if (post) s.rendererOptions.set("classification", "\"post\"");
        RenderSession rs(phantomStudy(), s, makeRenderer("shearwarp"));
        return rs.render();
    };
    for (FusionMode mode : {FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        const Image full = shearWarp(phantomStudy(), orthoPhantom(mode, 35.0));
        const Image pre = session(mode, false);
        ASSERT_GT(meanAlpha(full), 0.05);
        EXPECT_GT(psnr(pre, full), mode == FusionMode::Colour ? 26.0 : 36.0) << fusionModeName(mode);
        EXPECT_GT(meanAbsDiff(pre, full), 0.0) << fusionModeName(mode) << ": the models were read";
        EXPECT_TRUE(session(mode, true).identical(full)) << fusionModeName(mode) << ": classification post";
    }
}

TEST(ShearWarp, TraversalStructuresAreFarSmallerThanThreeCopiesPerModality)
{
    // The classic algorithm keeps three run-length-encoded copies of each modality (one per
    // principal axis). Here one copy of the n inputs (the voxel records) serves every axis,
    // and what finds their visible voxels (the voxel masks, the leaf table and lists) is a
    // small fraction of even one copy, let alone three.
    const Study& study = phantomStudy();
    ShearWarp r;
    Scene s = orthoPhantom(FusionMode::Material, 35.0);
    s.renderer = "shearwarp";
    r.render(study, s);
    const ShearWarp::Memory m = r.memory();
    EXPECT_GT(m.traversal, 0u);
    EXPECT_LT(double(m.traversal), 0.1 * double(m.records)) << m.traversal << " bytes against " << m.records;
    // Every view, whatever its axis, reuses them: no rebuild, no growth.
    s.camera.azimuth = 80.0;
    s.camera.elevation = 70.0;
    r.render(study, s);
    EXPECT_EQ(r.memory().traversal, m.traversal);
    EXPECT_EQ(r.memory().records, m.records);
}

TEST(ShearWarp, RefusesPerspectiveAndOptionsItDoesNotTake)
{
    Scene s = phantomScene();
    s.renderer = "shearwarp";
    s.modality = "MR";
    try {
        makeRenderer("shearwarp")->render(phantomStudy(), s);
        FAIL() << "a perspective camera was rendered";
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("camera.projection"), std::string::npos) << e.what();
    }
    s.camera.orthographic = true;
    s.rendererOptions.set("kernel", "0.5");
    EXPECT_THROW(makeRenderer("shearwarp")->render(phantomStudy(), s), Exception);
    s.rendererOptions = RendererOptions();
    s.rendererOptions.set("reference", "\"nope\"");
    s.fusion = mrPet(FusionMode::Material, {0.5f, 0.5f});
    EXPECT_THROW(makeRenderer("shearwarp")->render(phantomStudy(), s), ValueError);
}

TEST(ShearWarp, EveryModeMatchesTheReferenceRaycastOnTheMniStudy)
{
    // T1 + AAL + SPECT, 256x256, orthographic, equal weights: each mode (one sample per
    // slice) against the raycaster at step 0.25 (linear premultiplied RGB). Measured: pf
    // 37.5, pgf 43.9, mf 43.9, sf 45.5, cf 34.3 dB; bench/shearwarp_vs_volpack.py gives the
    // 512x512 sRGB figures.
    const Study& study = mniStudy();
    if (study.modalities().empty()) GTEST_SKIP() << "skipped: needs ../shared/data and mricron-data";
    for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                            FusionMode::Colour}) {
        Scene s = defaultScene();
        s.width = s.height = 256;
        s.camera.orthographic = true;
        s.fusion = mniFusion(mode);
        const Image reference = renderWith("raycast", study, s, 0.25);
        const Image sheared = renderWith("shearwarp", study, s, 1.0);
        ASSERT_GT(meanAlpha(reference), 0.1) << fusionModeName(mode);
        EXPECT_GT(psnr(sheared, reference), mode == FusionMode::Colour ? 32.0 : 35.0) << fusionModeName(mode);
    }
}
