/// @file pipeline/Shading.h
/// @brief Shading of one sample (paper, equation 3) and opacity correction for the step:
/// each formula written once, as a template over the lane type (pipeline/Lanes.h), so that a
/// renderer's scalar sample loop and a vectorised one compute the same colours.
///
/// Everything here is world space. Thread safety: pure functions and immutable tables.
#pragma once

#include <sparse/Lighting.h>
#include <sparse/Material.h>
#include <sparse/pipeline/ShadingLanes.h>

#include <openvdb/Types.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace sparse::pipeline {

/// One lane's vector is OpenVDB's.
template<> struct Vec3Of<float> { using type = openvdb::Vec3s; };

/// @brief Samples shaded four at a time: add() up to kSize samples (a copy of the material,
/// gradient, world position), shade() them at once, then read colour(i) in the order they were added.
/// With SSE2 one shadeSample<Float4> call shades the four (lanes a partial batch leaves empty
/// repeat the first sample); without it, shadeSample<float> each. Either way every colour
/// is the one shadeSample<float> gives that sample, bit for bit: the same operations in the
/// same order, lane by lane. For sample loops whose per-sample work is otherwise scalar:
/// they keep their order of composition and batch only the shading.
class ShadeBatch
{
public:
    static constexpr int kSize = 4;

    int size() const { return mCount; }
    bool full() const { return mCount == kSize; }
    void clear() { mCount = 0; }

    SPARSE_INLINE void add(const Material& m, const openvdb::Vec3s& g, const openvdb::Vec3s& position)
    {
        const int i = mCount++;
        mMaterials[i] = m;
        for (int k = 0; k < 3; ++k) {
            mGradient[k][i] = g[k];
            mPosition[k][i] = position[k];
        }
    }

    /// Shade what was added with equation (3) (surface-and-volume shading: under volume
    /// shading a sample's colour is its emission, with nothing to batch).
    SPARSE_INLINE void shade(const SurfaceRamp& ramp, const ShadingLights& lights, const openvdb::Vec3s& toEye)
    {
#if defined(__SSE2__)
        for (int i = mCount; i < kSize; ++i) {
            mMaterials[i] = mMaterials[0];
            for (int k = 0; k < 3; ++k) {
                mGradient[k][i] = mGradient[k][0];
                mPosition[k][i] = mPosition[k][0];
            }
        }
        // Shading reads every part of a material but its opacity.
        alignas(16) float scalar[4][kSize], colour[4][3][kSize];
        for (int i = 0; i < kSize; ++i) {
            const Material& m = mMaterials[i];
            scalar[0][i] = m.ka;
            scalar[1][i] = m.kd;
            scalar[2][i] = m.ks;
            scalar[3][i] = m.shininess;
            for (int k = 0; k < 3; ++k) {
                colour[0][k][i] = m.emission[k];
                colour[1][k][i] = m.ambient[k];
                colour[2][k][i] = m.diffuse[k];
                colour[3][k][i] = m.specular[k];
            }
        }
        MaterialLanes<Float4> m;
        m.alpha = Float4(0.0f);
        m.ka = Float4::load(scalar[0]);
        m.kd = Float4::load(scalar[1]);
        m.ks = Float4::load(scalar[2]);
        m.shininess = Float4::load(scalar[3]);
        Vec3L<Float4> g, position, eye;
        for (int k = 0; k < 3; ++k) {
            m.emission[k] = Float4::load(colour[0][k]);
            m.ambient[k] = Float4::load(colour[1][k]);
            m.diffuse[k] = Float4::load(colour[2][k]);
            m.specular[k] = Float4::load(colour[3][k]);
            g[k] = Float4::load(mGradient[k]);
            position[k] = Float4::load(mPosition[k]);
            eye[k] = Float4(toEye[k]);
        }
        const Vec3L<Float4> c = shadeSample<Float4>(m, g, true, ramp, lights, eye, position);
        for (int k = 0; k < 3; ++k) c[k].store(mColour[k]);
#else
        for (int i = 0; i < mCount; ++i) {
            const openvdb::Vec3s c = shadeSample<float>(mMaterials[i], openvdb::Vec3s(mGradient[0][i], mGradient[1][i], mGradient[2][i]),
                                                        true, ramp, lights, toEye,
                                                        openvdb::Vec3s(mPosition[0][i], mPosition[1][i], mPosition[2][i]));
            for (int k = 0; k < 3; ++k) mColour[k][i] = c[k];
        }
#endif
    }

