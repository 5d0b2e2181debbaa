/// @file JointFunction.h
/// @brief A joint transfer function (equation (5) of the paper, P&GF as one classification):
/// one material for the joint point of several inputs' windowed values, label ids and
/// gradient magnitudes, given as region primitives in the joint space (boxes, Gaussian
/// blobs, triangles), in the manner of multidimensional transfer-function widgets.
#pragma once

#include <sparse/Material.h>
#include <openvdb/Types.h>
#include <sparse/TransferFunction.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace sparse {

/// The most axes a joint function has (2 or 3 inputs, each with value and gradient).
constexpr size_t kMaxJointAxes = 6;

/// @brief One axis of the joint space: an input's windowed value u (scalars: the input's
/// window mapped to [0, 1]; label inputs: the label id), or its gradient magnitude on the
/// common scale (windowed units per mm, as the weight rules read it).
struct JointAxis
{
    enum class Quantity { Value, Gradient };
    int input = 0;  ///< index into the fusion's inputs
    Quantity quantity = Quantity::Value;
};

/// @brief One region of the joint space, with the material and peak opacity it classifies to
/// (a control point's fields; its value is unused). Its coverage c(x) in [0, 1] scales the
/// opacity: 1 inside a box or triangle, exp(-|(x - centre) / sigma|^2 / 2) for a Gaussian
/// (0 beyond 3 sigma on any axis).
struct JointRegion
{
    enum class Shape { Box, Gaussian, Triangle };
    Shape shape = Shape::Box;
    /// Box: the bounds per axis (inclusive; infinite: unbounded). Gaussian and triangle: the
    /// axes they do not constrain may still be bounded here.
    std::array<float, kMaxJointAxes> lo, hi;
    /// Gaussian: centre and standard deviation per axis (sigma 0: the axis is unconstrained).
    std::array<float, kMaxJointAxes> centre{}, sigma{};
    /// Triangle: its corners in the plane of the first two axes.
    std::array<std::array<float, 2>, 3> corners{};
    ControlPoint point;

    JointRegion()
    {
        lo.fill(-std::numeric_limits<float>::infinity());
        hi.fill(std::numeric_limits<float>::infinity());
    }

    /// The coverage at joint point @a x (one coordinate per axis, @a dims of them).
    float coverage(const float* x, size_t dims) const;
    /// The extent of the region's support on axis @a a: where its coverage can be above 0.
    std::pair<float, float> extent(size_t a) const;
};

/// @brief A joint transfer function given as a 2D lookup image over its two axes: the image's
/// columns span axis 0 over range[0] (left to right), its rows axis 1 over range[1] (bottom
/// to top, as the joint histogram's plot), each texel's straight RGBA the colour and opacity
/// of its point (bilinear between texel centres; outside the ranges, transparent). The
/// control point gives the Phong terms and scales the opacity.
struct JointLookup
{
    std::string path;  ///< where it was read from (errors)
    int width = 0, height = 0;
    std::vector<openvdb::Vec4s> texels;  ///< rows from the top
    std::array<std::array<float, 2>, 2> range{{{0.0f, 1.0f}, {0.0f, 1.0f}}};
    ControlPoint point;

    /// The RGBA at joint coordinates (@a x, @a y).
    openvdb::Vec4s sample(float x, float y) const;
    /// The lowest coordinate on axis @a a (0 or 1) at which the image has opacity (one texel
    /// below the lowest opaque texel's centre), +inf if it has none.
    float lowest(size_t a) const;
};

/// @brief A joint transfer function: axes, and regions in their space (or one lookup image). Where regions
/// overlap, @c blend decides: the first region that covers the point (First, the scene's
/// order), the one with the highest opacity (Max), or a mix of all of them weighted by
/// their opacities, the opacity being 1 - prod(1 - alpha_r c_r) (Mix). Outside every region
/// the material is transparent.
class JointFunction
{
public:
    enum class Blend { First, Max, Mix };

    std::vector<JointAxis> axes;
    std::vector<JointRegion> regions;
    Blend blend = Blend::First;
    /// In place of the regions: a lookup image over exactly two axes.
    std::shared_ptr<const JointLookup> lookup;

    /// @brief Check against a fusion of @a inputs inputs, of which those in @a labels are label
    /// inputs (no gradient axis on a label input; a Gaussian on a label axis makes no sense
    /// either). @a where names the function in errors.
    /// @throw ValueError naming the axis or region.
    void validate(size_t inputs, const std::vector<bool>& labels, const std::string& where) const;

    /// The material at joint point @a x (axes.size() coordinates).
    Material classify(const float* x) const;

    /// Whether some axis is a gradient magnitude.
    bool usesGradients() const;

    /// @brief Where input @a input's cells are worth sampling: the lowest windowed value that
    /// an opaque region bounding its value axis from below takes there (a sample in such a
    /// region reaches that bound on every axis the region bounds, so one of those inputs
    /// sampling it is enough); -inf when some opaque region bounds no value axis from below
    /// (it can cover any sample); +inf for an input on no value axis (its cells make no
    /// sample visible by themselves).
    float visibleFrom(int input) const;
};

/// A fingerprint of what the function classifies to (model and record keys).
std::uint64_t fingerprint(const JointFunction& joint);

} // namespace sparse
