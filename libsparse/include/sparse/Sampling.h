/// @file Sampling.h
/// @brief Fast per-thread sampling of one grid in its index space.
#pragma once

#include <openvdb/openvdb.h>

#include <cmath>

namespace sparse {

/// @brief Trilinear and nearest-neighbour sampling that caches the current leaf and reads its
/// buffer directly when all eight corners lie in it (7 of 8 cells of a leaf), falling back
/// to a ValueAccessor otherwise.
///
/// Sampling along a ray stays in one leaf for several samples; reading the leaf buffer
/// avoids the accessor's per-corner tree walk (measured about 3x faster than
/// tools::BoxSampler through an accessor on Colin27).
///
/// Not thread-safe: make one per thread (copying is cheap). Positions are in index space,
/// where voxel centres are at integer coordinates.
template<typename TreeT>
class LeafCachedSampler
{
public:
    using ValueT = typename TreeT::ValueType;
    using LeafT = typename TreeT::LeafNodeType;

    explicit LeafCachedSampler(const TreeT& tree) : mAcc(tree) {}

    /// Trilinear interpolation at index-space position @a p.
    ValueT trilinear(const openvdb::Vec3d& p)
    {
        const openvdb::Coord c0(int(std::floor(p.x())), int(std::floor(p.y())), int(std::floor(p.z())));
        const float fx = float(p.x() - c0.x()), fy = float(p.y() - c0.y()), fz = float(p.z() - c0.z());
        ValueT v[8];
        const openvdb::Coord local = c0 - mOrigin;
        if (!(mLeaf && unsigned(local.x()) < 7u && unsigned(local.y()) < 7u && unsigned(local.z()) < 7u)) {
            mLeaf = mAcc.probeConstLeaf(c0);
            if (mLeaf) mOrigin = mLeaf->origin();
        }
        const openvdb::Coord l = c0 - mOrigin;
        if (mLeaf && unsigned(l.x()) < 7u && unsigned(l.y()) < 7u && unsigned(l.z()) < 7u) {
            const ValueT* d = mLeaf->buffer().data() + ((l.x() << 6) | (l.y() << 3) | l.z());
            v[0] = d[0];  v[1] = d[1];  v[2] = d[8];  v[3] = d[9];
            v[4] = d[64]; v[5] = d[65]; v[6] = d[72]; v[7] = d[73];
        } else {
            for (int i = 0; i < 8; ++i) {
                v[i] = mAcc.getValue(c0.offsetBy((i >> 2) & 1, (i >> 1) & 1, i & 1));
            }
        }
        // v index bits: x (4), y (2), z (1).
        const ValueT z00 = v[0] + (v[1] - v[0]) * fz, z01 = v[2] + (v[3] - v[2]) * fz;
        const ValueT z10 = v[4] + (v[5] - v[4]) * fz, z11 = v[6] + (v[7] - v[6]) * fz;
        const ValueT y0 = z00 + (z01 - z00) * fy, y1 = z10 + (z11 - z10) * fy;
        return y0 + (y1 - y0) * fx;
    }

    /// Value of the voxel nearest to @a p.
    ValueT nearest(const openvdb::Vec3d& p)
    {
        return mAcc.getValue(openvdb::Coord(int(std::floor(p.x() + 0.5)), int(std::floor(p.y() + 0.5)),
                                            int(std::floor(p.z() + 0.5))));
    }

    /// Whether all eight voxels of the trilinear cell around @a p are active.
    bool cellActive(const openvdb::Vec3d& p)
    {
        const openvdb::Coord c0(int(std::floor(p.x())), int(std::floor(p.y())), int(std::floor(p.z())));
        for (int i = 0; i < 8; ++i) {
            if (!mAcc.isValueOn(c0.offsetBy((i >> 2) & 1, (i >> 1) & 1, i & 1))) return false;
        }
        return true;
    }

private:
    openvdb::tree::ValueAccessor<const TreeT> mAcc;
    const LeafT* mLeaf = nullptr;
    openvdb::Coord mOrigin{0};
};

} // namespace sparse
