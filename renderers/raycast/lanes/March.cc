/// @file raycast/lanes/March.cc
/// @brief The lane kernel of March.h, built once per instruction set: SPARSE_LANES_ISA is
/// 1 (SSE2, Float4), 2 (AVX2, Float8) or 3 (AVX-512, Float16). Only the loads, gathers and
/// transposes are written per set; the arithmetic is the pipeline's templates on the lane type, the
/// same operations in the same order as the scalar loop (built with -ffp-contract=off), so
/// every lane gives the scalar sample's numbers bit for bit.
#include "March.h"

#include <sparse/pipeline/ShadingLanes.h>

namespace sparse::raycast::lanes {

namespace {

using namespace sparse::pipeline;

#if SPARSE_LANES_ISA == 3

constexpr int W = 16;
using F = Float16;
using I = Int16;
using M = Mask16;
SPARSE_INLINE void istore(I a, int* p) { _mm512_store_si512(p, a.v); }
SPARSE_INLINE I iset(int x) { return {_mm512_set1_epi32(x)}; }
SPARSE_INLINE I add(I a, I b) { return {_mm512_add_epi32(a.v, b.v)}; }
SPARSE_INLINE I mul(I a, int b) { return {_mm512_mullo_epi32(a.v, _mm512_set1_epi32(b))}; }
SPARSE_INLINE I andc(I a, int c) { return {_mm512_and_si512(a.v, _mm512_set1_epi32(c))}; }
SPARSE_INLINE I shr(I a, int n) { return {_mm512_srai_epi32(a.v, n)}; }
SPARSE_INLINE I shl(I a, int n) { return {_mm512_slli_epi32(a.v, n)}; }
SPARSE_INLINE M eq(I a, I b) { return {_mm512_cmpeq_epi32_mask(a.v, b.v)}; }
SPARSE_INLINE I fromMask(M m) { return {_mm512_movm_epi32(m.m)}; }
SPARSE_INLINE F cvt(I a) { return {_mm512_cvtepi32_ps(a.v)}; }
SPARSE_INLINE I gatheri(const void* base, I index) { return {_mm512_i32gather_epi32(index.v, base, 4)}; }
SPARSE_INLINE F gatherf(const float* base, I index) { return {_mm512_i32gather_ps(index.v, base, 4)}; }
SPARSE_INLINE M bitOn(I words, I bit)
{
    return {_mm512_test_epi32_mask(_mm512_srlv_epi32(words.v, bit.v), _mm512_set1_epi32(1))};
}
SPARSE_INLINE unsigned maskBits(M m) { return m.m; }
SPARSE_INLINE M fromBits(unsigned b) { return {__mmask16(b)}; }

#elif SPARSE_LANES_ISA == 2

constexpr int W = 8;
using F = Float8;
using I = Int8;
using M = Mask8;
SPARSE_INLINE void istore(I a, int* p) { _mm256_store_si256(reinterpret_cast<__m256i*>(p), a.v); }
SPARSE_INLINE I iset(int x) { return {_mm256_set1_epi32(x)}; }
SPARSE_INLINE I add(I a, I b) { return {_mm256_add_epi32(a.v, b.v)}; }
SPARSE_INLINE I mul(I a, int b) { return {_mm256_mullo_epi32(a.v, _mm256_set1_epi32(b))}; }
SPARSE_INLINE I andc(I a, int c) { return {_mm256_and_si256(a.v, _mm256_set1_epi32(c))}; }
SPARSE_INLINE I shr(I a, int n) { return {_mm256_srai_epi32(a.v, n)}; }
SPARSE_INLINE I shl(I a, int n) { return {_mm256_slli_epi32(a.v, n)}; }
SPARSE_INLINE M eq(I a, I b) { return {_mm256_castsi256_ps(_mm256_cmpeq_epi32(a.v, b.v))}; }
SPARSE_INLINE I fromMask(M m) { return {_mm256_castps_si256(m.m)}; }
SPARSE_INLINE F cvt(I a) { return {_mm256_cvtepi32_ps(a.v)}; }
SPARSE_INLINE I gatheri(const void* base, I index)
{
    return {_mm256_i32gather_epi32(static_cast<const int*>(base), index.v, 4)};
}
SPARSE_INLINE F gatherf(const float* base, I index) { return {_mm256_i32gather_ps(base, index.v, 4)}; }
SPARSE_INLINE M bitOn(I words, I bit)
{
    const __m256i one = _mm256_set1_epi32(1);
    const __m256i b = _mm256_and_si256(_mm256_srlv_epi32(words.v, bit.v), one);
    return {_mm256_castsi256_ps(_mm256_cmpeq_epi32(b, one))};
}
SPARSE_INLINE unsigned maskBits(M m) { return unsigned(_mm256_movemask_ps(m.m)); }
SPARSE_INLINE M fromBits(unsigned b)
{
    const __m256i bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    const __m256i on = _mm256_and_si256(_mm256_set1_epi32(int(b)), bits);
    return {_mm256_castsi256_ps(_mm256_cmpeq_epi32(on, bits))};
}

#else  // SSE2: no gathers, no variable shifts; those go lane by lane

constexpr int W = 4;
using F = Float4;
using I = Int4;
using M = Mask4;
SPARSE_INLINE I iload(const int* p) { return {_mm_load_si128(reinterpret_cast<const __m128i*>(p))}; }
SPARSE_INLINE I iset(int x) { return {_mm_set1_epi32(x)}; }
SPARSE_INLINE I add(I a, I b) { return {_mm_add_epi32(a.v, b.v)}; }
SPARSE_INLINE I shr(I a, int n) { return {_mm_srai_epi32(a.v, n)}; }
SPARSE_INLINE I shl(I a, int n) { return {_mm_slli_epi32(a.v, n)}; }
SPARSE_INLINE I andc(I a, int c) { return {_mm_and_si128(a.v, _mm_set1_epi32(c))}; }
SPARSE_INLINE M eq(I a, I b) { return {_mm_castsi128_ps(_mm_cmpeq_epi32(a.v, b.v))}; }
SPARSE_INLINE I fromMask(M m) { return {_mm_castps_si128(m.m)}; }
SPARSE_INLINE F cvt(I a) { return {_mm_cvtepi32_ps(a.v)}; }
SPARSE_INLINE void spill(I a, int* out) { _mm_storeu_si128(reinterpret_cast<__m128i*>(out), a.v); }
SPARSE_INLINE void istore(I a, int* p) { spill(a, p); }
SPARSE_INLINE I mul(I a, int b)
{
    alignas(16) int x[4];
    spill(a, x);
    for (int& v : x) v *= b;
    return iload(x);
}
SPARSE_INLINE I gatheri(const void* base, I index)
{
    alignas(16) int x[4];
    spill(index, x);
    for (int& v : x) v = static_cast<const int*>(base)[v];
    return iload(x);
}
SPARSE_INLINE F gatherf(const float* base, I index)
{
    alignas(16) int x[4];
    alignas(16) float f[4];
    spill(index, x);
    for (int i = 0; i < 4; ++i) f[i] = base[x[i]];
    return F::load(f);
}
SPARSE_INLINE M bitOn(I words, I bit)
{
    alignas(16) int w[4], b[4];
    spill(words, w);
    spill(bit, b);
    for (int i = 0; i < 4; ++i) w[i] = ((unsigned(w[i]) >> b[i]) & 1u) ? -1 : 0;
    return {_mm_castsi128_ps(iload(w).v)};
}
SPARSE_INLINE unsigned maskBits(M m) { return unsigned(_mm_movemask_ps(m.m)); }
SPARSE_INLINE M fromBits(unsigned b)
{
    const __m128i bits = _mm_setr_epi32(1, 2, 4, 8);
    const __m128i on = _mm_and_si128(_mm_set1_epi32(int(b)), bits);
    return {_mm_castsi128_ps(_mm_cmpeq_epi32(on, bits))};
}

#endif

/// floorToInt() (Sampling.h) lane by lane: truncate, one less where that rounded up.
SPARSE_INLINE I floorLanes(F x)
{
    const I i = truncLanes(x);
    return add(i, fromMask(x < cvt(i)));  // the mask is -1 where true
}

SPARSE_INLINE F lerp(F a, F b, F f) { return a + (b - a) * f; }

/// @brief Two corners of each lane's cell that are neighbours along z (voxels v and v + 1 of
/// the brick, v = @a voxel[i] + @a offset): 16 bytes a lane, loaded whole, then transposed
/// into the four channels of each corner across lanes. (Per-element gathers cost more than
/// these loads on the CPUs measured: docs/performance.md.)
SPARSE_INLINE __m128i pairAt(const std::int16_t* voxels, const int* voxel, int i, int offset)
{
    return _mm_loadu_si128(reinterpret_cast<const __m128i*>(voxels + 4 * (voxel[i] + offset)));
}

/// Rows r[0..3] of 8 int16 to 8 columns of 4 lanes, each column's int16 in the low half of
/// @a lo (columns 0, 2, 4, 6) or the high half of @a hi (1, 3, 5, 7) of a 64-bit pair.
SPARSE_INLINE void transpose4(const __m128i r[4], __m128i u[4])
{
    const __m128i t0 = _mm_unpacklo_epi16(r[0], r[1]), t1 = _mm_unpackhi_epi16(r[0], r[1]);
    const __m128i t2 = _mm_unpacklo_epi16(r[2], r[3]), t3 = _mm_unpackhi_epi16(r[2], r[3]);
    u[0] = _mm_unpacklo_epi32(t0, t2);  // columns 0 and 1
    u[1] = _mm_unpackhi_epi32(t0, t2);  // 2 and 3
    u[2] = _mm_unpacklo_epi32(t1, t3);  // 4 and 5
    u[3] = _mm_unpackhi_epi32(t1, t3);  // 6 and 7
}

#if SPARSE_LANES_ISA >= 2
/// Rows r[0..7] of 8 int16 to their 8 columns (8 lanes each), sign-extended to float.
SPARSE_INLINE void transpose8(const __m128i r[8], __m256 col[8])
{
    __m128i u[4], w[4];
    transpose4(r, u);
    transpose4(r + 4, w);
    for (int j = 0; j < 4; ++j) {
        col[2 * j] = _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(_mm_unpacklo_epi64(u[j], w[j])));
        col[2 * j + 1] = _mm256_cvtepi32_ps(_mm256_cvtepi16_epi32(_mm_unpackhi_epi64(u[j], w[j])));
    }
}
#endif

/// The z-neighbour corners at @a offset: channel ch of the lower in a[ch], of the upper in b[ch].
SPARSE_INLINE void zPair(const std::int16_t* voxels, const int* voxel, int offset, F a[4], F b[4])
{
#if SPARSE_LANES_ISA == 3
    __m256 lo[8], hi[8];
    __m128i r[8];
    for (int i = 0; i < 8; ++i) r[i] = pairAt(voxels, voxel, i, offset);
    transpose8(r, lo);
    for (int i = 0; i < 8; ++i) r[i] = pairAt(voxels, voxel, 8 + i, offset);
    transpose8(r, hi);
    for (int ch = 0; ch < 4; ++ch) {
        a[ch] = F(_mm512_insertf32x8(_mm512_castps256_ps512(lo[ch]), hi[ch], 1));
        b[ch] = F(_mm512_insertf32x8(_mm512_castps256_ps512(lo[4 + ch]), hi[4 + ch], 1));
    }
#elif SPARSE_LANES_ISA == 2
    __m256 col[8];
    __m128i r[8];
    for (int i = 0; i < 8; ++i) r[i] = pairAt(voxels, voxel, i, offset);
    transpose8(r, col);
    for (int ch = 0; ch < 4; ++ch) {
        a[ch] = F(col[ch]);
        b[ch] = F(col[4 + ch]);
    }
#else
    __m128i r[4], u[4];
    for (int i = 0; i < 4; ++i) r[i] = pairAt(voxels, voxel, i, offset);
    transpose4(r, u);
    // Sign-extend: int16 into the high half of each int32, then shift down.
    auto low = [](__m128i x) { return F(_mm_cvtepi32_ps(_mm_srai_epi32(_mm_unpacklo_epi16(x, x), 16))); };
    auto high = [](__m128i x) { return F(_mm_cvtepi32_ps(_mm_srai_epi32(_mm_unpackhi_epi16(x, x), 16))); };
    F col[8];
    for (int j = 0; j < 4; ++j) {
        col[2 * j] = low(u[j]);
        col[2 * j + 1] = high(u[j]);
    }
    for (int ch = 0; ch < 4; ++ch) {
        a[ch] = col[ch];
        b[ch] = col[4 + ch];
    }
#endif
}

/// The x = const face at @a offset of each lane's cell: along z, then along y.
SPARSE_INLINE void face(const std::int16_t* voxels, const int* voxel, int offset, const F frac[3], F out[4])
{
    constexpr int Y = 9;
    F a[4], b[4], c[4], d[4];
    zPair(voxels, voxel, offset, a, b);
    zPair(voxels, voxel, offset + Y, c, d);
    for (int ch = 0; ch < 4; ++ch) out[ch] = lerp(lerp(a[ch], b[ch], frac[2]), lerp(c[ch], d[ch], frac[2]), frac[1]);
}

/// Lanes of a Material read from the table at entries @a index (the fields in @a uniform
/// from its first entry).
SPARSE_INLINE MaterialLanes<F> material(const float* table, unsigned uniform, I index)
{
    const I base = mul(index, kMaterialFloats);
    auto at = [&](int field) {
        return ((uniform >> field) & 1u) ? F(table[field]) : gatherf(table, add(base, iset(field)));
    };
    MaterialLanes<F> m;
    m.alpha = at(0);
    for (int k = 0; k < 3; ++k) {
        m.emission[k] = at(1 + k);
        m.ambient[k] = at(8 + k);
        m.diffuse[k] = at(11 + k);
        m.specular[k] = at(14 + k);
    }
    m.ka = at(4);
    m.kd = at(5);
    m.ks = at(6);
    m.shininess = at(7);
    return m;
}

} // namespace

