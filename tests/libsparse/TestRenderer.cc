// The renderer registry and the renderer block of a scene: names, errors, and options that
// reach the named renderer only.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Renderer.h>

using namespace sparse;

namespace {

/// A renderer that only reports what it was given: the registry's test double.
class OptionsRenderer : public Renderer
{
public:
    std::string name() const override { return "test-options"; }
    double gain = 0.0;

protected:
    void configure(const RendererOptions& options) override
    {
        options.expectOnly({"gain"}, name());
        gain = options.number("gain", 1.0, 0.0, 10.0);
    }
    Image renderScene(const Study&, const Scene& scene, const RenderContext&, RenderStats*, const ProgressFn&) override
    {
        return Image(scene.width, scene.height);
    }
};

const bool kRegistered = registerRenderer("test-options", [] { return std::make_unique<OptionsRenderer>(); });

std::string errorOf(const std::function<void()>& fn)
{
    try {
        fn();
    } catch (const Exception& e) {
        return e.what();
    }
    return "";
}

} // namespace

TEST(Registry, TheRegistryMakesRenderersByName)
{
    ASSERT_TRUE(kRegistered);
    const auto names = registeredRenderers();
    EXPECT_NE(std::find(names.begin(), names.end(), "test-options"), names.end());
    EXPECT_EQ(makeRenderer("test-options")->name(), "test-options");
    const std::string e = errorOf([] { makeRenderer("warp-drive"); });
    EXPECT_NE(e.find("renderer 'warp-drive' is not registered: expected one of"), std::string::npos) << e;
    EXPECT_NE(e.find("test-options"), std::string::npos) << e;
}

TEST(Registry, TheSceneHandsItsOwnFieldsToTheNamedRenderer)
{
    Scene s = parseScene(R"({"renderer": {"name": "test-options", "step": 0.25, "gain": 2.5}, "image": {"width": 8, "height": 4}})",
                         "scene.json");
    EXPECT_EQ(s.renderer, "test-options");
    EXPECT_EQ(s.settings.step, 0.25);
    EXPECT_TRUE(s.rendererOptions.has("gain"));
    EXPECT_FALSE(s.rendererOptions.has("step"));
    auto r = makeRenderer("test-options");
    const Image img = r->render(Study(), s);
    EXPECT_EQ(img.width(), 8);
    EXPECT_EQ(static_cast<OptionsRenderer&>(*r).gain, 2.5);

    // A field the renderer does not take, and a bad value, are errors that name the field.
    Scene bad = parseScene(R"({"renderer": {"name": "test-options", "gian": 2}})", "scene.json");
    std::string e = errorOf([&] { r->render(Study(), bad); });
    EXPECT_NE(e.find("scene.json: renderer.gian: unknown field for renderer 'test-options'"), std::string::npos) << e;
    EXPECT_NE(e.find("gain"), std::string::npos) << e;
    bad = parseScene(R"({"renderer": {"name": "test-options", "gain": "loud"}})", "scene.json");
    e = errorOf([&] { r->render(Study(), bad); });
    EXPECT_NE(e.find("scene.json: renderer.gain: expected a number, got a string"), std::string::npos) << e;
    bad = parseScene(R"({"renderer": {"name": "test-options", "gain": 11}})", "scene.json");
    EXPECT_THROW(r->render(Study(), bad), ValueError);
    // The common fields keep their checks.
    EXPECT_THROW(parseScene(R"({"renderer": {"name": "test-options", "step": "fine"}})", "scene.json"), FormatError);
    // A scene naming another renderer is refused rather than rendered by the wrong one.
    Scene other = s;
    other.renderer = "raycast";
    e = errorOf([&] { r->render(Study(), other); });
    EXPECT_NE(e.find("renderer.name is 'raycast', but this renderer is 'test-options'"), std::string::npos) << e;
}
