/// @file Gradient.h
/// @brief World-space gradient grids, built leaf-parallel over the active leaves.
#pragma once

#include <openvdb/openvdb.h>
#include <openvdb/util/NullInterrupter.h>

#include <vector>

namespace sparse {

/// @brief The world-space gradient of a scalar grid: central differences in index space
/// mapped to world space by the inverse transpose of the transform's Jacobian (so rotated
/// and anisotropic grids give true world gradients, in value units per mm).
///
/// Topology: every voxel (active or not) of every leaf of @a grid gets a value, so trilinear
/// interpolation of the gradient is defined wherever the data's is; elsewhere the background
/// is zero. Same transform as @a grid. Runs through tree::LeafManager, one accessor per task.
/// @param threaded use TBB (the result does not depend on it).
/// @param interrupter polled once per leaf; stops the build with sparse::InterruptedError.
openvdb::Vec3SGrid::Ptr worldGradient(const openvdb::FloatGrid& grid, bool threaded = true,
                                      openvdb::util::NullInterrupter* interrupter = nullptr);

/// @brief The same for a label grid, on the indicator (id != background): its gradient points
/// into the labelled region and gives label surfaces a normal.
openvdb::Vec3SGrid::Ptr worldGradient(const openvdb::Int32Grid& grid, bool threaded = true,
                                      openvdb::util::NullInterrupter* interrupter = nullptr);

/// @brief worldGradient()'s values at the voxels of any box of a grid's index space, without
/// building the gradient grid: what a renderer copies into bricks of its own reads the
/// gradient from here, so its setup allocates no grid it throws away.
///
/// A voxel gets what the grid worldGradient() returns holds there: the gradient where
/// @a grid has a leaf or an active tile, zero (the gradient's background) elsewhere.
/// Values are read leaf by leaf (copyBox()). Not thread-safe: one per thread.
template<typename GridT>
class GradientBox
{
public:
    /// @a grid must outlive this object and not change meanwhile.
    explicit GradientBox(const GridT& grid);
    /// Fill @a out (z fastest: out[(x * dim.y + y) * dim.z + z]) for the box [min, min + dim).
    void operator()(const openvdb::Coord& min, const openvdb::Coord& dim, openvdb::Vec3s* out);

private:
    typename GridT::ConstAccessor mAccessor;
    openvdb::Mat3s mToWorld;
    typename GridT::ValueType mBackground;
    std::vector<typename GridT::ValueType> mRaw;  ///< label grids: the ids, before the indicator
    std::vector<float> mValues;                    ///< the box and a voxel around it, as gradients read them
};

extern template class GradientBox<openvdb::FloatGrid>;
extern template class GradientBox<openvdb::Int32Grid>;

} // namespace sparse
