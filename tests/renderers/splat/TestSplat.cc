// The splatter's own tests: its footprints against the closed form, invariants of its sweep,
// its classification orders against each other, and its images and alignment error against
// the raycaster on the real scans (skipped without ../shared/data or mricron-data).
#include "MniStudy.h"
#include "RenderScenes.h"
#include "Sheets.h"

#include <sparse/Exceptions.h>
#include <sparse/Registration.h>
#include <sparse/RenderSession.h>
#include <sparse/io/ScanReader.h>
#include <sparse/splat/Splatter.h>

#include <cmath>
#include <filesystem>

using namespace sparse;
using namespace sparse::test;
namespace fs = std::filesystem;

TEST(SplatFootprint, OneVoxelIntegratesToItsValue)
{
    // The sheets' footprints of one kernel, summed over pixels and sheets (dz / s^2 per
    // sample), integrate to the voxel's volume: its value times the volume once multiplied by
    // the value. A rotated, anisotropic lattice; orthographic and perspective; with and
    // without the low-pass.
    openvdb::Mat3d r = openvdb::math::rotation<openvdb::Mat3d>(openvdb::Vec3d(1, 2, 3).unit(), 0.6);
    openvdb::Mat3d a = r * openvdb::Mat3d(0.8, 0.0, 0.0, 0.0, 1.1, 0.0, 0.0, 0.0, 2.0);
    const double volume = std::abs(a.det());
    for (bool ortho : {true, false}) {
        Camera cam = Camera::lookAt(openvdb::Vec3d(0, -100, 0), openvdb::Vec3d(0), openvdb::Vec3d(0, 0, 1));
        cam.setImageSize(200, 200);
        if (ortho) cam.setOrthographic(40.0);
        else cam.setPerspective(25.0);
        splat::detail::SplatFrame f;
        f.setCamera(cam);
        const splat::detail::LatticeKernel k(a, cam, 0.4);
        for (double lowpass : {0.0, 0.5}) {
            const double dz = 0.02, z0 = 100.0;
            double sum = 0.0, sumTable = 0.0;
            for (double z = z0 - 2.0 * k.zReach; z <= z0 + 2.0 * k.zReach; z += dz) {
                const double s = f.pixelsPerMm(z);
                const splat::detail::SheetFootprint fp(k, z, s, lowpass);
                const double d = z - z0, z2 = d * d / k.szz;
                const double cx = k.mx * d * s, cy = -k.my * d * s;
                for (int y = -60; y <= 60; ++y) {
                    for (int x = -60; x <= 60; ++x) {
                        const double dx = x - cx, dy = y - cy;
                        const double q = fp.qxx * dx * dx + 2.0 * fp.qxy * dx * dy + fp.qyy * dy * dy;
                        sum += fp.amp * std::exp(-0.5 * (z2 + q)) * dz / (s * s);
                        sumTable += fp.amp * f.table.cut(float(z2 + q)) * dz / (s * s);
                    }
                }
            }
            EXPECT_NEAR(sum / volume, 1.0, 2e-3) << (ortho ? "orthographic" : "perspective") << " lowpass " << lowpass;
            // The cut keeps 97 % of the Gaussian (3 standard deviations in 3D); the weights
            // are normalised by their sum, so the cut costs no brightness.
            EXPECT_NEAR(sumTable / volume, 0.971, 0.01) << (ortho ? "orthographic" : "perspective") << " lowpass " << lowpass;
        }
    }
}

TEST(Splat, ConstantsAreReproducedExactly)
{
    // A partition of unity: a constant slab reconstructs to the constant at every sample that
    // sees it fully, so its maximum projection is the constant, and its composite follows
    // Beer-Lambert (the conformance suite checks the latter).
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-20, -6, -20), openvdb::Coord(19, 5, 19)), 3.25f);
    Scene s = slabScene(0.1f, 0.5);
    s.settings.blend = BlendMode::Maximum;
    const Image img = renderWith("splat", study, s, 0.5);
    for (int y = 24; y < 40; ++y) for (int x = 24; x < 40; ++x) EXPECT_NEAR(img.value(x, y), 3.25f, 1e-5f);
}

TEST(Splat, TilesAndOcclusionCullingChangeNothing)
{
    // A voxel is culled only where its footprint falls on opaque pixels, which take no more
    // samples; tiles sweep their own sheets. So the image does not depend on the tile size
    // (which changes what each tile culls), bit for bit, in a fused render.
    Scene s = phantomScene();
    s.fusion = mrPet(FusionMode::Colour, {0.5f, 0.5f});
    s.width = 100;
    s.height = 90;
    s.renderer = "splat";
    const auto r = makeRenderer("splat");
    std::vector<Image> images;
    for (int tile : {8, 24, 64}) {
        s.rendererOptions = RendererOptions();
        s.rendererOptions.set("tile", std::to_string(tile));
        images.push_back(r->render(phantomStudy(), s));
    }
    ASSERT_GT(meanAlpha(images[0]), 0.05);
    EXPECT_TRUE(images[0].identical(images[1]));
    EXPECT_TRUE(images[0].identical(images[2]));
}

