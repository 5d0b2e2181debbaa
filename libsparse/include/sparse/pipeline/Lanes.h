/// @file pipeline/Lanes.h
/// @brief The lane types the per-sample pipeline is written over: @c float (one sample),
/// with SSE2 Float4 (four samples, one per lane), and in the SIMD kernels compiled for AVX2
/// or AVX-512 (raycast/lanes) Float8 and Float16. The shading formulas of Shading.h are
/// templates over them, so the scalar sample loops and the vectorised re-fusion compute the
/// same operations in the same order (STYLE.md 13: one formula, one place).
///
/// For a lane type F: arithmetic and comparisons lane by lane, comparisons give a mask
/// (@c bool for float), select(mask, a, b), any(mask), all(mask), sqrtLanes(), maxLanes(),
/// and an integer lane type with truncation.
#pragma once

#include <cmath>
#include <cstdint>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__AVX2__)
#include <immintrin.h>
#endif

/// Inlined into the sample loops whatever the compiler's estimate (the per-sample stages are
/// small and called per sample; a call costs more than they do).
#if defined(__GNUC__)
#define SPARSE_INLINE inline __attribute__((always_inline))
#else
#define SPARSE_INLINE inline
#endif

namespace sparse::pipeline {

// --- one lane: float ----------------------------------------------------------------

inline float select(bool mask, float a, float b) { return mask ? a : b; }
inline bool any(bool mask) { return mask; }
inline bool all(bool mask) { return mask; }
inline float sqrtLanes(float x) { return std::sqrt(x); }
inline float maxLanes(float a, float b) { return a < b ? b : a; }
/// Truncation toward zero, as int(x).
inline int truncLanes(float x) { return int(x); }
inline float toFloat(int k) { return float(k); }
/// The largest lane (the value itself for one lane).
inline int maxLane(int k) { return k; }
inline bool bitSet(int k, int bit) { return (k & bit) != 0; }
inline int select(bool mask, int a, int b) { return mask ? a : b; }
/// std::pow lane by lane.
inline float powLanes(float x, float n) { return std::pow(x, n); }

#if defined(__SSE2__)

// --- four lanes: SSE2 -----------------------------------------------------------------

/// A mask of four lanes (all bits set where true).
struct Mask4
{
    __m128 m;
    friend Mask4 operator&(Mask4 a, Mask4 b) { return {_mm_and_ps(a.m, b.m)}; }
    friend Mask4 operator|(Mask4 a, Mask4 b) { return {_mm_or_ps(a.m, b.m)}; }
};

/// Four 32-bit integers.
struct Int4
{
    __m128i v;
    friend Mask4 operator<(Int4 a, int b) { return {_mm_castsi128_ps(_mm_cmplt_epi32(a.v, _mm_set1_epi32(b)))}; }
    friend Mask4 operator>(Int4 a, int b) { return {_mm_castsi128_ps(_mm_cmpgt_epi32(a.v, _mm_set1_epi32(b)))}; }
};

/// Four floats, one sample per lane.
struct Float4
{
    __m128 v;
    Float4() = default;
    Float4(__m128 x) : v(x) {}
    Float4(float x) : v(_mm_set1_ps(x)) {}
    static Float4 load(const float* p) { return {_mm_load_ps(p)}; }
    void store(float* p) const { _mm_store_ps(p, v); }

