#include "RenderScenes.h"
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/pipeline/Shading.h>

using namespace sparse;

namespace {

void expectSceneError(const std::string& text, const std::string& needle)
{
    try {
        parseScene(text, "s.json");
        ADD_FAILURE() << "no error for " << text;
    } catch (const Exception& e) {
        EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
}

} // namespace

namespace {

void expectSamePoint(const ControlPoint& a, const ControlPoint& b, const std::string& what)
{
    EXPECT_EQ(a.value, b.value) << what;
    EXPECT_EQ(a.colour, b.colour) << what;
    EXPECT_EQ(a.alpha, b.alpha) << what;
    EXPECT_EQ(a.ke, b.ke) << what;
    EXPECT_EQ(a.ka, b.ka) << what;
    EXPECT_EQ(a.kd, b.kd) << what;
    EXPECT_EQ(a.ks, b.ks) << what;
    EXPECT_EQ(a.shininess, b.shininess) << what;
}

/// Every field of a scene as Scene.h documents its default (with @a lit: defaultScene()'s one
/// light; without, a default-constructed Scene's none).
void expectDefaultScene(const Scene& s, bool lit, const std::string& what)
{
    SCOPED_TRACE(what);
    EXPECT_EQ(s.modality, "");
    const ClassificationSpec& c = s.classification;
    EXPECT_EQ(c.kind, ClassificationSpec::Kind::Preset);
    EXPECT_EQ(c.preset, "");
    EXPECT_FALSE(c.relative);
    EXPECT_TRUE(c.points.empty());
    EXPECT_TRUE(c.gradientLevels.empty());
    EXPECT_TRUE(c.levelPoints.empty());
    EXPECT_FALSE(c.labelsGiven);
    EXPECT_TRUE(c.labels.sparseMaterials().empty());
    EXPECT_EQ(c.labels.classify(3).alpha, LabelTable().classify(3).alpha);
    EXPECT_EQ(c.channel, ColourChannel::Luminance);
    ControlPoint surface;  // defaultSurfaceMaterial(), as documented in Scene.cc
    surface.colour = openvdb::Vec3s(0.9f, 0.8f, 0.7f);
    surface.alpha = 1.0f;
    surface.ke = 0.0f;
    surface.ka = 0.15f;
    surface.kd = 0.75f;
    surface.ks = 0.3f;
    surface.shininess = 30.0f;
    expectSamePoint(s.surface, surface, "surface");
    expectSamePoint(defaultSurfaceMaterial(), surface, "defaultSurfaceMaterial()");
    EXPECT_EQ(s.shading, ShadingModel::SurfaceAndVolume);
    EXPECT_EQ(s.surfaceLo, 0.01f);
    EXPECT_EQ(s.surfaceHi, 0.05f);
    EXPECT_EQ(s.lighting.ambient, openvdb::Vec3s(1.0f));
    if (lit) {
        ASSERT_EQ(s.lighting.lights.size(), 1u);
        const Light& l = s.lighting.lights[0];
        EXPECT_EQ(l.type, Light::Type::Directional);
        EXPECT_TRUE(l.direction.eq(openvdb::Vec3d(0.4, -0.5, 1.0).unit(), 1e-12)) << l.direction;
        EXPECT_EQ(l.position, openvdb::Vec3d(0.0));
        EXPECT_EQ(l.colour, openvdb::Vec3s(1.0f));
        EXPECT_EQ(l.intensity, 1.0f);
        EXPECT_EQ(s.lightInCameraFrame, std::vector<bool>{true});
    } else {
        EXPECT_TRUE(s.lighting.lights.empty());
        EXPECT_TRUE(s.lightInCameraFrame.empty());
    }
    const CameraSpec& cam = s.camera;
    EXPECT_EQ(cam.view, "");
    EXPECT_EQ(cam.azimuth, 30.0);
    EXPECT_EQ(cam.elevation, 15.0);
    EXPECT_EQ(cam.distance, 0.0);
    EXPECT_FALSE(cam.eye.has_value());
    EXPECT_FALSE(cam.target.has_value());
    EXPECT_FALSE(cam.up.has_value());
    EXPECT_FALSE(cam.orthographic);
    EXPECT_EQ(cam.fov, 30.0);
    EXPECT_EQ(cam.orthoHeight, 0.0);
    EXPECT_EQ(cam.fit, CameraSpec::Fit::Visible);
    EXPECT_EQ(s.width, 512);
    EXPECT_EQ(s.height, 512);
    EXPECT_EQ(s.background, openvdb::Vec4s(0.0f, 0.0f, 0.0f, 1.0f));
    EXPECT_FALSE(s.aov);
    EXPECT_TRUE(s.clip.empty());
    EXPECT_EQ(s.renderer, "raycast");
    const RenderSettings& r = s.settings;
    EXPECT_EQ(r.step, 0.5);
    EXPECT_EQ(r.earlyTermination, 0.98f);
    EXPECT_EQ(r.opacityUnitMm, 1.0f);
    EXPECT_EQ(r.depthThreshold, 0.5f);
    EXPECT_EQ(r.blend, BlendMode::Composite);
    EXPECT_TRUE(r.jitter);
    EXPECT_FALSE(r.preintegration);
    for (const char* key : {"kernel", "name", "step", "reference", "spacing"}) EXPECT_FALSE(s.rendererOptions.has(key)) << key;
    EXPECT_FALSE(s.fusion.has_value());
    EXPECT_EQ(s.pipeline, Scene::Pipeline::Full);
}

} // namespace

TEST(Scene, EveryFieldHasADefault)
{
    expectDefaultScene(Scene(), false, "Scene()");
    expectDefaultScene(defaultScene(), true, "defaultScene()");
    // A scene file with no fields (a comment is none) is the default scene.
    expectDefaultScene(parseScene("{}", "s.json"), true, "{}");
    expectDefaultScene(parseScene(R"({"comment": "nothing set"})", "s.json"), true, "a comment only");
    // Empty blocks set nothing either.
    expectDefaultScene(parseScene(R"({"camera": {}, "image": {}, "renderer": {}, "shading": {}})", "s.json"), true,
                       "empty blocks");
}

TEST(Scene, ParsesTheFullSchema)
{
    const Scene s = parseScene(R"({
      "modality": "T1",
      "transfer_function": {"value_space": "relative", "points": [
          {"value": 0.2, "alpha": 0}, {"value": 0.5, "colour": [1, 0.5, 0], "alpha": 0.4, "ke": 0.2, "ks": 0.5}]},
      "shading": {"model": "volume", "surface_gradient": [0.02, 0.1]},
      "ambient": [0.2, 0.2, 0.2],
      "lights": [{"type": "directional", "direction": [0, 0, 1], "frame": "world"},
                 {"type": "point", "position": [10, 0, 0], "colour": [1, 0.9, 0.8], "intensity": 2}],
      "camera": {"view": "left", "projection": "orthographic", "height": 200},
      "image": {"width": 320, "height": 200, "background": [1, 1, 1, 0]},
      "renderer": {"name": "raycast", "step": 0.25, "blend": "mip", "early_termination": 0.95, "jitter": false}
    })", "s.json");
    EXPECT_EQ(s.modality, "T1");
    EXPECT_TRUE(s.classification.relative);
    ASSERT_EQ(s.classification.points.size(), 2u);
    EXPECT_FLOAT_EQ(s.classification.points[1].ke, 0.2f);
    EXPECT_EQ(s.shading, ShadingModel::Volume);
    ASSERT_EQ(s.lighting.lights.size(), 2u);
    EXPECT_FALSE(s.lightInCameraFrame[0]);
    EXPECT_EQ(s.lighting.lights[1].type, Light::Type::Point);
    EXPECT_EQ(s.camera.view, "left");
    EXPECT_TRUE(s.camera.orthographic);
    EXPECT_EQ(s.width, 320);
    EXPECT_EQ(s.background[3], 0.0f);
    EXPECT_EQ(s.settings.blend, BlendMode::Maximum);
    EXPECT_DOUBLE_EQ(s.settings.step, 0.25);
    EXPECT_FALSE(s.settings.jitter);
}

