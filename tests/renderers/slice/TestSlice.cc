// The slicing renderer's own tests (its perspective Beer-Lambert is the conformance suite's):
// back to front against front to back, brick budgets below the study, half-angle shadows
// against closed forms, threads, and
// every mode against the reference raycast on the real scans (skipped without
// ../shared/data or mricron-data).
#include "MniStudy.h"
#include "RenderScenes.h"

#include <sparse/Exceptions.h>
#include <sparse/RenderSession.h>
#include <sparse/slice/Slicer.h>

#include <cmath>

using namespace sparse;
using namespace sparse::test;
using sparse::slice::Slicer;

namespace {

/// @a scene rendered by @a r (a new slicer unless given) with renderer options @a options.
Image sliced(const Study& study, Scene scene, const std::vector<std::pair<std::string, std::string>>& options = {},
            bool threaded = true, Slicer* r = nullptr)
{
    scene.renderer = "slice";
    for (const auto& [key, json] : options) scene.rendererOptions.set(key, json);
    Slicer own;
    Slicer& use = r ? *r : own;
    use.setThreaded(threaded);
    return use.render(study, scene);
}

/// The phantom's fusion of MR and PET in mode @a mode.
Scene phantomFusion(FusionMode mode)
{
    Scene s = phantomScene();
    s.fusion = mrPet(mode, {0.5f, 0.5f});
    return s;
}

/// The largest difference of the colour and alpha channels of two images.
float maxDiff(const Image& a, const Image& b)
{
    float d = 0.0f;
    for (int y = 0; y < a.height(); ++y)
        for (int x = 0; x < a.width(); ++x)
            for (int c = 0; c < 4; ++c) d = std::max(d, std::abs(a.rgba(x, y)[c] - b.rgba(x, y)[c]));
    return d;
}

/// A floor (60 x 60 x 4 mm at z = -20, value @a floor) and a 10 mm cube 20 mm above it
/// (value 1), 1 mm voxels; values from 0 to @a floor.
Study floorAndCube(float floor = 1.0f)
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("scene");
    grid->setTransform(openvdb::math::Transform::createLinearTransform(1.0));
    grid->denseFill(openvdb::CoordBBox(openvdb::Coord(-30, -30, -20), openvdb::Coord(29, 29, -17)), floor, true);
    grid->denseFill(openvdb::CoordBBox(openvdb::Coord(-5, -5, 0), openvdb::Coord(4, 4, 9)), 1.0f, true);
    Modality m(grid);
    m.setValueRange(0.0, floor);
    Study s;
    s.add(m);
    return s;
}

/// Seen from above and in front, lit straight down (world frame): opaque, diffuse, a little
/// ambient light.
Scene floorScene()
{
    Scene s = defaultScene();
    ControlPoint lo, hi;
    lo.value = 0.49;
    hi.value = 0.51;
    hi.alpha = 0.9f;
    hi.ke = 0.0f;
    hi.ka = 0.2f;
    hi.kd = 0.8f;
    hi.ks = 0.0f;
    s.classification.kind = ClassificationSpec::Kind::Points;
    s.classification.points = {lo, hi};
    s.camera.eye = openvdb::Vec3d(0, -60, 100);
    s.camera.target = openvdb::Vec3d(0, 0, -10);
    s.camera.up = openvdb::Vec3d(0, 0, 1);
    s.camera.orthographic = true;
    s.camera.orthoHeight = 90.0;
    s.width = s.height = 96;
    Light down;
    down.direction = openvdb::Vec3d(0, 0, -1);
    s.lighting.lights = {down};
    s.lightInCameraFrame = {false};
    s.lighting.ambient = openvdb::Vec3s(1.0f);
    return s;
}

/// The pixel where world point @a w shows under @a scene's camera.
openvdb::Vec2i pixelOf(const Study& study, const Scene& scene, const openvdb::Vec3d& w)
{
    double x, y;
    EXPECT_TRUE(resolveCamera(scene, study).project(w, x, y));
    return openvdb::Vec2i(int(x), int(y));
}

} // namespace

