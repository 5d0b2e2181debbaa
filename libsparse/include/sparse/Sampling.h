/// @file Sampling.h
/// @brief Fast per-thread sampling of one grid in its index space.
#pragma once

#include <openvdb/openvdb.h>

#include <algorithm>
#include <cmath>

namespace sparse {

/// floor() as an int, without a libm call: baseline x86-64 has no SSE4.1 round instruction,
/// so std::floor is a function call (measured 6% of a raycast frame).
inline int floorToInt(float x)
{
    const int i = int(x);
    return i - int(x < float(i));
}
inline int floorToInt(double x)
{
    const int i = int(x);
    return i - int(x < double(i));
}

/// @brief Touch in @a out every leaf that the cells of the leaf at @a origin of another index
/// space reach, conservatively: the box around the corners of [origin, origin + 8)^3 mapped
/// by @a toOut (a point of the other index space to one of @a out's). A tolerance keeps a
/// leaf mapped by (nearly) the identity from touching its neighbours.
template<typename MapFn>
void touchLeavesReached(openvdb::BoolTree& out, const openvdb::Coord& origin, const MapFn& toOut)
{
    openvdb::Vec3d lo(HUGE_VAL), hi(-HUGE_VAL);
    for (int corner = 0; corner < 8; ++corner) {
        const openvdb::Vec3d p = toOut(origin.asVec3d() + 8.0 * openvdb::Vec3d((corner >> 2) & 1, (corner >> 1) & 1, corner & 1));
        lo = openvdb::math::minComponent(lo, p);
        hi = openvdb::math::maxComponent(hi, p);
    }
    // A leaf of @a out holds the cells [8 l, 8 l + 8).
    const openvdb::Coord a(floorToInt(lo.x() + 1e-6), floorToInt(lo.y() + 1e-6), floorToInt(lo.z() + 1e-6));
    const openvdb::Coord b(floorToInt(hi.x() - 1e-6), floorToInt(hi.y() - 1e-6), floorToInt(hi.z() - 1e-6));
    for (int x = a.x() >> 3; x <= b.x() >> 3; ++x)
        for (int y = a.y() >> 3; y <= b.y() >> 3; ++y)
            for (int z = a.z() >> 3; z <= b.z() >> 3; ++z) out.touchLeaf(openvdb::Coord(x * 8, y * 8, z * 8));
}

/// @brief Copy the values of the box [@a min, @a min + @a dim) of a tree into @a out (dense,
/// z fastest: out[(x * dim.y + y) * dim.z + z]), leaf by leaf: one probe per leaf the box
/// meets, then the leaf's buffer; a tile or the background fills its part at once. Reads
/// every voxel as ValueAccessor::getValue() does, at a fraction of its cost per voxel.
/// @a acc: an accessor of the tree (its cache is reused from box to box).
template<typename AccessorT, typename OutT>
void copyBox(AccessorT& acc, const openvdb::Coord& min, const openvdb::Coord& dim, OutT* out)
{
    using LeafT = typename AccessorT::TreeType::LeafNodeType;
    const openvdb::Coord max = min + dim - openvdb::Coord(1);
    for (int lx = min.x() & ~7; lx <= max.x(); lx += 8) {
        const int x0 = std::max(lx, min.x()), x1 = std::min(lx + 7, max.x());
        for (int ly = min.y() & ~7; ly <= max.y(); ly += 8) {
            const int y0 = std::max(ly, min.y()), y1 = std::min(ly + 7, max.y());
            for (int lz = min.z() & ~7; lz <= max.z(); lz += 8) {
                const int z0 = std::max(lz, min.z()), z1 = std::min(lz + 7, max.z());
                const openvdb::Coord origin(lx, ly, lz);
                const LeafT* leaf = acc.probeConstLeaf(origin);
                const auto fill = leaf ? typename LeafT::ValueType{} : acc.getValue(origin);
                for (int x = x0; x <= x1; ++x) {
                    for (int y = y0; y <= y1; ++y) {
                        OutT* row = out + (size_t(x - min.x()) * dim.y() + size_t(y - min.y())) * dim.z() - min.z();
                        if (leaf) {
                            const openvdb::Index base = openvdb::Index(((x & 7) << 6) | ((y & 7) << 3));
                            for (int z = z0; z <= z1; ++z) row[z] = OutT(leaf->getValue(base | openvdb::Index(z & 7)));
                        } else {
                            for (int z = z0; z <= z1; ++z) row[z] = OutT(fill);
                        }
                    }
                }
            }
        }
    }
}

/// @brief Trilinear and nearest-neighbour sampling that caches the current leaf and reads its
/// buffer directly when all eight corners lie in it (7 of 8 cells of a leaf), falling back
/// to a ValueAccessor otherwise.
///
/// Sampling along a ray stays in one leaf for several samples; reading the leaf buffer
/// avoids the accessor's tree walk for each of the eight corners.
///
/// Not thread-safe: make one per thread (copying is cheap). Positions are in index space,
/// where voxel centres are at integer coordinates. The tree must not change while a sampler
/// reads it.
template<typename TreeT>
class LeafCachedSampler
{
public:
    using ValueT = typename TreeT::ValueType;
    using LeafT = typename TreeT::LeafNodeType;

