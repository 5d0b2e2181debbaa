/// @file pipeline/Lanes.h
/// @brief The lane types the per-sample pipeline is written over: @c float (one sample) and,
/// with SSE2, Float4 (four samples, one per lane). The shading formulas of Shading.h are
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

} // namespace sparse::pipeline