    friend Float4 operator+(Float4 a, Float4 b) { return {_mm_add_ps(a.v, b.v)}; }
    friend Float4 operator-(Float4 a, Float4 b) { return {_mm_sub_ps(a.v, b.v)}; }
    friend Float4 operator*(Float4 a, Float4 b) { return {_mm_mul_ps(a.v, b.v)}; }
    friend Float4 operator/(Float4 a, Float4 b) { return {_mm_div_ps(a.v, b.v)}; }
    friend Float4 operator-(Float4 a) { return {_mm_xor_ps(a.v, _mm_set1_ps(-0.0f))}; }
    Float4& operator+=(Float4 b) { v = _mm_add_ps(v, b.v); return *this; }
    Float4& operator-=(Float4 b) { v = _mm_sub_ps(v, b.v); return *this; }
    Float4& operator*=(Float4 b) { v = _mm_mul_ps(v, b.v); return *this; }
    Float4& operator/=(Float4 b) { v = _mm_div_ps(v, b.v); return *this; }
    friend Mask4 operator<(Float4 a, Float4 b) { return {_mm_cmplt_ps(a.v, b.v)}; }
    friend Mask4 operator<=(Float4 a, Float4 b) { return {_mm_cmple_ps(a.v, b.v)}; }
    friend Mask4 operator>(Float4 a, Float4 b) { return {_mm_cmpgt_ps(a.v, b.v)}; }
    friend Mask4 operator>=(Float4 a, Float4 b) { return {_mm_cmpge_ps(a.v, b.v)}; }
    friend Mask4 operator!=(Float4 a, Float4 b) { return {_mm_cmpneq_ps(a.v, b.v)}; }
};

inline Float4 select(Mask4 mask, Float4 a, Float4 b)
{
    return {_mm_or_ps(_mm_and_ps(mask.m, a.v), _mm_andnot_ps(mask.m, b.v))};
}
inline Int4 select(Mask4 mask, Int4 a, Int4 b)
{
    const __m128i m = _mm_castps_si128(mask.m);
    return {_mm_or_si128(_mm_and_si128(m, a.v), _mm_andnot_si128(m, b.v))};
}
inline bool any(Mask4 mask) { return _mm_movemask_ps(mask.m) != 0; }
inline bool all(Mask4 mask) { return _mm_movemask_ps(mask.m) == 0xf; }
inline Float4 sqrtLanes(Float4 x) { return {_mm_sqrt_ps(x.v)}; }
inline Float4 maxLanes(Float4 a, Float4 b) { return {_mm_max_ps(a.v, b.v)}; }
inline Int4 truncLanes(Float4 x) { return {_mm_cvttps_epi32(x.v)}; }
inline Float4 toFloat(Int4 k) { return {_mm_cvtepi32_ps(k.v)}; }
inline Int4 select(Mask4 mask, int a, Int4 b) { return select(mask, Int4{_mm_set1_epi32(a)}, b); }
inline int maxLane(Int4 k)
{
    alignas(16) int ks[4];
    _mm_store_si128(reinterpret_cast<__m128i*>(ks), k.v);
    int m = ks[0];
    for (int i = 1; i < 4; ++i) m = ks[i] > m ? ks[i] : m;
    return m;
}
inline Mask4 bitSet(Int4 k, int bit)
{
    const __m128i b = _mm_set1_epi32(bit);
    return {_mm_castsi128_ps(_mm_cmpeq_epi32(_mm_and_si128(k.v, b), b))};
}
inline Float4 powLanes(Float4 x, Float4 n)
{
    alignas(16) float xs[4], ns[4];
    x.store(xs);
    n.store(ns);
    for (int i = 0; i < 4; ++i) xs[i] = std::pow(xs[i], ns[i]);
    return Float4::load(xs);
}

#endif // __SSE2__

#if defined(__AVX2__)

// --- eight lanes: AVX2 (only in TUs built for it: raycast/lanes) -------------------------

struct Mask8
{
    __m256 m;
    friend Mask8 operator&(Mask8 a, Mask8 b) { return {_mm256_and_ps(a.m, b.m)}; }
    friend Mask8 operator|(Mask8 a, Mask8 b) { return {_mm256_or_ps(a.m, b.m)}; }
};

struct Int8
{
    __m256i v;
    friend Mask8 operator<(Int8 a, int b) { return {_mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(b), a.v))}; }
    friend Mask8 operator>(Int8 a, int b) { return {_mm256_castsi256_ps(_mm256_cmpgt_epi32(a.v, _mm256_set1_epi32(b)))}; }
};

