#include "Bricks.h"

#include <sparse/Exceptions.h>
#include <sparse/Models.h>
#include <sparse/Progress.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>
#include <unordered_set>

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

/// Four channels of a voxel of a Vec4 grid, or of a Vec3 grid (the fourth 0).
inline openvdb::Vec4s fourChannels(const openvdb::Vec4s& v) { return v; }
inline openvdb::Vec4s fourChannels(const openvdb::Vec3s& v) { return openvdb::Vec4s(v[0], v[1], v[2], 0.0f); }

std::int16_t quantise(float v, float offset, float inverseScale)
{
    const float q = (v - offset) * inverseScale;
    return std::int16_t(std::lround(std::min(32767.0f, std::max(-32767.0f, q))));
}

} // namespace

template<typename GridT, typename>
Bricks::Bricks(const GridT& grid, const openvdb::Vec3SGrid& gradient, bool threaded)
{
    using ValueT = typename GridT::ValueType;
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

    // Quantisation: each gradient component over [-g, g]; scalar values over [lo, hi], label
    // ids as their index among the distinct ids.
    float g = 0.0f;
    forEachStoredValue(gradient.tree(), [&](const openvdb::Vec3s& v) {
        g = std::max(g, std::max(std::abs(v[0]), std::max(std::abs(v[1]), std::abs(v[2]))));
    });
    float lo = std::numeric_limits<float>::max(), hi = -lo;
    if constexpr (std::is_same_v<ValueT, float>) {
        forEachStoredValue(grid.tree(), [&](float v) { lo = std::min(lo, v); hi = std::max(hi, v); });
    } else {
        std::unordered_set<ValueT> ids;
        ValueT last = grid.background();
        ids.insert(last);
        forEachStoredValue(grid.tree(), [&](ValueT v) {
            if (v != last) ids.insert(last = v);
        });
        if (ids.size() > 65536) {
            throw ValueError("label grid '" + grid.getName() + "': expected at most 65536 distinct ids, got "
                             + std::to_string(ids.size()));
        }
        mLabels.assign(ids.begin(), ids.end());
        std::sort(mLabels.begin(), mLabels.end());
        lo = hi = 0.0f;
    }
    if (!std::isfinite(lo) || !std::isfinite(hi) || !std::isfinite(g)) {
        throw ValueError("grid '" + grid.getName() + "' holds non-finite values; cannot raycast it");
    }
    const float half = hi > lo ? 0.5f * (hi - lo) : 1.0f;
    const float gScale = g > 0.0f ? g / 32767.0f : 1.0f;
    for (int a = 0; a < 3; ++a) mScale[a] = gScale;
    mScale[3] = half / 32767.0f;
    mOffset[3] = 0.5f * (lo + hi);
    const float invValue = 1.0f / mScale[3], invGrad = 1.0f / gScale, mid = mOffset[3];

    ProgressTask progress("bricks", mBricks.size());
    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        progress.advance(end - begin);
        typename GridT::ConstAccessor values = grid.getConstAccessor();
        openvdb::Vec3SGrid::ConstAccessor grads = gradient.getConstAccessor();
        ValueT lastId{};
        std::int16_t lastCode = 0;
        bool haveLast = false;
        auto encode = [&](ValueT v) -> std::int16_t {
            if constexpr (std::is_same_v<ValueT, float>) {
                return quantise(v, mid, invValue);
            } else {
                if (!haveLast || v != lastId) {
                    haveLast = true;
                    lastId = v;
                    lastCode = std::int16_t(std::lower_bound(mLabels.begin(), mLabels.end(), v) - mLabels.begin() - 32768);
                }
                return lastCode;
            }
        };
        for (size_t b = begin; b != end; ++b) {
            Brick& brick = mBricks[b];
            Voxel* out = brick.voxels;
            for (int x = 0; x < kSide; ++x) for (int y = 0; y < kSide; ++y) for (int z = 0; z < kSide; ++z) {
                const openvdb::Coord c = brick.origin.offsetBy(x, y, z);
                const openvdb::Vec3s gv = grads.getValue(c);
                *out++ = Voxel{quantise(gv[0], 0.0f, invGrad), quantise(gv[1], 0.0f, invGrad),
                               quantise(gv[2], 0.0f, invGrad), encode(values.getValue(c))};
            }
        }
    });

    buildLookup(grid.getName());
}

