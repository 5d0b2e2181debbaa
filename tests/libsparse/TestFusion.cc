// Fusion weights (sparse/Fusion.h) and fusion scenes: evaluation, and errors that name the
// rule or entry at fault.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Scene.h>

#include <filesystem>

using namespace sparse;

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