struct Float8
{
    __m256 v;
    Float8() = default;
    Float8(__m256 x) : v(x) {}
    Float8(float x) : v(_mm256_set1_ps(x)) {}
    static Float8 load(const float* p) { return {_mm256_load_ps(p)}; }
    void store(float* p) const { _mm256_store_ps(p, v); }

    friend Float8 operator+(Float8 a, Float8 b) { return {_mm256_add_ps(a.v, b.v)}; }
    friend Float8 operator-(Float8 a, Float8 b) { return {_mm256_sub_ps(a.v, b.v)}; }
    friend Float8 operator*(Float8 a, Float8 b) { return {_mm256_mul_ps(a.v, b.v)}; }
    friend Float8 operator/(Float8 a, Float8 b) { return {_mm256_div_ps(a.v, b.v)}; }
    friend Float8 operator-(Float8 a) { return {_mm256_xor_ps(a.v, _mm256_set1_ps(-0.0f))}; }
    friend Mask8 operator<(Float8 a, Float8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_LT_OQ)}; }
    friend Mask8 operator<=(Float8 a, Float8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_LE_OQ)}; }
    friend Mask8 operator>(Float8 a, Float8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_GT_OQ)}; }
    friend Mask8 operator>=(Float8 a, Float8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_GE_OQ)}; }
    friend Mask8 operator!=(Float8 a, Float8 b) { return {_mm256_cmp_ps(a.v, b.v, _CMP_NEQ_UQ)}; }
};

inline Float8 select(Mask8 mask, Float8 a, Float8 b) { return {_mm256_blendv_ps(b.v, a.v, mask.m)}; }
inline Int8 select(Mask8 mask, Int8 a, Int8 b)
{
    return {_mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(b.v), _mm256_castsi256_ps(a.v), mask.m))};
}
inline Int8 select(Mask8 mask, int a, Int8 b) { return select(mask, Int8{_mm256_set1_epi32(a)}, b); }
inline bool any(Mask8 mask) { return _mm256_movemask_ps(mask.m) != 0; }
inline bool all(Mask8 mask) { return _mm256_movemask_ps(mask.m) == 0xff; }
inline Float8 sqrtLanes(Float8 x) { return {_mm256_sqrt_ps(x.v)}; }
inline Float8 maxLanes(Float8 a, Float8 b) { return {_mm256_max_ps(a.v, b.v)}; }
inline Int8 truncLanes(Float8 x) { return {_mm256_cvttps_epi32(x.v)}; }
inline Float8 toFloat(Int8 k) { return {_mm256_cvtepi32_ps(k.v)}; }
inline int maxLane(Int8 k)
{
    alignas(32) int ks[8];
    _mm256_store_si256(reinterpret_cast<__m256i*>(ks), k.v);
    int m = ks[0];
    for (int i = 1; i < 8; ++i) m = ks[i] > m ? ks[i] : m;
    return m;
}
inline Mask8 bitSet(Int8 k, int bit)
{
    const __m256i b = _mm256_set1_epi32(bit);
    return {_mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_and_si256(k.v, b), b))};
}
inline Float8 powLanes(Float8 x, Float8 n)
{
    alignas(32) float xs[8], ns[8];
    x.store(xs);
    n.store(ns);
    for (int i = 0; i < 8; ++i) xs[i] = __builtin_powf(xs[i], ns[i]);
    return Float8::load(xs);
}

#endif // __AVX2__

#if defined(__AVX512F__)

// --- sixteen lanes: AVX-512 (only in TUs built for it: raycast/lanes) ----------------------

struct Mask16
{
    __mmask16 m;
    friend Mask16 operator&(Mask16 a, Mask16 b) { return {__mmask16(a.m & b.m)}; }
    friend Mask16 operator|(Mask16 a, Mask16 b) { return {__mmask16(a.m | b.m)}; }
};

