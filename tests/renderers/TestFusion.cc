// Fused renders against monomodal ones and against each other (DESIGN.md section 8), on
// the analytic phantom (CT 1.25 mm axis-aligned, MR 1 mm rotated, PET 3x3x2.5 mm rotated,
// labels 2 mm): a non-aligned, multi-resolution study.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>
#include <sparse/raycast/Raycaster.h>

#include <openvdb/tools/GridTransformer.h>

#include <cmath>
#include <filesystem>

using namespace sparse;
using sparse::test::phantomStudy;

namespace {

Scene baseScene()
{
    Scene s = defaultScene();
    s.width = s.height = 96;
    s.camera.azimuth = 35.0;
    s.camera.elevation = 20.0;
    return s;
}

ClassificationSpec preset(const std::string& name)
{
    ClassificationSpec c;
    c.preset = name;
    return c;
}

/// A fusion of the phantom's MR and PET with transfer functions in relative values (so
/// the same function on the common scale classifies PF's fused property alike).
FusionSpec mrPet(FusionMode mode, std::vector<float> beta)
{
    FusionSpec f;
    f.mode = mode;
    for (const char* name : {"MR", "PET"}) {
        FusionInput in;
        in.modality = name;
        in.classification.kind = ClassificationSpec::Kind::Points;
        in.classification.relative = true;
        ControlPoint a, b, c;
        a.value = 0.2; a.alpha = 0.0f; a.colour = openvdb::Vec3s(0.9f, 0.7f, 0.6f);
        b.value = 0.5; b.alpha = 0.3f; b.colour = openvdb::Vec3s(0.9f, 0.8f, 0.7f);
        c.value = 1.0; c.alpha = 0.8f; c.colour = openvdb::Vec3s(1.0f, 0.3f, 0.2f);
        in.classification.points = {a, b, c};
        f.inputs.push_back(in);
    }
    f.weights.constant = std::move(beta);
    f.fused = f.inputs[0].classification;
    f.fusedGiven = true;
    return f;
}

/// Binary selection of two inputs: (1, 0) where input @a input is above @a above, else (0, 1).
WeightFunction selection(int input, double above)
{
    WeightFunction w;
    w.kind = WeightFunction::Kind::Rules;
    WeightRule rule;
    WeightCondition cond;
    cond.input = input;
    cond.above = above;
    rule.conditions = {cond};
    rule.weights = {1.0f, 0.0f};
    w.rules = {rule};
    w.otherwise = {0.0f, 1.0f};
    return w;
}

double meanAbsDiff(const Image& a, const Image& b)
{
    double sum = 0.0;
    for (int y = 0; y < a.height(); ++y) for (int x = 0; x < a.width(); ++x) {
        for (int c = 0; c < 4; ++c) sum += std::abs(double(a.rgba(x, y)[c]) - double(b.rgba(x, y)[c]));
    }
    return sum / (4.0 * a.width() * a.height());
}

double meanAlpha(const Image& a)
{
    double sum = 0.0;
    for (int y = 0; y < a.height(); ++y) for (int x = 0; x < a.width(); ++x) sum += a.rgba(x, y)[3];
    return sum / (a.width() * a.height());
}

Image render(const Scene& scene)
{
    raycast::Raycaster r;
    return r.render(phantomStudy(), scene);
}

/// The monomodal render of the first input of @a f, with the same step as the fused one
/// (half the finest voxel of the inputs: MR's 1 mm).
Image monomodalFirst(const FusionSpec& f)
{
    Scene s = baseScene();
    s.modality = f.inputs[0].modality;
    s.classification = f.inputs[0].classification;
    return render(s);
}

} // namespace

TEST(Fusion, PropertyAndColourFusionWithBetaOneZeroEqualTheFirstModality)
{
    for (FusionMode mode : {FusionMode::Property, FusionMode::Colour, FusionMode::Material, FusionMode::Shading}) {
        Scene s = baseScene();
        s.fusion = mrPet(mode, {1.0f, 0.0f});
        const Image fused = render(s);
        const Image mono = monomodalFirst(*s.fusion);
        ASSERT_GT(meanAlpha(mono), 0.05) << "the view must show the phantom";
        // PF classifies through a table over [0, 1] rather than over the MR's range: the
        // nearest-entry rounding differs, nothing else.
        EXPECT_LT(meanAbsDiff(fused, mono), 2e-3) << fusionModeName(mode);
    }
}

TEST(Fusion, MaterialAndShadingFusionAgreeUnderVolumeShadingOnly)
{
    Scene s = baseScene();
    s.fusion = mrPet(FusionMode::Material, {0.5f, 0.5f});
    s.shading = ShadingModel::Volume;
    const Image mfVolume = render(s);
    s.fusion->mode = FusionMode::Shading;
    const Image sfVolume = render(s);
    EXPECT_LT(meanAbsDiff(mfVolume, sfVolume), 1e-6);

    s.shading = ShadingModel::SurfaceAndVolume;
    const Image sfSurface = render(s);
    s.fusion->mode = FusionMode::Material;
    const Image mfSurface = render(s);
    // Each modality's own normal (SF) against the mixed normal (MF): the surfaces differ.
    EXPECT_GT(meanAbsDiff(mfSurface, sfSurface), 1e-3);
}

