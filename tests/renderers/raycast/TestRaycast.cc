// The raycaster against closed forms and invariants (DESIGN.md section 8).
#include "RenderScenes.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>
#include <sparse/Renderer.h>
#include <sparse/pipeline/Jitter.h>
#include <sparse/raycast/Raycaster.h>

#include <cmath>

using namespace sparse;
using namespace sparse::test;

namespace {

Image render(const Study& study, const Scene& scene, RenderStats* stats = nullptr, bool threaded = true)
{
    raycast::Raycaster r;
    r.setThreaded(threaded);
    return r.render(study, scene, stats);
}

} // namespace

TEST(Raycast, StepRefinementConvergesThanksToOpacityCorrection)
{
    const Study study = makePhantom([] { PhantomOptions o; o.voxelScale = 2.0; return o; }());
    Scene s = defaultScene();
    s.modality = "MR";
    s.width = s.height = 96;
    s.classification.preset = "mr-brain";
    s.settings.step = 0.5;
    const Image coarse = render(study, s);
    s.settings.step = 0.25;
    const Image fine = render(study, s);
    double sum = 0.0, maxDiff = 0.0;
    for (int y = 0; y < 96; ++y) for (int x = 0; x < 96; ++x) {
        const double d = std::abs(coarse.rgba(x, y)[3] - fine.rgba(x, y)[3]);
        sum += d;
        maxDiff = std::max(maxDiff, d);
    }
    // Measured: mean 0.004, max 0.05 (at silhouettes). Without opacity correction the mean
    // alpha difference is about ten times larger.
    EXPECT_LT(sum / (96 * 96), 0.01);
    EXPECT_LT(maxDiff, 0.15);
}

TEST(Raycast, OneBrightVoxelLandsWhereTheCameraProjectsIt)
{
    openvdb::initialize();
    auto xform = openvdb::math::Transform::createLinearTransform(2.0);
    xform->postRotate(0.3, openvdb::math::Z_AXIS);
    xform->postTranslate(openvdb::Vec3d(5, -3, 7));
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("dot");
    grid->setTransform(xform);
    const openvdb::Coord ijk(6, -4, 3);
    grid->tree().setValue(ijk, 100.0f);
    grid->tree().setValue(openvdb::Coord(-8, 8, -8), 1.0f);  // a second, dim voxel widens the box
    Modality m(grid);
    m.setValueRange(0, 100);
    Study study;
    study.add(m);
    Scene s = defaultScene();
    s.settings.blend = BlendMode::Maximum;
    s.width = 128;
    s.height = 96;
    s.camera.azimuth = 40;
    s.camera.elevation = 25;
    s.camera.distance = 120;
    const Image img = render(study, s);
    int bx = -1, by = -1;
    float best = -1.0f;
    for (int y = 0; y < img.height(); ++y) for (int x = 0; x < img.width(); ++x) {
        const float v = img.value(x, y);
        if (!std::isnan(v) && v > best) { best = v; bx = x; by = y; }
    }
    double px, py;
    ASSERT_TRUE(resolveCamera(s, study).project(xform->indexToWorld(ijk), px, py));
    EXPECT_GT(best, 50.0f);
    EXPECT_LE(std::abs(bx + 0.5 - px), 1.0) << "x " << bx << " vs " << px;
    EXPECT_LE(std::abs(by + 0.5 - py), 1.0) << "y " << by << " vs " << py;
}

TEST(Raycast, OrthographicBoxHasTheExpectedSilhouette)
{
    // Box of 20 x 10 x 30 voxel centres (1 mm), seen from anterior (along +y): 20 mm wide
    // (x) and 30 mm high (z) plus half a voxel on each side.
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-10, -5, -15), openvdb::Coord(9, 4, 14)), 1.0f);
    Scene s = slabScene(0.5f, 0.25);
    s.camera.orthoHeight = 64.0;  // 1 mm per pixel at 64 px
    // Aim a quarter pixel off the axes so no pixel centre lies exactly on a face.
    s.camera.eye = openvdb::Vec3d(0.25, -100, 0.25);
    s.camera.target = openvdb::Vec3d(0.25, 0, 0.25);
    const Image img = render(study, s);
    int minX = 1000, maxX = -1, minY = 1000, maxY = -1, inside = 0;
    for (int y = 0; y < 64; ++y) for (int x = 0; x < 64; ++x) {
        if (img.rgba(x, y)[3] > 0.5f) {
            minX = std::min(minX, x); maxX = std::max(maxX, x);
            minY = std::min(minY, y); maxY = std::max(maxY, y);
            ++inside;
        }
    }
    // Pixel centres sit at x = px - 31.25 and z = 31.75 - py (mm). The faces are at
    // x = -10.5, 9.5 and z = -15.5, 14.5: columns 21..40, rows 18..47 (+z is up).
    EXPECT_EQ(minX, 21);
    EXPECT_EQ(maxX, 40);
    EXPECT_EQ(minY, 18);
    EXPECT_EQ(maxY, 47);
    EXPECT_EQ(inside, 20 * 30);
}

