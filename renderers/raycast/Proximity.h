/// @file raycast/Proximity.h
/// @brief Leaf-level proximity clouds: how far a ray may leap through empty space before it
/// can meet a leaf of a mask.
///
/// OpenVDB's hierarchical DDA steps through every empty leaf-sized cell of an internal node
/// that has any child, with two accessor lookups per step. Around a head that fills its
/// bounding box that is most of the space a ray crosses before it hits, and all of the space
/// crossed by a ray that misses: on Colin27 finding the first span took a third of a frame.
/// A dense chessboard distance (in leaves) to the nearest mask leaf lets a ray leap out of a
/// whole cube of empty leaves at once (Cohen and Sheffer's proximity clouds); the
/// intersector then starts next to the first leaf the ray can meet, so its spans, and so the
/// image, are unchanged.
#pragma once

#include <sparse/ModelStore.h>

#include <openvdb/openvdb.h>
#include <openvdb/math/Ray.h>

#include <cstdint>
#include <vector>

namespace sparse::raycast {

class LeafProximity
{
public:
    using RayT = openvdb::math::Ray<double>;

    /// Distances over the bounding box of @a leafOrigins (origins of 8^3 leaves). Empty (no
    /// leaping) when there are none or the box exceeds @a maxCells leaves.
    explicit LeafProximity(const std::vector<openvdb::Coord>& leafOrigins, size_t maxCells = size_t(1) << 24);

    bool empty() const { return mDist.empty(); }

    /// Read back what save() wrote. @throw FormatError for distances that do not fill the box.
    explicit LeafProximity(StoredModel& in);
    /// Write the box and the distances into @a out (by reference: keep this alive until stored).
    void save(ModelWriter& out) const;

    /// @brief Move @a t forward along the index-space @a ray past empty leaves, up to where
    /// the ray enters the first mask leaf it meets.
    /// @return false if the ray leaves the box without meeting a mask leaf (nothing to
    /// sample); always true when empty().
    bool advance(const RayT& ray, double& t) const;

private:
    openvdb::Coord mMin{0}, mDim{0};  ///< in leaves
    std::vector<std::uint8_t> mDist;  ///< [x][y][z], capped at 255
};

} // namespace sparse::raycast