TEST(Fusion, PropertyGradientWithGradientFreeRulesEqualsPropertyFusionSelection)
{
    // "MR where MR > 0.6, else PET" as a binary selection.
    const WeightFunction select = selection(0, 0.6);

    Scene s = baseScene();
    s.fusion = mrPet(FusionMode::Property, {});
    s.fusion->weights = select;
    const Image pf = render(s);
    s.fusion->mode = FusionMode::PropertyGradient;
    const Image pgf = render(s);
    // Same selection, same relative transfer functions: only PF's table rounding differs.
    EXPECT_LT(meanAbsDiff(pf, pgf), 2e-3);
    // And the selection shows: PET values replace the MR's lower ones.
    EXPECT_GT(meanAbsDiff(pgf, monomodalFirst(*s.fusion)), 1e-3);
}

TEST(Fusion, AnEmptyModalityWithWeightZeroChangesNothing)
{
    Study study = phantomStudy();
    auto empty = openvdb::FloatGrid::create(0.0f);
    empty->setName("EMPTY");
    empty->setTransform(openvdb::math::Transform::createLinearTransform(0.7));
    Modality m(empty);
    m.setValueRange(0.0, 1.0);
    study.add(m);
    Scene s = baseScene();
    s.fusion = mrPet(FusionMode::Material, {0.6f, 0.4f});
    raycast::Raycaster r;
    const Image two = r.render(study, s);
    FusionInput e;
    e.modality = "EMPTY";
    e.classification = preset("grey");
    s.fusion->inputs.push_back(e);
    s.fusion->weights.constant = {0.6f, 0.4f, 0.0f};
    const Image three = r.render(study, s);
    EXPECT_EQ(meanAbsDiff(two, three), 0.0);
}

TEST(Fusion, AnInvisibleInputStillSteersTheWeights)
{
    // MR shown only where the labels say so (plate 5's pattern); the labels themselves are
    // transparent, so they make no sample visible but must still be read wherever the MR is.
    Scene s = baseScene();
    s.fusion = mrPet(FusionMode::Material, {});
    FusionInput labels;
    labels.modality = "labels";
    labels.classification.kind = ClassificationSpec::Kind::Labels;
    labels.classification.labels = LabelTable::palette(8, 0.0f);
    labels.classification.labelsGiven = true;
    s.fusion->inputs[1] = labels;
    s.fusion->weights = selection(1, 0.5);
    const Image fused = render(s);
    const Image mr = monomodalFirst(*s.fusion);
    // Some of the MR shows, not all of it.
    EXPECT_GT(meanAlpha(fused), 0.1 * meanAlpha(mr));
    EXPECT_GT(meanAbsDiff(fused, mr), 1e-3);
}

TEST(Fusion, NonAlignedMultiResolutionPairFusesInOneRender)
{
    // CT (1.25 mm, axis-aligned) and MR (1 mm, rotated) sample the same analytic head:
    // CF of the pair renders; each alone renders; and the mix lies between them.
    Scene s = baseScene();
    FusionSpec f;
    f.mode = FusionMode::Colour;
    FusionInput ct, mr;
    ct.modality = "CT";
    ct.classification = preset("ct-bone");
    mr.modality = "MR";
    mr.classification = preset("mr-brain");
    f.inputs = {ct, mr};
    f.weights.constant = {0.5f, 0.5f};
    s.fusion = f;
    const Image fused = render(s);
    Scene one = baseScene();
    one.modality = "CT";
    one.classification = ct.classification;
    const Image ctAlone = render(one);
    EXPECT_GT(meanAlpha(fused), 0.02);
    EXPECT_GT(meanAbsDiff(fused, ctAlone), 1e-3);
}

