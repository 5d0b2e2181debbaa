#include "Bricks.h"

#include <sparse/Exceptions.h>
#include <sparse/Gradient.h>
#include <sparse/Models.h>
#include <sparse/Progress.h>
#include <sparse/Sampling.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cstring>
#include <cmath>
#include <limits>
#include <mutex>
#include <new>
#include <tuple>
#include <utility>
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

/// The smallest and largest value a brick voxel can take from a scalar @a tree (its leaves'
/// voxels, active or not, its tiles and its background), leaf-parallel.
template<typename TreeT>
std::pair<float, float> storedRange(const TreeT& tree, bool threaded)
{
    std::vector<const typename TreeT::LeafNodeType*> leaves;
    leaves.reserve(tree.leafCount());
    for (auto leaf = tree.cbeginLeaf(); leaf; ++leaf) leaves.push_back(leaf.getLeaf());
    using Range = std::pair<float, float>;
    auto over = [&](const tbb::blocked_range<size_t>& r, Range m) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const float* v = leaves[i]->buffer().data();
            for (openvdb::Index k = 0; k < TreeT::LeafNodeType::SIZE; ++k) {
                m.first = std::min(m.first, v[k]);
                m.second = std::max(m.second, v[k]);
            }
        }
        return m;
    };
    auto both = [](Range a, Range b) { return Range(std::min(a.first, b.first), std::max(a.second, b.second)); };
    const Range none(std::numeric_limits<float>::max(), -std::numeric_limits<float>::max());
    const tbb::blocked_range<size_t> all(0, leaves.size(), 64);
    Range m = threaded ? tbb::parallel_reduce(all, none, over, both) : over(all, none);
    m = both(m, Range(tree.background(), tree.background()));
    auto tiles = tree.cbeginValueAll();
    tiles.setMaxDepth(TreeT::ValueAllCIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) m = both(m, Range(*tiles, *tiles));
    return m;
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
Bricks::Bricks(const GridT& grid, bool threaded, const Placement& place)
{
    using ValueT = typename GridT::ValueType;
    // Leaves whose cells reach an active voxel: the leaves of the gradient (the grid's, with
    // active tiles voxelised) and, for cells whose +1 corners cross into them, the leaves below.
    openvdb::BoolTree topology(false);
    auto touch = [&](const openvdb::Coord& o) {
        for (int i = 0; i < 8; ++i) topology.touchLeaf(o.offsetBy(-8 * ((i >> 2) & 1), -8 * ((i >> 1) & 1), -8 * (i & 1)));
    };
    for (auto leaf = grid.tree().cbeginLeaf(); leaf; ++leaf) touch(leaf->origin());
    {
        auto tiles = grid.tree().cbeginValueOn();
        tiles.setMaxDepth(GridT::TreeType::ValueOnCIter::LEAF_DEPTH - 1);
        for (; tiles; ++tiles) {
            const openvdb::CoordBBox box = tiles.getBoundingBox();
            for (int x = box.min().x(); x <= box.max().x(); x += 8)
                for (int y = box.min().y(); y <= box.max().y(); y += 8)
                    for (int z = box.min().z(); z <= box.max().z(); z += 8) touch(openvdb::Coord(x, y, z));
        }
    }
    std::vector<openvdb::Coord> origins;
    origins.reserve(topology.leafCount());
    for (auto leaf = topology.cbeginLeaf(); leaf; ++leaf) origins.push_back(leaf->origin());
    if (origins.empty()) return;

    // Quantisation: each gradient component over [-g, g]; scalar values over [lo, hi], label
    // ids as their index among the distinct ids. g is the largest gradient component in a
    // brick: every voxel of the gradient lies in one (its own leaf's), the rest are zero.
    float g = 0.0f;
    std::mutex merge;
    forRange(origins.size(), 16, threaded, [&](size_t begin, size_t end) {
        GradientBox<GridT> gradient(grid);
        openvdb::Vec3s grads[kVoxels];
        float local = 0.0f;
        for (size_t b = begin; b != end; ++b) {
            gradient(origins[b], openvdb::Coord(kSide), grads);
            for (const openvdb::Vec3s& v : grads) local = std::max(local, std::max(std::abs(v[0]), std::max(std::abs(v[1]), std::abs(v[2]))));
        }
        std::lock_guard<std::mutex> lock(merge);
        g = std::max(g, local);
    });
    float lo = std::numeric_limits<float>::max(), hi = -lo;
    if constexpr (std::is_same_v<ValueT, float>) {
        std::tie(lo, hi) = storedRange(grid.tree(), threaded);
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
    buildLookup(origins, grid.getName());
    mBricks = place ? place(*this, origins.size()) : PageArray<Brick>(origins.size());

    ProgressTask progress("bricks", mBricks.size());
    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        progress.advance(end - begin);
        typename GridT::ConstAccessor valueAcc = grid.getConstAccessor();
        GradientBox<GridT> gradient(grid);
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
        ValueT values[kVoxels];
        openvdb::Vec3s grads[kVoxels];
        for (size_t b = begin; b != end; ++b) {
            Brick& brick = *new (&mBricks[b]) Brick;  // first written here, by this thread
            brick.origin = origins[b];
            copyBox(valueAcc, brick.origin, openvdb::Coord(kSide), values);
            gradient(brick.origin, openvdb::Coord(kSide), grads);
            for (int i = 0; i < kVoxels; ++i) {
                const openvdb::Vec3s& gv = grads[i];
                brick.voxels[i] = Voxel{quantise(gv[0], 0.0f, invGrad), quantise(gv[1], 0.0f, invGrad),
                                        quantise(gv[2], 0.0f, invGrad), encode(values[i])};
            }
        }
    });
}

