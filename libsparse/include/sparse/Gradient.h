/// @file Gradient.h
/// @brief World-space gradient grids, built leaf-parallel over the active leaves.
#pragma once

#include <openvdb/openvdb.h>
#include <openvdb/util/NullInterrupter.h>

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

} // namespace sparse
