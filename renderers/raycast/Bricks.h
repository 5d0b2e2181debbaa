/// @file raycast/Bricks.h
/// @brief A modality's value and world gradient in padded, quantised bricks: the data the
/// raycaster's sample loop reads.
///
/// One brick per leaf of the sampled region, holding the leaf's 8^3 voxels plus the next
/// voxel along +x, +y and +z (9^3), so the eight corners of every trilinear cell whose
/// origin lies in the leaf are in one brick: no cell straddles leaves. (With plain leaves a
/// third of all cells do, and gathering their corners from up to eight leaves measured 9% of
/// a frame.) Each voxel is (gradient xyz, value) as four 16-bit integers scaled over the
/// modality's value and gradient ranges: 8 bytes a voxel where float value plus float
/// gradient take 16, so a ray's samples touch half the cache lines. The quantisation step is
/// range / 65534 (0.06 HU on a 4096 HU CT window), well below what a 4096-entry transfer
/// function resolves. Interpolating the integers and scaling after is exactly interpolating
/// the scaled values, since both are linear.
///
/// Label grids store, in place of the value, the index of the voxel's id among the grid's
/// distinct ids (exact: label() reads it back), and the gradient of the labelled region's
/// indicator; the sample loop takes the nearest id and interpolates the gradient.
#pragma once

#include <sparse/ModelStore.h>
#include <sparse/Resources.h>

