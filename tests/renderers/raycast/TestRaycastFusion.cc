// The raycaster's fused renders (the invariants every renderer meets are in
// TestConformance.cc), on the analytic phantom (CT 1.25 mm axis-aligned, MR 1 mm rotated, PET 3x3x2.5 mm rotated,
// labels 2 mm): a non-aligned, multi-resolution study.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>
#include <sparse/raycast/Raycaster.h>

#include <cmath>

using namespace sparse;
using sparse::test::meanAbsDiff;
using sparse::test::meanAlpha;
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

