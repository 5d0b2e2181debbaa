#include <sparse/Exceptions.h>
#include <sparse/Image.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>

using nlohmann::json;

namespace fs = std::filesystem;

namespace sparse {

namespace {

/// Strict reading of one JSON object: every key must be known, every value of its type.
class Reader
{
public:
    Reader(const json& obj, std::string path, const std::string& source,
           std::initializer_list<const char*> allowed)
        : mObj(obj), mPath(std::move(path)), mSource(source)
    {
        if (!mObj.is_object()) fail(mPath.empty() ? "the scene" : mPath, "expected an object", mObj);
        for (auto it = mObj.begin(); it != mObj.end(); ++it) {
            bool known = false;
            for (const char* a : allowed) known = known || it.key() == a;
            if (!known) {
                std::string list;
                for (const char* a : allowed) list += std::string(list.empty() ? "" : ", ") + a;
                throw FormatError(mSource + ": " + where(it.key()) + ": unknown field (expected one of "
                                  + list + ")");
            }
        }
    }

    bool has(const char* key) const { return mObj.contains(key); }
    const json& at(const char* key) const { return mObj.at(key); }
    std::string where(const std::string& key) const { return mPath.empty() ? key : mPath + "." + key; }
    const std::string& source() const { return mSource; }

    double number(const char* key, double def, double lo = -HUGE_VAL, double hi = HUGE_VAL) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_number()) fail(where(key), "expected a number", v);
        return checkRange(key, v.get<double>(), lo, hi);
    }
    int integer(const char* key, int def, int lo, int hi) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_number_integer()) fail(where(key), "expected an integer", v);
        return int(checkRange(key, double(v.get<long long>()), lo, hi));
    }
    std::string string(const char* key, const std::string& def) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_string()) fail(where(key), "expected a string", v);
        return v.get<std::string>();
    }
    bool boolean(const char* key, bool def) const
    {
        if (!has(key)) return def;
        const json& v = at(key);
        if (!v.is_boolean()) fail(where(key), "expected true or false", v);
        return v.get<bool>();
    }
    std::vector<double> numbers(const char* key, size_t minN, size_t maxN, double lo = -HUGE_VAL,
                                double hi = HUGE_VAL) const
    {
        const json& v = at(key);
        if (!v.is_array() || v.size() < minN || v.size() > maxN) {
            fail(where(key), minN == maxN ? "expected an array of " + std::to_string(minN) + " numbers"
                                          : "expected an array of " + std::to_string(minN) + " to "
                                                + std::to_string(maxN) + " numbers", v);
        }
        std::vector<double> out;
        for (size_t i = 0; i < v.size(); ++i) {
            if (!v[i].is_number()) fail(where(key) + "[" + std::to_string(i) + "]", "expected a number", v[i]);
            out.push_back(checkRange(key, v[i].get<double>(), lo, hi));
        }
        return out;
    }
    openvdb::Vec3d vec3(const char* key, const openvdb::Vec3d& def) const
    {
        if (!has(key)) return def;
        const auto n = numbers(key, 3, 3);
        return openvdb::Vec3d(n[0], n[1], n[2]);
    }
    openvdb::Vec3s colour(const char* key, const openvdb::Vec3s& def) const
    {
        if (!has(key)) return def;
        const auto n = numbers(key, 3, 3, 0.0, 1.0);
        return openvdb::Vec3s(float(n[0]), float(n[1]), float(n[2]));
    }
    template<typename... Names>
    std::string choice(const char* key, const std::string& def, Names... names) const
    {
        const std::string s = string(key, def);
        for (const char* n : {names...}) if (s == n) return s;
        std::string list;
        for (const char* n : {names...}) list += std::string(list.empty() ? "" : ", ") + n;
        throw ValueError(mSource + ": " + where(key) + ": expected one of " + list + ", got '" + s + "'");
    }

    [[noreturn]] void fail(const std::string& where, const std::string& expected, const json& got) const
    {
        std::string type = got.type_name();
        if (got.is_number()) type = "a number";
        else if (got.is_string()) type = "a string";
        else if (got.is_array()) type = "an array of " + std::to_string(got.size());
        else if (got.is_object()) type = "an object";
        else if (got.is_boolean()) type = "a boolean";
        throw FormatError(mSource + ": " + where + ": " + expected + ", got " + type);
    }

private:
    double checkRange(const char* key, double v, double lo, double hi) const
    {
        if (!std::isfinite(v) || v < lo || v > hi) {
            std::ostringstream os;
            os << mSource << ": " << where(key) << ": expected a value in [" << lo << ", " << hi << "], got " << v;
            throw ValueError(os.str());
        }
        return v;
    }
    const json& mObj;
    std::string mPath;
    const std::string& mSource;
};

/// A control point's material fields (colour, alpha and the Phong terms) from @a r.
void readMaterialFields(const Reader& r, ControlPoint& p)
{
    p.colour = r.colour("colour", p.colour);
    p.alpha = float(r.number("alpha", p.alpha, 0.0, 1.0));
    p.ke = float(r.number("ke", p.ke, 0.0, 10.0));
    p.ka = float(r.number("ka", p.ka, 0.0, 10.0));
    p.kd = float(r.number("kd", p.kd, 0.0, 10.0));
    p.ks = float(r.number("ks", p.ks, 0.0, 10.0));
    p.shininess = float(r.number("shininess", p.shininess, 1.0, 1000.0));
}