#if SPARSE_LANES_ISA == 3
void marchAvx512(const Tables& tables, const Ray& ray, const Brick& brick, double k, double t1, Batch& out)
#elif SPARSE_LANES_ISA == 2
void marchAvx2(const Tables& tables, const Ray& ray, const Brick& brick, double k, double t1, Batch& out)
#else
void marchSse2(const Tables& tables, const Ray& ray, const Brick& brick, double k, double t1, Batch& out)
#endif
{
    // The lattice points as the scalar loop has them: t = k step in double, then float.
    alignas(64) float tf[W];
    unsigned inRange = 0, kept = 0;
    for (int i = 0; i < W; ++i) {
        const double t = (k + double(i)) * ray.step;
        tf[i] = float(t);
        if (t <= t1) inRange |= 1u << i;
        if (t >= ray.clipLo && t <= ray.clipHi) kept |= 1u << i;
    }
    const F t = F::load(tf);
    I cell[3];
    F frac[3];
    unsigned inBrick = inRange;
    for (int a = 0; a < 3; ++a) {
        const F p = F(ray.eye[a]) + F(ray.dir[a]) * t;
        cell[a] = floorLanes(p);
        frac[a] = p - cvt(cell[a]);
        inBrick &= maskBits(eq(shr(cell[a], 3), iset(brick.leaf[a])));
    }
    // Lanes up to the first that leaves the brick or passes t1.
    const unsigned prefix = (1u << __builtin_ctz(~inBrick)) - 1u;  // ~inBrick has bit W set
    out.taken = __builtin_popcount(prefix);
    const I x = andc(cell[0], 7), y = andc(cell[1], 7), z = andc(cell[2], 7);
    // The cell's bit among the brick's visible cells: 64 x + 8 y + z.
    const I bit = add(add(shl(x, 6), shl(y, 3)), z);
    const unsigned visible = maskBits(bitOn(gatheri(brick.visible, shr(bit, 5)), andc(bit, 31)));
    const unsigned sampled = prefix & kept & visible;
    out.sampled = sampled;
    for (int i = 0; i < W; ++i) out.alpha[i] = 0.0f;
    if (!sampled) return;

    // Bricks::trilinear(): the cell's corners at voxel (x * 9 + y) * 9 + z of the brick and
    // its neighbours; along z, then y, for the x = 0 face and the x = 1 face, then along x.
    constexpr int X = 81;
    alignas(64) int voxel[W];
    istore(add(mul(add(mul(x, 9), y), 9), z), voxel);
    F y0[4], y1[4], vg[4];
    face(brick.voxels, voxel, 0, frac, y0);
    face(brick.voxels, voxel, X, frac, y1);
    for (int ch = 0; ch < 4; ++ch) vg[ch] = lerp(y0[ch], y1[ch], frac[0]) * F(tables.scale[ch]) + F(tables.offset[ch]);

    // TransferFunction1D::tableIndex(), then the frame's step opacity of that entry.
    F u = (vg[3] - F(tables.tfLo)) * F(tables.tfScale);
    u = select(u < F(0.0f), F(0.0f), select(u > F(float(tables.tfLast)), F(float(tables.tfLast)), u));
    const I index = truncLanes(u + F(0.5f));
    const F alpha = select(fromBits(sampled), gatherf(tables.stepAlpha, index), F(0.0f));
    const unsigned lit = maskBits(alpha > F(0.0f));
    alpha.store(out.alpha);
    if (!lit) return;

    const MaterialLanes<F> m = material(tables.materials, tables.uniform, index);
    Vec3L<F> g, toEye, position;
    for (int a = 0; a < 3; ++a) {
        g[a] = vg[a];
        toEye[a] = F(ray.toEye[a]);
        position[a] = F(0.0f);
    }
    if (ray.pointLights) {
        // pipeline::StageFrame::position(): the world point in double, then float.
        alignas(64) float pw[3][W];
        for (int i = 0; i < W; ++i) {
            const double ti = (k + double(i)) * ray.step;
            for (int a = 0; a < 3; ++a) pw[a][i] = float(ray.origin[a] + ti * ray.worldDir[a]);
        }
        for (int a = 0; a < 3; ++a) position[a] = F::load(pw[a]);
    }
    const Vec3L<F> c = shadeSample<F>(m, g, tables.shade, tables.ramp, tables.lights,
                                      toEye, position);
    for (int a = 0; a < 3; ++a) c[a].store(out.rgb[a]);
    t.store(out.t);
}

} // namespace sparse::raycast::lanes
