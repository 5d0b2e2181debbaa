// Intermediate-model builders and the model cache, on the analytic phantom.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Gradient.h>
#include <sparse/ModelCache.h>
#include <sparse/Models.h>
#include <sparse/Phantom.h>
#include <sparse/pipeline/Shading.h>

#include <openvdb/tools/Interpolation.h>

#include <atomic>
#include <cmath>
#include <thread>

using namespace sparse;
using sparse::test::phantomStudy;

namespace {

Classifier presetClassifier(const std::string& modality, const std::string& preset)
{
    ClassificationSpec spec;
    spec.preset = preset;
    return resolveClassifier(spec, phantomStudy().at(modality));
}

void expectSameMaterial(const Material& a, const Material& b)
{
    EXPECT_FLOAT_EQ(a.alpha, b.alpha);
    for (int c = 0; c < 3; ++c) {
        EXPECT_FLOAT_EQ(a.emission[c], b.emission[c]);
        EXPECT_FLOAT_EQ(a.diffuse[c], b.diffuse[c]);
        EXPECT_FLOAT_EQ(a.ambient[c], b.ambient[c]);
        EXPECT_FLOAT_EQ(a.specular[c], b.specular[c]);
    }
    EXPECT_FLOAT_EQ(a.ka, b.ka);
    EXPECT_FLOAT_EQ(a.kd, b.kd);
    EXPECT_FLOAT_EQ(a.ks, b.ks);
    EXPECT_FLOAT_EQ(a.shininess, b.shininess);
}

/// Every voxel of every leaf of @a a equals @a b's.
template<typename GridT>
void expectSameGrid(const GridT& a, const GridT& b)
{
    ASSERT_EQ(a.tree().leafCount(), b.tree().leafCount());
    auto acc = b.getConstAccessor();
    for (auto leaf = a.tree().cbeginLeaf(); leaf; ++leaf) {
        for (openvdb::Index i = 0; i < GridT::TreeType::LeafNodeType::SIZE; ++i) {
            const openvdb::Coord c = leaf->offsetToGlobalCoord(i);
            ASSERT_EQ(leaf->getValue(i), acc.getValue(c)) << c;
            ASSERT_EQ(leaf->isValueOn(i), acc.isValueOn(c)) << c;
        }
    }
}

/// Stops at once.
struct StopNow : openvdb::util::NullInterrupter
{
    bool wasInterrupted(int = -1) override { return true; }
};

/// Stops once it has been asked more than @a after times (from any thread); counts them.
struct StopAfter : openvdb::util::NullInterrupter
{
    explicit StopAfter(int stopAfter) : after(stopAfter) {}
    bool wasInterrupted(int = -1) override { return ++asked > after; }
    const int after;
    std::atomic<int> asked{0};
};

/// @brief @a build(threaded, interrupter) stopped at once, and after a few leaves, threaded
/// and serial: it throws InterruptedError naming @a what, soon after the stop (a leaf per
/// thread at most), long before its @a leaves leaves are done.
template<typename BuildFn>
void expectStopsWhenInterrupted(const std::string& what, size_t leaves, const BuildFn& build)
{
    for (bool threaded : {true, false}) {
        for (int after : {0, 5}) {
            StopAfter stop(after);
            try {
                build(threaded, &stop);
                ADD_FAILURE() << what << " ran to its end under an interrupter";
            } catch (const InterruptedError& e) {
                EXPECT_NE(std::string(e.what()).find(what + ": interrupted"), std::string::npos) << e.what();
            }
            // After the stop, each thread asks once more at most before it throws.
            const size_t threads = threaded ? std::max(1u, std::thread::hardware_concurrency()) : 1u;
            const size_t bound = size_t(after) + 2 * threads + 8;
            EXPECT_GT(stop.asked.load(), after) << what << ": the interrupter was not asked";
            EXPECT_LE(size_t(stop.asked.load()), bound) << what << (threaded ? " threaded" : " serial")
                                                        << ": it went on after the stop";
            EXPECT_LT(size_t(stop.asked.load()), leaves / 2) << what << ": " << leaves << " leaves";
        }
    }
}

} // namespace

