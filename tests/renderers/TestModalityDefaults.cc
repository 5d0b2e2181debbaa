// A new user's own scans: backgrounds chosen for the modality, no walls at the field of view,
// framing on the visible content, cutaways and per-input outputs, over every registered
// renderer where a renderer is involved.
#include "RenderScenes.h"

#include <sparse/Renderer.h>
#include <sparse/Scene.h>
#include <sparse/io/ScanReader.h>

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

namespace fs = std::filesystem;
using namespace sparse;

namespace {

constexpr int kN = 48;           ///< voxels per axis of the synthetic scans (1 mm)
constexpr double kRadius = 12.0; ///< of the body sphere, mm, centred in the scan

/// Write @a values (kN^3, x fastest, float32) to a raw file and read it back as a scan of
/// @a kind with @a options; the field of view is the whole kN^3 box.
Modality rawScan(const std::vector<float>& values, ModalityKind kind, io::ConversionOptions options, const std::string& name)
{
    const fs::path path = fs::temp_directory_path() / ("sparse_defaults_" + name + "_" + std::to_string(::getpid()) + ".raw");
    {
        std::ofstream out(path, std::ios::binary);
        out.write(reinterpret_cast<const char*>(values.data()), std::streamsize(values.size() * sizeof(float)));
    }
    io::RawLayout layout;
    layout.dims = openvdb::Coord(kN);
    layout.type = io::VoxelType::Float32;
    layout.origin = openvdb::Vec3d(-0.5 * (kN - 1));
    options.kind = kind;
    options.name = name;
    Modality m = io::readRaw(path.string(), layout, options);
    fs::remove(path);
    return m;
}

/// A CT of a body (a 40 HU sphere with a 1200 HU core) in air at -1024, with the corners
/// outside a cylindrical reconstruction field at -2048, as scanners write them.
std::vector<float> ctValues()
{
    std::vector<float> v(size_t(kN) * kN * kN);
    const double c = 0.5 * (kN - 1);
    for (int z = 0; z < kN; ++z) for (int y = 0; y < kN; ++y) for (int x = 0; x < kN; ++x) {
        const double r = std::sqrt((x - c) * (x - c) + (y - c) * (y - c) + (z - c) * (z - c));
        const bool outsideCircle = std::hypot(x - c, y - c) > 0.5 * kN;
        v[(size_t(z) * kN + y) * kN + x] = outsideCircle ? -2048.0f : r < 5.0 ? 1200.0f : r < kRadius ? 40.0f : -1024.0f;
    }
    return v;
}

/// The same body as an MR: noise in 0..30 around, tissue at 200.
std::vector<float> mrValues()
{
    std::vector<float> v(size_t(kN) * kN * kN);
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> noise(0.0f, 30.0f);
    const double c = 0.5 * (kN - 1);
    for (int z = 0; z < kN; ++z) for (int y = 0; y < kN; ++y) for (int x = 0; x < kN; ++x) {
        const double r = std::sqrt((x - c) * (x - c) + (y - c) * (y - c) + (z - c) * (z - c));
        v[(size_t(z) * kN + y) * kN + x] = r < kRadius ? 200.0f : noise(rng);
    }
    return v;
}

Study studyOf(std::vector<Modality> ms)
{
    Study s;
    for (Modality& m : ms) s.add(m);
    return s;
}

/// Orthographic view along +y (anterior), the study's box framed, volume shading.
Scene axialScene(const std::string& preset)
{
    Scene s = defaultScene();
    s.width = s.height = 64;
    s.camera.view = "anterior";
    s.camera.orthographic = true;
    s.camera.orthoHeight = 60.0;
    s.camera.fit = CameraSpec::Fit::Study;
    s.classification.preset = preset;
    return s;
}

/// The world x and z of pixel (px, py) in an orthographic anterior view of height 60 mm
/// about the origin (x right is patient left, z up).
void pixelWorld(const Camera& cam, int px, int py, double& wx, double& wz)
{
    openvdb::Vec3d o, d;
    cam.ray(px + 0.5, py + 0.5, o, d);
    wx = o.x();
    wz = o.z();
}

class DefaultsEveryRenderer : public ::testing::TestWithParam<std::string>
{
};

/// @a scene of @a study rendered by a new renderer named @a name (orthographic for a renderer
/// of parallel projections only).
Image renderAs(const std::string& name, const Study& study, Scene scene)
{
    scene.renderer = name;
    const std::unique_ptr<Renderer> r = makeRenderer(name);
    if (!r->perspective()) scene.camera.orthographic = true;
    return r->render(study, scene);
}

} // namespace

