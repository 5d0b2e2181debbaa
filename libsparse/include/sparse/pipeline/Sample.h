/// @file pipeline/Sample.h
/// @brief The record of one sample as the fusion stage reads it, for up to kMaxInputs
/// inputs, and the per-frame constants of the stages after classification.
#pragma once

#include <sparse/Classifier.h>
#include <sparse/Fusion.h>
#include <sparse/JointFunction.h>
#include <sparse/Material.h>
#include <sparse/pipeline/Shading.h>

#include <openvdb/Types.h>

#include <memory>
#include <vector>

namespace sparse {
struct FusionSpec;
}

namespace sparse::pipeline {

/// @brief What the fusion stage reads of each input at one sample. A renderer fills the
/// parts its mode reads (see fuseSample()): u and g for pf; mats, g and alphas for pgf and
/// mf; shaded and alphas for sf and cf; beta always.
struct SampleInputs
{
    float u[kMaxInputs];                ///< windowed values (pf, and the weights)
    const Material* mats[kMaxInputs];   ///< materials (pgf, mf)
    openvdb::Vec3s g[kMaxInputs];       ///< gradients on the common scale (pf, pgf, mf)
    openvdb::Vec3s shaded[kMaxInputs];  ///< each input's shaded colour (sf, cf)
    float alphas[kMaxInputs];           ///< material opacities (cf: step opacities)
    float beta[kMaxInputs];             ///< the weights
    /// pgf with a joint transfer function: the sample's one material (the weights then only
    /// fuse the gradient); null otherwise.
    const Material* joint = nullptr;
};

/// @brief The per-frame constants of shading, step opacity and property fusion: what every
/// renderer sets once per frame and the sample stages read.
struct StageFrame
{
    bool shade = true;              ///< surface-and-volume shading (else volume shading)
    SurfaceRamp ramp;               ///< where the surface term fades in (gradient magnitudes per mm)
    ShadingLights lights;           ///< world space
    StepOpacity stepOpacity;        ///< for the frame's step
    Classifier fused;               ///< pf: the fused property's transfer function on [0, 1]
    std::vector<float> fusedStepAlpha;  ///< pf, 1D: its table's opacities corrected for the step
    /// pgf: the fusion's joint transfer function (a copy of FusionSpec::joint), or null.
    std::shared_ptr<const JointFunction> joint;

    /// Take @a spec's joint function (pgf), if it has one.
    void setJoint(const FusionSpec& spec);

    /// The world position of the sample at distance @a t along the ray from @a eye in
    /// direction @a dir, where shading reads it (point lights), else zero.
    openvdb::Vec3s position(const openvdb::Vec3d& eye, double t, const openvdb::Vec3d& dir) const
    {
        return lights.anyPoint ? openvdb::Vec3s(eye + t * dir) : openvdb::Vec3s(0.0f);
    }
};

} // namespace sparse::pipeline
