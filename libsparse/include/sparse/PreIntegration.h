/// @file PreIntegration.h
/// @brief Pre-integrated classification (Engel, Kraus & Ertl, 2001): the transfer function
/// integrated over the segment between two samples, whose value is taken to vary linearly
/// from the front sample's to the back one's, so that a steep function or a thin feature
/// between two samples is not missed.
///
/// A segment's material is what one sample of that material would composite over the
/// segment: its opacity per reference length is 1 - exp(-mean extinction), the mean of the
/// function's extinction -ln(1 - alpha) over the values the segment crosses, and every
/// other component (emission, colours, Phong terms) is its extinction-weighted mean over
/// them. Every stage after classification (fusion, shading, step correction) then reads a
/// segment's material as it reads a sample's. Self-attenuation within one segment is
/// neglected, as in the paper.
#pragma once

#include <sparse/Material.h>
#include <sparse/TransferFunction.h>

#include <vector>

namespace sparse {

/// @brief A 1D transfer function pre-integrated over segments of @a stepOverReference
/// reference lengths, as a kBins x kBins table of (front, back) value bins over the values
/// [@a lo, @a hi] the samples can take (the data's range and the function's points: a
/// value clamped to the table would squeeze a segment's values into a narrower range, and
/// its opacity with them). Immutable; safe to read concurrently.
class PreIntegratedFunction
{
public:
    static constexpr int kBins = 256;

    PreIntegratedFunction(const TransferFunction1D& tf, float stepOverReference, double lo, double hi);

    /// The bin of @a value (nearest; clamped to the function's range).
    int bin(float value) const
    {
        float t = (value - mLo) * mScale;
        t = t < 0.0f ? 0.0f : (t > float(kBins - 1) ? float(kBins - 1) : t);
        return int(t + 0.5f);
    }
    /// The segment's material from bin @a front to bin @a back (alpha per reference length).
    const Material& material(int front, int back) const { return mMaterials[size_t(front) * kBins + size_t(back)]; }
    /// Its opacity over the whole segment (the material's, corrected for the step).
    float stepAlpha(int front, int back) const { return mStepAlpha[size_t(front) * kBins + size_t(back)]; }
    float stepOverReference() const { return mStepOverReference; }
    /// Memory held, in bytes.
    size_t bytes() const { return mMaterials.size() * sizeof(Material) + mStepAlpha.size() * sizeof(float); }

private:
    float mLo = 0.0f, mScale = 0.0f, mStepOverReference = 1.0f;
    std::vector<Material> mMaterials;
    std::vector<float> mStepAlpha;
};

/// @brief The segment between two samples of different labels, materials @a front and
/// @a back: each takes half the segment (its extinction and its extinction-weighted
/// components), as PreIntegratedFunction integrates a function.
Material labelSegment(const Material& front, const Material& back);

} // namespace sparse
