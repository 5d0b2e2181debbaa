/// @file pipeline/Fuse.h
/// @brief The fusion stage (DESIGN.md section 4): fuseSample<Mode>() turns one sample's
/// record into a colour and a step opacity, with the mode chosen at compile time.
#pragma once

#include <sparse/pipeline/Inputs.h>
#include <sparse/pipeline/Sample.h>

namespace sparse::pipeline {

/// Material sum: out += w m over every component (weights sum to one).
SPARSE_INLINE void addMaterial(Material& out, const Material& m, float w)
{
    out.alpha += w * m.alpha;
    out.emission += w * m.emission;
    out.ka += w * m.ka;
    out.kd += w * m.kd;
    out.ks += w * m.ks;
    out.shininess += w * m.shininess;
    out.ambient += w * m.ambient;
    out.diffuse += w * m.diffuse;
    out.specular += w * m.specular;
}

/// Property fusion's fused value, equation (4): p = sum of beta_i u_i over @a n inputs.
SPARSE_INLINE float fuseProperty(const float* beta, const float* u, size_t n)
{
    float p = 0.0f;
    for (size_t i = 0; i < n; ++i) p += beta[i] * u[i];
    return p;
}

/// Property fusion's gradient: sum of beta_i grad u_i (the fused field's gradient where the
/// weights are locally constant).
SPARSE_INLINE openvdb::Vec3s fuseGradient(const float* beta, const openvdb::Vec3s* g, size_t n)
{
    openvdb::Vec3s out(0.0f);
    for (size_t i = 0; i < n; ++i) out += beta[i] * g[i];
    return out;
}

/// @brief sf's mix of one input into (colour, opacity): @a sum + beta (shaded colour, material
/// opacity). V4 is four channels (r, g, b, opacity) of one sample: openvdb::Vec4s, or
/// Float4 in the SSE re-fusion (raycast/ReplaySimd.cc), with the same operations.
template<typename V4>
SPARSE_INLINE V4 mixShading(const V4& sum, float beta, const V4& shadedAlpha)
{
    return sum + V4(beta) * shadedAlpha;
}

/// @brief cf's mix of one input into (premultiplied colour, opacity): @a sum + beta alpha
/// (shaded colour, 1), @a alpha its step opacity (V4 as for mixShading()).
template<typename V4>
SPARSE_INLINE V4 mixColour(const V4& sum, float beta, float alpha, const V4& shadedOne)
{
    return sum + V4(beta * alpha) * shadedOne;
}

/// Whether mode @a M fuses into one material that is then shaded (pf, pgf, mf): its
/// samples can be fused now and shaded later (fuseMaterial(), ShadeBatch).
constexpr bool fusesMaterial(FusionMode M)
{
    return M == FusionMode::Property || M == FusionMode::PropertyGradient || M == FusionMode::Material;
}

/// @brief The first half of fuseSample() in pf, pgf and mf: the fused material @a m (pf: the
/// fused transfer function's), the gradient @a g it is shaded with and the step opacity
/// @a a; false where the sample is transparent. shadeSample(m, g, ...) gives its colour.
template<FusionMode M>
SPARSE_INLINE bool fuseMaterial(const SampleInputs& s, size_t n, const StageFrame& frame, Material& m, openvdb::Vec3s& g,
                                float& a)
{
    static_assert(fusesMaterial(M));
    if constexpr (M == FusionMode::Property) {
        const float pv = fuseProperty(s.beta, s.u, n);
        g = fuseGradient(s.beta, s.g, n);
        if (frame.fused.kind == Classifier::Kind::Function2D) {
            m = frame.fused.tf2.classify(pv, g.length());
            a = frame.stepOpacity(m.alpha);
        } else {
            const int index = frame.fused.tf1.tableIndex(pv);
            a = frame.fusedStepAlpha[size_t(index)];
            if (a <= 0.0f) return false;
            m = frame.fused.tf1.tableEntry(index);
        }
    } else {
        if (M == FusionMode::PropertyGradient && s.joint) {
            m = *s.joint;
            g = fuseGradient(s.beta, s.g, n);
        } else {
            m = zeroMaterial();
            g = openvdb::Vec3s(0.0f);
            for (size_t i = 0; i < n; ++i) {
                // The empty material adds nothing (an input without data there has no
                // gradient either).
                if (s.beta[i] <= 0.0f || s.mats[i] == &noDataMaterial()) continue;
                addMaterial(m, *s.mats[i], s.beta[i]);
                g += s.beta[i] * s.g[i];
            }
        }
        a = frame.stepOpacity(m.alpha);
    }
    return a > 0.0f;
}

/// @brief Fuse one sample in mode @a M into colour @a c and step opacity @a a; false where the
/// fused sample is transparent. PF fuses the values and gradients, classifies the fused
/// value with the fused transfer function and shades it; PGF and MF mix the materials and
/// shade the mix with the mixed gradient; SF mixes the shaded colours and the opacities;
/// CF the opacity-weighted colours and the step opacities. @a toEye: unit vector to the
/// eye; @a position: the world position (read for point lights).
template<FusionMode M>
SPARSE_INLINE bool fuseSample(const SampleInputs& s, size_t n, const StageFrame& frame, const openvdb::Vec3s& toEye,
                              const openvdb::Vec3s& position, openvdb::Vec3s& c, float& a)
{
    if constexpr (fusesMaterial(M)) {
        Material m;
        openvdb::Vec3s g;
        if (!fuseMaterial<M>(s, n, frame, m, g, a)) return false;
        c = shadeSample<float>(m, g, frame.shade, frame.ramp, frame.lights, toEye, position);
    } else if constexpr (M == FusionMode::Shading) {
        openvdb::Vec4s sum(0.0f);
        for (size_t i = 0; i < n; ++i) {
            if (s.beta[i] <= 0.0f) continue;
            const openvdb::Vec3s& x = s.shaded[i];
            sum = mixShading(sum, s.beta[i], openvdb::Vec4s(x[0], x[1], x[2], s.alphas[i]));
        }
        c = openvdb::Vec3s(sum[0], sum[1], sum[2]);
        a = frame.stepOpacity(sum[3]);
        if (a <= 0.0f) return false;
    } else {  // Colour: opacity-weighted RGBA of each input's whole pipeline
        static_assert(M == FusionMode::Colour);
        openvdb::Vec4s sum(0.0f);
        for (size_t i = 0; i < n; ++i) {
            if (s.beta[i] <= 0.0f || s.alphas[i] <= 0.0f) continue;
            const openvdb::Vec3s& x = s.shaded[i];
            sum = mixColour(sum, s.beta[i], s.alphas[i], openvdb::Vec4s(x[0], x[1], x[2], 1.0f));
        }
        a = sum[3];
        if (a <= 0.0f) return false;
        c = openvdb::Vec3s(sum[0], sum[1], sum[2]) / a;
    }
    return true;
}

/// @brief The step opacity fuseSample() gives sample @a s in mode @a M, without its colour
/// (what a light passing through the sample loses: shadows). sf and cf need no shading.
template<FusionMode M>
SPARSE_INLINE float fuseOpacity(const SampleInputs& s, size_t n, const StageFrame& frame)
{
    if constexpr (M == FusionMode::Property) {
        const float pv = fuseProperty(s.beta, s.u, n);
        if (frame.fused.kind == Classifier::Kind::Function2D) {
            return frame.stepOpacity(frame.fused.tf2.classify(pv, fuseGradient(s.beta, s.g, n).length()).alpha);
        }
        return frame.fusedStepAlpha[size_t(frame.fused.tf1.tableIndex(pv))];
    } else {
        if (M == FusionMode::PropertyGradient && s.joint) return frame.stepOpacity(s.joint->alpha);
        float a = 0.0f;
        for (size_t i = 0; i < n; ++i) {
            if (s.beta[i] <= 0.0f) continue;
            a += s.beta[i] * (M == FusionMode::PropertyGradient || M == FusionMode::Material ? s.mats[i]->alpha : s.alphas[i]);
        }
        return M == FusionMode::Colour ? a : frame.stepOpacity(a);
    }
}

/// @brief fuseSample() for a sample whose spacing along its ray is not the frame's step (a
/// perspective ray through planes or sheets): @a stretch (null: the frame's step) corrects
/// the step opacity, in cf each input's before they are mixed (the per-input outputs read
/// them), else the fused one.
template<FusionMode M>
SPARSE_INLINE bool fuseStretched(SampleInputs& s, size_t n, const StageFrame& frame, const StepOpacity* stretch,
                                 const openvdb::Vec3s& toEye, const openvdb::Vec3s& position, openvdb::Vec3s& c, float& a)
{
    if constexpr (M == FusionMode::Colour) {
        if (stretch) for (size_t i = 0; i < n; ++i) s.alphas[i] = (*stretch)(s.alphas[i]);
    }
    if (!fuseSample<M>(s, n, frame, toEye, position, c, a)) return false;
    if (M != FusionMode::Colour && stretch) a = (*stretch)(a);
    return true;
}

} // namespace sparse::pipeline