ControlPoint readPoint(const json& j, const std::string& path, const std::string& source)
{
    Reader r(j, path, source, {"value", "colour", "alpha", "ke", "ka", "kd", "ks", "shininess"});
    if (!r.has("value")) throw FormatError(source + ": " + path + ": missing field 'value'");
    ControlPoint p;
    p.value = r.number("value", 0.0);
    readMaterialFields(r, p);
    return p;
}

std::vector<ControlPoint> readPoints(const Reader& r, const char* key)
{
    const json& arr = r.at(key);
    if (!arr.is_array() || arr.empty()) r.fail(r.where(key), "expected a non-empty array of points", arr);
    std::vector<ControlPoint> pts;
    for (size_t i = 0; i < arr.size(); ++i) {
        pts.push_back(readPoint(arr[i], r.where(key) + "[" + std::to_string(i) + "]", r.source()));
    }
    for (size_t i = 1; i < pts.size(); ++i) {
        if (!(pts[i].value > pts[i - 1].value)) {
            throw ValueError(r.source() + ": " + r.where(key) + "[" + std::to_string(i)
                + "].value: values must increase along the points");
        }
    }
    return pts;
}

LabelTable::Entry readLabelEntry(const Reader& r)
{
    LabelTable::Entry e;
    const openvdb::Vec3s c = r.colour("colour", openvdb::Vec3s(1.0f));
    e.material.emission = e.material.ambient = e.material.diffuse = c;
    e.material.alpha = float(r.number("alpha", 0.5, 0.0, 1.0));
    e.material.ka = float(r.number("ka", e.material.ka, 0.0, 10.0));
    e.material.kd = float(r.number("kd", e.material.kd, 0.0, 10.0));
    e.material.ks = float(r.number("ks", e.material.ks, 0.0, 10.0));
    e.material.shininess = float(r.number("shininess", e.material.shininess, 1.0, 1000.0));
    e.visible = r.boolean("visible", true);
    return e;
}

void readClassification(const json& j, const std::string& path, const std::string& source, ClassificationSpec& c)
{
    Reader r(j, path, source, {"preset", "points", "levels", "labels", "default", "palette", "value_space", "channel"});
    const int given = int(r.has("preset")) + int(r.has("points")) + int(r.has("levels"))
        + int(r.has("labels") || r.has("palette"));
    if (given != 1) {
        throw FormatError(source + ": " + path + ": expected exactly one of preset, points, levels, labels/palette");
    }
    c.relative = r.choice("value_space", "absolute", "absolute", "relative") == "relative";
    c.channel = parseColourChannel(r.choice("channel", "luminance", "luminance", "red", "green", "blue"));
    if (r.has("preset")) {
        c.kind = ClassificationSpec::Kind::Preset;
        c.preset = r.string("preset", "");
        makePreset(c.preset, 0.0, 1.0);  // validates the name now
    } else if (r.has("points")) {
        c.kind = ClassificationSpec::Kind::Points;
        c.points = readPoints(r, "points");
    } else if (r.has("levels")) {
        c.kind = ClassificationSpec::Kind::Function2D;
        const json& arr = r.at("levels");
        if (!arr.is_array() || arr.empty()) r.fail(path + ".levels", "expected a non-empty array", arr);
        for (size_t i = 0; i < arr.size(); ++i) {
            Reader lr(arr[i], path + ".levels[" + std::to_string(i) + "]", source, {"gradient", "points"});
            if (!lr.has("gradient") || !lr.has("points")) {
                throw FormatError(source + ": " + path + ".levels[" + std::to_string(i) + "]: needs gradient and points");
            }
            c.gradientLevels.push_back(float(lr.number("gradient", 0.0, 0.0)));
            c.levelPoints.push_back(readPoints(lr, "points"));
        }
    } else {
        c.kind = ClassificationSpec::Kind::Labels;
        c.labelsGiven = true;
        const double paletteAlpha = r.has("palette") ? r.number("palette", 0.5, 0.0, 1.0) : -1.0;
        c.labels = paletteAlpha >= 0.0 ? LabelTable::palette(1023, float(paletteAlpha)) : LabelTable();
        if (r.has("default")) {
            Reader dr(r.at("default"), path + ".default", source,
                      {"colour", "alpha", "ka", "kd", "ks", "shininess", "visible"});
            c.labels.setDefault(readLabelEntry(dr));
        }
        if (r.has("labels")) {
            const json& arr = r.at("labels");
            if (!arr.is_array()) r.fail(path + ".labels", "expected an array", arr);
            std::map<int, size_t> seen;  // id -> index of its entry
            for (size_t i = 0; i < arr.size(); ++i) {
                Reader lr(arr[i], path + ".labels[" + std::to_string(i) + "]", source,
                          {"id", "colour", "alpha", "ka", "kd", "ks", "shininess", "visible"});
                if (!lr.has("id")) throw FormatError(source + ": " + lr.where("id") + ": missing");
                const int id = lr.integer("id", 0, -(1 << 30), 1 << 30);
                const auto first = seen.emplace(id, i);
                if (!first.second) {
                    throw FormatError(source + ": " + lr.where("id") + ": label id " + std::to_string(id)
                        + " is given twice (first at " + path + ".labels[" + std::to_string(first.first->second)
                        + "]): give each label once");
                }
                c.labels.set(id, readLabelEntry(lr));
            }
        }
    }
}


