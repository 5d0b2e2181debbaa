/// @file TransferFunction.h
/// @brief Classification: transfer functions from sample values (and gradient magnitudes)
/// or label ids to materials.
#pragma once

#include <sparse/Material.h>

#include <map>
#include <string>
#include <vector>

namespace sparse {

/// One control point of a piecewise-linear transfer function.
struct ControlPoint
{
    double value = 0.0;
    openvdb::Vec3s colour{1.0f}; ///< ambient/diffuse colour (linear RGB)
    float alpha = 0.0f;          ///< opacity per opacity unit length
    /// Emission E = ke * colour: 1 for volume shading (C = E); small for surface shading,
    /// where equation (3) adds the Phong terms to E.
    float ke = 1.0f;
    float ka = 0.1f, kd = 0.7f, ks = 0.2f, shininess = 20.0f;
};

/// The material of a control point (its value aside): emission ke * colour, ambient and
/// diffuse colour, white specular.
Material materialOf(const ControlPoint& p);

/// @brief A 1D piecewise-linear transfer function over the sample value, baked into a lookup
/// table for the hot loop. Below the first and above the last control point the end points'
/// materials hold.
///
/// Thread safety: classify() is const and safe to call concurrently.
class TransferFunction1D
{
public:
    static constexpr int kTableSize = 4096;

    /// A transparent function (classifies everything as empty).
    TransferFunction1D();
    /// @throw ValueError if there are no points, values are not increasing, or a colour,
    /// opacity or Phong term is out of range (colours and opacity in [0, 1], k >= 0, n >= 1).
    explicit TransferFunction1D(std::vector<ControlPoint> points);

    const std::vector<ControlPoint>& points() const { return mPoints; }

    /// Material at @a value (table lookup, nearest of kTableSize entries).
    const Material& classify(float value) const { return mTable[size_t(tableIndex(value))]; }

    /// The table entry classify() uses for @a value, so that a renderer can keep per-frame
    /// tables beside it (e.g. opacity corrected for its step length).
    int tableIndex(float value) const
    {
        float t = (value - mLo) * mScale;
        t = t < 0.0f ? 0.0f : (t > float(kTableSize - 1) ? float(kTableSize - 1) : t);
        return int(t + 0.5f);
    }
    const Material& tableEntry(int index) const { return mTable[size_t(index)]; }
    /// tableIndex() in lanes (raycast/lanes): (value - tableLo()) * tableScale(), clamped, rounded.
    float tableLo() const { return mLo; }
    float tableScale() const { return mScale; }

    /// Exact piecewise-linear evaluation (no table), for tests and table building.
    Material evaluate(double value) const;

    /// A value below which classify() returns zero opacity (-inf if none, +inf if nothing
    /// is ever visible): samples below it are empty.
    double firstOpaqueValue() const;

private:
    std::vector<ControlPoint> mPoints;
    std::vector<Material> mTable;
    float mLo = 0.0f, mScale = 0.0f;
};

/// @brief A 2D transfer function over (value, gradient magnitude): 1D functions given at
/// increasing gradient magnitudes (world units per mm), interpolated linearly between them
/// and clamped outside.
class TransferFunction2D
{
public:
    TransferFunction2D() = default;
    /// @throw ValueError if the levels are empty or not increasing.
    TransferFunction2D(std::vector<float> gradientLevels, std::vector<TransferFunction1D> functions);

    Material classify(float value, float gradientMagnitude) const;
    bool empty() const { return mFunctions.empty(); }
    const std::vector<float>& levels() const { return mLevels; }
    const std::vector<TransferFunction1D>& functions() const { return mFunctions; }

private:
    std::vector<float> mLevels;
    std::vector<TransferFunction1D> mFunctions;
};

/// @brief Classification of label volumes: per label id a material and a visibility flag;
/// ids not listed take the default entry.
class LabelTable
{
public:
    struct Entry
    {
        Material material;
        bool visible = true;
    };

    LabelTable();
    void set(int id, const Entry& entry);
    void setDefault(const Entry& entry) { mDefault = entry; rebuild(); }
    /// Material of label @a id (transparent if it is not visible).
    const Material& classify(int id) const
    {
        if (id >= 0 && id < int(mDense.size())) return mDense[size_t(id)];
        auto it = mSparse.find(id);
        return it != mSparse.end() ? it->second : mDefaultMaterial;
    }
    /// An evenly spread palette for ids 1..count (0 stays transparent), opacity @a alpha.
    static LabelTable palette(int count, float alpha);

    /// What classify() returns, for fingerprints: ids 0..1023, the other listed ids, and
    /// the material of every unlisted id.
    const std::vector<Material>& denseMaterials() const { return mDense; }
    const std::map<int, Material>& sparseMaterials() const { return mSparse; }
    const Material& defaultMaterial() const { return mDefaultMaterial; }

private:
    void rebuild();
    std::map<int, Entry> mEntries;
    Entry mDefault;
    Material mDefaultMaterial;
    std::vector<Material> mDense;      ///< ids 0..1023 for the hot loop
    std::map<int, Material> mSparse;   ///< other ids
};

/// @brief The names of the built-in presets: "ct-bone", "ct-skin", "mr-skin", "mr-brain",
/// "hot-metal", "grey".
std::vector<std::string> presetNames();

/// @brief A preset transfer function for a modality whose values span [lo, hi] (for a scan,
/// its robust range: Modality::robustRange()). CT presets are in Hounsfield units; the
/// others are placed relative to [lo, hi].
/// @throw ValueError for an unknown name, listing the valid ones.
TransferFunction1D makePreset(const std::string& name, double lo, double hi);

} // namespace sparse