TEST(Models, PreclassifiedMaterialsAreTheClassifierAtEachVoxelAndThreadedEqualsSerial)
{
    const auto mr = phantomStudy().at("MR").gridAs<openvdb::FloatGrid>();
    const Classifier cls = presetClassifier("MR", "mr-brain");
    const MaterialGrids a = preclassify(*mr, cls, nullptr, true), b = preclassify(*mr, cls, nullptr, false);
    expectSameGrid(*a.colourAlpha, *b.colourAlpha);
    expectSameGrid(*a.emission, *b.emission);
    expectSameGrid(*a.phong, *b.phong);
    // The leaves of the data with its active tiles voxelised, as the gradient has them.
    EXPECT_EQ(a.colourAlpha->tree().leafCount(), worldGradient(*mr)->tree().leafCount());
    int visible = 0, n = 0;
    for (auto it = mr->tree().cbeginValueOn(); it; ++it) {
        if ((n++ % 97) != 0) continue;
        const Material want = cls.tf1.classify(*it);
        expectSameMaterial(a.material(it.getCoord()), want);
        visible += want.alpha > 0.0f;
    }
    EXPECT_GT(visible, 10) << "the function must show some of the phantom";
    EXPECT_GT(a.memUsage(), 0u);
    // Labels: the material of the id.
    const auto labels = phantomStudy().at("labels").gridAs<openvdb::Int32Grid>();
    const Classifier lc = resolveClassifier(ClassificationSpec{}, phantomStudy().at("labels"));
    const MaterialGrids l = preclassify(*labels, lc);
    for (auto it = labels->tree().cbeginValueOn(); it; ++it) expectSameMaterial(l.material(it.getCoord()), lc.labels.classify(*it));
    EXPECT_THROW(preclassify(*labels, cls), ValueError);
    EXPECT_THROW(preclassify(*mr, lc), ValueError);
}

TEST(Models, PreclassifiedTwoDimensionalFunctionsReadTheGradient)
{
    const auto mr = phantomStudy().at("MR").gridAs<openvdb::FloatGrid>();
    ClassificationSpec spec;
    spec.kind = ClassificationSpec::Kind::Function2D;
    spec.relative = true;
    ControlPoint a, b;
    a.value = 0.2;
    b.value = 1.0;
    b.alpha = 0.6f;
    spec.gradientLevels = {0.0f, 50.0f};
    spec.levelPoints = {{a, b}, {a, b}};
    spec.levelPoints[1][1].colour = openvdb::Vec3s(1.0f, 0.0f, 0.0f);
    const Classifier cls = resolveClassifier(spec, phantomStudy().at("MR"));
    ASSERT_EQ(cls.kind, Classifier::Kind::Function2D);
    EXPECT_THROW(preclassify(*mr, cls), ValueError);
    const auto grad = worldGradient(*mr);
    const MaterialGrids m = preclassify(*mr, cls, grad.get());
    int n = 0;
    for (auto it = mr->tree().cbeginValueOn(); it; ++it) {
        if ((n++ % 211) != 0) continue;
        expectSameMaterial(m.material(it.getCoord()), cls.tf2.classify(*it, grad->tree().getValue(it.getCoord()).length()));
    }
}