TEST(ModalityDefaults, CtAirIsInactiveByDefault)
{
    openvdb::initialize();
    const Modality ct = rawScan(ctValues(), ModalityKind::CT, {}, "ct");
    const auto grid = ct.gridAs<openvdb::FloatGrid>();
    EXPECT_EQ(grid->background(), -1024.0f);
    EXPECT_NE(ct.backgroundNote().find("CT air"), std::string::npos) << ct.backgroundNote();
    // Active: the body (4/3 pi 12^3 = 7238 voxels), not the air nor the padding.
    const double body = 4.0 / 3.0 * M_PI * std::pow(kRadius, 3);
    EXPECT_NEAR(double(ct.activeVoxelCount()), body, 0.05 * body);
    // The padding at -2048 reads as air, so no interpolation runs through the skin range.
    EXPECT_EQ(grid->tree().getValue(openvdb::Coord(0, 0, kN / 2)), -1024.0f);
    // The robust range ignores the few bone outliers' extremes only within the body.
    const auto robust = ct.robustRange();
    EXPECT_GE(robust.first, 40.0 - 1e-3);
    EXPECT_LE(robust.second, 1200.0 + 1e-3);

    // An explicit background still wins, with its tolerance.
    io::ConversionOptions o;
    o.background = 0.0;
    const Modality given = rawScan(ctValues(), ModalityKind::CT, o, "ct0");
    EXPECT_EQ(given.gridAs<openvdb::FloatGrid>()->background(), 0.0f);
    EXPECT_EQ(given.activeVoxelCount(), openvdb::Index64(kN) * kN * kN);
    EXPECT_NE(given.backgroundNote().find("given"), std::string::npos);
}

TEST(ModalityDefaults, MrNoiseFloorIsInactiveByDefault)
{
    openvdb::initialize();
    const Modality mr = rawScan(mrValues(), ModalityKind::MR, {}, "mr");
    const double body = 4.0 / 3.0 * M_PI * std::pow(kRadius, 3);
    EXPECT_NEAR(double(mr.activeVoxelCount()), body, 0.05 * body) << mr.backgroundNote();
    EXPECT_NE(mr.backgroundNote().find("noise floor"), std::string::npos) << mr.backgroundNote();
    EXPECT_GT(mr.gridAs<openvdb::FloatGrid>()->background(), 5.0f);
    EXPECT_LT(mr.gridAs<openvdb::FloatGrid>()->background(), 25.0f);
    // A scan cropped to its content (no dark faces) keeps every voxel.
    const Modality full = rawScan(std::vector<float>(size_t(kN) * kN * kN, 100.0f), ModalityKind::MR, {}, "flat");
    EXPECT_EQ(full.activeVoxelCount(), openvdb::Index64(kN) * kN * kN);
}

