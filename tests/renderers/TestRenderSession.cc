// RenderSession: each kind of parameter change rebuilds exactly the models it invalidates.
#include "RenderScenes.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>
#include <sparse/RenderSession.h>
#include <sparse/raycast/Raycaster.h>

#include <set>

using namespace sparse;
using sparse::test::meanAlpha;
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


/// Expect @a replayed, a re-fusion of @a session from its ray record, to equal the render of
/// the session's scene with nothing recorded (no session, no cache; cf still from its
/// pre-shaded models) up to the record's 16-bit channels (measured on the phantom: mean abs
/// below 1e-5, max below 2e-3).
void expectEqualsUnrecordedRender(const RenderSession& session, const Image& replayed)
{
    Scene direct = session.scene();
    if (direct.fusion->mode != FusionMode::Colour) direct.pipeline = Scene::Pipeline::Full;
    raycast::Raycaster raycaster;
    const Image reference = raycaster.render(session.study(), direct);
    ASSERT_GT(meanAlpha(reference), 0.05) << "the view must show the phantom";
    const Difference d = difference(reference, replayed);
    EXPECT_LT(d.mean, 1e-4) << "max " << d.max;
    EXPECT_LT(d.max, 5e-3) << "mean " << d.mean;
}

/// The kinds of model ("gradient", "materials", "shaded", "fused", "rays") built in
/// @a events, with the modality for per-modality ones.
std::multiset<std::string> built(const std::vector<ModelCache::Event>& events)
{
    std::multiset<std::string> out;
    for (const ModelCache::Event& e : events) {
        if (e.hit) continue;
        const std::string& k = e.key;
        if (k.rfind("fused", 0) == 0) out.insert("fused");
        else if (k.rfind("rays/", 0) == 0) out.insert("rays");
        else out.insert(k.substr(0, k.find('@')));  // kind/modality
    }
    return out;
}

using Set = std::multiset<std::string>;

/// What a matrix row expects each change to rebuild.
struct Expect
{
    FusionMode mode;
    Set first, camera, light, tf, beta;
};

/// Apply the matrix's changes in turn to a session, calling @a step after each, and compare
/// what @a step built with @a e.
template<typename StepFn>
void checkInvalidation(RenderSession& session, const Expect& e, const StepFn& step)
{
    const Set none;
    EXPECT_EQ(step(), e.first);
    EXPECT_EQ(step(), none) << "nothing changed";

    CameraSpec cam = session.scene().camera;
    cam.azimuth += 40.0;
    session.setCamera(cam);
    EXPECT_EQ(step(), e.camera) << "camera";

    Lighting lights = session.scene().lighting;
    lights.ambient = openvdb::Vec3s(0.6f);
    session.setLighting(lights, session.scene().lightInCameraFrame);
    EXPECT_EQ(step(), e.light) << "light";

    ClassificationSpec tf;
    tf.preset = "hot-metal";
    session.setTransferFunction(1, tf);
    EXPECT_EQ(step(), e.tf) << "transfer function of PET";

    WeightFunction w;
    w.constant = {0.2f, 0.5f, 0.3f};
    session.setWeights(w);
    EXPECT_EQ(step(), e.beta) << "weights";
}

const Set kNone;
const Set kGradients{"gradient/MR", "gradient/PET", "gradient/labels"};
const Set kMaterials{"materials/MR", "materials/PET", "materials/labels"};
const Set kShaded{"shaded/MR", "shaded/PET", "shaded/labels"};

Set unite(std::initializer_list<Set> sets)
{
    Set out;
    for (const Set& s : sets) out.insert(s.begin(), s.end());
    return out;
}

} // namespace

TEST(RenderSession, EachChangeRebuildsExactlyTheGridModelsItInvalidates)
{
    // The grid models of DESIGN.md section 5's table, as buildIntermediateModels() keeps them.
    const Expect table[] = {
        {FusionMode::Property, {"fused"}, kNone, kNone, kNone, {"fused"}},
        {FusionMode::PropertyGradient, kGradients, kNone, kNone, kNone, kNone},
        {FusionMode::Material, unite({kGradients, kMaterials}), kNone, kNone, {"materials/PET"}, kNone},
        {FusionMode::Shading, unite({kGradients, kMaterials}), kNone, kNone, {"materials/PET"}, kNone},
        // Pre-shaded colours with the specular term follow the camera and the lights.
        {FusionMode::Colour, unite({kGradients, kMaterials, kShaded}), kShaded, kShaded, {"materials/PET", "shaded/PET"}, kNone},
    };
    for (const Expect& e : table) {
        SCOPED_TRACE(fusionModeName(e.mode));
        RenderSession session(phantomStudy(), fusedScene(e.mode), std::make_unique<raycast::Raycaster>());
        ModelCache cache;
        checkInvalidation(session, e, [&] {
            cache.takeEvents();
            buildIntermediateModels(session.study(), session.scene(), cache);
            return built(cache.takeEvents());
        });
    }
}