    explicit LeafCachedSampler(const TreeT& tree) : mAcc(tree) {}

    /// Trilinear interpolation at index-space position @a p.
#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline ValueT trilinear(const openvdb::Vec3d& p)
    {
        const int x = floorToInt(p.x()), y = floorToInt(p.y()), z = floorToInt(p.z());
        return trilinear(openvdb::Coord{x, y, z}, float(p.x() - x), float(p.y() - y), float(p.z() - z));
    }

    /// Trilinear interpolation in the cell at @a c0 with fractions (fx, fy, fz) in [0, 1),
    /// for callers that already split the position.
#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline ValueT trilinear(const openvdb::Coord& c0, float fx, float fy, float fz)
    {
        ValueT v[8];
        openvdb::Coord l = c0 - mOrigin;
        if (!(mData && unsigned(l.x()) < 7u && unsigned(l.y()) < 7u && unsigned(l.z()) < 7u)) {
            // New leaf: look it up once and keep its buffer (data() is not free under
            // OpenVDB's delayed loading, so it is not called per sample).
            if (const LeafT* leaf = mAcc.probeConstLeaf(c0)) {
                mOrigin = leaf->origin();
                mData = leaf->buffer().data();
            } else {
                mData = nullptr;
            }
            l = c0 - mOrigin;
        }
        if (mData && unsigned(l.x()) < 7u && unsigned(l.y()) < 7u && unsigned(l.z()) < 7u) {
            const ValueT* d = mData + ((l.x() << 6) | (l.y() << 3) | l.z());
            v[0] = d[0];  v[1] = d[1];  v[2] = d[8];  v[3] = d[9];
            v[4] = d[64]; v[5] = d[65]; v[6] = d[72]; v[7] = d[73];
        } else {
            gatherAcrossLeaves(c0, v);
        }
        // v index bits: x (4), y (2), z (1).
        const ValueT z00 = v[0] + (v[1] - v[0]) * fz, z01 = v[2] + (v[3] - v[2]) * fz;
        const ValueT z10 = v[4] + (v[5] - v[4]) * fz, z11 = v[6] + (v[7] - v[6]) * fz;
        const ValueT y0 = z00 + (z01 - z00) * fy, y1 = z10 + (z11 - z10) * fy;
        return y0 + (y1 - y0) * fx;
    }

    /// The eight corners of a cell that straddles leaves (a third of all cells): the up to
    /// eight leaves involved are looked up once and kept while the cell stays in that block.
    void gatherAcrossLeaves(const openvdb::Coord& c0, ValueT* v)
    {
        const openvdb::Coord base = c0 & ~7;
        if (base != mBlockOrigin || !mBlockValid) {
            mBlockOrigin = base;
            mBlockValid = true;
            for (int i = 0; i < 8; ++i) {
                const LeafT* leaf = mAcc.probeConstLeaf(base.offsetBy(8 * ((i >> 2) & 1), 8 * ((i >> 1) & 1), 8 * (i & 1)));
                mBlock[i] = leaf ? leaf->buffer().data() : nullptr;
            }
        }
        for (int i = 0; i < 8; ++i) {
            const openvdb::Coord c = c0.offsetBy((i >> 2) & 1, (i >> 1) & 1, i & 1);
            const openvdb::Coord rel = c - base;
            const int block = ((rel.x() >> 3) << 2) | ((rel.y() >> 3) << 1) | (rel.z() >> 3);
            const ValueT* d = mBlock[block];
            // A missing leaf may be a tile: ask the tree.
            v[i] = d ? d[((c.x() & 7) << 6) | ((c.y() & 7) << 3) | (c.z() & 7)] : mAcc.getValue(c);
        }
    }

    /// Value of the voxel nearest to @a p.
    ValueT nearest(const openvdb::Vec3d& p)
    {
        return mAcc.getValue(openvdb::Coord{floorToInt(p.x() + 0.5), floorToInt(p.y() + 0.5), floorToInt(p.z() + 0.5)});
    }

    /// Whether all eight voxels of the trilinear cell around @a p are active.
    bool cellActive(const openvdb::Vec3d& p)
    {
        const openvdb::Coord c0{floorToInt(p.x()), floorToInt(p.y()), floorToInt(p.z())};
        for (int i = 0; i < 8; ++i) {
            if (!mAcc.isValueOn(c0.offsetBy((i >> 2) & 1, (i >> 1) & 1, i & 1))) return false;
        }
        return true;
    }

private:
    /// Unregistered (IsSafe = false): the tree must outlive the sampler and keep its topology
    /// while the sampler is used, which renders guarantee; registering costs a lock per
    /// sampler.
    openvdb::tree::ValueAccessor<const TreeT, false> mAcc;
    const ValueT* mData = nullptr;  ///< buffer of the cached leaf
    openvdb::Coord mOrigin{0};
    const ValueT* mBlock[8] = {};   ///< buffers of the 2x2x2 leaves from mBlockOrigin
    openvdb::Coord mBlockOrigin{0};
    bool mBlockValid = false;
};

} // namespace sparse
