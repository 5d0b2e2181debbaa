/// @file pipeline/Composite.h
/// @brief Composition (stage v): front-to-back along a ray or through sheets (equation 2,
/// with early termination and the depth of first significant opacity), back-to-front
/// through slices, and image-level blending of whole renders.
#pragma once

#include <sparse/Image.h>
#include <sparse/pipeline/Shading.h>

#include <openvdb/Types.h>

#include <limits>
#include <vector>

namespace sparse::pipeline {

/// @brief Front-to-back composition, equation (2): C += (1 - A) a c, A += (1 - A) a. Records
/// the depth at which the opacity first reaches @a depthThreshold.
struct FrontToBack
{
    openvdb::Vec3s rgb{0.0f};
    float alpha = 0.0f;
    float depth = std::numeric_limits<float>::infinity();

    /// Add a sample of colour @a c and step opacity @a a at depth @a t; true once the
    /// opacity reaches @a earlyTermination (the ray may stop).
    SPARSE_INLINE bool add(const openvdb::Vec3s& c, float a, float t, float earlyTermination, float depthThreshold)
    {
        const float w = (1.0f - alpha) * a;
        rgb += w * c;
        const float before = alpha;
        alpha += w;
        if (before < depthThreshold && alpha >= depthThreshold) depth = t;
        return alpha >= earlyTermination;
    }
    /// Premultiplied RGBA.
    openvdb::Vec4s rgba() const { return openvdb::Vec4s(rgb[0], rgb[1], rgb[2], alpha); }
};

/// @brief Back-to-front composition (the "over" operator applied from the far end): C =
/// a c + (1 - a) C, A = a + (1 - a) A. The same samples give front-to-back's colour.
struct BackToFront
{
    openvdb::Vec3s rgb{0.0f};
    float alpha = 0.0f;

    SPARSE_INLINE void add(const openvdb::Vec3s& c, float a)
    {
        rgb = a * c + (1.0f - a) * rgb;
        alpha = a + (1.0f - a) * alpha;
    }
    openvdb::Vec4s rgba() const { return openvdb::Vec4s(rgb[0], rgb[1], rgb[2], alpha); }
};

/// @brief Image-level intermixing: @a out += @a weight times @a image (premultiplied RGBA),
/// the depth the nearer of the two. Same size required.
/// @throw ValueError for images of different sizes.
void blendImage(Image& out, const Image& image, float weight);

} // namespace sparse::pipeline