struct Int16
{
    __m512i v;
    friend Mask16 operator<(Int16 a, int b) { return {_mm512_cmplt_epi32_mask(a.v, _mm512_set1_epi32(b))}; }
    friend Mask16 operator>(Int16 a, int b) { return {_mm512_cmpgt_epi32_mask(a.v, _mm512_set1_epi32(b))}; }
};

struct Float16
{
    __m512 v;
    Float16() = default;
    Float16(__m512 x) : v(x) {}
    Float16(float x) : v(_mm512_set1_ps(x)) {}
    static Float16 load(const float* p) { return {_mm512_load_ps(p)}; }
    void store(float* p) const { _mm512_store_ps(p, v); }

    friend Float16 operator+(Float16 a, Float16 b) { return {_mm512_add_ps(a.v, b.v)}; }
    friend Float16 operator-(Float16 a, Float16 b) { return {_mm512_sub_ps(a.v, b.v)}; }
    friend Float16 operator*(Float16 a, Float16 b) { return {_mm512_mul_ps(a.v, b.v)}; }
    friend Float16 operator/(Float16 a, Float16 b) { return {_mm512_div_ps(a.v, b.v)}; }
    friend Float16 operator-(Float16 a)
    {
        return {_mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(a.v), _mm512_set1_epi32(int(0x80000000u))))};
    }
    friend Mask16 operator<(Float16 a, Float16 b) { return {_mm512_cmp_ps_mask(a.v, b.v, _CMP_LT_OQ)}; }
    friend Mask16 operator<=(Float16 a, Float16 b) { return {_mm512_cmp_ps_mask(a.v, b.v, _CMP_LE_OQ)}; }
    friend Mask16 operator>(Float16 a, Float16 b) { return {_mm512_cmp_ps_mask(a.v, b.v, _CMP_GT_OQ)}; }
    friend Mask16 operator>=(Float16 a, Float16 b) { return {_mm512_cmp_ps_mask(a.v, b.v, _CMP_GE_OQ)}; }
    friend Mask16 operator!=(Float16 a, Float16 b) { return {_mm512_cmp_ps_mask(a.v, b.v, _CMP_NEQ_UQ)}; }
};

inline Float16 select(Mask16 mask, Float16 a, Float16 b) { return {_mm512_mask_blend_ps(mask.m, b.v, a.v)}; }
inline Int16 select(Mask16 mask, Int16 a, Int16 b) { return {_mm512_mask_blend_epi32(mask.m, b.v, a.v)}; }
inline Int16 select(Mask16 mask, int a, Int16 b) { return select(mask, Int16{_mm512_set1_epi32(a)}, b); }
inline bool any(Mask16 mask) { return mask.m != 0; }
inline bool all(Mask16 mask) { return mask.m == 0xffff; }
inline Float16 sqrtLanes(Float16 x) { return {_mm512_sqrt_ps(x.v)}; }
inline Float16 maxLanes(Float16 a, Float16 b) { return {_mm512_max_ps(a.v, b.v)}; }
inline Int16 truncLanes(Float16 x) { return {_mm512_cvttps_epi32(x.v)}; }
inline Float16 toFloat(Int16 k) { return {_mm512_cvtepi32_ps(k.v)}; }
inline int maxLane(Int16 k) { return _mm512_reduce_max_epi32(k.v); }
inline Mask16 bitSet(Int16 k, int bit) { return {_mm512_test_epi32_mask(k.v, _mm512_set1_epi32(bit))}; }
inline Float16 powLanes(Float16 x, Float16 n)
{
    alignas(64) float xs[16], ns[16];
    x.store(xs);
    n.store(ns);
    for (int i = 0; i < 16; ++i) xs[i] = __builtin_powf(xs[i], ns[i]);
    return Float16::load(xs);
}

#endif // __AVX512F__

} // namespace sparse::pipeline
