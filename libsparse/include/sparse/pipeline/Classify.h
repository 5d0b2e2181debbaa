/// @file pipeline/Classify.h
/// @brief Classification and weighting of one fused sample (stages iii and the weights):
/// from what a renderer's reconstruction gave each input (values, gradients, ids, colours,
/// whether it has data there) to the record fuseSample() reads. Written once for every
/// renderer that classifies after reconstruction (post-classification).
#pragma once

#include <sparse/Fusion.h>
#include <sparse/JointFunction.h>
#include <sparse/pipeline/Inputs.h>
#include <sparse/pipeline/Sample.h>
#include <sparse/pipeline/Shading.h>

#include <limits>

namespace sparse::pipeline {

/// @brief What reconstruction gave each input at one sample besides SampleInputs' u and g:
/// the value in the modality's units (scalars; colours: the channel), the gradient magnitude
/// on the common scale (where needGradientMagnitude), the label id, the colour (colour
/// grids), and whether the input has no data there (outside its field of view, cut away).
struct InputReadings
{
    float values[kMaxInputs];
    float gm[kMaxInputs];
    int ids[kMaxInputs];
    openvdb::Vec3s rgb[kMaxInputs];
    bool absent[kMaxInputs];
    /// Pre-integration (read only where ResolvedInput::preintegrate): whether the sample
    /// ends a segment whose front sample was read, and that sample's value and id.
    bool segment[kMaxInputs];
    float frontValues[kMaxInputs];
    int frontIds[kMaxInputs];
    Material store[kMaxInputs];  ///< 2D transfer functions, colours and label segments classify into these
    Material joint;              ///< a joint transfer function classifies into this