TEST(Splat, RefusesOptionsItDoesNotTake)
{
    Scene s = defaultScene();
    s.renderer = "splat";
    s.rendererOptions.set("kernel", "0.1");
    EXPECT_THROW(makeRenderer("splat")->render(phantomStudy(), s), ValueError);
    s.rendererOptions = RendererOptions();
    s.rendererOptions.set("sheets", "3");
    EXPECT_THROW(makeRenderer("splat")->render(phantomStudy(), s), FormatError);
    s.rendererOptions = RendererOptions();
    s.rendererOptions.set("reference", "\"PET\"");
    EXPECT_THROW(makeRenderer("splat")->render(phantomStudy(), s), ValueError) << "PET is not rendered";
}

TEST(Splat, ModelsAgreeWithPostClassification)
{
    // The intermediate pipeline splats pre-classified materials (mf, sf) and pre-shaded
    // colours (cf); post-classification splats values. Classifying before interpolating
    // differs at the transfer function's edges and on the phantom's noise (96x96; measured:
    // mf 32.8 dB, sf 33.5 dB, cf 23.2 dB, where the raycaster's own pre-shaded cf is 28.0 dB
    // from its full pipeline). Both renderers read the same pre-shaded models alike (36.4 dB).
    auto session = [](const std::string& renderer, FusionMode mode, bool post) {
        Scene s = phantomScene();
        s.renderer = renderer;
        s.fusion = mrPet(mode, {0.5f, 0.5f});
        s.pipeline = Scene::Pipeline::Intermediate;
        if (post) s.rendererOptions.set("classification", "\"post\"");
        RenderSession rs(phantomStudy(), s, makeRenderer(renderer));
        return rs.render();
    };
    for (FusionMode mode : {FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        Scene s = phantomScene();
        s.renderer = "splat";
        s.fusion = mrPet(mode, {0.5f, 0.5f});
        const Image full = makeRenderer("splat")->render(phantomStudy(), s);
        const Image pre = session("splat", mode, false);
        ASSERT_GT(meanAlpha(full), 0.05);
        EXPECT_GT(psnr(pre, full), mode == FusionMode::Colour ? 20.0 : 30.0) << fusionModeName(mode);
        EXPECT_GT(meanAbsDiff(pre, full), 0.0) << fusionModeName(mode) << ": the models were read";
        EXPECT_TRUE(session("splat", mode, true).identical(full)) << fusionModeName(mode) << ": classification post";
        if (mode == FusionMode::Colour) {
            EXPECT_GT(psnr(pre, session("raycast", mode, false)), 34.0);
        }
    }
}

TEST(Splat, EveryModeMatchesTheReferenceRaycastOnTheMniStudy)
{
    // T1 + AAL + SPECT, 256x256, equal weights: each mode splatted (step 0.5) against the
    // raycaster at step 0.25 (linear premultiplied RGB). Measured: pf 47.4, pgf 53.5, mf 53.5,
    // sf 54.2, cf 43.5 dB (the raycaster at step 0.5: 54.0, 62.0, 62.0, 57.5, 46.1 dB);
    // bench/splat_vs_raycast.py gives the 512x512 figures.
    const Study& study = mniStudy();
    if (study.modalities().empty()) GTEST_SKIP() << "skipped: needs ../shared/data and mricron-data";
    for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                            FusionMode::Colour}) {
        Scene s = defaultScene();
        s.width = s.height = 256;
        s.fusion = mniFusion(mode);
        const Image reference = renderWith("raycast", study, s, 0.25);
        const Image splatted = renderWith("splat", study, s, 0.5);
        ASSERT_GT(meanAlpha(reference), 0.1) << fusionModeName(mode);
        EXPECT_GT(psnr(splatted, reference), mode == FusionMode::Colour ? 40.0 : 44.0) << fusionModeName(mode);
    }
}