TEST_P(DefaultsEveryRenderer, NoWallAtTheFieldOfViewUnderAnyBackground)
{
    openvdb::initialize();
    // Backgrounds: the default (air), 0 (border voxels active, unlike the outside), and 0
    // with every voxel active. Rays that miss the body see only air and the field's border.
    std::vector<io::ConversionOptions> settings(3);
    settings[1].background = 0.0;
    settings[2].background = 0.0;
    settings[2].tolerance = 0.0;
    for (size_t k = 0; k < settings.size(); ++k) {
        const Modality ct = rawScan(ctValues(), ModalityKind::CT, settings[k], "CT");
        const Modality mr = rawScan(mrValues(), ModalityKind::MR, {}, "MR");
        const Study study = studyOf({ct, mr});
        std::vector<Scene> scenes{axialScene("ct-skin")};
        scenes[0].modality = "CT";
        for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                                FusionMode::Colour}) {
            Scene s = axialScene("ct-skin");
            s.fusion.emplace();
            s.fusion->mode = mode;
            for (const char* name : {"CT", "MR"}) {
                FusionInput in;
                in.modality = name;
                in.classification.preset = std::string(name) == "CT" ? "ct-skin" : "mr-skin";
                s.fusion->inputs.push_back(in);
            }
            // pf: the fused value of the body (about 0.8) shows, that of air (below 0.35) not.
            ControlPoint p0, p1;
            p0.value = 0.45;
            p0.alpha = 0.0f;
            p1.value = 0.55;
            p1.alpha = 0.8f;
            s.fusion->fused.kind = ClassificationSpec::Kind::Points;
            s.fusion->fused.points = {p0, p1};
            s.fusion->fusedGiven = true;
            scenes.push_back(s);
        }
        for (const Scene& scene : scenes) {
            const Image img = renderAs(GetParam(), study, scene);
            const Camera cam = resolveCamera(scene, study);
            int hits = 0;
            for (int y = 0; y < img.height(); ++y) {
                for (int x = 0; x < img.width(); ++x) {
                    double wx, wz;
                    pixelWorld(cam, x, y, wx, wz);
                    if (std::hypot(wx, wz) < kRadius - 2.0) hits += img.rgba(x, y)[3] > 0.1f;
                    if (std::hypot(wx, wz) > kRadius + 2.0) {
                        ASSERT_EQ(img.rgba(x, y)[3], 0.0f)
                            << "setting " << k << ", " << (scene.fusion ? fusionModeName(scene.fusion->mode) : "mono")
                            << ": pixel (" << x << ", " << y << ") sees a wall";
                    }
                }
            }
            EXPECT_GT(hits, 100) << "the body must show";
        }
    }
}

TEST(ModalityDefaults, FittedFramingPutsTheVisibleBoxInsideTheMargin)
{
    openvdb::initialize();
    const Study study = studyOf({rawScan(ctValues(), ModalityKind::CT, {}, "CT")});
    for (bool ortho : {false, true}) {
        for (const char* preset : {"ct-bone", "ct-skin"}) {
            Scene s = defaultScene();
            s.width = 160;
            s.height = 100;
            s.camera.orthographic = ortho;
            s.classification.preset = preset;
            const openvdb::BBoxd box = visibleWorldBBox(s, study);
            // ct-bone sees the 5 mm core only, ct-skin the 12 mm body.
            const double r = std::string(preset) == "ct-bone" ? 5.0 : kRadius;
            EXPECT_NEAR(box.max().x(), r, 1.5) << preset;
            EXPECT_NEAR(box.min().z(), -r, 1.5) << preset;
            const Camera cam = resolveCamera(s, study);
            double lo[2] = {HUGE_VAL, HUGE_VAL}, hi[2] = {-HUGE_VAL, -HUGE_VAL};
            for (int i = 0; i < 8; ++i) {
                const openvdb::Vec3d p((i & 4) ? box.max().x() : box.min().x(), (i & 2) ? box.max().y() : box.min().y(),
                                       (i & 1) ? box.max().z() : box.min().z());
                double px, py;
                ASSERT_TRUE(cam.project(p, px, py));
                lo[0] = std::min(lo[0], px), hi[0] = std::max(hi[0], px);
                lo[1] = std::min(lo[1], py), hi[1] = std::max(hi[1], py);
            }
            const double mx = CameraSpec::kFitMargin * s.width, my = CameraSpec::kFitMargin * s.height;
            EXPECT_GE(lo[0], mx - 0.5);
            EXPECT_LE(hi[0], s.width - mx + 0.5);
            EXPECT_GE(lo[1], my - 0.5);
            EXPECT_LE(hi[1], s.height - my + 0.5);
            // Tight: the box touches the margin on one axis.
            const bool touches = lo[1] < my + 1.0 || lo[0] < mx + 1.0 || hi[1] > s.height - my - 1.0 || hi[0] > s.width - mx - 1.0;
            EXPECT_TRUE(touches) << preset << (ortho ? " ortho" : " perspective") << ": x " << lo[0] << ".." << hi[0] << ", y "
                                 << lo[1] << ".." << hi[1];
        }
    }
}