    /// Input @a i read as its background (@a absent: as having no data).
    void setEmpty(const ResolvedInput& in, size_t i, bool absentHere)
    {
        values[i] = in.background;
        gm[i] = 0.0f;
        ids[i] = in.labelBackground;
        rgb[i] = openvdb::Vec3s(0.0f);
        absent[i] = absentHere;
        segment[i] = false;
    }
};

/// @brief Classify input @a i (its own transfer function; where it has no data, the empty
/// material): SampleInputs' material and opacity (cf: the step opacity of its pipeline).
template<FusionMode M>
SPARSE_INLINE void classifyInput(const ResolvedInput& in, const StageFrame& stage, size_t i, InputReadings& r,
                                 SampleInputs& s)
{
    if (r.absent[i] || in.surface) {  // a surface has no matter between its crossings
        s.mats[i] = &noDataMaterial();
        s.alphas[i] = 0.0f;
        return;
    }
    s.mats[i] = nullptr;
    if (in.preintegrate && r.segment[i]) {
        // The segment from the front sample: its material (alpha per reference length).
        if (const PreIntegratedFunction* p = in.preintegrated) {
            s.mats[i] = &p->material(p->bin(r.frontValues[i]), p->bin(r.values[i]));
            if (in.colour) {
                r.store[i] = colourMaterial(*s.mats[i], r.rgb[i]);
                s.mats[i] = &r.store[i];
            }
        } else if (in.label && r.frontIds[i] != r.ids[i]) {
            r.store[i] = labelSegment(in.cls.labels.classify(r.frontIds[i]), in.cls.labels.classify(r.ids[i]));
            s.mats[i] = &r.store[i];
        }
    }
    if (!s.mats[i]) s.mats[i] = in.classify(r.values[i], r.gm[i], r.ids[i], r.rgb[i], r.store[i]);
    s.alphas[i] = M == FusionMode::Colour ? stage.stepOpacity(s.mats[i]->alpha) : s.mats[i]->alpha;
}

/// @brief Classify one sample by the joint transfer function @a joint into r.joint (s.joint
/// points there): its point is each axis input's u (labels: the id; an input without data
/// there: NaN, which only regions that leave its axis unbounded cover) or gradient magnitude.
SPARSE_INLINE void classifyJoint(const JointFunction& joint, const ResolvedInput* const* inputs, InputReadings& r,
                                 SampleInputs& s)
{
    float x[kMaxJointAxes];
    for (size_t a = 0; a < joint.axes.size(); ++a) {
        const JointAxis& axis = joint.axes[a];
        const size_t i = size_t(axis.input);
        x[a] = r.absent[i] ? std::numeric_limits<float>::quiet_NaN()
             : axis.quantity == JointAxis::Quantity::Gradient ? r.gm[i]
             : inputs[i]->label ? float(r.ids[i]) : s.u[i];
    }
    r.joint = joint.classify(x);
    s.joint = &r.joint;
}

/// @brief The weights of one sample and, for the modes that fuse after classification, each
/// input's classification and (sf, cf) its shading with its own normal, equations (7) to (9),
/// at world position @a pw seen along @a toEye. Only the inputs with a weight are
/// classified and shaded unless @a every (a record or per-input outputs want them all) or
/// the weights are derived from the materials. @a inputs: @a n resolved inputs; u and g of
/// @a s and @a r filled by the renderer. @a Classify false: the materials and opacities of
/// @a s are given (pre-classified models), only weights and shading remain. @a Shade false:
/// sf and cf leave the inputs unshaded (what fuseOpacity() reads).
template<FusionMode M, bool Classify = true, bool Shade = true>
SPARSE_INLINE void classifyAndWeigh(const ResolvedInput* const* inputs, size_t n, const WeightFunction& weights,
                                    const StageFrame& stage, bool every, const openvdb::Vec3s& toEye,
                                    const openvdb::Vec3s& pw, InputReadings& r, SampleInputs& s)
{
    if constexpr (M == FusionMode::Property) {
        weights.evaluate(s.u, r.gm, r.ids, s.alphas, s.beta, n);
        // A surface's distance steers the weights; it is no property to fuse (it has no
        // matter between its crossings): it adds 0, as an input without data does.
        for (size_t i = 0; i < n; ++i) {
            if (!inputs[i]->surface) continue;
            s.u[i] = 0.0f;
            s.g[i] = openvdb::Vec3s(0.0f);
        }
        return;
    } else {
        if constexpr (M == FusionMode::PropertyGradient) {
            if (stage.joint) {
                // Equation (5) as one classification of the joint point; the weights fuse
                // the gradient. Each input's own classification only where it is asked for.
                classifyJoint(*stage.joint, inputs, r, s);
                weights.evaluate(s.u, r.gm, r.ids, s.alphas, s.beta, n);
                if (every) for (size_t i = 0; i < n; ++i) classifyInput<M>(*inputs[i], stage, i, r, s);
                return;
            }
        }
        if constexpr (!Classify) {
            weights.evaluate(s.u, r.gm, r.ids, s.alphas, s.beta, n);
        } else if (every || weights.kind == WeightFunction::Kind::Opacity) {
            for (size_t i = 0; i < n; ++i) classifyInput<M>(*inputs[i], stage, i, r, s);
            weights.evaluate(s.u, r.gm, r.ids, s.alphas, s.beta, n);
        } else {
            weights.evaluate(s.u, r.gm, r.ids, s.alphas, s.beta, n);
            for (size_t i = 0; i < n; ++i) if (s.beta[i] > 0.0f) classifyInput<M>(*inputs[i], stage, i, r, s);
        }
        if constexpr (Shade && (M == FusionMode::Shading || M == FusionMode::Colour)) {
            for (size_t i = 0; i < n; ++i) {
                const bool used = (every || s.beta[i] > 0.0f) && (M == FusionMode::Shading || s.alphas[i] > 0.0f);
                s.shaded[i] = used ? shadeSample<float>(*s.mats[i], s.g[i], stage.shade, stage.ramp, stage.lights, toEye, pw)
                                   : openvdb::Vec3s(0.0f);
            }
        }
    }
}

} // namespace sparse::pipeline