TEST(RenderSession, EachChangeRebuildsExactlyTheRaycastersModelsItInvalidates)
{
    // What the raycaster reads in the intermediate pipeline: pf the fused grid; pgf, mf, sf
    // and cf a ray record, which follows the camera, the transfer functions and (where the
    // inputs are shaded before the fusion) the lights, never the weights. The second render
    // of the same rays records them: each step renders twice.
    const Set rays{"rays"};
    const Expect table[] = {
        {FusionMode::Property, {"fused"}, kNone, kNone, kNone, {"fused"}},
        {FusionMode::PropertyGradient, rays, rays, kNone, rays, kNone},
        {FusionMode::Material, rays, rays, kNone, rays, kNone},
        {FusionMode::Shading, rays, rays, rays, rays, kNone},
        {FusionMode::Colour, unite({kGradients, kMaterials, kShaded, rays}), unite({kShaded, rays}),
         unite({kShaded, rays}), {"materials/PET", "shaded/PET", "rays"}, kNone},
    };
    for (const Expect& e : table) {
        SCOPED_TRACE(fusionModeName(e.mode));
        Scene scene = fusedScene(e.mode);
        scene.pipeline = Scene::Pipeline::Intermediate;
        RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
        checkInvalidation(session, e, [&] {
            session.render();
            Set out = built(session.lastEvents());
            session.render();
            for (const std::string& k : built(session.lastEvents())) out.insert(k);
            return out;
        });
    }
}