std::vector<float> readWeights(const Reader& r, const char* key)
{
    std::vector<float> w;
    for (double v : r.numbers(key, 1, kMaxInputs)) w.push_back(float(v));
    return w;
}

/// A cutaway: {"box": {"min": [x, y, z], "max": [x, y, z]}, "planes": [{"point": [..],
/// "normal": [..]}, ...] (up to 6; the normal points to the side kept), "invert": false}.
pipeline::Clipping readClip(const json& j, const std::string& path, const std::string& source)
{
    Reader r(j, path, source, {"box", "planes", "invert"});
    pipeline::ClipRegion region;
    if (r.has("box")) {
        Reader br(r.at("box"), path + ".box", source, {"min", "max"});
        if (!br.has("min") || !br.has("max")) throw FormatError(source + ": " + path + ".box: expected both min and max");
        const openvdb::Vec3d lo = br.vec3("min", {}), hi = br.vec3("max", {});
        for (int a = 0; a < 3; ++a) {
            if (!(hi[a] > lo[a])) throw ValueError(source + ": " + path + ".box: expected min < max on every axis");
        }
        region.addBox(lo, hi);
    }
    if (r.has("planes")) {
        const json& arr = r.at("planes");
        if (!arr.is_array() || arr.empty() || arr.size() > 6) r.fail(path + ".planes", "expected an array of 1 to 6 planes", arr);
        for (size_t i = 0; i < arr.size(); ++i) {
            const std::string pp = path + ".planes[" + std::to_string(i) + "]";
            Reader pr(arr[i], pp, source, {"point", "normal"});
            if (!pr.has("point") || !pr.has("normal")) throw FormatError(source + ": " + pp + ": expected both point and normal");
            const openvdb::Vec3d n = pr.vec3("normal", {});
            if (!(n.length() > 1e-9)) throw ValueError(source + ": " + pp + ".normal: must not be zero");
            region.addPlane(pr.vec3("point", {}), n);
        }
    }
    if (region.planes.empty()) throw FormatError(source + ": " + path + ": expected a box, planes or both");
    region.invert = r.boolean("invert", false);
    return {region};
}

/// @a n coordinates of the joint space at @a key of @a r (null: @a missing, an unbounded side).
std::array<float, kMaxJointAxes> readJointPoint(const Reader& r, const char* key, size_t n, float missing)
{
    std::array<float, kMaxJointAxes> out;
    out.fill(missing);
    const json& v = r.at(key);
    if (!v.is_array() || v.size() != n) r.fail(r.where(key), "expected an array of " + std::to_string(n) + " coordinates (one per axis)", v);
    for (size_t a = 0; a < n; ++a) {
        if (v[a].is_null() && std::isinf(missing)) continue;
        if (!v[a].is_number() || !std::isfinite(v[a].get<double>())) {
            r.fail(r.where(key) + "[" + std::to_string(a) + "]", std::isinf(missing) ? "expected a number or null" : "expected a number", v[a]);
        }
        out[a] = float(v[a].get<double>());
    }
    return out;
}