TEST(Slice, BackToFrontEqualsFrontToBackWithItsDepthsAndLayers)
{
    // The over operator from the back and equation (2) from the front composite the same
    // samples: the same colours up to rounding, the same depths (back to front resolves them
    // from its trace), the same per-input outputs.
    const Study& study = phantomStudy();
    for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                            FusionMode::Colour}) {
        Scene s = phantomFusion(mode);
        s.aov = true;
        s.settings.earlyTermination = 1.0f;
        const Image back = sliced(study, s);
        const Image front = sliced(study, s, {{"order", "\"front-to-back\""}});
        ASSERT_GT(meanAlpha(back), 0.05) << fusionModeName(mode);
        EXPECT_LT(maxDiff(back, front), 2e-5f) << fusionModeName(mode);
        int depths = 0;
        for (int y = 0; y < s.height; ++y) {
            for (int x = 0; x < s.width; ++x) {
                EXPECT_EQ(back.depth(x, y), front.depth(x, y)) << fusionModeName(mode) << " at " << x << ", " << y;
                depths += std::isfinite(back.depth(x, y));
                for (size_t i = 0; i < 2; ++i) {
                    const Image::Layer& lb = back.layers()[i];
                    const Image::Layer& lf = front.layers()[i];
                    const size_t p = lb.index(x, y, s.width);
                    EXPECT_EQ(lb.depth[p], lf.depth[p]);
                    for (int c = 0; c < 4; ++c) EXPECT_NEAR(lb.rgba[p][c], lf.rgba[p][c], 2e-5f);
                    EXPECT_NEAR(lb.weight[p], lf.weight[p], 2e-5f);
                }
            }
        }
        EXPECT_GT(depths, 100) << fusionModeName(mode);
    }
}

TEST(Slice, ABudgetBelowTheStudyRendersTheSameImage)
{
    // Without a budget every brick is built once and kept: a second frame builds none. A
    // budget of a few bricks goes in batches, evicts and rebuilds every frame, and the image
    // is the same bit for bit (each pixel composites the same samples in the same order).
    // With shadows (the floor and the cube, lit obliquely) a plane's bricks go in chunks,
    // each built for the eye and again for the light.
    const Study cube = floorAndCube();
    for (bool shadows : {false, true}) {
        const Study& study = shadows ? cube : phantomStudy();
        Scene s = shadows ? floorScene() : phantomFusion(FusionMode::Material);
        if (shadows) s.lighting.lights[0].direction = openvdb::Vec3d(0.3, 0.2, -1).unit();
        auto turn = [&](double degrees) {
            if (shadows) s.camera.eye = openvdb::Vec3d(degrees, -60, 100);
            else s.camera.azimuth += degrees;
        };
        const std::vector<std::pair<std::string, std::string>> opt = {{"shadows", shadows ? "true" : "false"}};
        Slicer unlimited;
        const Image a = sliced(study, s, opt, true, &unlimited);
        const Slicer::BrickStats first = unlimited.brickStats();
        ASSERT_GT(meanAlpha(a), 0.05);
        ASSERT_GT(first.bricks, 20u);
        EXPECT_EQ(first.uploaded, first.bricks);
        EXPECT_EQ(first.evicted, 0u);
        turn(10.0);
        const Image a2 = sliced(study, s, opt, true, &unlimited);
        EXPECT_EQ(unlimited.brickStats().uploaded, 0u);
        EXPECT_EQ(unlimited.brickStats().resident, unlimited.brickStats().bricks);

        Slicer small;
        auto tight = opt;
        const double mb = 6.0 * double(first.brickBytes) / (1024.0 * 1024.0);
        tight.push_back({"brickBudgetMB", std::to_string(mb)});
        turn(shadows ? 0.0 : -10.0);
        EXPECT_TRUE(sliced(study, s, tight, true, &small).identical(a)) << "shadows " << shadows;
        const Slicer::BrickStats st = small.brickStats();
        EXPECT_GT(st.batches, 2u);
        if (shadows) {
            EXPECT_GT(st.batches, size_t(st.planes)) << "some plane went in chunks";
        }
        EXPECT_GT(st.evicted, 0u);
        EXPECT_LE(st.residentBytes, st.budgetBytes);
        EXPECT_GE(st.uploaded, st.bricks);
        turn(10.0);
        EXPECT_TRUE(sliced(study, s, tight, true, &small).identical(a2)) << "shadows " << shadows;
        EXPECT_GE(small.brickStats().uploaded, small.brickStats().bricks - 6);
    }
}

