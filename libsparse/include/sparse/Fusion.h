/// @file Fusion.h
/// @brief Multimodal fusion (DESIGN.md section 4, paper section 3.2): the stage at which the
/// modalities are fused and the weight functions beta.
#pragma once

#include <cstddef>
#include <limits>
#include <string>
#include <vector>

namespace sparse {

/// The most modalities one fusion takes (the per-sample records are arrays of this size).
constexpr size_t kMaxInputs = 8;

/// @brief Where in the per-sample pipeline the modalities are fused.
/// - Property (PF, eq. 4): p = sum beta_i u_i on the common scale (each modality's value
///   window mapped to [0, 1]); the fused property has its own transfer function; its gradient
///   is sum beta_i grad u_i (the gradient of the fused field wherever beta is locally
///   constant: everywhere for constant weights, off the boundaries of a selection).
/// - PropertyGradient (P&GF, eq. 5): one classification over all (value, gradient) pairs:
///   weights from rules on values and gradient magnitudes pick or mix the modalities'
///   materials, classified by their own transfer functions; one shading with the fused normal.
/// - Material (MF, eq. 6): each modality classified, materials mixed, one shading.
/// - Shading (SF, eqs. 7/8): each modality shaded with its own normal, colours mixed, opacity
///   mixed as in MF (so MF and SF agree under volume shading).
/// - Colour (CF, eq. 9): each modality's whole sample pipeline (opacity corrected for the
///   step too); the opacity-weighted RGBA mixed.
/// - Image: each modality rendered alone, the images blended (constant weights only).
enum class FusionMode { Property, PropertyGradient, Material, Shading, Colour, Image };

/// Scene and command-line name: pf, pgf, mf, sf, cf, image.
const char* fusionModeName(FusionMode mode);
/// @throw ValueError naming the accepted names.
FusionMode parseFusionMode(const std::string& name);

/// @brief One condition of a selection rule, on one input (index into the fusion's inputs):
/// its windowed value u in [above, below], its gradient magnitude on the common scale (per
/// mm) in [gradientAbove, gradientBelow], and for a label input, its id among @c ids (if
/// any given; a label input's u is 1 inside any label, 0 outside).
struct WeightCondition
{
    int input = 0;
    double above = -std::numeric_limits<double>::infinity();
    double below = std::numeric_limits<double>::infinity();
    double gradientAbove = -std::numeric_limits<double>::infinity();
    double gradientBelow = std::numeric_limits<double>::infinity();
    std::vector<int> ids;
};

/// @brief A rule: when all its conditions hold, the weights are @c weights.
struct WeightRule
{
    std::vector<WeightCondition> conditions;
    std::vector<float> weights;
};

/// @brief The weights beta_i(x) of a fusion: non-negative, summing to one at every point.
class WeightFunction
{
public:
    enum class Kind {
        Constant,  ///< the same weights everywhere
        Rules,     ///< first rule whose conditions hold, else @c otherwise (binary selection)
        Table,     ///< piecewise linear over one input's windowed value (an n-valued TF)
        Opacity    ///< beta_i = alpha_i / sum alpha (from the materials or colours; MF, SF, CF)
    };
    Kind kind = Kind::Constant;
    std::vector<float> constant;  ///< empty: uniform
    std::vector<WeightRule> rules;
    std::vector<float> otherwise;
    int tableInput = 0;
    std::vector<float> tableValues;                ///< increasing
    std::vector<std::vector<float>> tableWeights;  ///< one weight vector per value

    /// @brief Check against @a n inputs and @a mode; @a where names the weights in errors.
    /// @throw ValueError naming the offending rule or entry (wrong length, negative weight,
    /// weights that do not sum to one within 1e-4, unknown input, opacity weights before
    /// classification).
    void validate(size_t n, FusionMode mode, const std::string& where) const;

    /// Whether evaluate() reads gradient magnitudes.
    bool usesGradients() const;

    /// @brief The weights at one sample: @a u windowed values, @a gm gradient magnitudes on
    /// the common scale, @a ids label ids (0 for scalars), @a alpha opacities (Opacity kind).
    void evaluate(const float* u, const float* gm, const int* ids, const float* alpha, float* beta, size_t n) const;
};

} // namespace sparse