TEST(Raycast, EmptySpaceSkippingIsReal)
{
    // Two small blobs at opposite corners of a 128^3 box cost far fewer samples than the
    // same box filled.
    openvdb::initialize();
    auto sparseGrid = openvdb::FloatGrid::create(0.0f);
    sparseGrid->setName("sparse");
    sparseGrid->denseFill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(7)), 1.0f, true);
    sparseGrid->denseFill(openvdb::CoordBBox(openvdb::Coord(120), openvdb::Coord(127)), 1.0f, true);
    Modality sm(sparseGrid);
    sm.setValueRange(0, 1);
    Study sparseStudy;
    sparseStudy.add(sm);
    const Study denseStudy = boxStudy(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(127)), 1.0f);
    Scene s = slabScene(0.0001f, 0.5);
    s.camera.eye.reset();
    s.camera.target.reset();
    s.camera.orthographic = false;
    s.camera.azimuth = 30;
    s.camera.elevation = 20;
    s.camera.distance = 400;
    RenderStats sparseStats, denseStats;
    render(sparseStudy, s, &sparseStats);
    render(denseStudy, s, &denseStats);
    EXPECT_GT(sparseStats.samples, 0u);
    EXPECT_LT(double(sparseStats.samples), 0.05 * double(denseStats.samples))
        << sparseStats.samples << " vs " << denseStats.samples;
}

TEST(Raycast, JitterOffsetsAreFixedPerPixelAndSpreadOverAStep)
{
    // Offsets in [0, 1), spread evenly, and unlike between neighbours (no rings); the same
    // pixel always gets the same one.
    int quarters[4] = {0, 0, 0, 0};
    double neighbours = 0.0;
    for (int y = 0; y < 64; ++y) {
        for (int x = 0; x < 64; ++x) {
            const double j = pipeline::rayOffset(x, y);
            ASSERT_GE(j, 0.0);
            ASSERT_LT(j, 1.0);
            EXPECT_EQ(j, pipeline::rayOffset(x, y));
            ++quarters[int(j * 4.0)];
            neighbours += std::abs(j - pipeline::rayOffset(x + 1, y)) + std::abs(j - pipeline::rayOffset(x, y + 1));
        }
    }
    for (int q : quarters) EXPECT_NEAR(q / 4096.0, 0.25, 0.03);
    EXPECT_GT(neighbours / (2 * 4096.0), 0.3);  // independent uniform offsets: 1/3
}

TEST(Raycast, JitteredRaysFindTheFaceWithinAStepAndAreDeterministic)
{
    // An opaque box face at y = -20.5 mm seen along +y: the depth is the first sample past
    // the face, k step - shift from the pixel's origin, so within one step of the face in
    // every pixel (were the depth not measured from the eye again, up to two steps); without
    // jitter it is the same in every pixel.
    Study study;
    study.add(boxModality(openvdb::CoordBBox(openvdb::Coord(-30, -20, -30), openvdb::Coord(30, 19, 30)), 1.0f));
    Scene s = slabScene(1.0f, 0.3);
    const Camera cam = resolveCamera(s, study);
    auto depths = [&](bool jitter, double& lo, double& hi) {
        s.settings.jitter = jitter;
        const Image image = render(study, s);
        EXPECT_EQ(image.rgba(7, 9), render(study, s, nullptr, false).rgba(7, 9));
        lo = HUGE_VAL;
        hi = -HUGE_VAL;
        for (int y = 0; y < image.height(); ++y) {
            for (int x = 0; x < image.width(); ++x) {
                openvdb::Vec3d o, d;
                cam.ray(x + 0.5, y + 0.5, o, d);
                const double face = -20.5 - o.y();
                lo = std::min(lo, double(image.depth(x, y)) - face);
                hi = std::max(hi, double(image.depth(x, y)) - face);
            }
        }
        return image;
    };
    double lo = 0.0, hi = 0.0;
    const Image jittered = depths(true, lo, hi);
    EXPECT_GE(lo, -0.01);  // the function's ramp: values 0.49 to 0.51, 0.01 mm either side
    EXPECT_LT(hi, 0.3 + 0.01);
    EXPECT_GT(hi - lo, 0.25);  // spread over the step
    const Image again = render(study, s);
    for (int y = 0; y < 64; ++y) for (int x = 0; x < 64; ++x) ASSERT_EQ(jittered.rgba(x, y), again.rgba(x, y));
    depths(false, lo, hi);
    EXPECT_LT(hi - lo, 1e-4);
}