/// The joint transfer function of a pgf fusion (JointFunction.h), on the inputs of @a f.
template<typename InputIndexFn>
JointFunction readJoint(const json& j, const std::string& source, const InputIndexFn& inputIndex)
{
    Reader r(j, "fusion.joint", source, {"axes", "blend", "regions", "image", "range", "alpha", "ke", "ka", "kd", "ks", "shininess"});
    JointFunction out;
    if (!r.has("axes") || r.has("regions") == r.has("image")) {
        throw FormatError(source + ": fusion.joint: needs axes, and regions or an image");
    }
    const json& axes = r.at("axes");
    if (!axes.is_array() || axes.size() < 2 || axes.size() > kMaxJointAxes) {
        r.fail("fusion.joint.axes", "expected an array of 2 to " + std::to_string(kMaxJointAxes) + " axes", axes);
    }
    for (size_t a = 0; a < axes.size(); ++a) {
        Reader ar(axes[a], "fusion.joint.axes[" + std::to_string(a) + "]", source, {"modality", "quantity"});
        if (!ar.has("modality")) throw FormatError(source + ": " + ar.where("modality") + ": missing");
        JointAxis axis;
        axis.input = inputIndex(ar);
        axis.quantity = ar.choice("quantity", "value", "value", "gradient") == "gradient" ? JointAxis::Quantity::Gradient
                                                                                           : JointAxis::Quantity::Value;
        out.axes.push_back(axis);
    }
    if (r.has("image")) {
        // A lookup image over the two axes, its path relative to the scene file.
        auto lookup = std::make_shared<JointLookup>();
        const std::string name = r.string("image", "");
        const fs::path dir = fs::path(source).parent_path();
        lookup->path = fs::path(name).is_absolute() || dir.empty() ? name : (dir / name).string();
        try {
            lookup->texels = readRgbaImage(lookup->path, lookup->width, lookup->height);
        } catch (const Exception& e) {
            throw FormatError(source + ": fusion.joint.image: " + e.what());
        }
        lookup->point.alpha = 1.0f;
        readMaterialFields(r, lookup->point);
        if (r.has("range")) {
            const json& range = r.at("range");
            if (!range.is_array() || range.size() != 2) r.fail("fusion.joint.range", "expected [[lo, hi], [lo, hi]] (one per axis)", range);
            for (size_t a = 0; a < 2; ++a) {
                if (!range[a].is_array() || range[a].size() != 2 || !range[a][0].is_number() || !range[a][1].is_number()) {
                    r.fail("fusion.joint.range[" + std::to_string(a) + "]", "expected [lo, hi]", range[a]);
                }
                lookup->range[a] = {float(range[a][0].get<double>()), float(range[a][1].get<double>())};
            }
        }
        out.lookup = lookup;
        return out;
    }
    if (r.has("range") || r.has("alpha") || r.has("ke") || r.has("ka") || r.has("kd") || r.has("ks") || r.has("shininess")) {
        throw FormatError(source + ": fusion.joint: range and the material fields go with an image (regions carry their own)");
    }
    const std::string blend = r.choice("blend", "first", "first", "max", "mix");
    out.blend = blend == "max" ? JointFunction::Blend::Max : blend == "mix" ? JointFunction::Blend::Mix : JointFunction::Blend::First;
    const json& regions = r.at("regions");
    if (!regions.is_array() || regions.empty()) r.fail("fusion.joint.regions", "expected a non-empty array of regions", regions);
    const size_t n = out.axes.size();
    const float inf = std::numeric_limits<float>::infinity();
    for (size_t k = 0; k < regions.size(); ++k) {
        const std::string path = "fusion.joint.regions[" + std::to_string(k) + "]";
        Reader rr(regions[k], path, source, {"box", "gaussian", "triangle", "colour", "alpha", "ke", "ka", "kd", "ks", "shininess"});
        const int shapes = int(rr.has("box")) + int(rr.has("gaussian")) + int(rr.has("triangle"));
        if (shapes != 1) throw FormatError(source + ": " + path + ": expected exactly one of box, gaussian, triangle");
        JointRegion region;
        region.point.alpha = 1.0f;
        readMaterialFields(rr, region.point);
        const char* shape = rr.has("box") ? "box" : rr.has("gaussian") ? "gaussian" : "triangle";
        Reader sr(rr.at(shape), rr.where(shape), source, {"min", "max", "centre", "sigma", "corners"});
        if (sr.has("min")) region.lo = readJointPoint(sr, "min", n, -inf);
        if (sr.has("max")) region.hi = readJointPoint(sr, "max", n, inf);
        if (rr.has("box")) {
            if (sr.has("centre") || sr.has("sigma") || sr.has("corners")) throw FormatError(source + ": " + sr.where("min") + ": a box takes min and max only");
            if (!sr.has("min") && !sr.has("max")) throw FormatError(source + ": " + rr.where("box") + ": needs min, max or both");
        } else if (rr.has("gaussian")) {
            region.shape = JointRegion::Shape::Gaussian;
            if (!sr.has("centre") || !sr.has("sigma") || sr.has("corners")) throw FormatError(source + ": " + rr.where("gaussian") + ": needs centre and sigma");
            region.centre = readJointPoint(sr, "centre", n, 0.0f);
            region.sigma = readJointPoint(sr, "sigma", n, 0.0f);
        } else {
            region.shape = JointRegion::Shape::Triangle;
            if (!sr.has("corners") || sr.has("centre") || sr.has("sigma")) throw FormatError(source + ": " + rr.where("triangle") + ": needs corners");
            const json& c = sr.at("corners");
            if (!c.is_array() || c.size() != 3) sr.fail(sr.where("corners"), "expected 3 corners in the plane of the first two axes", c);
            for (size_t v = 0; v < 3; ++v) {
                const json& p = c[v];
                if (!p.is_array() || p.size() != 2 || !p[0].is_number() || !p[1].is_number()) {
                    sr.fail(sr.where("corners") + "[" + std::to_string(v) + "]", "expected [x, y]", p);
                }
                region.corners[v] = {float(p[0].get<double>()), float(p[1].get<double>())};
            }
        }
        out.regions.push_back(region);
    }
    return out;
}

