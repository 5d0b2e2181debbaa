// RenderSession: each kind of parameter change rebuilds exactly the models it invalidates.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>
#include <sparse/RenderSession.h>
#include <sparse/raycast/Raycaster.h>

#include <set>

using namespace sparse;
using sparse::test::phantomStudy;

namespace {

Scene fusedScene(FusionMode mode)
{
    Scene s = defaultScene();
    s.width = s.height = 32;
    FusionSpec f;
    f.mode = mode;
    for (const char* name : {"MR", "PET", "labels"}) {
        FusionInput in;
        in.modality = name;
        if (std::string(name) != "labels") in.classification.preset = "mr-brain";
        f.inputs.push_back(in);
    }
    f.weights.constant = {0.4f, 0.3f, 0.3f};
    s.fusion = f;
    return s;
}

/// Mean and largest absolute difference over the RGBA channels of two images.
struct Difference
{
    double mean = 0.0, max = 0.0;
};
Difference difference(const Image& a, const Image& b)
{
    Difference d;
    for (int y = 0; y < a.height(); ++y) for (int x = 0; x < a.width(); ++x) for (int c = 0; c < 4; ++c) {
        const double e = std::abs(double(a.rgba(x, y)[c]) - double(b.rgba(x, y)[c]));
        d.mean += e;
        d.max = std::max(d.max, e);
    }
    d.mean /= 4.0 * a.width() * a.height();
    return d;
}

double meanAlpha(const Image& a)
{
    double sum = 0.0;
    for (int y = 0; y < a.height(); ++y) for (int x = 0; x < a.width(); ++x) sum += a.rgba(x, y)[3];
    return sum / (a.width() * a.height());
}

/// The kinds of model ("gradient", "materials", "shaded", "fused") built by
/// the session's last models() call, with the modality for per-modality ones.
std::multiset<std::string> built(const RenderSession& session)
{
    std::multiset<std::string> out;
    for (const ModelCache::Event& e : session.lastEvents()) {
        if (e.hit) continue;
        const std::string& k = e.key;
        if (k.rfind("fused", 0) == 0) out.insert("fused");
        else out.insert(k.substr(0, k.find('@')));  // kind/modality
    }
    return out;
}

} // namespace

TEST(RenderSession, EachChangeRebuildsExactlyWhatItInvalidates)
{
    using Set = std::multiset<std::string>;
    const Set none;
    const Set gradients{"gradient/MR", "gradient/PET", "gradient/labels"};
    const Set materials{"materials/MR", "materials/PET", "materials/labels"};
    const Set shaded{"shaded/MR", "shaded/PET", "shaded/labels"};
    struct Expect
    {
        FusionMode mode;
        Set first, camera, light, tf, beta;
    };
    Set all = gradients;
    all.insert(materials.begin(), materials.end());
    Set cfFirst = all;
    cfFirst.insert(shaded.begin(), shaded.end());
    const Expect table[] = {
        {FusionMode::Property, {"fused"}, none, none, none, {"fused"}},
        {FusionMode::PropertyGradient, gradients, none, none, none, none},
        {FusionMode::Material, all, none, none, {"materials/PET"}, none},
        {FusionMode::Shading, all, none, none, {"materials/PET"}, none},
        // Pre-shaded colours with the specular term follow the camera and the lights.
        {FusionMode::Colour, cfFirst, shaded, shaded, {"materials/PET", "shaded/PET"}, none},
    };
    for (const Expect& e : table) {
        SCOPED_TRACE(fusionModeName(e.mode));
        RenderSession session(phantomStudy(), fusedScene(e.mode), std::make_unique<raycast::Raycaster>());
        session.models();
        EXPECT_EQ(built(session), e.first);
        session.models();
        EXPECT_EQ(built(session), none) << "nothing changed";

        CameraSpec cam = session.scene().camera;
        cam.azimuth += 40.0;
        session.setCamera(cam);
        session.models();
        EXPECT_EQ(built(session), e.camera) << "camera";

        Lighting lights = session.scene().lighting;
        lights.ambient = openvdb::Vec3s(0.6f);
        session.setLighting(lights, session.scene().lightInCameraFrame);
        session.models();
        EXPECT_EQ(built(session), e.light) << "light";

        ClassificationSpec tf;
        tf.preset = "hot-metal";
        session.setTransferFunction(1, tf);
        session.models();
        EXPECT_EQ(built(session), e.tf) << "transfer function of PET";

        WeightFunction w;
        w.constant = {0.2f, 0.5f, 0.3f};
        session.setWeights(w);
        session.models();
        EXPECT_EQ(built(session), e.beta) << "weights";
    }
}

TEST(RenderSession, TheCacheBudgetBoundsTheModels)
{
    // A budget below one modality's models: every call rebuilds, and the cache stays within it.
    RenderSession session(phantomStudy(), fusedScene(FusionMode::Material), std::make_unique<raycast::Raycaster>(), 1 << 20);
    for (int i = 0; i < 2; ++i) {
        const IntermediateModels m = session.models();
        ASSERT_EQ(m.materials.size(), 3u);
        EXPECT_LE(session.cache().bytes(), session.cache().budget());
    }
}