void Bricks::buildLookup(const std::vector<openvdb::Coord>& origins, const std::string& gridName)
{
    // Bricks by leaf: a dense table of 128^3-voxel blocks, each a table of its 16^3 leaves.
    openvdb::Coord leafMax(std::numeric_limits<int>::min());
    mLeafMin = openvdb::Coord(std::numeric_limits<int>::max());
    for (const openvdb::Coord& o : origins) {
        const openvdb::Coord l(o.x() >> 3, o.y() >> 3, o.z() >> 3);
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
    for (size_t b = 0; b < origins.size(); ++b) {
        const openvdb::Coord o = origins[b];
        const openvdb::Coord l = openvdb::Coord(o.x() >> 3, o.y() >> 3, o.z() >> 3) - mLeafMin;
        std::int32_t& block = mTop[size_t(((l.x() >> 4) * mTopDim.y() + (l.y() >> 4)) * mTopDim.z() + (l.z() >> 4))];
        if (block < 0) {
            block = std::int32_t(mBlocks.size() / 4096);
            mBlocks.resize(mBlocks.size() + 4096, -1);
        }
        mBlocks[size_t(block) * 4096 + size_t(((l.x() & 15) << 8) | ((l.y() & 15) << 4) | (l.z() & 15))] = std::int32_t(b);
    }
}

void Bricks::save(ModelWriter& out) const
{
    saveTables(out, mBricks.size());
    out.write(mBricks.data(), mBricks.size());
}

void Bricks::saveTables(ModelWriter& out, size_t count) const
{
    out.value(mLeafMin);
    out.value(mLeafDim);
    out.value(mTopDim);
    out.write(mScale, 4);
    out.write(mOffset, 4);
    out.vector(mTop);
    out.vector(mBlocks);
    out.vector(mLabels);
    out.value(std::uint64_t(count));
}

Bricks::Bricks(StoredModel& in)
{
    mLeafMin = *in.read<openvdb::Coord>();
    mLeafDim = *in.read<openvdb::Coord>();
    mTopDim = *in.read<openvdb::Coord>();
    std::memcpy(mScale, in.read<float>(4), sizeof mScale);
    std::memcpy(mOffset, in.read<float>(4), sizeof mOffset);
    mTop = in.vector<std::int32_t>();
    mBlocks = in.vector<std::int32_t>();
    mLabels = in.vector<int>();
    const std::uint64_t n = *in.read<std::uint64_t>();
    const Brick* bricks = in.read<Brick>(size_t(n));
    if (!in.atEnd()) throw FormatError("stored bricks: bytes after the bricks");
    // The lookup must only ever name bricks that are there.
    const double topSize = double(mTopDim.x()) * double(mTopDim.y()) * double(mTopDim.z());
    if (mTopDim.x() < 0 || mTopDim.y() < 0 || mTopDim.z() < 0 || topSize != double(mTop.size()) || mBlocks.size() % 4096 != 0 ||
        mTopDim.x() != (mLeafDim.x() + 15) >> 4 || mTopDim.y() != (mLeafDim.y() + 15) >> 4 || mTopDim.z() != (mLeafDim.z() + 15) >> 4 ||
        mLabels.size() > 65536) {
        throw FormatError("stored bricks: inconsistent lookup tables");
    }
    for (std::int32_t t : mTop) if (t < -1 || std::int64_t(t) * 4096 >= std::int64_t(mBlocks.size())) throw FormatError("stored bricks: bad block index");
    for (std::int32_t b : mBlocks) if (b < -1 || std::uint64_t(std::int64_t(b) + 1) > n) throw FormatError("stored bricks: bad brick index");
    mBricks = PageArray<Brick>(in.mapping(), bricks, size_t(n));
}

template<typename GridT, typename Fn>
void Bricks::fill(const Bricks& layout, const GridT& grid, bool threaded, const Fn& fn)
{
    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        typename GridT::ConstAccessor acc = grid.getConstAccessor();
        typename GridT::ValueType values[kVoxels];
        for (size_t b = begin; b != end; ++b) {
            Brick& brick = *new (&mBricks[b]) Brick;  // first written here, by this thread
            brick.origin = layout.mBricks[b].origin;
            copyBox(acc, brick.origin, openvdb::Coord(kSide), values);
            for (int i = 0; i < kVoxels; ++i) brick.voxels[i] = fn(values[i]);
        }
    });
}