TEST(Models, PreShadedColoursAreEquationThreeAtEachVoxel)
{
    const auto mr = phantomStudy().at("MR").gridAs<openvdb::FloatGrid>();
    const Classifier cls = presetClassifier("MR", "mr-brain");
    const MaterialGrids mats = preclassify(*mr, cls);
    const auto grad = worldGradient(*mr);
    Lighting lights;
    Light l;
    l.direction = openvdb::Vec3d(0.3, 0.8, -0.52).unit();
    lights.lights = {l};
    const Camera camera = Camera::lookAt(openvdb::Vec3d(0, -400, 50), openvdb::Vec3d(0), openvdb::Vec3d(0, 0, 1));
    PreshadeOptions opt;
    opt.surfaceLo = 0.5f;
    opt.surfaceHi = 2.0f;
    opt.camera = &camera;
    const auto withView = preshade(mats, *grad, lights, opt, true);
    expectSameGrid(*withView, *preshade(mats, *grad, lights, opt, false));
    opt.camera = nullptr;
    const auto independent = preshade(mats, *grad, lights, opt);
    const ShadingLights sl(lights);
    int surfaces = 0, n = 0;
    for (auto it = mr->tree().cbeginValueOn(); it; ++it) {
        if ((n++ % 53) != 0) continue;
        const openvdb::Coord c = it.getCoord();
        const Material m = cls.tf1.classify(*it);
        const openvdb::Vec3s g = grad->tree().getValue(c);
        const float w = pipeline::SurfaceRamp(opt.surfaceLo, opt.surfaceHi).weight(g.length());
        const openvdb::Vec3d pw = mr->transform().indexToWorld(c);
        openvdb::Vec3s want = m.emission, flat = m.emission;
        if (w > 0.0f) {
            ++surfaces;
            const openvdb::Vec3s nrm = g.unitSafe();
            want = pipeline::shadeLanes<float>(m, nrm, openvdb::Vec3s((camera.eye() - pw).unitSafe()), openvdb::Vec3s(pw), sl, w, true);
            flat = m.emission + w * (m.ka * m.ambient + m.kd * std::abs(nrm.dot(-openvdb::Vec3s(l.direction))) * m.diffuse);
        }
        const openvdb::Vec4s got = withView->tree().getValue(c), gotFlat = independent->tree().getValue(c);
        for (int k = 0; k < 3; ++k) {
            EXPECT_NEAR(got[k], want[k], 1e-5) << c;
            EXPECT_NEAR(gotFlat[k], flat[k], 1e-5) << c;
        }
        EXPECT_FLOAT_EQ(got[3], m.alpha);
    }
    EXPECT_GT(surfaces, 10);
}

TEST(Models, FusedPropertyIsTheWeightedSumOfWindowedValues)
{
    FusionSpec f;
    f.mode = FusionMode::Property;
    FusionInput mr, pet;
    mr.modality = "MR";
    pet.modality = "PET";
    pet.windowGiven = true;
    pet.windowLo = 0.0;
    pet.windowHi = 2.0;
    f.inputs = {mr, pet};
    f.weights.constant = {0.25f, 0.75f};
    const Study& s = phantomStudy();
    const auto target = openvdb::math::Transform::createLinearTransform(2.0);
    const std::vector<FusionGrid> grids{{s.at("MR").grid(), s.at("MR").valueRange().first, s.at("MR").valueRange().second},
                                        {s.at("PET").grid(), 0.0, 2.0}};
    const auto a = fuseProperties(grids, f.weights, *target, {}, true), b = fuseProperties(grids, f.weights, *target, {}, false);
    expectSameGrid(*a, *b);
    const auto mrGrid = s.at("MR").gridAs<openvdb::FloatGrid>(), petGrid = s.at("PET").gridAs<openvdb::FloatGrid>();
    const auto [lo, hi] = s.at("MR").valueRange();
    int n = 0, checked = 0;
    for (auto it = a->tree().cbeginValueOn(); it; ++it) {
        if ((n++ % 31) != 0) continue;
        const openvdb::Vec3d w = target->indexToWorld(it.getCoord());
        const double um = (openvdb::tools::BoxSampler::sample(mrGrid->tree(), mrGrid->transform().worldToIndex(w)) - lo) / (hi - lo);
        const double up = openvdb::tools::BoxSampler::sample(petGrid->tree(), petGrid->transform().worldToIndex(w)) / 2.0;
        EXPECT_NEAR(*it, 0.25 * um + 0.75 * up, 1e-5);
        ++checked;
    }
    EXPECT_GT(checked, 100);
    // Opacity weights have no materials to read here.
    f.weights.kind = WeightFunction::Kind::Opacity;
    EXPECT_THROW(fuseProperties(grids, f.weights, *target), ValueError);
    // An empty window and a grid that is neither scalar nor label are refused.
    EXPECT_THROW(fuseProperties({{s.at("MR").grid(), 1.0, 1.0}}, WeightFunction{}, *target), ValueError);
    EXPECT_THROW(fuseProperties({{openvdb::Vec3SGrid::create(), 0.0, 1.0}}, WeightFunction{}, *target), ValueError);
}