TEST(RenderSession, SettersCheckTheirInput)
{
    RenderSession session(phantomStudy(), fusedScene(FusionMode::Material), std::make_unique<raycast::Raycaster>());
    EXPECT_THROW(session.setTransferFunction(3, ClassificationSpec{}), KeyError);
    WeightFunction bad;
    bad.constant = {0.5f, 0.5f, 0.5f};
    EXPECT_THROW(session.setWeights(bad), ValueError);
    session.setFusionMode(FusionMode::Colour);
    EXPECT_EQ(session.scene().fusion->mode, FusionMode::Colour);
    const Image img = session.render();
    EXPECT_EQ(img.width(), 32);
}

TEST(RenderSession, ColourFusionFromPreShadedModelsMatchesTheFullPipeline)
{
    // Pre-shading classifies and shades before interpolating: the images differ by design,
    // within the bound measured here (mean abs 0.0057, max 0.50 on the phantom at 96x96: a
    // few silhouette pixels where the interpolated opacity crosses the surface differently).
    Scene scene = fusedScene(FusionMode::Colour);
    scene.width = scene.height = 96;
    RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
    const Image full = session.render();
    scene.pipeline = Scene::Pipeline::Intermediate;
    session.setScene(scene);
    const Image pre = session.render();
    const Difference d = difference(full, pre);
    ASSERT_GT(meanAlpha(full), 0.05) << "the view must show the phantom";
    EXPECT_LT(d.mean, 0.01) << "max " << d.max;
    EXPECT_LT(d.max, 0.6) << "mean " << d.mean;
    // Re-fusion: a new beta reuses every model.
    WeightFunction w;
    w.constant = {0.6f, 0.2f, 0.2f};
    session.setWeights(w);
    const Image refused = session.render();
    for (const ModelCache::Event& e : session.lastEvents()) EXPECT_TRUE(e.hit) << e.key;
    double changed = 0.0;
    for (int y = 0; y < 96; ++y) for (int x = 0; x < 96; ++x) changed += std::abs(refused.rgba(x, y)[0] - pre.rgba(x, y)[0]);
    EXPECT_GT(changed, 1.0) << "the weights must show";
    // Other modes do not read models yet: a clear error.
    scene.fusion->mode = FusionMode::Material;
    session.setScene(scene);
    EXPECT_THROW(session.render(), ValueError);
}

TEST(RenderSession, PropertyFusionFromTheFusedGridMatchesTheFullPipeline)
{
    // The fused property sampled once on the finest input's grid, then interpolated, against
    // the inputs interpolated and then fused: equal where the weights are constant, up to the
    // resampling (measured: mean abs 0.0030 on the phantom at 96x96).
    Scene scene = fusedScene(FusionMode::Property);
    scene.width = scene.height = 96;
    scene.fusion->fused = scene.fusion->inputs[0].classification;
    scene.fusion->fused.relative = true;
    scene.fusion->fusedGiven = true;
    RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
    const Image full = session.render();
    scene.pipeline = Scene::Pipeline::Intermediate;
    session.setScene(scene);
    const Image pre = session.render();
    ASSERT_GT(meanAlpha(full), 0.05);
    EXPECT_LT(difference(full, pre).mean, 0.01);
    // And a changed beta rebuilds the fused property only.
    WeightFunction w;
    w.constant = {0.6f, 0.2f, 0.2f};
    session.setWeights(w);
    session.render();
    size_t builds = 0;
    for (const ModelCache::Event& e : session.lastEvents()) builds += !e.hit;
    EXPECT_EQ(builds, 1u);
}

TEST(RenderSession, ColourFusionFromModelsHonoursRulesOnValuesAndGradients)
{
    // "MR where its gradient is steep, else PET": the intermediate path still reads the
    // inputs' values and gradients for the weights.
    Scene scene = fusedScene(FusionMode::Colour);
    scene.width = scene.height = 96;
    WeightFunction w;
    w.kind = WeightFunction::Kind::Rules;
    WeightRule rule;
    WeightCondition cond;
    cond.input = 0;
    cond.gradientAbove = 0.02;
    rule.conditions = {cond};
    rule.weights = {1.0f, 0.0f, 0.0f};
    w.rules = {rule};
    w.otherwise = {0.0f, 1.0f, 0.0f};
    scene.fusion->weights = w;
    RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
    const Image full = session.render();
    scene.pipeline = Scene::Pipeline::Intermediate;
    session.setScene(scene);
    const Image pre = session.render();
    scene.fusion->weights.rules.clear();  // PET everywhere: what ignoring the rule would give
    session.setScene(scene);
    const Image petOnly = session.render();
    const double same = difference(full, pre).mean, differ = difference(petOnly, pre).mean;
    EXPECT_LT(same, 0.5 * differ) << same << " vs " << differ;
}
