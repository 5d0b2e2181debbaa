/// @file Lighting.h
/// @brief Lights and the shading models of the per-sample pipeline (paper, equation 3).
#pragma once

#include <sparse/Material.h>

#include <openvdb/math/Math.h>
#include <openvdb/Types.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace sparse {

/// A directional light (direction it shines along, world space) or a point light (position).
struct Light
{
    enum class Type { Directional, Point };
    Type type = Type::Directional;
    openvdb::Vec3d direction{0.0, 1.0, 0.0}; ///< unit vector the light travels along
    openvdb::Vec3d position{0.0, 0.0, 0.0};
    openvdb::Vec3s colour{1.0f};
    float intensity = 1.0f;
};

/// Ambient light plus any number of lights.
struct Lighting
{
    openvdb::Vec3s ambient{1.0f};
    std::vector<Light> lights;
};

/// How a sample's colour is computed from its material.
enum class ShadingModel {
    Volume,          ///< C = E
    SurfaceAndVolume ///< C = E + ambient + sum of Phong diffuse and specular, weighted by the
                     ///< gradient magnitude (paper, equation 3)
};

/// @brief Smooth weight in [0, 1] of the surface term: 0 below @a lo, 1 above @a hi, a
/// smoothstep between, so shading does not pop where the gradient crosses a threshold.
inline float surfaceWeight(float gradientMagnitude, float lo, float hi)
{
    if (gradientMagnitude <= lo) return 0.0f;
    if (gradientMagnitude >= hi) return 1.0f;
    const float t = (gradientMagnitude - lo) / (hi - lo);
    return t * t * (3.0f - 2.0f * t);
}

/// x^n for x in [0, 1]. For whole n up to 128 (the usual case) by repeated squaring, exact
/// and several times faster than std::pow. Fractional n from 8 to 128 (fused or interpolated
/// materials mix shininesses) as x^k ((1 - f) + f x) with k = floor(n), f = n - k: within
/// 2 f (1 - f) e^-2 / k^2 of x^n (4e-4 at n = 12.5, 1e-3 at 8.5), and a pow saved. Else std::pow.
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
inline float specularPower(float x, float n)
{
    const int k = int(n);
    if (k < 8 && float(k) != n) return std::pow(x, n);
    if (k > 128) return std::pow(x, n);
    float result = 1.0f, base = x;
    for (int e = k; e > 0; e >>= 1) {
        if (e & 1) result *= base;
        base *= base;
    }
    const float f = n - float(k);
    return f > 0.0f ? result * ((1.0f - f) + f * x) : result;
}

/// @brief Lights made ready for a per-sample loop: single precision, directional lights as
/// the unit vector towards the light, intensity folded into the colour.
struct ShadingLights
{
    struct Entry
    {
        bool point = false;
        openvdb::Vec3s vector{0.0f};    ///< towards a directional light, or a point light's position
        openvdb::Vec3s radiance{1.0f};  ///< colour x intensity
    };
    openvdb::Vec3s ambient{1.0f};
    std::vector<Entry> lights;
    bool anyPoint = false;  ///< whether shading needs the sample position

    ShadingLights() = default;
    explicit ShadingLights(const Lighting& lighting) : ambient(lighting.ambient)
    {
        for (const Light& l : lighting.lights) {
            Entry e;
            e.point = l.type == Light::Type::Point;
            e.vector = e.point ? openvdb::Vec3s(l.position) : -openvdb::Vec3s(l.direction);
            e.radiance = l.intensity * l.colour;
            anyPoint = anyPoint || e.point;
            lights.push_back(e);
        }
    }
};

/// @brief The Phong geometry of light @a l at @a position with unit normal @a n (facing
/// @a toEye): @a ndl = N.L and @a rdv = max(0, R.V), R the reflection of L about N; false
/// where the light does not reach that side.
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
inline bool lightGeometry(const ShadingLights::Entry& l, const openvdb::Vec3s& n, const openvdb::Vec3s& toEye,
                          const openvdb::Vec3s& position, float& ndl, float& rdv)
{
    openvdb::Vec3s toLight = l.vector;
    if (l.point) {
        toLight -= position;
        const float len = toLight.length();
        if (len <= 0.0f) return false;
        toLight /= len;
    }
    ndl = n.dot(toLight);
    if (ndl <= 0.0f) return false;
    const openvdb::Vec3s reflected = 2.0f * ndl * n - toLight;
    rdv = std::max(0.0f, reflected.dot(toEye));
    return true;
}

/// @brief Shade one sample with equation (3): emission, plus (weighted by @a weight) the
/// ambient term and, per light, two-sided Lambert diffuse and Phong specular.
/// @param normal unit normal (world space); @param toEye unit vector from the sample to the
/// eye; @param position world position (read only for point lights).
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
inline openvdb::Vec3s shadeSurface(const Material& m, const openvdb::Vec3s& normal,
                                   const openvdb::Vec3s& toEye, const openvdb::Vec3s& position,
                                   const ShadingLights& lighting, float weight)
{
    openvdb::Vec3s c = m.emission;
    if (weight <= 0.0f) return c;
    openvdb::Vec3s surface = m.ka * m.ambient * lighting.ambient;
    // Volumes have no inside or outside: light the side facing the viewer.
    const openvdb::Vec3s n = normal.dot(toEye) < 0.0f ? -normal : normal;
    float ndl, rdv;
    for (const ShadingLights::Entry& l : lighting.lights) {
        if (!lightGeometry(l, n, toEye, position, ndl, rdv)) continue;
        surface += l.radiance * (m.kd * ndl * m.diffuse + m.ks * specularPower(rdv, m.shininess) * m.specular);
    }
    return c + weight * surface;
}

/// @brief Opacity of a step of length @a step given the opacity @a alpha of a reference step
/// @a reference: 1 - (1 - alpha)^(step / reference), so images converge as the step shrinks.
inline float correctOpacity(float alpha, float stepOverReference)
{
    if (alpha <= 0.0f) return 0.0f;
    if (alpha >= 1.0f) return 1.0f;
    return 1.0f - std::pow(1.0f - alpha, stepOverReference);
}

} // namespace sparse