TEST(Scene, BadScenesNameTheField)
{
    expectSceneError(R"({"camera": {"fov": 30, "zoom": 2}})", "camera.zoom: unknown field");
    expectSceneError(R"({"colour": 1})", "colour: unknown field");
    expectSceneError(R"({"camera": {"fov": "wide"}})", "camera.fov: expected a number, got a string");
    expectSceneError(R"({"image": {"width": 0}})", "image.width: expected a value in [1, 32768], got 0");
    expectSceneError(R"({"renderer": {"step": -1}})", "renderer.step");
    expectSceneError(R"({"renderer": {"jitter": 1}})", "renderer.jitter: expected true or false");
    expectSceneError(R"({"renderer": {"blend": "sum"}})", "expected one of composite, mip, minip, average, got 'sum'");
    expectSceneError(R"({"transfer_function": {"preset": "rainbow"}})", "unknown transfer-function preset 'rainbow'");
    expectSceneError(R"({"transfer_function": {"points": [{"value": 2}, {"value": 1}]}})", "values must increase");
    expectSceneError(R"({"lights": [{"direction": [0, 0]}]})", "lights[0].direction: expected an array of 3 numbers");
    expectSceneError(R"({"camera": {"view": "front"}})", "camera.view");
    expectSceneError("{ not json", "not valid JSON");
}

