/// @file Lighting.h
/// @brief Lights and the shading models of the per-sample pipeline (paper, equation 3; the
/// shading itself is in pipeline/Shading.h).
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

} // namespace sparse