TEST(Splat, OnTheFlyAlignmentErrorIsWithinThePapers)
{
    // The paper measured 0.0140. The MNI SPECT (2 mm) on the Colin27 T1's 1 mm lattice nests
    // in it: trilinear on trilinear reproduces it, error 0 (the AAL shares the T1's lattice).
    // The porcine MR (0.5 x 0.5 x 2.5 mm, registered by its matrix) on the CT's lattice does
    // not: measured 0.0012 on ct_ds2.
    const Study& mni = mniStudy();
    if (!mni.modalities().empty()) {
        Scene s = defaultScene();
        s.width = s.height = 64;
        for (const pipeline::AlignmentError& e : pipeline::alignmentError(mni, "T1", resolveCamera(s, mni), 1.0)) {
            EXPECT_GT(e.samples, 10000u) << e.modality;
            EXPECT_LT(e.meanRelative, 1e-6) << e.modality;
        }
    }
    const std::string dir = test::sharedDataDir() + "/mridir_porcine_ct_mr";
    if (test::sharedDataDir().empty() || !fs::exists(dir + "/ct_ds2.nii.gz")) GTEST_SKIP() << "skipped: needs ../shared/data";
    io::ConversionOptions ct;
    ct.name = "CT";
    ct.kind = ModalityKind::CT;
    io::ConversionOptions mr;
    mr.name = "T2";
    mr.kind = ModalityKind::MR;
    Study pig;
    pig.add(io::readScan(dir + "/ct_ds2.nii.gz", ct));
    Modality t2 = io::readScan(dir + "/mr_T2.nii.gz", mr);
    t2.applyRegistration(toLps(readMatrixFile(dir + "/T_mrworld_to_ctworld.txt"), WorldFrame::RAS));
    pig.add(t2);
    Scene s = defaultScene();
    s.width = s.height = 64;
    const auto errors = pipeline::alignmentError(pig, "CT", resolveCamera(s, pig), 1.0);
    ASSERT_EQ(errors.size(), 1u);
    EXPECT_GT(errors[0].samples, 10000u);
    EXPECT_GT(errors[0].meanRelative, 0.0) << "the lattices do not nest";
    EXPECT_LT(errors[0].meanRelative, 0.0140);
}


TEST(Splat, WeightsAloneReFuseFromTheSheetRecord)
{
    // sf and cf from the models: the second render of the same sheets records them, and a
    // change of the weights alone re-fuses from the record (no traversal, no splatting) with
    // the image of a fresh sweep, bit for bit. Where the new weights see past a pixel's
    // record the frame is swept again, with the same image.
    for (FusionMode mode : {FusionMode::Shading, FusionMode::Colour}) {
        Scene s = phantomScene();
        s.renderer = "splat";
        s.fusion = mrPet(mode, {0.5f, 0.5f});
        s.pipeline = Scene::Pipeline::Intermediate;
        RenderSession session(phantomStudy(), s, makeRenderer("splat"));
        RenderStats stats;
        const Image first = session.render(&stats);
        EXPECT_EQ(stats.replayed, 0u);
        const Image recorded = session.render(&stats);
        EXPECT_TRUE(recorded.identical(first)) << fusionModeName(mode) << ": the recording's image";
        for (const std::vector<float>& beta : {std::vector<float>{0.6f, 0.4f}, std::vector<float>{0.2f, 0.8f}}) {
            WeightFunction w;
            w.constant = beta;
            session.setWeights(w);
            const Image refused = session.render(&stats);
            const std::uint64_t replayed = stats.replayed;
            Scene fresh = s;
            fresh.fusion->weights = w;
            RenderSession other(phantomStudy(), fresh, makeRenderer("splat"));
            const Image swept = other.render(&stats);
            EXPECT_EQ(stats.replayed, 0u);
            ASSERT_GT(meanAlpha(swept), 0.02);
            EXPECT_TRUE(refused.identical(swept)) << fusionModeName(mode) << " beta " << beta[0] << ": " << meanAbsDiff(refused, swept);
            // (0.6, 0.4) re-fuses from the record (measured 46 203 samples in sf, 42 461 in cf);
            // the PET-heavy (0.2, 0.8) sees past it and is swept.
            if (beta[0] == 0.6f) EXPECT_GT(replayed, 10000u) << fusionModeName(mode) << ": re-fused from the record";
            else EXPECT_EQ(replayed, 0u) << fusionModeName(mode) << ": swept";
        }
    }
}

TEST(Splat, AnyInputCanBeTheReference)
{
    // The PET's coarser lattice as the reference: the MR is sampled at the PET's voxel
    // centres (on-the-fly alignment onto a coarser grid), so the image softens but keeps its
    // shape (measured on the phantom: mean |difference| 0.013).
    Scene s = phantomScene();
    s.renderer = "splat";
    s.fusion = mrPet(FusionMode::Colour, {0.5f, 0.5f});
    const Image fine = makeRenderer("splat")->render(phantomStudy(), s);
    s.rendererOptions.set("reference", "\"PET\"");
    const Image coarse = makeRenderer("splat")->render(phantomStudy(), s);
    ASSERT_GT(meanAlpha(coarse), 0.05);
    EXPECT_GT(meanAbsDiff(fine, coarse), 0.0);
    EXPECT_LT(meanAbsDiff(fine, coarse), 0.03);
}