template<typename Vec4GridT>
Bricks::Bricks(const Bricks& layout, const Vec4GridT& grid, bool threaded)
    : mLeafMin(layout.mLeafMin), mLeafDim(layout.mLeafDim), mTopDim(layout.mTopDim), mTop(layout.mTop),
      mBlocks(layout.mBlocks)
{
    mBricks = PageArray<Brick>(layout.mBricks.size());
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
    fill(layout, grid, threaded, [&](const typename Vec4GridT::ValueType& value) {
        const openvdb::Vec4s v = fourChannels(value);
        return Voxel{quantise(v[0], mOffset[0], inv[0]), quantise(v[1], mOffset[1], inv[1]),
                     quantise(v[2], mOffset[2], inv[2]), quantise(v[3], mOffset[3], inv[3])};
    });
}

template<typename Fn>
std::vector<Bricks::CellMask> Bricks::cellsWith(Fn code, unsigned need, bool threaded) const
{
    std::vector<CellMask> masks(mBricks.size());
    forRange(mBricks.size(), 16, threaded, [&](size_t begin, size_t end) {
        unsigned codes[kSide][kSide][kSide];
        for (size_t b = begin; b != end; ++b) {
            const Voxel* v = mBricks[b].voxels;
            for (int x = 0; x < kSide; ++x) for (int y = 0; y < kSide; ++y) for (int z = 0; z < kSide; ++z) {
                codes[x][y][z] = code(*v++);
            }
            CellMask& m = masks[b];
            for (int x = 0; x < 8; ++x) for (int y = 0; y < 8; ++y) for (int z = 0; z < 8; ++z) {
                unsigned any = 0;
                for (int c = 0; c < 8 && (any & need) != need; ++c) any |= codes[x + (c >> 2)][y + ((c >> 1) & 1)][z + (c & 1)];
                if ((any & need) == need) m.setOn(openvdb::Index((x << 6) | (y << 3) | z));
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
    return cellsWith([&](const Voxel& v) { return double(value(v)) >= threshold ? 1u : 0u; }, 1u, threaded);
}

std::vector<Bricks::CellMask> Bricks::cellsCrossing(float level, bool threaded) const
{
    return cellsWith([&](const Voxel& v) { return value(v) <= level ? 1u : 2u; }, 3u, threaded);
}

std::vector<Bricks::CellMask> Bricks::cellsWithLabels(const std::function<bool(int)>& visible, bool threaded) const
{
    std::vector<char> byCode(mLabels.size());
    for (size_t i = 0; i < mLabels.size(); ++i) byCode[i] = visible(mLabels[i]);
    return cellsWith([&](const Voxel& v) { return byCode[size_t(int(v[3]) + 32768)] != 0 ? 1u : 0u; }, 1u, threaded);
}

template Bricks::Bricks(const openvdb::FloatGrid&, bool, const Placement&);
template Bricks::Bricks(const openvdb::Int32Grid&, bool, const Placement&);
template Bricks::Bricks(const Bricks&, const Vec4SGrid&, bool);
template Bricks::Bricks(const Bricks&, const openvdb::Vec3SGrid&, bool);

} // namespace sparse::raycast