TEST(Models, AColoursChannelKeepsItsTopologyAndTransform)
{
    openvdb::initialize();
    auto rgb = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.1f, 0.2f, 0.3f));
    rgb->setTransform(openvdb::math::Transform::createLinearTransform(0.5));
    rgb->denseFill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(15)), openvdb::Vec3s(1.0f, 0.5f, 0.25f), true);
    rgb->tree().setValue(openvdb::Coord(20, 1, 1), openvdb::Vec3s(0.0f, 1.0f, 0.0f));
    const auto green = colourChannel(*rgb, ColourChannel::Green);
    EXPECT_EQ(green->activeVoxelCount(), rgb->activeVoxelCount());
    EXPECT_TRUE(green->transform() == rgb->transform());
    EXPECT_EQ(green->background(), 0.2f);
    EXPECT_EQ(green->tree().getValue(openvdb::Coord(3)), 0.5f);  // inside an active tile
    EXPECT_EQ(green->tree().getValue(openvdb::Coord(20, 1, 1)), 1.0f);
    const auto lum = colourChannel(*rgb, ColourChannel::Luminance, false);
    EXPECT_NEAR(lum->tree().getValue(openvdb::Coord(20, 1, 1)), 0.7152f, 1e-6f);
    StopNow stop;
    EXPECT_THROW(colourChannel(*rgb, ColourChannel::Red, true, &stop), InterruptedError);
}

TEST(Models, AnInterrupterStopsTheBuild)
{
    const auto mr = phantomStudy().at("MR").gridAs<openvdb::FloatGrid>();
    StopNow stop;
    EXPECT_THROW(preclassify(*mr, presetClassifier("MR", "grey"), nullptr, true, &stop), InterruptedError);
    EXPECT_THROW(worldGradient(*mr, true, &stop), InterruptedError);
    EXPECT_THROW(worldGradient(*phantomStudy().at("labels").gridAs<openvdb::Int32Grid>(), false, &stop), InterruptedError);
}

TEST(Models, PreshadeAndFusedPropertiesStopWhenInterruptedAndKeepNothing)
{
    const auto mr = phantomStudy().at("MR").gridAs<openvdb::FloatGrid>();
    const MaterialGrids mats = preclassify(*mr, presetClassifier("MR", "mr-brain"));
    const auto grad = worldGradient(*mr);
    Lighting lights;
    Light l;
    l.direction = openvdb::Vec3d(0.3, 0.8, -0.52).unit();
    lights.lights = {l};
    const size_t shadedLeaves = mats.colourAlpha->tree().leafCount();
    expectStopsWhenInterrupted("preshade", shadedLeaves, [&](bool threaded, openvdb::util::NullInterrupter* stop) {
        return preshade(mats, *grad, lights, PreshadeOptions(), threaded, stop);
    });
    const Study& s = phantomStudy();
    const auto target = openvdb::math::Transform::createLinearTransform(1.5);
    const std::vector<FusionGrid> grids{{s.at("MR").grid(), s.at("MR").valueRange().first, s.at("MR").valueRange().second},
                                        {s.at("PET").grid(), 0.0, 2.0}};
    WeightFunction w;
    w.constant = {0.25f, 0.75f};
    const auto fused = fuseProperties(grids, w, *target);
    expectStopsWhenInterrupted("fuseProperties", fused->tree().leafCount(), [&](bool threaded, openvdb::util::NullInterrupter* stop) {
        return fuseProperties(grids, w, *target, {}, threaded, stop);
    });
    // Built through the model cache, an interrupted model is not kept: the next get builds
    // it whole.
    ModelCache cache;
    const auto shadedBytes = [](const Vec4SGrid& g) { return size_t(g.memUsage()); };
    const auto fusedBytes = [](const openvdb::FloatGrid& g) { return size_t(g.memUsage()); };
    StopAfter stop(3);
    EXPECT_THROW(cache.get<Vec4SGrid>("shaded", [&]() -> std::shared_ptr<const Vec4SGrid> {
        return preshade(mats, *grad, lights, PreshadeOptions(), true, &stop); }, shadedBytes), InterruptedError);
    StopAfter stop2(3);
    EXPECT_THROW(cache.get<openvdb::FloatGrid>("fused", [&]() -> std::shared_ptr<const openvdb::FloatGrid> {
        return fuseProperties(grids, w, *target, {}, true, &stop2); }, fusedBytes), InterruptedError);
    EXPECT_EQ(cache.size(), 0u);
    EXPECT_EQ(cache.bytes(), 0u);
    EXPECT_FALSE(cache.contains("shaded"));
    EXPECT_FALSE(cache.contains("fused"));
    const auto shaded = cache.get<Vec4SGrid>("shaded", [&]() -> std::shared_ptr<const Vec4SGrid> {
        return preshade(mats, *grad, lights); }, shadedBytes);
    expectSameGrid(*shaded, *preshade(mats, *grad, lights, PreshadeOptions(), false));
    expectSameGrid(*cache.get<openvdb::FloatGrid>("fused", [&]() -> std::shared_ptr<const openvdb::FloatGrid> {
        return fuseProperties(grids, w, *target); }, fusedBytes), *fused);
    EXPECT_EQ(cache.size(), 2u);
}