TEST(Slice, ACubeShadowsTheFloorBelowIt)
{
    // Lit straight down, the floor under the cube receives no direct light through 10 mm of
    // opacity 0.9 per mm: only the ambient term (0.2 of the lit floor's 1.0) remains. The
    // floor beside it and the cube's top face the light through nothing but their own first
    // samples (a volume shadows itself): lit alike. Without shadows all three are lit alike.
    const Study study = floorAndCube();
    const Scene s = floorScene();
    const Image plain = sliced(study, s);
    const Image shadowed = sliced(study, s, {{"shadows", "true"}});
    const openvdb::Vec2i under = pixelOf(study, s, openvdb::Vec3d(0, 0, -16.5));
    const openvdb::Vec2i beside = pixelOf(study, s, openvdb::Vec3d(18, 0, -16.5));
    const openvdb::Vec2i top = pixelOf(study, s, openvdb::Vec3d(0, 0, 9.5));
    auto grey = [](const Image& img, const openvdb::Vec2i& p) { return img.rgba(p.x(), p.y())[1]; };
    ASSERT_GT(grey(plain, beside), 0.5f);
    EXPECT_NEAR(grey(plain, under), grey(plain, beside), 0.02f);
    EXPECT_NEAR(grey(plain, top), grey(plain, beside), 0.02f);
    EXPECT_NEAR(grey(shadowed, top), grey(shadowed, beside), 0.02f);
    EXPECT_GT(grey(shadowed, beside), 0.6f * grey(plain, beside));
    EXPECT_NEAR(grey(shadowed, under), 0.2f * grey(plain, under), 0.03f);
    // A light coming towards the viewer (the eye composites back to front): the cube's
    // shadow falls 0.6 mm towards the camera per mm down, 10 to 16 mm in front of it.
    Scene facing = s;
    facing.camera.eye = openvdb::Vec3d(0, -100, 40);
    facing.lighting.lights[0].direction = openvdb::Vec3d(0, -0.6, -1).unit();
    ASSERT_LT(resolveCamera(facing, study).forward().dot(facing.lighting.lights[0].direction), 0.0);
    const Image b = sliced(study, facing, {{"shadows", "true"}});
    const Image bPlain = sliced(study, facing);
    const openvdb::Vec2i under2 = pixelOf(study, facing, openvdb::Vec3d(0, -13, -16.5));
    const openvdb::Vec2i beside2 = pixelOf(study, facing, openvdb::Vec3d(18, -13, -16.5));
    ASSERT_GT(grey(bPlain, beside2), 0.3f);
    EXPECT_NEAR(grey(bPlain, under2), grey(bPlain, beside2), 0.02f);
    EXPECT_LT(grey(b, under2), 0.5f * grey(b, beside2));
}

TEST(Slice, ATranslucentCubesShadowFollowsBeerLambertAlongTheLight)
{
    // The cube at 0.05 opacity per mm over an opaque floor (value 2): straight down, the light
    // reaches the floor under it through 10 mm of the cube, T = 0.95^10. There the floor shows
    // its ambient term plus the direct light of the floor beside it, times T (seen: T within
    // 4e-4).
    const Study study = floorAndCube(2.0f);
    Scene s = floorScene();
    ControlPoint clear = s.classification.points[0], cube = s.classification.points[1], floor = cube;
    cube.alpha = 0.05f;
    std::vector<ControlPoint> points{clear, cube, cube, floor, floor};
    points[2].value = 1.2;
    points[3].value = 1.3;
    points[4].value = 2.0;
    s.classification.points = points;
    const Image plain = sliced(study, s);
    const Image shadowed = sliced(study, s, {{"shadows", "true"}});
    const openvdb::Vec2i under = pixelOf(study, s, openvdb::Vec3d(0, 0, -16.5));
    const openvdb::Vec2i beside = pixelOf(study, s, openvdb::Vec3d(18, 0, -16.5));
    auto grey = [](const Image& img, const openvdb::Vec2i& p) { return double(img.rgba(p.x(), p.y())[1]); };
    ASSERT_GT(grey(plain, beside), 0.5);
    EXPECT_NEAR(grey(plain, under), grey(plain, beside), 0.02) << "the cube does not hide the floor point";
    const double ambient = 0.2 * grey(plain, under), t = std::pow(0.95, 10.0);
    EXPECT_NEAR(grey(shadowed, under), ambient + (grey(shadowed, beside) - ambient) * t, 0.01)
        << "transmittance " << (grey(shadowed, under) - ambient) / (grey(shadowed, beside) - ambient) << ", expected " << t;
}