void readFusion(const json& j, const std::string& source, FusionSpec& f)
{
    Reader r(j, "fusion", source, {"mode", "inputs", "weights", "transfer_function", "joint"});
    f.mode = parseFusionMode(r.choice("mode", "mf", "pf", "pgf", "mf", "sf", "cf", "image"));
    if (!r.has("inputs")) throw FormatError(source + ": fusion.inputs: missing (1 to " + std::to_string(kMaxInputs) + " modalities)");
    const json& arr = r.at("inputs");
    if (!arr.is_array() || arr.empty() || arr.size() > kMaxInputs) {
        r.fail("fusion.inputs", "expected an array of 1 to " + std::to_string(kMaxInputs) + " inputs", arr);
    }
    for (size_t i = 0; i < arr.size(); ++i) {
        const std::string path = "fusion.inputs[" + std::to_string(i) + "]";
        Reader ir(arr[i], path, source, {"modality", "window", "transfer_function", "clip"});
        FusionInput in;
        if (!ir.has("modality")) throw FormatError(source + ": " + path + ".modality: missing");
        in.modality = ir.string("modality", "");
        for (const FusionInput& other : f.inputs) {
            if (other.modality == in.modality) throw ValueError(source + ": " + path + ".modality: '" + in.modality + "' is already an input");
        }
        if (ir.has("window")) {
            const auto w = ir.numbers("window", 2, 2);
            if (!(w[1] > w[0])) throw ValueError(source + ": " + path + ".window: expected lo < hi");
            in.windowGiven = true;
            in.windowLo = w[0];
            in.windowHi = w[1];
        }
        if (ir.has("transfer_function")) readClassification(ir.at("transfer_function"), path + ".transfer_function", source, in.classification);
        if (ir.has("clip")) in.clip = readClip(ir.at("clip"), path + ".clip", source);
        f.inputs.push_back(in);
    }
    auto inputIndex = [&](const Reader& cr) {
        const std::string name = cr.string("modality", "");
        for (size_t i = 0; i < f.inputs.size(); ++i) if (f.inputs[i].modality == name) return int(i);
        throw ValueError(source + ": " + cr.where("modality") + ": '" + name + "' is not one of the fusion's inputs");
    };
    if (r.has("weights")) {
        Reader wr(r.at("weights"), "fusion.weights", source, {"constant", "rules", "otherwise", "table", "opacity"});
        WeightFunction& w = f.weights;
        const int given = int(wr.has("constant")) + int(wr.has("rules")) + int(wr.has("table")) + int(wr.has("opacity"));
        if (given != 1) throw FormatError(source + ": fusion.weights: expected exactly one of constant, rules, table, opacity");
        if (wr.has("constant")) {
            w.kind = WeightFunction::Kind::Constant;
            w.constant = readWeights(wr, "constant");
        } else if (wr.has("rules")) {
            w.kind = WeightFunction::Kind::Rules;
            const json& rules = wr.at("rules");
            if (!rules.is_array() || rules.empty()) wr.fail("fusion.weights.rules", "expected a non-empty array", rules);
            for (size_t k = 0; k < rules.size(); ++k) {
                const std::string rp = "fusion.weights.rules[" + std::to_string(k) + "]";
                Reader rr(rules[k], rp, source, {"if", "weights"});
                if (!rr.has("if") || !rr.has("weights")) throw FormatError(source + ": " + rp + ": needs if and weights");
                WeightRule rule;
                const json& conds = rr.at("if");
                if (!conds.is_array() || conds.empty()) rr.fail(rp + ".if", "expected a non-empty array", conds);
                for (size_t c = 0; c < conds.size(); ++c) {
                    Reader cr(conds[c], rp + ".if[" + std::to_string(c) + "]", source,
                              {"modality", "above", "below", "gradient_above", "gradient_below", "ids"});
                    if (!cr.has("modality")) throw FormatError(source + ": " + cr.where("modality") + ": missing");
                    WeightCondition cond;
                    cond.input = inputIndex(cr);
                    cond.above = cr.number("above", cond.above);
                    cond.below = cr.number("below", cond.below);
                    cond.gradientAbove = cr.number("gradient_above", cond.gradientAbove);
                    cond.gradientBelow = cr.number("gradient_below", cond.gradientBelow);
                    if (cr.has("ids")) for (double id : cr.numbers("ids", 1, 100000)) cond.ids.push_back(int(id));
                    rule.conditions.push_back(cond);
                }
                rule.weights = readWeights(rr, "weights");
                w.rules.push_back(rule);
            }
            if (!wr.has("otherwise")) throw FormatError(source + ": fusion.weights.otherwise: missing (weights where no rule holds)");
            w.otherwise = readWeights(wr, "otherwise");
        } else if (wr.has("table")) {
            w.kind = WeightFunction::Kind::Table;
            Reader tr(wr.at("table"), "fusion.weights.table", source, {"modality", "points"});
            if (!tr.has("modality") || !tr.has("points")) throw FormatError(source + ": fusion.weights.table: needs modality and points");
            w.tableInput = inputIndex(tr);
            const json& pts = tr.at("points");
            if (!pts.is_array() || pts.empty()) tr.fail("fusion.weights.table.points", "expected a non-empty array", pts);
            for (size_t k = 0; k < pts.size(); ++k) {
                Reader pr(pts[k], "fusion.weights.table.points[" + std::to_string(k) + "]", source, {"value", "weights"});
                if (!pr.has("value") || !pr.has("weights")) throw FormatError(source + ": " + pr.where("value") + ": needs value and weights");
                w.tableValues.push_back(float(pr.number("value", 0.0)));
                w.tableWeights.push_back(readWeights(pr, "weights"));
            }
        } else {
            if (!wr.boolean("opacity", true)) throw ValueError(source + ": fusion.weights.opacity: expected true");
            w.kind = WeightFunction::Kind::Opacity;
        }
    }
    if (r.has("transfer_function")) {
        if (f.mode != FusionMode::Property) {
            throw ValueError(source + ": fusion.transfer_function: only property fusion (pf) classifies a fused property; "
                             "give each input its own transfer_function");
        }
        readClassification(r.at("transfer_function"), "fusion.transfer_function", source, f.fused);
        f.fusedGiven = true;
    }
    if (r.has("joint")) {
        if (f.mode != FusionMode::PropertyGradient) {
            throw ValueError(source + ": fusion.joint: a joint transfer function classifies property-and-gradient fusion "
                             "(mode pgf), got mode " + fusionModeName(f.mode));
        }
        f.joint = readJoint(r.at("joint"), source, inputIndex);
        f.joint->validate(f.inputs.size(), {}, source + ": fusion.joint");
    }
    f.weights.validate(f.inputs.size(), f.mode, source + ": fusion.weights");
}

} // namespace