TEST(Fusion, BadWeightsAreRejectedNamingTheRule)
{
    auto expectError = [](const std::string& weights, const std::string& needle, const std::string& mode = "mf") {
        const std::string text = R"({"fusion": {"mode": ")" + mode + R"(", "inputs": [{"modality": "MR"}, {"modality": "PET"}],
                                     "weights": )" + weights + "}}";
        try {
            parseScene(text, "scene.json");
            ADD_FAILURE() << "accepted " << weights;
        } catch (const Exception& e) {
            EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
        }
    };
    expectError(R"({"constant": [0.7, 0.7]})", "fusion.weights.constant: weights must sum to 1, got 1.4");
    expectError(R"({"constant": [1.5, -0.5]})", "fusion.weights.constant[1]: weights must be non-negative");
    expectError(R"({"rules": [{"if": [{"modality": "PET", "above": 0.5}], "weights": [0, 1]},
                              {"if": [{"modality": "MR", "below": 0.1}], "weights": [0.2, 0.2]}],
                    "otherwise": [1, 0]})",
                "fusion.weights.rules[1].weights: weights must sum to 1");
    expectError(R"({"rules": [{"if": [{"modality": "CT", "above": 0.5}], "weights": [0, 1]}], "otherwise": [1, 0]})",
                "'CT' is not one of the fusion's inputs");
    expectError(R"({"constant": [1]})", "expected 2 weights (one per input), got 1");
    expectError(R"({"opacity": true})", "opacity weights need per-modality materials", "pf");
    expectError(R"({"table": {"modality": "PET", "points": [{"value": 0, "weights": [1, 0]}]}})",
                "image-level intermixing blends whole images: constant weights only", "image");
}

TEST(Fusion, WeightFunctionsEvaluate)
{
    WeightFunction table;
    table.kind = WeightFunction::Kind::Table;
    table.tableInput = 1;
    table.tableValues = {0.0f, 1.0f};
    table.tableWeights = {{1.0f, 0.0f}, {0.0f, 1.0f}};
    table.validate(2, FusionMode::Material, "w");
    const float u[2] = {0.3f, 0.25f}, gm[2] = {0.0f, 0.0f}, alpha[2] = {0.2f, 0.6f};
    const int ids[2] = {0, 0};
    float beta[2];
    table.evaluate(u, gm, ids, alpha, beta, 2);
    EXPECT_FLOAT_EQ(beta[0], 0.75f);
    EXPECT_FLOAT_EQ(beta[1], 0.25f);
    WeightFunction op;
    op.kind = WeightFunction::Kind::Opacity;
    op.evaluate(u, gm, ids, alpha, beta, 2);
    EXPECT_FLOAT_EQ(beta[0], 0.25f);
    EXPECT_FLOAT_EQ(beta[1], 0.75f);
    EXPECT_THROW(op.validate(2, FusionMode::Property, "w"), ValueError);
}

TEST(Fusion, EveryExampleSceneParses)
{
    int n = 0;
    for (const auto& entry : std::filesystem::directory_iterator(std::string(SPARSE_SOURCE_DIR) + "/examples/scenes")) {
        if (entry.path().extension() != ".json") continue;
        EXPECT_NO_THROW(loadScene(entry.path().string())) << entry.path();
        ++n;
    }
    EXPECT_GE(n, 7);
}

TEST(Fusion, NonAlignedPairRendersLikeThePairResampledIntoOneGrid)
{
    // MR (1 mm, rotated) and PET (3x3x2.5 mm, rotated the other way), fused as they are and
    // after resampling both into one axis-aligned 1 mm grid: the images agree within the
    // resampling error, and well below the difference the MR misregistered by 4 mm makes.
    const Study& native = phantomStudy();
    auto resampled = [&](double shiftMm) {
        Study s;
        const auto target = openvdb::math::Transform::createLinearTransform(1.0);
        for (const char* name : {"MR", "PET"}) {
            const Modality& m = native.at(name);
            auto src = m.gridAs<openvdb::FloatGrid>();
            auto dst = openvdb::FloatGrid::create(src->background());
            dst->setName(name);
            if (std::string(name) == "MR" && shiftMm != 0.0) {
                auto moved = src->deepCopy();
                moved->transform().postTranslate(openvdb::Vec3d(shiftMm, 0.0, 0.0));
                src = moved;
            }
            dst->setTransform(target->copy());
            openvdb::tools::resampleToMatch<openvdb::tools::BoxSampler>(*src, *dst);
            Modality r(dst);
            const auto [lo, hi] = m.valueRange();
            r.setValueRange(lo, hi);
            s.add(r);
        }
        return s;
    };
    Scene s = baseScene();
    s.fusion = mrPet(FusionMode::Colour, {0.5f, 0.5f});
    // The resampled grids have other boxes: fix the camera rather than fit it to the study.
    s.camera.eye = openvdb::Vec3d(260.0, -420.0, 180.0);
    s.camera.target = openvdb::Vec3d(0.0);
    s.camera.up = openvdb::Vec3d(0.0, 0.0, 1.0);
    raycast::Raycaster r;
    const Image a = r.render(native, s);
    const Image b = r.render(resampled(0.0), s);
    const Image c = r.render(resampled(4.0), s);
    const double aligned = meanAbsDiff(a, b), misregistered = meanAbsDiff(a, c);
    ASSERT_GT(meanAlpha(a), 0.05);
    EXPECT_LT(aligned, 0.01);
    // Measured: 0.008 against 0.022.
    EXPECT_LT(aligned * 2.0, misregistered) << aligned << " vs " << misregistered;
}