void Bricks::buildLookup(const std::string& gridName)
{
    // Bricks by leaf: a dense table of 128^3-voxel blocks, each a table of its 16^3 leaves.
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
        throw ValueError("grid '" + gridName + "': active voxels spread over more than 2^24 blocks of 128^3 voxels; "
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

template<typename GridT, typename Fn>
void Bricks::fill(const GridT& grid, bool threaded, const Fn& fn)
{
    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        typename GridT::ConstAccessor acc = grid.getConstAccessor();
        for (size_t b = begin; b != end; ++b) {
            Brick& brick = mBricks[b];
            Voxel* out = brick.voxels;
            for (int x = 0; x < kSide; ++x) for (int y = 0; y < kSide; ++y) for (int z = 0; z < kSide; ++z) {
                *out++ = fn(acc, brick.origin.offsetBy(x, y, z));
            }
        }
    });
}

template<typename Vec4GridT>
Bricks::Bricks(const Bricks& layout, const Vec4GridT& grid, bool threaded)
    : mLeafMin(layout.mLeafMin), mLeafDim(layout.mLeafDim), mTopDim(layout.mTopDim), mTop(layout.mTop),
      mBlocks(layout.mBlocks)
{
    mBricks.resize(layout.mBricks.size());
    for (size_t i = 0; i < mBricks.size(); ++i) mBricks[i].origin = layout.mBricks[i].origin;
    openvdb::Vec4s lo(std::numeric_limits<float>::max()), hi(-std::numeric_limits<float>::max());
    forEachStoredValue(grid.tree(), [&](const auto& value) {
        const openvdb::Vec4s v = fourChannels(value);
        lo = openvdb::math::minComponent(lo, v);
        hi = openvdb::math::maxComponent(hi, v);
    });
    float inv[4];
    for (int c = 0; c < 4; ++c) {
        if (!std::isfinite(lo[c]) || !std::isfinite(hi[c])) {
            throw ValueError("grid '" + grid.getName() + "' holds non-finite values; cannot raycast it");
        }
        const float half = hi[c] > lo[c] ? 0.5f * (hi[c] - lo[c]) : 1.0f;
        mScale[c] = half / 32767.0f;
        mOffset[c] = 0.5f * (lo[c] + hi[c]);
        inv[c] = 1.0f / mScale[c];
    }
    fill(grid, threaded, [&](const typename Vec4GridT::ConstAccessor& acc, const openvdb::Coord& c) {
        const openvdb::Vec4s v = fourChannels(acc.getValue(c));
        return Voxel{quantise(v[0], mOffset[0], inv[0]), quantise(v[1], mOffset[1], inv[1]),
                     quantise(v[2], mOffset[2], inv[2]), quantise(v[3], mOffset[3], inv[3])};
    });
}

template<typename Fn>
std::vector<Bricks::CellMask> Bricks::cellsWith(Fn reaches, bool threaded) const
{
    std::vector<CellMask> masks(mBricks.size());
    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        bool reach[kSide][kSide][kSide];
        for (size_t b = begin; b != end; ++b) {
            const Voxel* v = mBricks[b].voxels;
            for (int x = 0; x < kSide; ++x) for (int y = 0; y < kSide; ++y) for (int z = 0; z < kSide; ++z) {
                reach[x][y][z] = reaches(*v++);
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

std::vector<Bricks::CellMask> Bricks::cellsReaching(double threshold, bool threaded) const
{
    if (threshold == -HUGE_VAL) {
        std::vector<CellMask> masks(mBricks.size());
        for (CellMask& m : masks) m.setOn();
        return masks;
    }
    return cellsWith([&](const Voxel& v) { return double(value(v)) >= threshold; }, threaded);
}

std::vector<Bricks::CellMask> Bricks::cellsWithLabels(const std::function<bool(int)>& visible, bool threaded) const
{
    std::vector<char> byCode(mLabels.size());
    for (size_t i = 0; i < mLabels.size(); ++i) byCode[i] = visible(mLabels[i]);
    return cellsWith([&](const Voxel& v) { return byCode[size_t(int(v[3]) + 32768)] != 0; }, threaded);
}

template Bricks::Bricks(const openvdb::FloatGrid&, const openvdb::Vec3SGrid&, bool);
template Bricks::Bricks(const openvdb::Int32Grid&, const openvdb::Vec3SGrid&, bool);
template Bricks::Bricks(const Bricks&, const Vec4SGrid&, bool);
template Bricks::Bricks(const Bricks&, const openvdb::Vec3SGrid&, bool);

} // namespace sparse::raycast