TEST(Scene, NamedViewsLookFromTheirSide)
{
    const openvdb::Vec3d c(1, 2, 3);
    EXPECT_TRUE(Camera::namedView("anterior", c, 100).forward().eq(openvdb::Vec3d(0, 1, 0)));
    EXPECT_TRUE(Camera::namedView("posterior", c, 100).forward().eq(openvdb::Vec3d(0, -1, 0)));
    EXPECT_TRUE(Camera::namedView("left", c, 100).forward().eq(openvdb::Vec3d(-1, 0, 0)));
    EXPECT_TRUE(Camera::namedView("right", c, 100).forward().eq(openvdb::Vec3d(1, 0, 0)));
    EXPECT_TRUE(Camera::namedView("superior", c, 100).forward().eq(openvdb::Vec3d(0, 0, -1)));
    EXPECT_TRUE(Camera::namedView("inferior", c, 100).forward().eq(openvdb::Vec3d(0, 0, 1)));
    // From the front, the patient's left (+x in LPS) is on the viewer's right.
    EXPECT_TRUE(Camera::namedView("anterior", c, 100).right().eq(openvdb::Vec3d(1, 0, 0)));
    EXPECT_THROW(Camera::namedView("front", c, 100), ValueError);
}

TEST(Scene, TransferFunctionsInterpolateAndOpacityCorrects)
{
    ControlPoint a, b;
    a.value = 0;
    a.alpha = 0;
    b.value = 10;
    b.alpha = 0.8f;
    b.colour = openvdb::Vec3s(1, 0, 0);
    const TransferFunction1D tf({a, b});
    EXPECT_NEAR(tf.evaluate(5).alpha, 0.4f, 1e-6);
    EXPECT_NEAR(tf.classify(5.0f).alpha, 0.4f, 1e-3);
    EXPECT_EQ(tf.classify(-3.0f).alpha, 0.0f);
    EXPECT_NEAR(tf.classify(30.0f).alpha, 0.8f, 1e-6);
    // Two half steps absorb what one full step does.
    const float half = pipeline::correctOpacity(0.5f, 0.5f);
    EXPECT_NEAR(1.0f - (1.0f - half) * (1.0f - half), 0.5f, 1e-6);
    EXPECT_THROW(TransferFunction1D({b, a}), ValueError);
    LabelTable labels;
    LabelTable::Entry e;
    e.material.alpha = 0.7f;
    labels.set(5, e);
    e.visible = false;
    labels.set(6, e);
    EXPECT_EQ(labels.classify(5).alpha, 0.7f);
    EXPECT_EQ(labels.classify(6).alpha, 0.0f);
    EXPECT_EQ(labels.classify(7).alpha, 0.0f);
    EXPECT_EQ(labels.classify(100000).alpha, 0.0f);
}

TEST(Scene, AFittedCameraKeepsEveryCornerOfTheBoxInView)
{
    // An elongated box off the origin, seen from oblique orbits all round: every corner of
    // the box the camera fits projects inside the image less the margin, and one touches
    // it (the fit is tight). Any corner can be the one that decides the distance.
    const Study study = test::boxStudy(openvdb::CoordBBox(openvdb::Coord(-20, -6, -3), openvdb::Coord(9, 14, 30)), 1.0f);
    const openvdb::BBoxd box = study.worldBBox();
    for (bool ortho : {false, true}) {
        for (double azimuth = 10.0; azimuth < 360.0; azimuth += 40.0) {
            for (double elevation : {-55.0, -20.0, 15.0, 40.0, 70.0}) {
                Scene s = defaultScene();
                s.width = 120;
                s.height = 80;
                s.camera.azimuth = azimuth;
                s.camera.elevation = elevation;
                s.camera.orthographic = ortho;
                s.camera.fit = CameraSpec::Fit::Study;
                const Camera cam = resolveCamera(s, study);
                const double mx = CameraSpec::kFitMargin * s.width, my = CameraSpec::kFitMargin * s.height;
                double slack = HUGE_VAL;  // the least distance of a corner inside the margin
                for (int i = 0; i < 8; ++i) {
                    const openvdb::Vec3d p((i & 4) ? box.max().x() : box.min().x(), (i & 2) ? box.max().y() : box.min().y(),
                                           (i & 1) ? box.max().z() : box.min().z());
                    double px, py;
                    ASSERT_TRUE(cam.project(p, px, py)) << "corner " << i << " behind the eye";
                    const double inside = std::min(std::min(px - mx, s.width - mx - px), std::min(py - my, s.height - my - py));
                    EXPECT_GE(inside, -1e-6) << (ortho ? "orthographic" : "perspective") << ", azimuth " << azimuth
                                             << ", elevation " << elevation << ": corner " << i << " at (" << px << ", "
                                             << py << ")";
                    slack = std::min(slack, inside);
                }
                EXPECT_LT(slack, 1e-6) << "azimuth " << azimuth << ", elevation " << elevation << ": the fit is not tight";
            }
        }
    }
}