namespace {

/// Values 0.6 (1 - |y| / 30) along the view: the peak of shellFunction(), 0.495 to 0.505,
/// lies 0.5 mm deep twice along every ray, between samples 1 mm apart.
Modality shellVolume()
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("shell");
    auto acc = grid->getAccessor();
    for (int x = -30; x < 30; ++x)
        for (int y = -30; y <= 30; ++y)
            for (int z = -30; z < 30; ++z) acc.setValue(openvdb::Coord(x, y, z), 0.6f * (1.0f - float(std::abs(y)) / 30.0f));
    return Modality(grid);
}

std::vector<ControlPoint> shellFunction()
{
    ControlPoint lo, peak, hi;
    lo.value = 0.495;
    peak.value = 0.5;
    peak.alpha = 0.9f;
    hi.value = 0.505;
    return {lo, peak, hi};
}

/// The opacity of a ray through shellVolume(): optical depth 2 integral(tau(v) dv) / 0.02 per mm.
double shellOpacity()
{
    double integral = 0.0;
    constexpr int kN = 100000;
    for (int i = 0; i < kN; ++i) {
        const double u = (i + 0.5) / kN;  // across 0.495 to 0.505
        const double a = 0.9 * (1.0 - std::abs(2.0 * u - 1.0));
        integral += -std::log(1.0 - a) * 0.01 / kN;
    }
    return 1.0 - std::exp(-2.0 * integral / 0.02);
}

/// The worst difference of @a image's opacity from @a expected.
double worstOpacityError(const Image& image, double expected)
{
    double error = 0.0;
    for (int y = 0; y < image.height(); ++y)
        for (int x = 0; x < image.width(); ++x) error = std::max(error, std::abs(image.rgba(x, y)[3] - expected));
    return error;
}

} // namespace

TEST(Raycast, PreIntegrationFindsAThinShellBetweenSamples)
{
    // Pre-integration composites the shell in every pixel; sampling alone finds it or not
    // depending on where the samples fall.
    Study study;
    study.add(shellVolume());
    Scene s = slabScene(0.0f, 1.0);
    s.classification.points = shellFunction();
    s.modality = "shell";
    const double expected = shellOpacity();
    s.settings.preintegration = true;
    // The table's bins are 0.6 / 255 wide: a segment's ends are rounded to them, measured
    // worst 0.022 (0.505 to 0.547).
    EXPECT_LT(worstOpacityError(render(study, s), expected), 0.03) << "expected opacity " << expected;
    s.settings.preintegration = false;
    EXPECT_GT(worstOpacityError(render(study, s), expected), 0.2);
}

TEST(Raycast, PreIntegrationFindsTheShellInEveryModeThatClassifiesEachInput)
{
    // The shell fused with an empty input under weights (1, 0): pgf, mf, sf and cf classify
    // it by segments as the monomodal render does.
    Study study;
    study.add(shellVolume());
    study.add(boxModality(openvdb::CoordBBox(openvdb::Coord(-2), openvdb::Coord(1)), 0.0f, nullptr, "empty"));
    Scene s = slabScene(0.0f, 1.0);
    s.settings.preintegration = true;
    FusionSpec f;
    FusionInput shell, empty;
    shell.modality = "shell";
    shell.classification.kind = ClassificationSpec::Kind::Points;
    shell.classification.points = shellFunction();
    empty.modality = "empty";
    empty.classification = shell.classification;
    f.inputs = {shell, empty};
    f.weights.constant = {1.0f, 0.0f};
    const double expected = shellOpacity();
    for (FusionMode mode : {FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        f.mode = mode;
        s.fusion = f;
        EXPECT_LT(worstOpacityError(render(study, s), expected), 0.03) << fusionModeName(mode);
    }
}

TEST(Raycast, OnlyTheRaycasterPreIntegrates)
{
    Study study;
    study.add(shellVolume());
    Scene s = slabScene(0.0f, 1.0);
    s.classification.points = shellFunction();
    s.settings.preintegration = true;
    int others = 0;
    for (const std::string& name : registeredRenderers()) {
        if (name == "raycast") continue;
        ++others;
        s.renderer = name;
        try {
            makeRenderer(name)->render(study, s);
            ADD_FAILURE() << name << " pre-integrated";
        } catch (const ValueError& e) {
            EXPECT_NE(std::string(e.what()).find("preintegration"), std::string::npos) << e.what();
        }
    }
    EXPECT_EQ(others + 1, int(registeredRenderers().size())) << "raycast is registered";
    EXPECT_GT(others, 0);
}