namespace {

/// @brief Parse JSON text, refusing a key given twice in one object (nlohmann keeps the
/// last one silently, so a typo'd copy would override the intended field).
json parseJson(const std::string& text, const std::string& source)
{
    std::vector<std::set<std::string>> keys;
    const json::parser_callback_t refuseDuplicates = [&](int depth, json::parse_event_t event, json& parsed) {
        if (event == json::parse_event_t::object_start) {
            keys.emplace_back();
        } else if (event == json::parse_event_t::object_end) {
            if (!keys.empty()) keys.pop_back();
        } else if (event == json::parse_event_t::key && !keys.empty()) {
            const std::string key = parsed.get<std::string>();
            if (!keys.back().insert(key).second) {
                throw FormatError(source + ": duplicate key \"" + key + "\" in one JSON object (at depth "
                    + std::to_string(depth) + "): give each field once");
            }
        }
        return true;
    };
    try {
        return json::parse(text, refuseDuplicates);
    } catch (const json::exception& e) {  // parse errors, and numbers out of range
        throw FormatError(source + ": not valid JSON: " + e.what());
    }
}

} // namespace

void RendererOptions::set(const std::string& key, const std::string& text)
{
    mValues[key] = parseJson(text, mWhere + "." + key).dump();
}

namespace {

/// A one-field object holding option @a key of @a values, for a Reader to check.
json optionObject(const std::map<std::string, std::string>& values, const std::string& key)
{
    json obj = json::object();
    const auto it = values.find(key);
    if (it != values.end()) obj[key] = json::parse(it->second);
    return obj;
}

/// @a where is "file: renderer": a Reader's source and path.
std::pair<std::string, std::string> splitWhere(const std::string& where)
{
    const size_t colon = where.rfind(": ");
    if (colon == std::string::npos) return {"scene", where};
    return {where.substr(0, colon), where.substr(colon + 2)};
}

} // namespace

double RendererOptions::number(const std::string& key, double fallback, double lo, double hi) const
{
    const json obj = optionObject(mValues, key);
    const auto [source, path] = splitWhere(mWhere);
    return Reader(obj, path, source, {key.c_str()}).number(key.c_str(), fallback, lo, hi);
}

bool RendererOptions::boolean(const std::string& key, bool fallback) const
{
    const json obj = optionObject(mValues, key);
    const auto [source, path] = splitWhere(mWhere);
    return Reader(obj, path, source, {key.c_str()}).boolean(key.c_str(), fallback);
}

std::string RendererOptions::string(const std::string& key, const std::string& fallback,
                                    const std::vector<std::string>& choices) const
{
    const json obj = optionObject(mValues, key);
    const auto [source, path] = splitWhere(mWhere);
    const std::string v = Reader(obj, path, source, {key.c_str()}).string(key.c_str(), fallback);
    if (choices.empty() || std::find(choices.begin(), choices.end(), v) != choices.end()) return v;
    std::string list;
    for (const std::string& c : choices) list += (list.empty() ? "" : ", ") + c;
    throw ValueError(mWhere + "." + key + ": expected one of " + list + ", got '" + v + "'");
}

void RendererOptions::expectOnly(const std::vector<std::string>& known, const std::string& renderer) const
{
    for (const auto& kv : mValues) {
        if (std::find(known.begin(), known.end(), kv.first) != known.end()) continue;
        std::string list = "name, step, blend, early_termination, opacity_unit_mm, depth_threshold";
        for (const std::string& k : known) list += ", " + k;
        throw FormatError(mWhere + "." + kv.first + ": unknown field for renderer '" + renderer + "' (expected one of " +
                          list + ")");
    }
}

void RenderSettings::validate() const
{
    if (!(step >= 1e-3 && step <= 16.0)) throw ValueError("renderer.step: expected 0.001 to 16 voxels, got " + std::to_string(step));
    if (!(earlyTermination > 0.0f && earlyTermination <= 1.0f)) throw ValueError("renderer.early_termination: expected (0, 1]");
    if (!(opacityUnitMm > 0.0f)) throw ValueError("renderer.opacity_unit_mm: expected > 0");
    if (!(depthThreshold > 0.0f && depthThreshold <= 1.0f)) throw ValueError("renderer.depth_threshold: expected (0, 1]");
}