TEST_P(DefaultsEveryRenderer, ClipPlanesCutASphereToItsClosedForm)
{
    openvdb::initialize();
    const Modality ct = rawScan(ctValues(), ModalityKind::CT, {}, "CT");
    const Modality mr = rawScan(mrValues(), ModalityKind::MR, {}, "MR");
    const Study study = studyOf({ct, mr});
    // Keep x >= 3 mm (the normal points to the side kept), then cut that half away instead.
    pipeline::ClipRegion half;
    half.addPlane(openvdb::Vec3d(3, 0, 0), openvdb::Vec3d(1, 0, 0));
    for (bool invert : {false, true}) {
        pipeline::ClipRegion r = half;
        r.invert = invert;
        Scene s = axialScene("ct-skin");
        s.modality = "CT";
        s.clip = {r};
        const Image img = renderAs(GetParam(), study, s);
        const Camera cam = resolveCamera(s, study);
        for (int y = 0; y < img.height(); ++y) {
            for (int x = 0; x < img.width(); ++x) {
                double wx, wz;
                pixelWorld(cam, x, y, wx, wz);
                const double rr = std::hypot(wx, wz);
                const bool kept = invert ? wx < 3.0 : wx > 3.0;
                // Inside the kept half of the disc the body shows; outside it nothing does.
                if (rr < kRadius - 1.5 && std::abs(wx - 3.0) > 1.0) {
                    if (kept) {
                        EXPECT_GT(img.rgba(x, y)[3], 0.1f) << x << "," << y << (invert ? " inverted" : "");
                    } else {
                        EXPECT_EQ(img.rgba(x, y)[3], 0.0f) << x << "," << y << (invert ? " inverted" : "");
                    }
                }
                if (rr > kRadius + 1.5) {
                    EXPECT_EQ(img.rgba(x, y)[3], 0.0f);
                }
            }
        }
    }
    // Per input: the CT cut away left of x = 0, the MR whole: the left half shows the MR only.
    half = pipeline::ClipRegion();
    half.addPlane(openvdb::Vec3d(0.0), openvdb::Vec3d(1, 0, 0));
    Scene s = axialScene("ct-skin");
    s.fusion.emplace();
    s.fusion->mode = FusionMode::Colour;
    FusionInput a, b;
    a.modality = "CT";
    a.classification.preset = "ct-bone";
    a.clip = {half};
    b.modality = "MR";
    ControlPoint m0, m1;  // a faint MR, so that the rays reach the CT's bone core
    m0.value = 0.5;
    m0.alpha = 0.0f;
    m1.value = 1.0;
    m1.alpha = 0.02f;
    b.classification.kind = ClassificationSpec::Kind::Points;
    b.classification.relative = true;
    b.classification.points = {m0, m1};
    s.fusion->inputs = {a, b};
    s.aov = true;
    const Image img = renderAs(GetParam(), study, s);
    ASSERT_EQ(img.layers().size(), 2u);
    const Camera cam = resolveCamera(s, study);
    int ctLeft = 0, ctRight = 0, mrLeft = 0;
    for (int y = 0; y < img.height(); ++y) {
        for (int x = 0; x < img.width(); ++x) {
            double wx, wz;
            pixelWorld(cam, x, y, wx, wz);
            if (std::hypot(wx, wz) > 4.0) continue;  // the bone core
            const float ctAlpha = img.layers()[0].rgba[img.layers()[0].index(x, y, img.width())][3];
            const float mrAlpha = img.layers()[1].rgba[img.layers()[1].index(x, y, img.width())][3];
            if (wx < -1.0) {
                ctLeft += ctAlpha > 0.0f;
                mrLeft += mrAlpha > 0.05f;
            } else if (wx > 1.0) {
                ctRight += ctAlpha > 0.01f;
            }
        }
    }
    EXPECT_EQ(ctLeft, 0);
    EXPECT_GT(ctRight, 5);
    EXPECT_GT(mrLeft, 5);
}

