#include "Bricks.h"

#include <sparse/Exceptions.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace sparse::raycast {

namespace {

/// Calls @a fn with every value a brick voxel can take from @a tree: its leaves' voxels
/// (active or not), its tiles and its background.
template<typename TreeT, typename Fn>
void forEachStoredValue(const TreeT& tree, Fn fn)
{
    fn(tree.background());
    for (auto leaf = tree.cbeginLeaf(); leaf; ++leaf) {
        for (openvdb::Index i = 0; i < TreeT::LeafNodeType::SIZE; ++i) fn(leaf->getValue(i));
    }
    auto tiles = tree.cbeginValueAll();
    tiles.setMaxDepth(TreeT::ValueAllCIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) fn(*tiles);
}

template<typename Fn>
void forRange(size_t n, size_t grain, bool threaded, Fn fn)
{
    if (threaded) {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, n, grain), [&](const tbb::blocked_range<size_t>& r) { fn(r.begin(), r.end()); });
    } else {
        fn(size_t(0), n);
    }
}

std::int16_t quantise(float v, float offset, float inverseScale)
{
    const float q = (v - offset) * inverseScale;
    return std::int16_t(std::lround(std::min(32767.0f, std::max(-32767.0f, q))));
}

} // namespace

Bricks::Bricks(const openvdb::FloatGrid& grid, const openvdb::Vec3SGrid& gradient, bool threaded)
{
    // Leaves whose cells reach an active voxel: the gradient's leaves (the grid's, with active
    // tiles voxelised) and, for cells whose +1 corners cross into them, the leaves below.
    openvdb::BoolTree topology(false);
    for (auto leaf = gradient.tree().cbeginLeaf(); leaf; ++leaf) {
        for (int i = 0; i < 8; ++i) {
            topology.touchLeaf(leaf->origin().offsetBy(-8 * ((i >> 2) & 1), -8 * ((i >> 1) & 1), -8 * (i & 1)));
        }
    }
    mBricks.resize(topology.leafCount());
    {
        size_t i = 0;
        for (auto leaf = topology.cbeginLeaf(); leaf; ++leaf) mBricks[i++].origin = leaf->origin();
    }
    if (mBricks.empty()) return;

    // Quantisation: value over [lo, hi] and each gradient component over [-g, g].
    float lo = std::numeric_limits<float>::max(), hi = -lo, g = 0.0f;
    forEachStoredValue(grid.tree(), [&](float v) { lo = std::min(lo, v); hi = std::max(hi, v); });
    forEachStoredValue(gradient.tree(), [&](const openvdb::Vec3s& v) {
        g = std::max(g, std::max(std::abs(v[0]), std::max(std::abs(v[1]), std::abs(v[2]))));
    });
    if (!std::isfinite(lo) || !std::isfinite(hi) || !std::isfinite(g)) {
        throw ValueError("grid '" + grid.getName() + "' holds non-finite values; cannot raycast it");
    }
    const float half = hi > lo ? 0.5f * (hi - lo) : 1.0f;
    const float gScale = g > 0.0f ? g / 32767.0f : 1.0f;
    for (int a = 0; a < 3; ++a) mScale[a] = gScale;
    mScale[3] = half / 32767.0f;
    mOffset[3] = 0.5f * (lo + hi);
    const float invValue = 1.0f / mScale[3], invGrad = 1.0f / gScale, mid = mOffset[3];

    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        openvdb::FloatGrid::ConstAccessor values = grid.getConstAccessor();
        openvdb::Vec3SGrid::ConstAccessor grads = gradient.getConstAccessor();
        for (size_t b = begin; b != end; ++b) {
            Brick& brick = mBricks[b];
            Voxel* out = brick.voxels;
            for (int x = 0; x < kSide; ++x) for (int y = 0; y < kSide; ++y) for (int z = 0; z < kSide; ++z) {
                const openvdb::Coord c = brick.origin.offsetBy(x, y, z);
                const openvdb::Vec3s gv = grads.getValue(c);
                *out++ = Voxel{quantise(gv[0], 0.0f, invGrad), quantise(gv[1], 0.0f, invGrad),
                               quantise(gv[2], 0.0f, invGrad), quantise(values.getValue(c), mid, invValue)};
            }
        }
    });

    // Lookup tables.
    openvdb::Coord leafMax(std::numeric_limits<int>::min());
    mLeafMin = openvdb::Coord(std::numeric_limits<int>::max());
    for (const Brick& b : mBricks) {
        const openvdb::Coord l(b.origin.x() >> 3, b.origin.y() >> 3, b.origin.z() >> 3);
        mLeafMin.minComponent(l);
        leafMax.maxComponent(l);
    }
    mLeafDim = leafMax - mLeafMin + openvdb::Coord(1);
    mTopDim = openvdb::Coord((mLeafDim.x() + 15) >> 4, (mLeafDim.y() + 15) >> 4, (mLeafDim.z() + 15) >> 4);
    const double topSize = double(mTopDim.x()) * double(mTopDim.y()) * double(mTopDim.z());
    if (topSize > double(1 << 24)) {
        throw ValueError("grid '" + grid.getName() + "': active voxels spread over more than 2^24 blocks of 128^3 voxels; "
                         "too sparse for the raycaster's brick table");
    }
    mTop.assign(size_t(topSize), -1);
    for (size_t b = 0; b < mBricks.size(); ++b) {
        const openvdb::Coord o = mBricks[b].origin;
        const openvdb::Coord l = openvdb::Coord(o.x() >> 3, o.y() >> 3, o.z() >> 3) - mLeafMin;
        std::int32_t& block = mTop[size_t(((l.x() >> 4) * mTopDim.y() + (l.y() >> 4)) * mTopDim.z() + (l.z() >> 4))];
        if (block < 0) {
            block = std::int32_t(mBlocks.size() / 4096);
            mBlocks.resize(mBlocks.size() + 4096, -1);
        }
        mBlocks[size_t(block) * 4096 + size_t(((l.x() & 15) << 8) | ((l.y() & 15) << 4) | (l.z() & 15))] = std::int32_t(b);
    }
}

std::vector<Bricks::CellMask> Bricks::cellsReaching(double threshold, bool threaded) const
{
    std::vector<CellMask> masks(mBricks.size());
    if (threshold == -HUGE_VAL) {
        for (CellMask& m : masks) m.setOn();
        return masks;
    }
    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        bool reach[kSide][kSide][kSide];
        for (size_t b = begin; b != end; ++b) {
            const Voxel* v = mBricks[b].voxels;
            for (int x = 0; x < kSide; ++x) for (int y = 0; y < kSide; ++y) for (int z = 0; z < kSide; ++z) {
                reach[x][y][z] = double(value(*v++)) >= threshold;
            }
            CellMask& m = masks[b];
            for (int x = 0; x < 8; ++x) for (int y = 0; y < 8; ++y) for (int z = 0; z < 8; ++z) {
                bool any = false;
                for (int c = 0; c < 8 && !any; ++c) any = reach[x + (c >> 2)][y + ((c >> 1) & 1)][z + (c & 1)];
                if (any) m.setOn(openvdb::Index((x << 6) | (y << 3) | z));
            }
        }
    });
    return masks;
}

} // namespace sparse::raycast
