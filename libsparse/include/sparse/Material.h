/// @file Material.h
/// @brief Optical properties of a sample: what classification produces and shading uses.
#pragma once

#include <openvdb/Types.h>

namespace sparse {

/// @brief The material of a sample (paper, section 3.1): opacity per unit length of one
/// reference step, emission E, Phong coefficients k_a, k_d, k_s, shininess n and the
/// ambient, diffuse and specular colours O_a, O_d, O_s. Colours are linear RGB in [0, 1].
struct Material
{
    float alpha = 0.0f;
    openvdb::Vec3s emission{0.0f};
    float ka = 0.1f, kd = 0.7f, ks = 0.2f, shininess = 20.0f;
    openvdb::Vec3s ambient{1.0f}, diffuse{1.0f}, specular{1.0f};

    /// Component-wise linear interpolation (used by piecewise-linear transfer functions and
    /// by material fusion).
    static Material lerp(const Material& a, const Material& b, float t)
    {
        Material m;
        const float s = 1.0f - t;
        m.alpha = s * a.alpha + t * b.alpha;
        m.emission = s * a.emission + t * b.emission;
        m.ka = s * a.ka + t * b.ka;
        m.kd = s * a.kd + t * b.kd;
        m.ks = s * a.ks + t * b.ks;
        m.shininess = s * a.shininess + t * b.shininess;
        m.ambient = s * a.ambient + t * b.ambient;
        m.diffuse = s * a.diffuse + t * b.diffuse;
        m.specular = s * a.specular + t * b.specular;
        return m;
    }
};

} // namespace sparse