TEST(ModelCache, HitsDoNotRebuildAndTheBudgetHolds)
{
    ModelCache cache(100);
    int builds = 0;
    auto get = [&](const std::string& key, size_t bytes) {
        return cache.get<int>(key, [&]() { ++builds; return std::make_shared<const int>(int(bytes)); },
                              [](const int& v) { return size_t(v); });
    };
    get("a", 40);
    get("b", 40);
    EXPECT_EQ(*get("a", 40), 40);  // a hit, and now the most recent
    EXPECT_EQ(builds, 2);
    get("c", 40);                  // evicts b, the least recently used
    EXPECT_LE(cache.bytes(), cache.budget());
    EXPECT_TRUE(cache.contains("a"));
    EXPECT_FALSE(cache.contains("b"));
    EXPECT_TRUE(cache.contains("c"));
    EXPECT_EQ(*get("big", 150), 150);  // larger than the budget: returned, not kept
    EXPECT_FALSE(cache.contains("big"));
    EXPECT_LE(cache.bytes(), cache.budget());
    const auto events = cache.takeEvents();
    ASSERT_EQ(events.size(), 5u);
    EXPECT_TRUE(events[2].hit);
    EXPECT_FALSE(events[3].hit);
    // Many random sizes: the budget is never exceeded.
    for (int i = 0; i < 200; ++i) {
        get("k" + std::to_string(i % 37), size_t((i * 7919) % 60 + 1));
        ASSERT_LE(cache.bytes(), cache.budget());
    }
    // erase() drops one model and its bytes.
    const std::string key = cache.keys().front();
    const size_t before = cache.bytes(), size = cache.size();
    cache.erase(key);
    cache.erase("no such key");
    EXPECT_FALSE(cache.contains(key));
    EXPECT_LT(cache.bytes(), before);
    EXPECT_EQ(cache.size(), size - 1);
}

TEST(ModelCache, FingerprintsFollowWhatAModelDependsOn)
{
    const Classifier a = presetClassifier("MR", "mr-brain"), b = presetClassifier("MR", "mr-brain");
    EXPECT_EQ(fingerprint(a), fingerprint(b));
    EXPECT_NE(fingerprint(a), fingerprint(presetClassifier("MR", "grey")));
    WeightFunction w1, w2;
    w1.constant = {0.5f, 0.5f};
    w2.constant = {0.4f, 0.6f};
    EXPECT_NE(fingerprint(w1), fingerprint(w2));
    Lighting l1, l2;
    l2.ambient = openvdb::Vec3s(0.5f);
    EXPECT_NE(fingerprint(l1), fingerprint(l2));
}

TEST(Shading, SpecularPowerIsExactForWholeExponentsAndWithinItsBoundElse)
{
    // Whole exponents by squaring: exact up to float rounding. Fractional ones from 8 up: within
    // 2 f (1 - f) e^-2 / k^2 of pow (the bound pipeline/Shading.h states); below 8: std::pow.
    for (float n : {1.0f, 2.0f, 5.0f, 20.0f, 24.0f, 128.0f, 3.5f, 8.5f, 12.5f, 21.33f, 100.7f, 200.5f}) {
        const int k = int(n);
        const float f = n - float(k);
        const double bound = (k < 8 || k > 128) ? 1e-6 : 2.0 * f * (1.0 - f) * std::exp(-2.0) / (double(k) * k) + 1e-6;
        double worst = 0.0;
        for (int i = 0; i <= 1000; ++i) {
            const float x = float(i) / 1000.0f;
            worst = std::max(worst, std::abs(double(pipeline::specularPower(x, n)) - std::pow(double(x), double(n))));
        }
        EXPECT_LE(worst, f == 0.0f ? 1e-5 : bound) << "n = " << n;  // whole: float rounding only
    }
}