TEST(Slice, ShadowsAreThreadSafeAndLitFromEitherSide)
{
    // The light behind the viewer (the eye composites front to back) and in front of it
    // (back to front): threads take tiles, the output is the same bit for bit.
    const Study& study = phantomStudy();
    for (double z : {1.0, -1.0}) {
        Scene s = phantomFusion(FusionMode::Shading);
        Light l;
        l.direction = openvdb::Vec3d(0.6, -0.3, z).unit();
        s.lighting.lights = {l};
        s.lightInCameraFrame = {true};
        const Image threaded = sliced(study, s, {{"shadows", "true"}}, true);
        const Image serial = sliced(study, s, {{"shadows", "true"}}, false);
        ASSERT_GT(meanAlpha(threaded), 0.05);
        EXPECT_TRUE(threaded.identical(serial)) << "light z " << z;
        EXPECT_GT(meanAbsDiff(threaded, sliced(study, s)), 1e-4) << "light z " << z << ": the shadows show";
    }
}

TEST(Slice, RefusesShadowsWithoutADirectionalLightAndOptionsItDoesNotTake)
{
    const Study& study = phantomStudy();
    Scene s = phantomFusion(FusionMode::Material);
    Light point;
    point.type = Light::Type::Point;
    s.lighting.lights = {point};
    s.lightInCameraFrame = {true};
    try {
        sliced(study, s, {{"shadows", "true"}});
        FAIL() << "shadows without a directional light";
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("renderer.shadows"), std::string::npos) << e.what();
    }
    EXPECT_THROW(sliced(study, phantomFusion(FusionMode::Material), {{"order", "\"sideways\""}}), Exception);
    EXPECT_THROW(sliced(study, phantomFusion(FusionMode::Material), {{"brickBudgetMB", "-1"}}), Exception);
    EXPECT_THROW(sliced(study, phantomFusion(FusionMode::Material), {{"kernel", "0.5"}}), Exception);
}

TEST(Slice, PreShadedBricksAgreeWithPostClassification)
{
    // cf reads the session's pre-shaded colours (the paper's path), mf and sf its
    // pre-classified materials; "classification": "post" reads the values as the full
    // pipeline does.
    for (FusionMode mode : {FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        Scene s = phantomFusion(mode);
        s.renderer = "slice";
        const Image full = sliced(phantomStudy(), s);
        s.pipeline = Scene::Pipeline::Intermediate;
        RenderSession pre(phantomStudy(), s, makeRenderer("slice"));
        Scene post = s;
        post.rendererOptions.set("classification", "\"post\"");
        RenderSession postSession(phantomStudy(), post, makeRenderer("slice"));
        const Image models = pre.render();
        EXPECT_GT(psnr(models, full), mode == FusionMode::Colour ? 26.0 : 36.0) << fusionModeName(mode);
        EXPECT_GT(meanAbsDiff(models, full), 0.0) << fusionModeName(mode) << ": the models were read";
        EXPECT_TRUE(postSession.render().identical(full)) << fusionModeName(mode) << ": classification post";
    }
}

TEST(Slice, EveryModeMatchesTheReferenceRaycastOnTheMniStudy)
{
    // T1 + AAL + SPECT, 256x256, perspective, equal weights: each mode at step 0.5 against
    // the raycaster at step 0.25 (linear premultiplied RGB), and cf from pre-shaded bricks
    // against the raycaster's own intermediate cf. Measured: see below.
    const Study& study = mniStudy();
    if (study.modalities().empty()) GTEST_SKIP() << "skipped: needs ../shared/data and mricron-data";
    for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                            FusionMode::Colour}) {
        Scene s = defaultScene();
        s.width = s.height = 256;
        s.fusion = mniFusion(mode);
        const Image reference = renderWith("raycast", study, s, 0.25);
        const Image slicedImage = renderWith("slice", study, s, 0.5);
        ASSERT_GT(meanAlpha(reference), 0.1) << fusionModeName(mode);
        const double db = psnr(slicedImage, reference);
        std::printf("%s: slice %.1f dB\n", fusionModeName(mode), db);
        EXPECT_GT(db, 35.0) << fusionModeName(mode);
        if (mode != FusionMode::Colour) continue;
        s.pipeline = Scene::Pipeline::Intermediate;
        s.settings.step = 0.5;
        s.renderer = "raycast";
        RenderSession ray(study, s, makeRenderer("raycast"));
        s.renderer = "slice";
        RenderSession sl(study, s, makeRenderer("slice"));
        const double rayDb = psnr(ray.render(), reference), sliceDb = psnr(sl.render(), reference);
        std::printf("cf from the models: raycast %.1f dB, slice %.1f dB\n", rayDb, sliceDb);
        EXPECT_GT(sliceDb, rayDb - 0.5);
    }
}