void Scene::validate() const
{
    settings.validate();
    if (width < 1 || height < 1 || width > 32768 || height > 32768) {
        throw ValueError("image size must be 1..32768 pixels, got " + std::to_string(width) + "x" + std::to_string(height));
    }
    if (!(surfaceLo >= 0.0f && surfaceHi > surfaceLo)) throw ValueError("shading.surface_gradient: expected 0 <= lo < hi");
    if (renderer.empty()) throw ValueError("renderer.name: expected a renderer name, got an empty string");
    if (fusion) {
        if (fusion->inputs.empty() || fusion->inputs.size() > kMaxInputs) {
            throw ValueError("fusion: expected 1 to " + std::to_string(kMaxInputs) + " inputs, got " + std::to_string(fusion->inputs.size()));
        }
        fusion->weights.validate(fusion->inputs.size(), fusion->mode, "fusion.weights");
        if (fusion->joint) {
            if (fusion->mode != FusionMode::PropertyGradient) {
                throw ValueError(std::string("fusion.joint: a joint transfer function classifies pgf, got mode ") +
                                 fusionModeName(fusion->mode));
            }
            fusion->joint->validate(fusion->inputs.size(), {}, "fusion.joint");
        }
        if (settings.blend != BlendMode::Composite) throw ValueError("fusion: renders by composition only (renderer.blend)");
    }
}

Scene defaultScene()
{
    Scene s;
    Light key;
    key.direction = openvdb::Vec3d(0.4, -0.5, 1.0).unit();  // from upper left, into the scene
    s.lighting.lights.push_back(key);
    s.lighting.ambient = openvdb::Vec3s(1.0f);
    s.lightInCameraFrame.push_back(true);
    return s;
}

Scene parseScene(const std::string& text, const std::string& source)
{
    const json j = parseJson(text, source);
    Scene s = defaultScene();
    Reader r(j, "", source, {"comment", "modality", "transfer_function", "shading", "lights", "ambient", "camera", "image", "renderer", "fusion",
                                  "pipeline", "clip"});
    r.string("comment", "");  // free text for the reader of the file: checked to be a string, unused
    s.modality = r.string("modality", "");
    if (r.has("transfer_function")) readClassification(r.at("transfer_function"), "transfer_function", source, s.classification);
    if (r.has("shading")) {
        Reader sr(r.at("shading"), "shading", source, {"model", "surface_gradient"});
        s.shading = sr.choice("model", "surface-and-volume", "volume", "surface-and-volume") == "volume"
            ? ShadingModel::Volume : ShadingModel::SurfaceAndVolume;
        if (sr.has("surface_gradient")) {
            const auto g = sr.numbers("surface_gradient", 2, 2, 0.0);
            s.surfaceLo = float(g[0]);
            s.surfaceHi = float(g[1]);
            if (!(s.surfaceHi > s.surfaceLo)) throw ValueError(source + ": shading.surface_gradient: expected lo < hi");
        }
    }
    if (r.has("ambient")) s.lighting.ambient = r.colour("ambient", s.lighting.ambient);
    if (r.has("lights")) {
        const json& arr = r.at("lights");
        if (!arr.is_array()) r.fail("lights", "expected an array", arr);
        s.lighting.lights.clear();
        s.lightInCameraFrame.clear();
        for (size_t i = 0; i < arr.size(); ++i) {
            Reader lr(arr[i], "lights[" + std::to_string(i) + "]", source,
                      {"type", "direction", "position", "colour", "intensity", "frame"});
            Light l;
            l.type = lr.choice("type", "directional", "directional", "point") == "point" ? Light::Type::Point
                                                                                         : Light::Type::Directional;
            const bool camera = lr.choice("frame", "camera", "camera", "world") == "camera";
            if (l.type == Light::Type::Directional) {
                const openvdb::Vec3d d = lr.vec3("direction", openvdb::Vec3d(0, 0, 1));
                if (d.length() < 1e-9) throw ValueError(source + ": " + lr.where("direction") + ": must not be zero");
                l.direction = d.unit();
            } else {
                l.position = lr.vec3("position", openvdb::Vec3d(0.0));
            }
            l.colour = lr.colour("colour", l.colour);
            l.intensity = float(lr.number("intensity", 1.0, 0.0, 1000.0));
            s.lighting.lights.push_back(l);
            s.lightInCameraFrame.push_back(camera);
        }
    }
    if (r.has("camera")) {
        Reader cr(r.at("camera"), "camera", source,
                  {"view", "azimuth", "elevation", "distance", "eye", "target", "up", "projection", "fov", "height", "fit"});
        CameraSpec& c = s.camera;
        if (cr.has("view")) {
            c.view = cr.choice("view", "", "anterior", "posterior", "left", "right", "superior", "inferior");
        }
        c.azimuth = cr.number("azimuth", c.azimuth, -360.0, 360.0);
        c.elevation = cr.number("elevation", c.elevation, -90.0, 90.0);
        c.distance = cr.number("distance", c.distance, 0.0);
        if (cr.has("eye")) c.eye = cr.vec3("eye", {});
        if (cr.has("target")) c.target = cr.vec3("target", {});
        if (cr.has("up")) c.up = cr.vec3("up", {});
        if (c.eye.has_value() != c.target.has_value()) {
            throw FormatError(source + ": camera: eye and target go together");
        }
        c.orthographic = cr.choice("projection", "perspective", "perspective", "orthographic") == "orthographic";
        c.fov = cr.number("fov", c.fov, 1e-3, 179.0);
        c.orthoHeight = cr.number("height", c.orthoHeight, 0.0);
        c.fit = cr.choice("fit", "visible", "visible", "study") == "study" ? CameraSpec::Fit::Study : CameraSpec::Fit::Visible;
    }
    if (r.has("image")) {
        Reader ir(r.at("image"), "image", source, {"width", "height", "background", "aov"});
        s.aov = ir.boolean("aov", s.aov);
        s.width = ir.integer("width", s.width, 1, 32768);
        s.height = ir.integer("height", s.height, 1, 32768);
        if (ir.has("background")) {
            const auto b = ir.numbers("background", 3, 4, 0.0, 1.0);
            s.background = openvdb::Vec4s(float(b[0]), float(b[1]), float(b[2]), b.size() == 4 ? float(b[3]) : 1.0f);
        }
    }
    if (r.has("renderer")) {
        // The common fields are read here; the renderer's own go to it unread
        // (Renderer::configure() parses them).
        const json& block = r.at("renderer");
        json common = json::object();
        s.rendererOptions = RendererOptions(source + ": renderer");
        if (block.is_object()) {
            static const std::set<std::string> kCommon{"name", "step", "blend", "early_termination", "opacity_unit_mm",
                                                       "depth_threshold"};
            for (auto it = block.begin(); it != block.end(); ++it) {
                if (kCommon.count(it.key())) common[it.key()] = it.value();
                else s.rendererOptions.set(it.key(), it.value().dump());
            }
        }
        Reader rr(block.is_object() ? common : block, "renderer", source,
                  {"name", "step", "blend", "early_termination", "opacity_unit_mm", "depth_threshold"});
        s.renderer = rr.string("name", s.renderer);
        RenderSettings& rc = s.settings;
        rc.step = rr.number("step", rc.step, 1e-3, 16.0);
        const std::string blend = rr.choice("blend", "composite", "composite", "mip", "minip", "average");
        rc.blend = blend == "mip" ? BlendMode::Maximum : blend == "minip" ? BlendMode::Minimum
                 : blend == "average" ? BlendMode::Average : BlendMode::Composite;
        rc.earlyTermination = float(rr.number("early_termination", rc.earlyTermination, 1e-3, 1.0));
        rc.opacityUnitMm = float(rr.number("opacity_unit_mm", rc.opacityUnitMm, 1e-6));
        rc.depthThreshold = float(rr.number("depth_threshold", rc.depthThreshold, 1e-3, 1.0));
    }
    if (r.has("fusion")) {
        s.fusion.emplace();
        readFusion(r.at("fusion"), source, *s.fusion);
    }
    if (r.has("clip")) s.clip = readClip(r.at("clip"), "clip", source);
    s.pipeline = r.choice("pipeline", "full", "full", "intermediate") == "intermediate" ? Scene::Pipeline::Intermediate
                                                                                        : Scene::Pipeline::Full;
    s.validate();
    return s;
}

