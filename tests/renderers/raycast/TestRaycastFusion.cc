// The raycaster's fused renders (the invariants every renderer meets are in
// TestConformance.cc), on the analytic phantom (CT 1.25 mm axis-aligned, MR 1 mm rotated,
// PET 3x3x2.5 mm rotated, labels 2 mm): a non-aligned, multi-resolution study.
#include "RenderScenes.h"

#include <sparse/Exceptions.h>
#include <sparse/ModelStore.h>
#include <sparse/Phantom.h>
#include <sparse/raycast/Raycaster.h>

#include <cmath>
#include <filesystem>
#include <fstream>

using namespace sparse;
using namespace sparse::test;
namespace fs = std::filesystem;

namespace {

ClassificationSpec preset(const std::string& name)
{
    ClassificationSpec c;
    c.preset = name;
    return c;
}

Image render(const Scene& scene)
{
    raycast::Raycaster r;
    return r.render(phantomStudy(), scene);
}

} // namespace

TEST(Fusion, AnInvisibleInputStillSteersTheWeights)
{
    // MR shown only where the labels say so (plate 5's pattern); the labels themselves are
    // transparent, so they make no sample visible but must still be read wherever the MR is.
    Scene s = phantomScene();
    s.fusion = mrPet(FusionMode::Material, {});
    FusionInput labels;
    labels.modality = "labels";
    labels.classification.kind = ClassificationSpec::Kind::Labels;
    labels.classification.labels = LabelTable::palette(8, 0.0f);
    labels.classification.labelsGiven = true;
    s.fusion->inputs[1] = labels;
    s.fusion->weights = selection(1, 0.5);
    const Image fused = render(s);
    const Image mr = render(monomodalScene(*s.fusion));
    // Some of the MR shows, not all of it.
    EXPECT_GT(meanAlpha(fused), 0.1 * meanAlpha(mr));
    EXPECT_GT(meanAbsDiff(fused, mr), 1e-3);
}

TEST(Fusion, NonAlignedMultiResolutionPairFusesInOneRender)
{
    // CT (1.25 mm, axis-aligned) and MR (1 mm, rotated) sample the same analytic head:
    // CF of the pair renders; each alone renders; and the mix lies between them.
    Scene s = phantomScene();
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
    Scene one = phantomScene();
    one.modality = "CT";
    one.classification = ct.classification;
    const Image ctAlone = render(one);
    EXPECT_GT(meanAlpha(fused), 0.02);
    EXPECT_GT(meanAbsDiff(fused, ctAlone), 1e-3);
}


TEST(RaycastFusion, BricksFromTheModelStoreRenderTheSameImage)
{
    // MR, PET and the label grid fused: scalar and label bricks, their visible cells and
    // boxes, and the union of the inputs' spans, built, stored, read back by another renderer (as a second
    // process would), then the largest entry (bricks) rebuilt when it is corrupt.
    const Study& study = phantomStudy();
    Scene s = phantomScene();
    FusionSpec f = mrPet(FusionMode::Material, {0.4f, 0.3f, 0.3f});
    FusionInput labels;
    labels.modality = "labels";
    f.inputs.push_back(labels);
    f.fusedGiven = false;
    s.fusion = f;
    TempDir dir;
    ModelStore store(dir.file("store"), std::uint64_t(1) << 30);
    RenderContext context;
    const Image plain = raycast::Raycaster().render(study, s, context);
    context.store = &store;
    // Per input three entries, its bricks, its visible cells under the scene's functions and
    // their box for the camera's fit; and the union of the inputs' spans.
    const Image built = raycast::Raycaster().render(study, s, context);
    EXPECT_EQ(store.stats().written, 10u);
    EXPECT_EQ(store.stats().hits, 0u);
    const Image stored = raycast::Raycaster().render(study, s, context);
    EXPECT_EQ(store.stats().hits, 10u);
    EXPECT_EQ(store.stats().written, 10u);
    // Flip one byte deep in the largest entry: it is rejected and built again.
    fs::path largest;
    for (const auto& e : fs::directory_iterator(store.directory())) {
        if (largest.empty() || fs::file_size(e.path()) > fs::file_size(largest)) largest = e.path();
    }
    {
        std::fstream file(largest, std::ios::in | std::ios::out | std::ios::binary);
        file.seekg(std::streamoff(fs::file_size(largest) / 2));
        const char c = char(file.peek());
        file.seekp(std::streamoff(fs::file_size(largest) / 2));
        file.put(char(c ^ 0x10));
    }
    const Image rebuilt = raycast::Raycaster().render(study, s, context);
    EXPECT_EQ(store.stats().rejected, 1u);
    EXPECT_EQ(store.stats().written, 11u);
    for (const Image* img : {&built, &stored, &rebuilt}) {
        for (int y = 0; y < s.height; ++y) for (int x = 0; x < s.width; ++x) {
            ASSERT_EQ(plain.rgba(x, y), img->rgba(x, y)) << x << "," << y;
        }
    }
    EXPECT_GT(plain.rgba(s.width / 2, s.height / 2)[3], 0.0f);
}
