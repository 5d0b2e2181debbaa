/// @file JointHistogram.h
/// @brief The joint histogram of two modalities over their overlap in world space, and its
/// plot with a joint transfer function's regions drawn over it: what a user designs a joint
/// function (JointFunction.h) with.
#pragma once

#include <sparse/Image.h>
#include <sparse/JointFunction.h>
#include <sparse/Modality.h>

#include <cmath>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace sparse {

/// @brief One axis of a joint histogram: a modality's windowed value u = (v - lo) / (hi - lo)
/// (the coordinate a joint function's value axis takes), or a label modality's id.
struct HistogramAxis
{
    std::string name;
    bool label = false;
    double lo = 0.0, hi = 1.0;  ///< the value window; labels: the lowest and highest id

    /// The axis coordinate of value (or id) @a v: u for values, the id itself for labels.
    double coordinate(double v) const { return label ? v : (v - lo) / (hi - lo); }
    /// Where coordinate @a c falls along the axis, 0 to 1 (ids: their centres).
    double fraction(double c) const { return label ? (c - lo + 0.5) / (hi - lo + 1.0) : c; }
};

struct JointHistogram
{
    HistogramAxis a, b;  ///< horizontal, vertical
    int bins = 0;
    std::vector<std::uint64_t> counts;  ///< [ib * bins + ia]
    std::uint64_t samples = 0;          ///< the points counted

    /// The bin of fraction @a f (0 to 1) along an axis.
    int bin(double f) const
    {
        const int i = int(std::floor(f * bins));
        return i < 0 ? 0 : i >= bins ? bins - 1 : i;
    }
    std::uint64_t at(int ia, int ib) const { return counts[size_t(ib) * size_t(bins) + size_t(ia)]; }
};

/// @brief The joint histogram of @a a and @a b in @a bins x @a bins bins. The points are the
/// voxel centres of the input with the smaller voxels in its scanned box (indexBBox()); each
/// is mapped through world space into the other's index space and counted where it lies
/// inside that one's field of view (fieldOfView(): everywhere for a grid without scanned
/// dimensions). Each modality is read in its own index space (no resampled
/// copy): the finer at its voxel, the other trilinear (labels: the nearest voxel). Windows
/// default to the modalities' value ranges (@a windowA, @a windowB; labels take none).
/// Voxel-parallel when @a threaded; the counts do not depend on it.
/// @throw ValueError for colour grids, a window on a label modality, bins outside 2..4096,
/// or modalities that do not overlap.
JointHistogram jointHistogram(const Modality& a, const Modality& b, int bins,
                              std::optional<std::pair<double, double>> windowA = std::nullopt,
                              std::optional<std::pair<double, double>> windowB = std::nullopt, bool threaded = true);

/// @brief The histogram as an image: counts on a black-red-yellow-white ramp (@a logScale:
/// log(1 + count)), a on the horizontal axis growing to the right and b on the vertical one
/// growing upwards, each axis labelled with its name and range, @a plot pixels square. With
/// @a joint, whose axes @a axisA and @a axisB are a's and b's, its regions drawn in their
/// colours: boxes as rectangles, Gaussians as their 1 and 2 sigma ellipses, triangles as
/// triangles (projected along its other axes). @throw ValueError when a or b is none of the
/// joint function's axes (@a axisA or @a axisB is -1): its regions have no place on that axis.
Image drawJointHistogram(const JointHistogram& h, bool logScale, int plot = 512, const JointFunction* joint = nullptr,
                         int axisA = -1, int axisB = -1);

} // namespace sparse