Scene loadScene(const std::string& path)
{
    std::ifstream in(path);
    if (!in) throw IoError(path + ": cannot open scene file");
    std::stringstream ss;
    ss << in.rdbuf();
    return parseScene(ss.str(), path);
}

const Modality& sceneModality(const Scene& scene, const Study& study)
{
    if (study.empty()) throw ValueError("the study has no modalities to render");
    return scene.modality.empty() ? study[0] : study.at(scene.modality);
}

Lighting resolveLighting(const Scene& scene, const Camera& camera)
{
    Lighting out = scene.lighting;
    for (size_t i = 0; i < out.lights.size(); ++i) {
        if (i < scene.lightInCameraFrame.size() && scene.lightInCameraFrame[i]) {
            Light& l = out.lights[i];
            const openvdb::Vec3d d = l.direction;
            l.direction = (d.x() * camera.right() + d.y() * camera.up() + d.z() * camera.forward()).unit();
            if (l.type == Light::Type::Point) {
                const openvdb::Vec3d p = l.position;
                l.position = camera.eye() + p.x() * camera.right() + p.y() * camera.up() + p.z() * camera.forward();
            }
        }
    }
    return out;
}

Classifier resolveClassifier(const Scene& scene, const Modality& m)
{
    return resolveClassifier(scene.classification, m);
}

Classifier resolveFusedClassifier(const FusionSpec& fusion)
{
    ClassificationSpec spec = fusion.fused;
    if (!fusion.fusedGiven) spec.preset = "grey";
    if (spec.kind == ClassificationSpec::Kind::Labels) throw ValueError("fusion.transfer_function: a fused property takes no label table");
    // The fused property lives on [0, 1]: absolute and relative coincide.
    ClassifiedGrid fused;
    fused.name = "fused";
    return resolveClassifier(spec, fused);
}

std::pair<double, double> fusionWindow(const FusionInput& input, const Modality& m)
{
    if (input.windowGiven) return {input.windowLo, input.windowHi};
    const auto [lo, hi] = m.valueRange();
    return {lo, hi > lo ? hi : lo + 1.0};
}

} // namespace sparse
