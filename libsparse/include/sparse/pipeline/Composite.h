/// @file pipeline/Composite.h
/// @brief Composition (stage v): front-to-back along a ray or through sheets (equation 2,
/// with early termination and the depth of first significant opacity), back-to-front
/// through slices, and image-level blending of whole renders.
#pragma once

#include <sparse/Image.h>
#include <sparse/Scene.h>
#include <sparse/pipeline/Sample.h>
#include <sparse/pipeline/Shading.h>

#include <openvdb/Types.h>

#include <algorithm>
#include <limits>
#include <string>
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
        addColour(addOpacity(a, t, depthThreshold), c);
        return alpha >= earlyTermination;
    }
    /// @brief add() in two halves, for loops that shade later what they composite now: the
    /// opacity (and depth) of a sample, returning its weight w; then, in the same order of
    /// samples, its colour by that weight. The same numbers as add(): the colour never
    /// enters the opacity.
    SPARSE_INLINE float addOpacity(float a, float t, float depthThreshold)
    {
        const float w = (1.0f - alpha) * a;
        const float before = alpha;
        alpha += w;
        if (before < depthThreshold && alpha >= depthThreshold) depth = t;
        return w;
    }
    SPARSE_INLINE void addColour(float w, const openvdb::Vec3s& c) { rgb += w * c; }
    /// Premultiplied RGBA.
    openvdb::Vec4s rgba() const { return openvdb::Vec4s(rgb[0], rgb[1], rgb[2], alpha); }
};

/// @brief Front-to-back composition of samples shaded four at a time (ShadeBatch): add()
/// composites a sample's opacity at once (so a ray stops where it would one by one) and
/// its colour once its batch is shaded, in the order the samples came. The same numbers as
/// FrontToBack::add() on shadeSample<float>'s colours.
class BatchedFrontToBack
{
public:
    /// @a stage and @a toEye (unit, toward the eye) must outlive it.
    BatchedFrontToBack(FrontToBack& acc, const StageFrame& stage, const openvdb::Vec3s& toEye)
        : mAcc(&acc), mStage(&stage), mToEye(toEye) {}

    /// Add a sample of material @a m, gradient @a g, world position @a position (point
    /// lights), step opacity @a a at depth @a t; true once the ray is done (all added).
    SPARSE_INLINE bool add(const Material& m, const openvdb::Vec3s& g, const openvdb::Vec3s& position, float a, float t,
                           float earlyTermination, float depthThreshold)
    {
        mWeight[mBatch.size()] = mAcc->addOpacity(a, t, depthThreshold);
        mBatch.add(m, g, position);
        const bool done = mAcc->alpha >= earlyTermination;
        if (mBatch.full() || done) flush();
        return done;
    }
    /// Shade and add what is pending (at the end of a ray).
    SPARSE_INLINE void flush()
    {
        if (mBatch.size() == 0) return;
        mBatch.shade(mStage->ramp, mStage->lights, mToEye);
        for (int i = 0; i < mBatch.size(); ++i) mAcc->addColour(mWeight[i], mBatch.colour(i));
        mBatch.clear();
    }

private:
    FrontToBack* mAcc;
    const StageFrame* mStage;
    openvdb::Vec3s mToEye;
    ShadeBatch mBatch;
    float mWeight[ShadeBatch::kSize] = {};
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

/// @brief Per-input outputs of one ray of a fused render (Image::Layer): each input's share
/// of every composited sample, its own first-hit depth and its opacity-weighted mean weight.
/// The shares sum to the sample's contribution in every mode, so the layers sum to the
/// image: in cf each input brings its own opacity-weighted colour, in sf its weighted
/// shaded colour (the opacity split by the inputs' weighted opacities), and in pf, pgf and
/// mf, which shade after fusion, the fused colour split by weighted opacity (pf: by weight).
struct InputAovs
{
    openvdb::Vec4s rgba[kMaxInputs];
    float depth[kMaxInputs];
    float own[kMaxInputs];     ///< each input's own accumulated opacity along the ray
    float weight[kMaxInputs];  ///< sum of composited opacity times weight
    float total = 0.0f;        ///< composited opacity

    void reset(size_t n)
    {
        for (size_t i = 0; i < n; ++i) {
            rgba[i] = openvdb::Vec4s(0.0f);
            depth[i] = std::numeric_limits<float>::infinity();
            own[i] = weight[i] = 0.0f;
        }
        total = 0.0f;
    }

    /// @brief Add sample @a s (fused into colour @a c and step opacity @a a, at depth @a t)
    /// composited behind opacity @a before (FrontToBack::alpha before the sample).
    template<FusionMode M>
    SPARSE_INLINE void add(const SampleInputs& s, size_t n, const StageFrame& stage, const openvdb::Vec3s& c, float a,
                           float before, float t, float depthThreshold)
    {
        const float T = 1.0f - before;
        float sum = 0.0f;
        for (size_t i = 0; i < n; ++i) sum += s.beta[i] * s.alphas[i];
        for (size_t i = 0; i < n; ++i) {
            rgba[i] += T * share<M>(s, i, sum, c, a);
            weight[i] += T * a * s.beta[i];
            const float was = own[i];
            own[i] += (1.0f - own[i]) * ownStep<M>(s, i, stage, a);
            if (was < depthThreshold && own[i] >= depthThreshold) depth[i] = t;
        }
        total += T * a;
    }

