/// @file pipeline/Surface.h
/// @brief Surfaces in the per-sample pipeline (a level-set input, ResolvedInput::surface):
/// where a ray crosses one between two of its samples, and what that crossing composites at
/// its own depth. A renderer finds the brackets (two ray points whose signed distances
/// differ in sign) and composites the crossing between the samples on either side of it.
///
/// A crossing is a sample at which only the surface has matter (the volumes' matter is
/// their own samples'). Every mode then gives the same thing, the one-input case of its
/// formula: pf, pgf and mf the surface's material, sf and cf its shaded colour, with the
/// normal of the distance's gradient, and the opacity that every mode mixes, beta times the
/// surface's alpha. A crossing has no length: its opacity is not corrected for the step.
#pragma once

#include <sparse/pipeline/Inputs.h>
#include <sparse/pipeline/Sample.h>
#include <sparse/pipeline/Shading.h>

#include <algorithm>
#include <cmath>

namespace sparse::pipeline {

/// Whether a signed distance goes from one side to the other between @a a and @a b (zero
/// counts as inside, so that a crossing is found once).
SPARSE_INLINE bool crosses(float a, float b) { return (a <= 0.0f) != (b <= 0.0f); }

/// @brief The ray parameter in [@a ta, @a tb] where the continuous function @a distance of
/// the parameter is zero, given its values @a da at ta and @a db at tb, which crosses() says
/// bracket a root. The Illinois variant of regula falsi, to within @a tolerance of the
/// parameter: it keeps the bracket, and converges superlinearly on the smooth (trilinear)
/// distance along a ray.
template<typename DistanceFn>
double findCrossing(const DistanceFn& distance, double ta, float da, double tb, float db, double tolerance)
{
    constexpr int kMaxIterations = 24;
    int kept = 0;  // which end stayed last time: -1 ta, +1 tb
    for (int i = 0; i < kMaxIterations && tb - ta > tolerance; ++i) {
        const double t = std::clamp((ta * double(db) - tb * double(da)) / (double(db) - double(da)), ta, tb);
        const float d = distance(t);
        if (d == 0.0f) return t;
        if (crosses(da, d)) {
            tb = t;
            db = d;
            if (kept == -1) da *= 0.5f;
            kept = -1;
        } else {
            ta = t;
            da = d;
            if (kept == 1) db *= 0.5f;
            kept = 1;
        }
    }
    return (ta * double(db) - tb * double(da)) / (double(db) - double(da));
}

/// @brief The colour @a c and opacity @a a of a crossing of surface input @a in, weighted
/// @a beta there, where the distance's gradient is @a gradient (any length; its direction
/// is the normal): Phong shading of the surface material with the frame's lights, whatever
/// the scene's shading model (a surface has a normal everywhere). @a toEye: unit vector to
/// the eye; @a position: the crossing's world position (point lights).
SPARSE_INLINE void shadeCrossing(const ResolvedInput& in, const openvdb::Vec3s& gradient, float beta, const StageFrame& frame,
                                 const openvdb::Vec3s& toEye, const openvdb::Vec3s& position, openvdb::Vec3s& c, float& a)
{
    static const SurfaceRamp kWholeSurface(0.0f, 0.0f);  // the surface term in full at any gradient
    c = shadeSample<float>(in.surfaceMaterial, gradient, true, kWholeSurface, frame.lights, toEye, position);
    a = beta * in.surfaceMaterial.alpha;
}

} // namespace sparse::pipeline
