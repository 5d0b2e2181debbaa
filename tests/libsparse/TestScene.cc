#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Scene.h>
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

TEST(Scene, EveryFieldHasADefault)
{
    const Scene s = parseScene("{}", "s.json");
    EXPECT_EQ(s.width, 512);
    EXPECT_EQ(s.settings.blend, BlendMode::Composite);
    EXPECT_EQ(s.shading, ShadingModel::SurfaceAndVolume);
    EXPECT_EQ(s.lighting.lights.size(), 1u);
    EXPECT_TRUE(s.settings.jitter);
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