    /// @brief Add a crossing of surface input @a i (pipeline/Surface.h: colour @a c, opacity
    /// @a a, the surface's own alpha @a own) at depth @a t behind opacity @a before: all of
    /// it is that input's.
    SPARSE_INLINE void addCrossing(size_t i, const openvdb::Vec3s& c, float a, float own, float before, float t,
                                   float depthThreshold)
    {
        const float T = 1.0f - before;
        rgba[i] += T * a * openvdb::Vec4s(c[0], c[1], c[2], 1.0f);
        weight[i] += T * a;
        const float was = this->own[i];
        this->own[i] += (1.0f - this->own[i]) * own;
        if (was < depthThreshold && this->own[i] >= depthThreshold) depth[i] = t;
        total += T * a;
    }

    /// @brief Back-to-front: add sample @a s in front of everything added so far (the "over"
    /// operator on every output; BackToFront's colour and alpha, split like add()'s). The
    /// per-input depths need the samples in front, which are not known yet: the renderer
    /// finds them from ownStep() front to back.
    template<FusionMode M>
    SPARSE_INLINE void addInFront(const SampleInputs& s, size_t n, const StageFrame& stage, const openvdb::Vec3s& c,
                                  float a)
    {
        float sum = 0.0f;
        for (size_t i = 0; i < n; ++i) sum += s.beta[i] * s.alphas[i];
        const float behind = 1.0f - a;
        for (size_t i = 0; i < n; ++i) {
            rgba[i] = share<M>(s, i, sum, c, a) + behind * rgba[i];
            weight[i] = a * s.beta[i] + behind * weight[i];
            const float step = ownStep<M>(s, i, stage, a);
            own[i] = step + (1.0f - step) * own[i];
        }
        total = a + behind * total;
    }

    /// @brief Input @a i's own step opacity at sample @a s (fused step opacity @a a): pf's
    /// inputs have none of their own, so their weighted share of the fused one.
    template<FusionMode M>
    static SPARSE_INLINE float ownStep(const SampleInputs& s, size_t i, const StageFrame& stage, float a)
    {
        return M == FusionMode::Property ? a * s.beta[i] : M == FusionMode::Colour ? s.alphas[i] : stage.stepOpacity(s.alphas[i]);
    }

    /// Write the @a n inputs' outputs at pixel (@a x, @a y) of @a image's layers (one per
    /// input), the depths less @a depthShift (a ray marched from before the eye).
    void store(Image& image, int x, int y, size_t n, float depthShift = 0.0f) const
    {
        for (size_t i = 0; i < n; ++i) {
            Image::Layer& layer = image.layers()[i];
            const size_t p = layer.index(x, y, image.width());
            layer.rgba[p] = rgba[i];
            layer.depth[p] = depth[i] - depthShift;
            layer.weight[p] = total > 0.0f ? weight[i] / total : 0.0f;
        }
    }

private:
    /// Input @a i's premultiplied share of sample @a s (fused colour @a c, step opacity @a a;
    /// @a sum: the weighted opacities) in front of nothing.
    template<FusionMode M>
    static SPARSE_INLINE openvdb::Vec4s share(const SampleInputs& s, size_t i, float sum, const openvdb::Vec3s& c, float a)
    {
        const float ba = s.beta[i] * s.alphas[i];
        if constexpr (M == FusionMode::Colour) {
            return openvdb::Vec4s(ba * s.shaded[i][0], ba * s.shaded[i][1], ba * s.shaded[i][2], ba);  // a = sum
        } else {
            const float alpha = a * (M == FusionMode::Property ? s.beta[i] : sum > 0.0f ? ba / sum : s.beta[i]);
            const openvdb::Vec3s rgb = M == FusionMode::Shading ? a * s.beta[i] * s.shaded[i] : alpha * c;
            return openvdb::Vec4s(rgb[0], rgb[1], rgb[2], alpha);
        }
    }
};

/// @brief Whether a reconstructed sample whose share of voxels with data is @a data counts in a
/// projection: samples near data only (the rest is empty space); the minimum looks inside
/// the data only (every corner or weight on data), as the minimum of empty space is the
/// background.
SPARSE_INLINE bool projectionCounts(BlendMode blend, float data)
{
    return data > 0.0f && (blend != BlendMode::Minimum || data >= 0.9999f);
}

/// @brief A sample of @a value at depth @a t into a pixel's projection: the sum of the values
/// over @a background (average), else the best value and its depth.
SPARSE_INLINE void addToProjection(BlendMode blend, double value, double background, float t, double& best, float& bestT,
                                   double& sum)
{
    if (blend == BlendMode::Average) {
        sum += value - background;
    } else if (blend == BlendMode::Maximum ? value > best : value < best) {
        best = value;
        bestT = t;
    }
}

/// The projected @a value at pixel (@a x, @a y) of @a image: the value, and its grey on the window [@a lo, @a hi].
inline void writeProjection(Image& image, int x, int y, double value, float lo, float hi)
{
    const float grey = std::min(1.0f, std::max(0.0f, (float(value) - lo) / (hi - lo)));
    image.rgba(x, y) = openvdb::Vec4s(grey, grey, grey, 1.0f);
    image.value(x, y) = float(value);
}

/// @brief Image-level intermixing: @a out += @a weight times @a image (premultiplied RGBA),
/// the depth the nearer of the two. Same size required.
/// @throw ValueError for images of different sizes.
void blendImage(Image& out, const Image& image, float weight);

/// @brief The per-input layer (Image::Layer) of an input rendered alone into @a image and
/// weighted by @a weight: added to @a out as @a name, holding @a weight times its RGBA, its
/// depth, and @a weight where it shows. Same size required; @a image may be @a out.
/// @throw ValueError for images of different sizes or a name Image::addLayer() refuses.
void addImageLayer(Image& out, const std::string& name, const Image& image, float weight);

} // namespace sparse::pipeline