TEST(RenderSession, TheCacheBudgetBoundsTheModels)
{
    // A budget below one modality's models: every call rebuilds, and the cache stays within it.
    {
        ModelCache cache(1 << 20);
        for (int i = 0; i < 2; ++i) {
            const IntermediateModels m =
                buildIntermediateModels(phantomStudy(), fusedScene(FusionMode::Material), cache);
            ASSERT_EQ(m.materials.size(), 3u);
            EXPECT_LE(cache.bytes(), cache.budget());
        }
    }
    // A budget below one ray record: nothing is kept, and the renders stay right.
    Scene scene = fusedScene(FusionMode::Material);
    scene.pipeline = Scene::Pipeline::Intermediate;
    RenderSession small(phantomStudy(), scene, std::make_unique<raycast::Raycaster>(), 1024);
    RenderSession large(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
    small.render();  // the first render of the rays records nothing
    large.render();
    for (int i = 0; i < 2; ++i) {
        const Image a = small.render();
        EXPECT_EQ(built(small.lastEvents()), Set{"rays"}) << "render " << i;
        EXPECT_LE(small.cache().bytes(), small.cache().budget());
        // The second large render replays its record: equal up to the record's quantisation.
        EXPECT_LT(difference(a, large.render()).max, 1e-3);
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
    // within the bound measured here (mean abs 0.0056, max 0.70 on the phantom at 96x96: a
    // few silhouette pixels where the interpolated opacity crosses the surface differently;
    // the max was 0.50 before samples outside a grid's field of view read no data).
    Scene scene = fusedScene(FusionMode::Colour);
    scene.width = scene.height = 96;
    scene.camera.fit = CameraSpec::Fit::Study;  // the framing the bound was measured at
    RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
    const Image full = session.render();
    scene.pipeline = Scene::Pipeline::Intermediate;
    session.setScene(scene);
    const Image pre = session.render();
    const Difference d = difference(full, pre);
    ASSERT_GT(meanAlpha(full), 0.05) << "the view must show the phantom";
    EXPECT_LT(d.mean, 0.01) << "max " << d.max;
    EXPECT_LT(d.max, 0.75) << "mean " << d.mean;
    // Re-fusion: a new beta reuses every grid model (and records the rays: their second render).
    WeightFunction w;
    w.constant = {0.6f, 0.2f, 0.2f};
    session.setWeights(w);
    const Image refused = session.render();
    EXPECT_EQ(built(session.lastEvents()), Set{"rays"});
    double changed = 0.0;
    for (int y = 0; y < 96; ++y) for (int x = 0; x < 96; ++x) changed += std::abs(refused.rgba(x, y)[0] - pre.rgba(x, y)[0]);
    EXPECT_GT(changed, 1.0) << "the weights must show";
}

TEST(RenderSession, ReFusionShadesPointLightsBackLightsAndEveryShininessAsTheFullPipeline)
{
    // pgf and mf re-fuse and shade four samples at a time: a point light (its direction
    // per sample), a light from behind (reaching few samples) and fused shininesses from 6.8
    // (0.8 x 3.5 + 0.2 x 20: std::pow's share) to 84 (repeated squaring) must shade as the
    // full pipeline does.
    ControlPoint p0, p1, p2;
    p1.value = 0.3;
    p1.alpha = 0.3f;
    p0.shininess = p1.shininess = 3.5f;
    p2.value = 1.0;
    p2.alpha = 0.9f;
    p2.colour = openvdb::Vec3s(0.9f, 0.6f, 0.5f);
    p2.ke = 0.1f;
    p2.ks = 0.6f;
    p2.shininess = 100.0f;
    Light point, back;
    point.type = Light::Type::Point;
    point.position = openvdb::Vec3d(40.0, -220.0, 60.0);
    point.colour = openvdb::Vec3s(1.0f, 0.9f, 0.8f);
    back.direction = openvdb::Vec3d(0.0, -1.0, 0.0);
    back.intensity = 0.5f;
    WeightFunction mostlyFirst;
    mostlyFirst.constant = {0.8f, 0.1f, 0.1f};
    for (FusionMode mode : {FusionMode::PropertyGradient, FusionMode::Material}) {
        SCOPED_TRACE(fusionModeName(mode));
        Scene scene = fusedScene(mode);
        scene.width = scene.height = 64;
        scene.fusion->inputs[0].classification.kind = ClassificationSpec::Kind::Points;
        scene.fusion->inputs[0].classification.relative = true;
        scene.fusion->inputs[0].classification.points = {p0, p1, p2};
        scene.lighting.lights = {point, back};
        scene.pipeline = Scene::Pipeline::Intermediate;
        RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
        session.render();
        session.render();
        session.setWeights(mostlyFirst);
        RenderStats stats;
        const Image replayed = session.render(&stats);
        EXPECT_GT(stats.replayed, stats.samples / 2);
        expectEqualsUnrecordedRender(session, replayed);
    }
}

TEST(RenderSession, ReFusionUnderWeightsOnValuesMatchesTheFullPipeline)
{
    // Weights that read the inputs' gradients: the record keeps values, gradient magnitudes
    // and ids too, and a re-fusion under new rules equals the full render under them.
    auto rules = [](double threshold, std::vector<float> steep, std::vector<float> otherwise) {
        return test::gradientSelection(0, threshold, std::move(steep), std::move(otherwise));
    };
    for (FusionMode mode : {FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        SCOPED_TRACE(fusionModeName(mode));
        Scene scene = fusedScene(mode);
        scene.width = scene.height = 64;
        scene.fusion->weights = rules(0.02, {0.7f, 0.2f, 0.1f}, {0.2f, 0.3f, 0.5f});
        scene.pipeline = Scene::Pipeline::Intermediate;
        RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
        session.render();
        const Image recorded = session.render();
        session.setWeights(rules(0.05, {0.5f, 0.1f, 0.4f}, {0.6f, 0.2f, 0.2f}));
        RenderStats stats;
        const Image replayed = session.render(&stats);
        EXPECT_GT(stats.replayed, stats.samples / 2);
        expectEqualsUnrecordedRender(session, replayed);
        EXPECT_GT(difference(recorded, replayed).mean, 1e-3) << "the weights must show";
    }
}

TEST(RenderSession, ReFusionFromTheRayRecordMatchesTheFullPipeline)
{
    // The record holds what the full pipeline computes before the fusion, in 16-bit channels:
    // a re-fusion from it equals the full render at the new weights up to that quantisation,
    // including rays that the new weights let see deeper than the record and that march on
    // from its end.
    // cf from the record equals cf from the pre-shaded models it was recorded from.
    WeightFunction opaqueFirst, clearFirst;
    opaqueFirst.constant = {0.8f, 0.1f, 0.1f};
    clearFirst.constant = {0.1f, 0.1f, 0.8f};
    for (FusionMode mode : {FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        SCOPED_TRACE(fusionModeName(mode));
        Scene scene = fusedScene(mode);
        scene.width = scene.height = 96;
        scene.fusion->weights = opaqueFirst;
        scene.pipeline = Scene::Pipeline::Intermediate;
        RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
        RenderStats stats;
        session.render(&stats);
        EXPECT_EQ(built(session.lastEvents()).count("rays"), 0u) << "the first render of the rays records nothing";
        const Image recorded = session.render(&stats);
        EXPECT_EQ(built(session.lastEvents()).count("rays"), 1u);
        EXPECT_EQ(stats.replayed, 0u);
        session.setWeights(clearFirst);
        const Image replayed = session.render(&stats);
        for (const ModelCache::Event& e : session.lastEvents()) EXPECT_TRUE(e.hit) << e.key;
        EXPECT_GT(stats.replayed, 0u);
        EXPECT_GT(stats.samples, stats.replayed) << "some rays must march on past the record";
        expectEqualsUnrecordedRender(session, replayed);
        EXPECT_GT(difference(recorded, replayed).mean, 1e-3) << "the weights must show";

        // One record at a time: a new view's replaces the old one's.
        auto records = [&] {
            const std::vector<std::string> keys = session.cache().keys();
            return std::count_if(keys.begin(), keys.end(), [](const std::string& k) { return k.rfind("rays/", 0) == 0; });
        };
        EXPECT_EQ(records(), 1);
        CameraSpec cam = session.scene().camera;
        cam.azimuth += 30.0;
        session.setCamera(cam);
        session.render();
        session.render();
        EXPECT_EQ(built(session.lastEvents()).count("rays"), 1u);
        EXPECT_EQ(records(), 1);
    }
}

TEST(RenderSession, ReFusionWithAJointFunctionMatchesTheFullPipeline)
{
    // pgf classified by a joint function over the MR's and PET's values, the labels' ids and
    // the MR's gradient magnitude: the record keeps each sample's joint point, so new weights
    // (which fuse the gradient) replay it; a new joint function records anew.
    Scene scene = fusedScene(FusionMode::PropertyGradient);
    scene.width = scene.height = 64;
    scene.pipeline = Scene::Pipeline::Intermediate;
    JointFunction joint;
    joint.axes = {JointAxis{0, JointAxis::Quantity::Value}, JointAxis{1, JointAxis::Quantity::Value},
                  JointAxis{2, JointAxis::Quantity::Value}, JointAxis{0, JointAxis::Quantity::Gradient}};
    JointRegion hot, edges, tissue;
    hot.lo[1] = 0.6f;  // PET high, at any MR value
    hot.point.colour = openvdb::Vec3s(1.0f, 0.3f, 0.1f);
    hot.point.alpha = 0.5f;
    edges.shape = JointRegion::Shape::Gaussian;  // the MR's edges, inside a label
    edges.centre[3] = 0.05f;
    edges.sigma[3] = 0.02f;
    edges.lo[2] = 1.0f;
    edges.point.colour = openvdb::Vec3s(0.2f, 0.9f, 0.3f);
    edges.point.alpha = 0.4f;
    tissue.lo[0] = 0.3f;
    tissue.point.colour = openvdb::Vec3s(0.8f, 0.8f, 0.9f);
    tissue.point.alpha = 0.05f;
    joint.regions = {hot, edges, tissue};
    joint.blend = JointFunction::Blend::Mix;
    scene.fusion->joint = joint;
    WeightFunction mrNormals, petNormals;
    mrNormals.constant = {0.8f, 0.1f, 0.1f};
    petNormals.constant = {0.1f, 0.8f, 0.1f};
    scene.fusion->weights = mrNormals;
    RenderSession session(phantomStudy(), scene, std::make_unique<raycast::Raycaster>());
    session.render();
    const Image recorded = session.render();
    EXPECT_EQ(built(session.lastEvents()).count("rays"), 1u);
    session.setWeights(petNormals);
    RenderStats stats;
    const Image replayed = session.render(&stats);
    EXPECT_GT(stats.replayed, stats.samples / 2);
    expectEqualsUnrecordedRender(session, replayed);
    EXPECT_GT(difference(recorded, replayed).mean, 1e-4) << "the weights (the normals) must show";

    Scene changed = session.scene();
    changed.fusion->joint->regions[2].point.colour = openvdb::Vec3s(1.0f, 0.2f, 0.2f);
    session.setScene(changed);
    session.render(&stats);
    EXPECT_EQ(stats.replayed, 0u) << "a new joint function is a new classification";
    const Image again = session.render(&stats);
    EXPECT_EQ(built(session.lastEvents()).count("rays"), 1u);
    expectEqualsUnrecordedRender(session, again);
    EXPECT_GT(difference(again, replayed).mean, 1e-3);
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
