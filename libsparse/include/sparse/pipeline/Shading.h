/// @file pipeline/Shading.h
/// @brief Shading of one sample (paper, equation 3) and opacity correction for the step:
/// each formula written once, as a template over the lane type (pipeline/Lanes.h), so that a
/// renderer's scalar sample loop and a vectorised one compute the same colours.
///
/// Everything here is world space. Thread safety: pure functions and immutable tables.
#pragma once

#include <sparse/Lighting.h>
#include <sparse/Material.h>
#include <sparse/pipeline/Lanes.h>

#include <openvdb/Types.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace sparse::pipeline {

/// Three lanes of F: a vector per sample (openvdb::Vec3s for one lane).
template<typename F>
struct Vec3Lanes
{
    F v[3];
    F& operator[](int i) { return v[i]; }
    const F& operator[](int i) const { return v[i]; }
};
template<typename F> struct Vec3Of { using type = Vec3Lanes<F>; };
template<> struct Vec3Of<float> { using type = openvdb::Vec3s; };
template<typename F> using Vec3L = typename Vec3Of<F>::type;

template<typename V>
SPARSE_INLINE auto dot3(const V& a, const V& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/// A material with one lane type for its scalars and its colours: Material itself for one
/// lane, MaterialLanes<Float4> for four. Shading reads emission, ka, kd, ks, shininess and
/// the ambient, diffuse and specular colours.
template<typename F>
struct MaterialLanes
{
    F alpha, ka, kd, ks, shininess;
    Vec3L<F> emission, ambient, diffuse, specular;
};

/// @brief The smooth ramp in [0, 1] over gradient magnitude that fades the surface term of
/// equation (3) in between @a lo and @a hi (a smoothstep, so shading does not pop).
struct SurfaceRamp
{
    float lo = 0.0f, hi = 1.0f;
    float scale = 1.0f;  ///< 1 / (hi - lo); 0 for an empty ramp

    SurfaceRamp() = default;
    SurfaceRamp(float l, float h) : lo(l), hi(h), scale(h > l ? 1.0f / (h - l) : 0.0f) {}

    /// The weight at gradient magnitude @a gm (0 at or below lo, 1 at or above hi).
    template<typename F>
    SPARSE_INLINE F weight(F gm) const
    {
        const F t = (gm - F(lo)) * F(scale);
        const F w = select(gm >= F(hi), F(1.0f), t * t * (F(3.0f) - (t + t)));
        return select(gm <= F(lo), F(0.0f), w);
    }
};

/// @brief x^n for x in [0, 1]. Whole n up to 128 (the usual case) by repeated squaring, exact
/// and several times faster than std::pow. Fractional n from 8 to 128 (fused or interpolated
/// materials mix shininesses) as x^k ((1 - f) + f x) with k = floor(n), f = n - k: within
/// 2 f (1 - f) e^-2 / k^2 of x^n (4e-4 at n = 12.5, 1e-3 at 8.5), and a pow saved. Else
/// std::pow.
template<typename F>
SPARSE_INLINE F specularPower(F x, F n)
{
    const auto k = truncLanes(n);
    const F kf = toFloat(k);
    const auto powMask = ((k < 8) & (kf != n)) | (k > 128);
    if (all(powMask)) return powLanes(x, n);
    const auto whole = select(powMask, 0, k);
    F result(1.0f), base = x;
    for (int bit = 1, top = maxLane(whole); bit <= top; bit <<= 1) {
        result = select(bitSet(whole, bit), result * base, result);
        base = base * base;
    }
    const F f = n - kf;
    const auto fractional = f > F(0.0f);
    if (any(fractional)) result = select(fractional, result * ((F(1.0f) - f) + f * x), result);
    if (any(powMask)) result = select(powMask, powLanes(x, n), result);
    return result;
}

/// @brief The Phong geometry of light @a l at @a position with unit normal @a n (facing
/// @a toEye): @a ndl = N.L and @a rdv = max(0, R.V), R the reflection of L about N. Returns
/// the lanes the light reaches (where N.L > 0).
template<typename F>
SPARSE_INLINE auto lightGeometry(const ShadingLights::Entry& l, const Vec3L<F>& n, const Vec3L<F>& toEye,
                                 const Vec3L<F>& position, F& ndl, F& rdv)
{
    Vec3L<F> toLight;
    for (int k = 0; k < 3; ++k) toLight[k] = F(l.vector[k]);
    auto reach = F(1.0f) > F(0.0f);
    if (l.point) {
        for (int k = 0; k < 3; ++k) toLight[k] = toLight[k] - position[k];
        const F len = sqrtLanes(dot3(toLight, toLight));
        reach = len > F(0.0f);
        for (int k = 0; k < 3; ++k) toLight[k] = toLight[k] / len;
    }
    ndl = dot3(n, toLight);
    reach = reach & (ndl > F(0.0f));
    if (!any(reach)) return reach;  // one lane: the light is behind the surface
    const F twoNdl = ndl + ndl;
    Vec3L<F> reflected;
    for (int k = 0; k < 3; ++k) reflected[k] = twoNdl * n[k] - toLight[k];
    rdv = maxLanes(F(0.0f), dot3(reflected, toEye));
    return reach;
}

/// @brief Shade with equation (3): emission, plus (weighted by @a weight, in the lanes of
/// @a lanes) the ambient term and, per light, two-sided Lambert diffuse and Phong specular.
/// @param normal unit normal; @param toEye unit vector from the sample to the eye;
/// @param position world position (read only for point lights).
template<typename F, typename MaterialT, typename MaskT>
SPARSE_INLINE Vec3L<F> shadeLanes(const MaterialT& m, const Vec3L<F>& normal, const Vec3L<F>& toEye,
                                  const Vec3L<F>& position, const ShadingLights& lighting, F weight, MaskT lanes)
{
    Vec3L<F> surface;
    for (int k = 0; k < 3; ++k) surface[k] = F(m.ka) * F(m.ambient[k]) * F(lighting.ambient[k]);
    // Volumes have no inside or outside: light the side facing the viewer.
    const auto back = dot3(normal, toEye) < F(0.0f);
    Vec3L<F> n;
    for (int k = 0; k < 3; ++k) n[k] = select(back, -normal[k], normal[k]);
    F ndl, rdv;
    for (const ShadingLights::Entry& l : lighting.lights) {
        const auto reach = lanes & lightGeometry<F>(l, n, toEye, position, ndl, rdv);
        if (!any(reach)) continue;
        const F diffuse = F(m.kd) * ndl;
        const F specular = F(m.ks) * specularPower(rdv, F(m.shininess));
        for (int k = 0; k < 3; ++k) {
            const F lit = F(l.radiance[k]) * (diffuse * F(m.diffuse[k]) + specular * F(m.specular[k]));
            surface[k] = select(reach, surface[k] + lit, surface[k]);
        }
    }
    Vec3L<F> c;
    for (int k = 0; k < 3; ++k) c[k] = select(lanes, F(m.emission[k]) + weight * surface[k], F(m.emission[k]));
    return c;
}

/// @brief The colour of material @a m at a sample with gradient @a g (world space, on the
/// scale of @a ramp): emission under volume shading or where the gradient is below the
/// ramp, else equation (3) with the normal g / |g| and the ramp's weight.
template<typename F, typename MaterialT>
SPARSE_INLINE Vec3L<F> shadeSample(const MaterialT& m, const Vec3L<F>& g, bool shade, const SurfaceRamp& ramp,
                                   const ShadingLights& lights, const Vec3L<F>& toEye, const Vec3L<F>& position)
{
    Vec3L<F> c;
    for (int k = 0; k < 3; ++k) c[k] = F(m.emission[k]);
    if (!shade) return c;
    // Below the ramp no square root is needed.
    const F gm2 = dot3(g, g);
    const auto lanes = gm2 > F(ramp.lo * ramp.lo);
    if (!any(lanes)) return c;
    const F gm = sqrtLanes(gm2);
    const F inv = F(1.0f) / gm;
    Vec3L<F> n;
    for (int k = 0; k < 3; ++k) n[k] = g[k] * inv;
    return shadeLanes<F>(m, n, toEye, position, lights, ramp.weight(gm), lanes);
}

/// @brief Samples shaded four at a time: add() up to kSize samples (a copy of the material,
/// gradient, world position), shade() them at once, then read colour(i) in the order they were added.
/// With SSE2 one shadeSample<Float4> call shades the four (lanes a partial batch leaves empty
/// repeat the first sample); without it, shadeSample<float> each. Either way every colour
/// is the one shadeSample<float> gives that sample, bit for bit: the same operations in the
/// same order, lane by lane. For sample loops whose per-sample work is otherwise scalar:
/// they keep their order of composition and batch only the shading.
class ShadeBatch
{
public:
    static constexpr int kSize = 4;

    int size() const { return mCount; }
    bool full() const { return mCount == kSize; }
    void clear() { mCount = 0; }

    SPARSE_INLINE void add(const Material& m, const openvdb::Vec3s& g, const openvdb::Vec3s& position)
    {
        const int i = mCount++;
        mMaterials[i] = m;
        for (int k = 0; k < 3; ++k) {
            mGradient[k][i] = g[k];
            mPosition[k][i] = position[k];
        }
    }

    /// Shade what was added with equation (3) (surface-and-volume shading: under volume
    /// shading a sample's colour is its emission, with nothing to batch).
    SPARSE_INLINE void shade(const SurfaceRamp& ramp, const ShadingLights& lights, const openvdb::Vec3s& toEye)
    {
#if defined(__SSE2__)
        for (int i = mCount; i < kSize; ++i) {
            mMaterials[i] = mMaterials[0];
            for (int k = 0; k < 3; ++k) {
                mGradient[k][i] = mGradient[k][0];
                mPosition[k][i] = mPosition[k][0];
            }
        }
        // Shading reads every part of a material but its opacity.
        alignas(16) float scalar[4][kSize], colour[4][3][kSize];
        for (int i = 0; i < kSize; ++i) {
            const Material& m = mMaterials[i];
            scalar[0][i] = m.ka;
            scalar[1][i] = m.kd;
            scalar[2][i] = m.ks;
            scalar[3][i] = m.shininess;
            for (int k = 0; k < 3; ++k) {
                colour[0][k][i] = m.emission[k];
                colour[1][k][i] = m.ambient[k];
                colour[2][k][i] = m.diffuse[k];
                colour[3][k][i] = m.specular[k];
            }
        }
        MaterialLanes<Float4> m;
        m.alpha = Float4(0.0f);
        m.ka = Float4::load(scalar[0]);
        m.kd = Float4::load(scalar[1]);
        m.ks = Float4::load(scalar[2]);
        m.shininess = Float4::load(scalar[3]);
        Vec3L<Float4> g, position, eye;
        for (int k = 0; k < 3; ++k) {
            m.emission[k] = Float4::load(colour[0][k]);
            m.ambient[k] = Float4::load(colour[1][k]);
            m.diffuse[k] = Float4::load(colour[2][k]);
            m.specular[k] = Float4::load(colour[3][k]);
            g[k] = Float4::load(mGradient[k]);
            position[k] = Float4::load(mPosition[k]);
            eye[k] = Float4(toEye[k]);
        }
        const Vec3L<Float4> c = shadeSample<Float4>(m, g, true, ramp, lights, eye, position);
        for (int k = 0; k < 3; ++k) c[k].store(mColour[k]);
#else
        for (int i = 0; i < mCount; ++i) {
            const openvdb::Vec3s c = shadeSample<float>(mMaterials[i], openvdb::Vec3s(mGradient[0][i], mGradient[1][i], mGradient[2][i]),
                                                        true, ramp, lights, toEye,
                                                        openvdb::Vec3s(mPosition[0][i], mPosition[1][i], mPosition[2][i]));
            for (int k = 0; k < 3; ++k) mColour[k][i] = c[k];
        }
#endif
    }

    openvdb::Vec3s colour(int i) const { return openvdb::Vec3s(mColour[0][i], mColour[1][i], mColour[2][i]); }

private:
    int mCount = 0;
    Material mMaterials[kSize];  ///< copies: a loop's material may be a temporary
    alignas(16) float mGradient[3][kSize] = {}, mPosition[3][kSize] = {}, mColour[3][kSize] = {};
};

/// @brief Opacity @a alpha of a reference step corrected for a step @a stepOverReference times
/// as long: 1 - (1 - alpha)^(step / reference), so images converge as the step shrinks.
inline float correctOpacity(float alpha, float stepOverReference)
{
    if (alpha <= 0.0f) return 0.0f;
    if (alpha >= 1.0f) return 1.0f;
    return 1.0f - std::pow(1.0f - alpha, stepOverReference);
}

/// @brief correctOpacity() for one frame's step, from a table (linear between entries:
/// within 1e-6 for alpha <= 0.9), so that samples whose materials are mixed per sample do
/// not pay a pow each.
class StepOpacity
{
public:
    static constexpr int kSteps = 1024;
    StepOpacity() = default;
    explicit StepOpacity(float stepOverReference) : mStepOverReference(stepOverReference), mTable(kSteps + 1)
    {
        for (int i = 0; i <= kSteps; ++i) mTable[size_t(i)] = correctOpacity(float(i) / float(kSteps), stepOverReference);
    }
    float stepOverReference() const { return mStepOverReference; }

    SPARSE_INLINE float operator()(float a) const
    {
        if (a <= 0.0f) return 0.0f;
        if (a >= 1.0f) return 1.0f;
        const float x = a * float(kSteps);
        const int i = int(x);
        const float t = x - float(i);
        return mTable[size_t(i)] + t * (mTable[size_t(i) + 1] - mTable[size_t(i)]);
    }

    /// The exact correction of every entry of a 1D transfer function's table (one pow per
    /// entry per frame instead of one per sample), indexed like the table.
    template<typename TableT>
    std::vector<float> exactTable(const TableT& tf, int size) const
    {
        std::vector<float> out(static_cast<size_t>(size));
        for (int i = 0; i < size; ++i) out[size_t(i)] = correctOpacity(tf.tableEntry(i).alpha, mStepOverReference);
        return out;
    }

private:
    float mStepOverReference = 1.0f;
    std::vector<float> mTable;
};

/// @brief Step opacities for samples spaced @a stretch times the frame's step along their
/// rays (a perspective ray through view-aligned planes, an oblique ray through slices),
/// binned in stretch (bins of kBin: within 1e-3 relative of the exact correction): a frame
/// step opacity a becomes 1 - (1 - a)^stretch.
class StretchOpacity
{
public:
    static constexpr double kBin = 0.002;

    /// Bins for stretches from @a lo to @a hi; none (at() gives null) where both are 1.
    void reset(double lo, double hi)
    {
        mTables.clear();
        mLo = lo;
        if (std::abs(lo - 1.0) < 1e-9 && std::abs(hi - 1.0) < 1e-9) return;
        const int bins = int(std::ceil((hi - lo) / kBin)) + 1;
        for (int b = 0; b < bins; ++b) mTables.emplace_back(float(lo + b * kBin));
    }
    /// The correction for @a stretch, or null where every sample has the frame's step.
    SPARSE_INLINE const StepOpacity* at(float stretch) const
    {
        if (mTables.empty()) return nullptr;
        const double at = (double(stretch) - mLo) / kBin + 0.5;  // the nearest bin
        const long bin = at > 0.0 ? long(at) : 0;
        return &mTables[size_t(std::min<long>(bin, long(mTables.size()) - 1))];
    }

private:
    double mLo = 1.0;
    std::vector<StepOpacity> mTables;
};

} // namespace sparse::pipeline