    openvdb::Vec3s colour(int i) const { return openvdb::Vec3s(mColour[0][i], mColour[1][i], mColour[2][i]); }

private:
    int mCount = 0;
    Material mMaterials[kSize];  ///< copies: a loop's material may be a temporary
    alignas(16) float mGradient[3][kSize] = {}, mPosition[3][kSize] = {}, mColour[3][kSize] = {};
};

/// @brief Opacity @a alpha of a reference step corrected for a step @a stepOverReference times
/// as long: 1 - (1 - alpha)^(step / reference), so images converge as the step shrinks.
inline float correctOpacity(float alpha, float stepOverReference)
{
    if (alpha <= 0.0f) return 0.0f;
    if (alpha >= 1.0f) return 1.0f;
    return 1.0f - std::pow(1.0f - alpha, stepOverReference);
}

/// @brief correctOpacity() for one frame's step, from a table (linear between entries:
/// within 1e-6 for alpha <= 0.9), so that samples whose materials are mixed per sample do
/// not pay a pow each.
class StepOpacity
{
public:
    static constexpr int kSteps = 1024;
    StepOpacity() = default;
    explicit StepOpacity(float stepOverReference) : mStepOverReference(stepOverReference), mTable(kSteps + 1)
    {
        for (int i = 0; i <= kSteps; ++i) mTable[size_t(i)] = correctOpacity(float(i) / float(kSteps), stepOverReference);
    }
    float stepOverReference() const { return mStepOverReference; }

    SPARSE_INLINE float operator()(float a) const
    {
        if (a <= 0.0f) return 0.0f;
        if (a >= 1.0f) return 1.0f;
        const float x = a * float(kSteps);
        const int i = int(x);
        const float t = x - float(i);
        return mTable[size_t(i)] + t * (mTable[size_t(i) + 1] - mTable[size_t(i)]);
    }

    /// The exact correction of every entry of a 1D transfer function's table (one pow per
    /// entry per frame instead of one per sample), indexed like the table.
    template<typename TableT>
    std::vector<float> exactTable(const TableT& tf, int size) const
    {
        std::vector<float> out(static_cast<size_t>(size));
        for (int i = 0; i < size; ++i) out[size_t(i)] = correctOpacity(tf.tableEntry(i).alpha, mStepOverReference);
        return out;
    }

private:
    float mStepOverReference = 1.0f;
    std::vector<float> mTable;
};

/// @brief Step opacities for samples spaced @a stretch times the frame's step along their
/// rays (a perspective ray through view-aligned planes, an oblique ray through slices),
/// binned in stretch (bins of kBin: within 1e-3 relative of the exact correction): a frame
/// step opacity a becomes 1 - (1 - a)^stretch.
class StretchOpacity
{
public:
    static constexpr double kBin = 0.002;

    /// Bins for stretches from @a lo to @a hi; none (at() gives null) where both are 1.
    void reset(double lo, double hi)
    {
        mTables.clear();
        mLo = lo;
        if (std::abs(lo - 1.0) < 1e-9 && std::abs(hi - 1.0) < 1e-9) return;
        const int bins = int(std::ceil((hi - lo) / kBin)) + 1;
        for (int b = 0; b < bins; ++b) mTables.emplace_back(float(lo + b * kBin));
    }
    /// The correction for @a stretch, or null where every sample has the frame's step.
    SPARSE_INLINE const StepOpacity* at(float stretch) const
    {
        if (mTables.empty()) return nullptr;
        const double at = (double(stretch) - mLo) / kBin + 0.5;  // the nearest bin
        const long bin = at > 0.0 ? long(at) : 0;
        return &mTables[size_t(std::min<long>(bin, long(mTables.size()) - 1))];
    }

private:
    double mLo = 1.0;
    std::vector<StepOpacity> mTables;
};

} // namespace sparse::pipeline
