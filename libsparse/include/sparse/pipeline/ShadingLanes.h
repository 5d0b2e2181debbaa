/// @file pipeline/ShadingLanes.h
/// @brief The shading formulas of equation (3) as templates over the lane type
/// (pipeline/Lanes.h): the surface ramp, the specular power, the Phong geometry of a light and
/// the shaded colour. No OpenVDB here: the SIMD kernels (raycast/lanes), compiled for an
/// instruction set of their own, instantiate them on wide lanes, while Shading.h gives them
/// openvdb::Vec3s for one lane and ShadingLights for the lights.
///
/// A lights type has @c ambient[3] and a range @c lights of entries with @c point,
/// @c vector[3] (towards a directional light, or a point light's position) and
/// @c radiance[3]. Thread safety: pure functions.
#pragma once

#include <sparse/pipeline/Lanes.h>

namespace sparse::pipeline {

/// Three lanes of F: a vector per sample (openvdb::Vec3s for one lane, Shading.h).
template<typename F>
struct Vec3Lanes
{
    F v[3];
    F& operator[](int i) { return v[i]; }
    const F& operator[](int i) const { return v[i]; }
};
template<typename F> struct Vec3Of { using type = Vec3Lanes<F>; };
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
template<typename F, typename LightT>
SPARSE_INLINE auto lightGeometry(const LightT& l, const Vec3L<F>& n, const Vec3L<F>& toEye,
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
template<typename F, typename MaterialT, typename LightsT, typename MaskT>
SPARSE_INLINE Vec3L<F> shadeLanes(const MaterialT& m, const Vec3L<F>& normal, const Vec3L<F>& toEye,
                                  const Vec3L<F>& position, const LightsT& lighting, F weight, MaskT lanes)
{
    Vec3L<F> surface;
    for (int k = 0; k < 3; ++k) surface[k] = F(m.ka) * F(m.ambient[k]) * F(lighting.ambient[k]);
    // Volumes have no inside or outside: light the side facing the viewer.
    const auto back = dot3(normal, toEye) < F(0.0f);
    Vec3L<F> n;
    for (int k = 0; k < 3; ++k) n[k] = select(back, -normal[k], normal[k]);
    F ndl, rdv;
    for (const auto& l : lighting.lights) {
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
template<typename F, typename MaterialT, typename LightsT>
SPARSE_INLINE Vec3L<F> shadeSample(const MaterialT& m, const Vec3L<F>& g, bool shade, const SurfaceRamp& ramp,
                                   const LightsT& lights, const Vec3L<F>& toEye, const Vec3L<F>& position)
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

} // namespace sparse::pipeline