TEST_P(DefaultsEveryRenderer, AovLayersSumToTheImageInAdditiveModes)
{
    Scene s = test::phantomScene();
    s.width = s.height = 48;
    s.aov = true;
    for (FusionMode mode : {FusionMode::Colour, FusionMode::Shading, FusionMode::Material, FusionMode::Image}) {
        s.fusion = test::mrPet(mode, {0.6f, 0.4f});
        const Image img = renderAs(GetParam(), test::phantomStudy(), s);
        ASSERT_EQ(img.layers().size(), s.fusion->inputs.size());
        double err = 0.0, total = 0.0;
        int depths = 0;
        for (int y = 0; y < img.height(); ++y) {
            for (int x = 0; x < img.width(); ++x) {
                openvdb::Vec4s sum(0.0f);
                for (const Image::Layer& l : img.layers()) {
                    const size_t p = l.index(x, y, img.width());
                    sum += l.rgba[p];
                    depths += std::isfinite(l.depth[p]);
                    EXPECT_GE(l.weight[p], 0.0f);
                    EXPECT_LE(l.weight[p], 1.0f + 1e-5f);
                }
                for (int c = 0; c < 4; ++c) err = std::max(err, double(std::abs(sum[c] - img.rgba(x, y)[c])));
                total += img.rgba(x, y)[3];
            }
        }
        EXPECT_LT(err, 1e-4) << fusionModeName(mode);
        EXPECT_GT(total, 50.0) << "the view must show the phantom";
        EXPECT_GT(depths, 100) << fusionModeName(mode);
    }
}

INSTANTIATE_TEST_SUITE_P(Defaults, DefaultsEveryRenderer, ::testing::ValuesIn(registeredRenderers()),
                         [](const ::testing::TestParamInfo<std::string>& info) { return info.param; });

TEST(ModalityDefaults, PorcineCtDefaultsMakeAirInactiveAndLeaveNoWalls)
{
    const std::string dir = test::sharedDataDir();
    const std::string path = dir + "/mridir_porcine_ct_mr/ct_ds2.nii.gz";
    if (dir.empty() || !fs::exists(path)) GTEST_SKIP() << "skipped: " << path << " is absent (put ../shared/data beside the clone)";
    openvdb::initialize();
    io::ConversionOptions o;
    o.kind = ModalityKind::CT;
    o.name = "CT";
    const Modality ct = io::readScan(path, o);
    EXPECT_EQ(ct.gridAs<openvdb::FloatGrid>()->background(), -1024.0f) << ct.backgroundNote();
    const openvdb::Coord d = ct.indexDims();
    const double fraction = double(ct.activeVoxelCount()) / (double(d.x()) * d.y() * d.z());
    EXPECT_LT(fraction, 0.5) << "air and the -2048 outside the reconstruction circle are inactive";
    EXPECT_FALSE(ct.gridAs<openvdb::FloatGrid>()->tree().isValueOn(openvdb::Coord(0, 0, d.z() / 2))) << "a corner outside the circle";
    // With the old background of 0 every voxel is active: the corners of a superior view lie
    // outside the reconstruction circle, where a wall used to show.
    io::ConversionOptions zero = o;
    zero.background = 0.0;
    const Study study = studyOf({io::readScan(path, zero)});
    Scene s = defaultScene();
    s.width = s.height = 64;
    s.camera.view = "superior";
    s.camera.orthographic = true;
    s.camera.fit = CameraSpec::Fit::Study;
    s.classification.preset = "ct-skin";
    const Image img = makeRenderer("raycast")->render(study, s);
    EXPECT_GT(img.rgba(32, 32)[3], 0.2f) << "the phantom shows";
    for (int k = 0; k < 4; ++k) EXPECT_EQ(img.rgba(k % 2 ? 63 - 2 : 2, k / 2 ? 63 - 2 : 2)[3], 0.0f) << "corner " << k;
}
