#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/TransferFunction.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

namespace sparse {

Material materialOf(const ControlPoint& p)
{
    Material m;
    m.alpha = p.alpha;
    m.emission = p.ke * p.colour;
    m.ambient = p.colour;
    m.diffuse = p.colour;
    m.specular = openvdb::Vec3s(1.0f);
    m.ka = p.ka;
    m.kd = p.kd;
    m.ks = p.ks;
    m.shininess = p.shininess;
    return m;
}

namespace {

void checkPoint(const ControlPoint& p, size_t i)
{
    const std::string where = "transfer function point " + std::to_string(i) + ": ";
    if (!std::isfinite(p.value)) throw ValueError(where + "value must be finite");
    for (int c = 0; c < 3; ++c) {
        if (!(p.colour[c] >= 0.0f && p.colour[c] <= 1.0f)) {
            throw ValueError(where + "colour components must be in [0, 1], got " + formatNumber(p.colour[c]));
        }
    }
    if (!(p.alpha >= 0.0f && p.alpha <= 1.0f)) {
        throw ValueError(where + "alpha must be in [0, 1], got " + formatNumber(p.alpha));
    }
    if (!(p.ka >= 0.0f && p.kd >= 0.0f && p.ks >= 0.0f && p.ke >= 0.0f)) {
        throw ValueError(where + "ke, ka, kd, ks must be >= 0");
    }
    if (!(p.shininess >= 1.0f)) throw ValueError(where + "shininess must be >= 1, got " + formatNumber(p.shininess));
}

} // namespace

TransferFunction1D::TransferFunction1D()
    : TransferFunction1D(std::vector<ControlPoint>{ControlPoint{}})
{
}

TransferFunction1D::TransferFunction1D(std::vector<ControlPoint> points)
    : mPoints(std::move(points))
{
    if (mPoints.empty()) throw ValueError("transfer function: expected at least one control point");
    for (size_t i = 0; i < mPoints.size(); ++i) {
        checkPoint(mPoints[i], i);
        if (i > 0 && !(mPoints[i].value > mPoints[i - 1].value)) {
            throw ValueError("transfer function point " + std::to_string(i)
                + ": values must increase, got " + formatNumber(mPoints[i].value) + " after "
                + formatNumber(mPoints[i - 1].value));
        }
    }
    const double lo = mPoints.front().value;
    const double hi = mPoints.size() > 1 ? mPoints.back().value : lo + 1.0;
    mLo = float(lo);
    mScale = float((kTableSize - 1) / (hi - lo));
    mTable.resize(kTableSize);
    for (int i = 0; i < kTableSize; ++i) mTable[size_t(i)] = evaluate(lo + (hi - lo) * i / (kTableSize - 1));
}

Material TransferFunction1D::evaluate(double value) const
{
    if (value <= mPoints.front().value) return materialOf(mPoints.front());
    if (value >= mPoints.back().value) return materialOf(mPoints.back());
    auto it = std::upper_bound(mPoints.begin(), mPoints.end(), value,
        [](double v, const ControlPoint& p) { return v < p.value; });
    const ControlPoint& b = *it;
    const ControlPoint& a = *(it - 1);
    const float t = float((value - a.value) / (b.value - a.value));
    return Material::lerp(materialOf(a), materialOf(b), t);
}

double TransferFunction1D::firstOpaqueValue() const
{
    // From the table classify() reads, so that no value below the result classifies as
    // visible: entry i serves values from (i - 0.5) / scale above the low end.
    for (int i = 0; i < kTableSize; ++i) {
        if (mTable[size_t(i)].alpha > 0.0f) {
            return i == 0 ? -std::numeric_limits<double>::infinity() : double(mLo) + (double(i) - 0.5) / double(mScale);
        }
    }
    return std::numeric_limits<double>::infinity();
}

TransferFunction2D::TransferFunction2D(std::vector<float> levels, std::vector<TransferFunction1D> functions)
    : mLevels(std::move(levels)), mFunctions(std::move(functions))
{
    if (mLevels.empty() || mLevels.size() != mFunctions.size()) {
        throw ValueError("2D transfer function: expected one 1D function per gradient level, got "
            + std::to_string(mFunctions.size()) + " for " + std::to_string(mLevels.size()) + " levels");
    }
    for (size_t i = 1; i < mLevels.size(); ++i) {
        if (!(mLevels[i] > mLevels[i - 1])) throw ValueError("2D transfer function: gradient levels must increase");
    }
}

Material TransferFunction2D::classify(float value, float g) const
{
    if (g <= mLevels.front()) return mFunctions.front().classify(value);
    if (g >= mLevels.back()) return mFunctions.back().classify(value);
    const size_t i = size_t(std::upper_bound(mLevels.begin(), mLevels.end(), g) - mLevels.begin());
    const float t = (g - mLevels[i - 1]) / (mLevels[i] - mLevels[i - 1]);
    return Material::lerp(mFunctions[i - 1].classify(value), mFunctions[i].classify(value), t);
}

LabelTable::LabelTable()
{
    mDefault.visible = false;
    rebuild();
}

void LabelTable::set(int id, const Entry& entry)
{
    mEntries[id] = entry;
    rebuild();
}

void LabelTable::rebuild()
{
    auto visibleMaterial = [](const Entry& e) {
        Material m = e.material;
        if (!e.visible) m.alpha = 0.0f;
        return m;
    };
    mDefaultMaterial = visibleMaterial(mDefault);
    mDense.assign(1024, mDefaultMaterial);
    mSparse.clear();
    for (const auto& [id, e] : mEntries) {
        if (id >= 0 && id < 1024) mDense[size_t(id)] = visibleMaterial(e);
        else mSparse[id] = visibleMaterial(e);
    }
}

LabelTable LabelTable::palette(int count, float alpha)
{
    LabelTable t;
    for (int id = 1; id <= count; ++id) {
        // Golden-angle hues, full saturation: neighbouring ids get distinct colours.
        const float h = std::fmod(float(id) * 0.618034f, 1.0f) * 6.0f;
        const float x = 1.0f - std::abs(std::fmod(h, 2.0f) - 1.0f);
        openvdb::Vec3s rgb = h < 1 ? openvdb::Vec3s(1, x, 0) : h < 2 ? openvdb::Vec3s(x, 1, 0)
            : h < 3 ? openvdb::Vec3s(0, 1, x) : h < 4 ? openvdb::Vec3s(0, x, 1)
            : h < 5 ? openvdb::Vec3s(x, 0, 1) : openvdb::Vec3s(1, 0, x);
        Entry e;
        e.material.alpha = alpha;
        e.material.emission = 0.3f * rgb;
        e.material.ambient = e.material.diffuse = rgb;
        t.mEntries[id] = e;
    }
    t.rebuild();
    return t;
}

std::vector<std::string> presetNames()
{
    return {"ct-bone", "ct-skin", "mr-skin", "mr-brain", "hot-metal", "grey"};
}

TransferFunction1D makePreset(const std::string& name, double lo, double hi)
{
    if (!(hi > lo)) hi = lo + 1.0;
    auto rel = [&](double f) { return lo + f * (hi - lo); };
    // Surface presets (bones, skin) glow little and rely on the Phong terms; the others are
    // volumetric and emit their colour.
    auto pt = [](double v, float r, float g, float b, float a, float ke = 1.0f) {
        ControlPoint p;
        p.value = v;
        p.colour = openvdb::Vec3s(r, g, b);
        p.alpha = a;
        p.ke = ke;
        if (ke < 1.0f) {
            p.ka = 0.25f;
            p.kd = 0.75f;
            p.ks = 0.25f;
            p.shininess = 24.0f;
        }
        return p;
    };
    if (name == "ct-bone") {
        return TransferFunction1D({pt(150, 0.9f, 0.8f, 0.6f, 0.0f, 0.1f), pt(400, 0.95f, 0.9f, 0.8f, 0.4f, 0.1f),
                                   pt(1200, 1.0f, 1.0f, 0.95f, 0.9f, 0.1f)});
    }
    if (name == "ct-skin") {
        return TransferFunction1D({pt(-600, 0.8f, 0.5f, 0.4f, 0.0f, 0.1f), pt(-300, 0.9f, 0.6f, 0.5f, 0.15f, 0.1f),
                                   pt(100, 0.9f, 0.7f, 0.6f, 0.05f, 0.1f), pt(300, 1.0f, 1.0f, 0.9f, 0.6f, 0.1f)});
    }
    if (name == "mr-skin") {
        return TransferFunction1D({pt(rel(0.12), 0.85f, 0.65f, 0.55f, 0.0f, 0.1f),
                                   pt(rel(0.25), 0.9f, 0.7f, 0.6f, 0.5f, 0.1f),
                                   pt(rel(1.0), 0.95f, 0.85f, 0.8f, 0.9f, 0.1f)});
    }
    if (name == "mr-brain") {
        return TransferFunction1D({pt(rel(0.25), 0.6f, 0.4f, 0.4f, 0.0f), pt(rel(0.4), 0.85f, 0.6f, 0.55f, 0.08f),
                                   pt(rel(0.55), 1.0f, 0.9f, 0.8f, 0.3f), pt(rel(1.0), 1.0f, 1.0f, 1.0f, 0.6f)});
    }
    if (name == "hot-metal") {
        return TransferFunction1D({pt(rel(0.3), 0.3f, 0.0f, 0.0f, 0.0f), pt(rel(0.5), 0.9f, 0.2f, 0.0f, 0.05f),
                                   pt(rel(0.75), 1.0f, 0.7f, 0.0f, 0.2f), pt(rel(1.0), 1.0f, 1.0f, 0.8f, 0.5f)});
    }
    if (name == "grey") {
        return TransferFunction1D({pt(rel(0.0), 0.0f, 0.0f, 0.0f, 0.0f), pt(rel(1.0), 1.0f, 1.0f, 1.0f, 0.3f)});
    }
    std::string names;
    for (const auto& n : presetNames()) names += (names.empty() ? "" : ", ") + n;
    throw ValueError("unknown transfer-function preset '" + name + "': expected one of " + names);
}

} // namespace sparse