#include <openvdb/openvdb.h>

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <type_traits>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace sparse::raycast {

class Bricks
{
public:
    static constexpr int kSide = 9;
    static constexpr int kVoxels = kSide * kSide * kSide;
    using Voxel = std::array<std::int16_t, 4>;  ///< gradient x, y, z, value
    using CellMask = openvdb::util::NodeMask<3>;

    struct Brick
    {
        openvdb::Coord origin;          ///< of the leaf
        alignas(16) Voxel voxels[kVoxels];  ///< [x][y][z], x slowest
    };

    /// Bricks for every leaf whose cells reach an active voxel of @a grid (its leaves and the
    /// leaves just below them on each axis), with worldGradient()'s gradient (taken here,
    /// brick by brick: no gradient grid is built). Leaf-parallel when @a threaded; the result
    /// does not depend on it. GridT is FloatGrid (scalars) or Int32Grid (labels; at most
    /// 65536 distinct ids).
    ///
    /// @a place, when given, is where the bricks go: called once the tables are made (all
    /// that saveTables() writes) with their count, it returns the memory to fill, e.g. a store
    /// entry placed to be filled in place (ModelStore::place()); without it, pages of their own.
    using Placement = std::function<PageArray<Brick>(const Bricks& tables, size_t count)>;
    template<typename GridT, typename = std::enable_if_t<!std::is_same_v<GridT, Bricks>>>
    explicit Bricks(const GridT& grid, bool threaded = true, const Placement& place = {});

    /// @brief Bricks with the leaves (and so the brick indices) of @a layout, holding the
    /// four channels of @a grid (a grid of Vec4s in the same index space, e.g. pre-shaded
    /// RGBA; or of Vec3s, e.g. a colour modality, the fourth channel 0), each quantised over
    /// its own range.
    template<typename Vec4GridT>
    Bricks(const Bricks& layout, const Vec4GridT& grid, bool threaded = true);

    /// @brief Bricks read back from a payload that save() wrote (the bricks stay in its
    /// read-only mapping). @throw FormatError for a payload that is not consistent.
    explicit Bricks(StoredModel& stored);
    /// Write everything into @a out (the bricks themselves by reference: keep this alive
    /// until @a out is stored).
    void save(ModelWriter& out) const;
    /// What save() writes before the bricks themselves, for @a count bricks (by reference:
    /// keep this alive until @a out is stored).
    void saveTables(ModelWriter& out, size_t count) const;

    size_t size() const { return mBricks.size(); }
    const Brick& brick(size_t i) const { return mBricks[i]; }

    /// The brick of the leaf holding @a c, or nullptr.
    const Brick* find(const openvdb::Coord& c) const
    {
        const openvdb::Coord leaf(c.x() >> 3, c.y() >> 3, c.z() >> 3);
        const openvdb::Coord l = leaf - mLeafMin;
        if (unsigned(l.x()) >= unsigned(mLeafDim.x()) || unsigned(l.y()) >= unsigned(mLeafDim.y()) ||
            unsigned(l.z()) >= unsigned(mLeafDim.z())) {
            return nullptr;
        }
        const std::int32_t block =
            mTop[size_t(((l.x() >> 4) * mTopDim.y() + (l.y() >> 4)) * mTopDim.z() + (l.z() >> 4))];
        if (block < 0) return nullptr;
        const std::int32_t b = mBlocks[size_t(block) * 4096 + size_t(((l.x() & 15) << 8) | ((l.y() & 15) << 4) | (l.z() & 15))];
        return b < 0 ? nullptr : &mBricks[size_t(b)];
    }

    /// The gradient per quantisation unit (every gradient component lies within 32767 of them).
    float gradientStep() const { return mScale[0]; }
    /// (gradient, value) = quantised x scales() + offsets(), channel by channel.
    const float* scales() const { return mScale; }
    const float* offsets() const { return mOffset; }

    /// Label bricks: the distinct ids, ascending.
    const std::vector<int>& labels() const { return mLabels; }

    /// Index of @a b in brick(i) order.
    size_t indexOf(const Brick* b) const { return size_t(b - mBricks.data()); }

    /// Per brick, the cells (by origin voxel) whose eight corners include a value of at least
    /// @a threshold: a trilinear sample below it can only come from the other cells. -inf:
    /// every cell.
    std::vector<CellMask> cellsReaching(double threshold, bool threaded = true) const;

    /// Per brick, the cells with corners on both sides of @a level (at or below it, and
    /// above): the cells a level set's surface crosses, where @a level is 0.
    std::vector<CellMask> cellsCrossing(float level, bool threaded = true) const;

    /// Label bricks: per brick, the cells with a corner whose id is @a visible (the nearest
    /// id of a sample is one of its cell's corners).
    std::vector<CellMask> cellsWithLabels(const std::function<bool(int)>& visible, bool threaded = true) const;

    /// Value at voxel @a i of a brick (dequantised).
    float value(const Voxel& v) const { return float(v[3]) * mScale[3] + mOffset[3]; }

    /// Label bricks: the id of a voxel.
    int label(const Voxel& v) const { return mLabels[size_t(int(v[3]) + 32768)]; }

    /// Label bricks: the id nearest to fractions (fx, fy, fz) in the cell at local voxel
    /// (x, y, z) of @a b, i.e. the corner on the same side of each half.
    int nearestLabel(const Brick& b, int x, int y, int z, float fx, float fy, float fz) const
    {
        return label(b.voxels[((x + (fx >= 0.5f)) * kSide + y + (fy >= 0.5f)) * kSide + z + (fz >= 0.5f)]);
    }

    /// (gradient, value) interpolated in the cell at local voxel (x, y, z) of @a b with
    /// fractions (fx, fy, fz) in [0, 1).
#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline openvdb::Vec4s trilinear(const Brick& b, int x, int y, int z, float fx, float fy, float fz) const
    {
        const Voxel* d = b.voxels + (x * kSide + y) * kSide + z;
#if defined(__SSE2__)
        // Sign-extend four int16 to float.
        auto load = [](const Voxel& v) {
            const __m128i q = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(v.data()));
            return _mm_cvtepi32_ps(_mm_srai_epi32(_mm_unpacklo_epi16(q, q), 16));
        };
        auto lerp = [](__m128 a, __m128 b, __m128 f) { return _mm_add_ps(a, _mm_mul_ps(_mm_sub_ps(b, a), f)); };
        const __m128 wz = _mm_set1_ps(fz), wy = _mm_set1_ps(fy), wx = _mm_set1_ps(fx);
        constexpr int Y = kSide, X = kSide * kSide;
        const __m128 z00 = lerp(load(d[0]), load(d[1]), wz), z01 = lerp(load(d[Y]), load(d[Y + 1]), wz);
        const __m128 z10 = lerp(load(d[X]), load(d[X + 1]), wz), z11 = lerp(load(d[X + Y]), load(d[X + Y + 1]), wz);
        const __m128 r = lerp(lerp(z00, z01, wy), lerp(z10, z11, wy), wx);
        alignas(16) float out[4];
        _mm_store_ps(out, _mm_add_ps(_mm_mul_ps(r, _mm_loadu_ps(mScale)), _mm_loadu_ps(mOffset)));
        return openvdb::Vec4s(out[0], out[1], out[2], out[3]);
#else
        constexpr int Y = kSide, X = kSide * kSide;
        openvdb::Vec4s v[8];
        const int off[8] = {0, 1, Y, Y + 1, X, X + 1, X + Y, X + Y + 1};
        for (int i = 0; i < 8; ++i) v[i] = openvdb::Vec4s(d[off[i]][0], d[off[i]][1], d[off[i]][2], d[off[i]][3]);
        const openvdb::Vec4s z00 = v[0] + (v[1] - v[0]) * fz, z01 = v[2] + (v[3] - v[2]) * fz;
        const openvdb::Vec4s z10 = v[4] + (v[5] - v[4]) * fz, z11 = v[6] + (v[7] - v[6]) * fz;
        const openvdb::Vec4s y0 = z00 + (z01 - z00) * fy, y1 = z10 + (z11 - z10) * fy;
        const openvdb::Vec4s r = y0 + (y1 - y0) * fx;
        return openvdb::Vec4s(r[0] * mScale[0] + mOffset[0], r[1] * mScale[1] + mOffset[1],
                              r[2] * mScale[2] + mOffset[2], r[3] * mScale[3] + mOffset[3]);
#endif
    }

private:
    /// Fill the lookup tables from the bricks' @a origins. @throw ValueError for leaves spread
    /// too thinly (@a gridName names the grid).
    void buildLookup(const std::vector<openvdb::Coord>& origins, const std::string& gridName);

    PageArray<Brick> mBricks;  ///< made in parallel: the first write to a page is slow
    /// Brick lookup by leaf: a dense table of 16^3-leaf blocks (128^3 voxels) over the leaves'
    /// bounding box, each present block a dense 16^3 table of brick indices (-1: none). Two
    /// loads per leaf change, and memory bounded by the occupied blocks however sparse the
    /// grid.
    openvdb::Coord mLeafMin{0}, mLeafDim{0}, mTopDim{0};
    std::vector<std::int32_t> mTop;
    std::vector<std::int32_t> mBlocks;
    float mScale[4] = {1, 1, 1, 1};
    float mOffset[4] = {0, 0, 0, 0};
    std::vector<int> mLabels;  ///< label bricks: the distinct ids, ascending

    /// The cells whose eight corners' codes (@a code of each voxel, bits) together hold
    /// every bit of @a need.
    template<typename Fn>
    std::vector<CellMask> cellsWith(Fn code, unsigned need, bool threaded) const;
    /// Make every brick, at the origin of @a layout's, its voxels fn(value of the grid there).
    template<typename GridT, typename Fn>
    void fill(const Bricks& layout, const GridT& grid, bool threaded, const Fn& fn);
};

} // namespace sparse::raycast
