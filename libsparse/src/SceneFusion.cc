// The fusion block of a scene: inputs, weights and the joint transfer function.
#include "SceneReader.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Image.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <limits>

namespace fs = std::filesystem;

namespace sparse::scene_json {

namespace {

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
                for (size_t k = 0; k < 2; ++k) {
                    const double v = range[a][k].get<double>();
                    if (!(std::abs(v) <= double(std::numeric_limits<float>::max()))) {
                        throw FormatError(source + ": fusion.joint.range[" + std::to_string(a) + "][" + std::to_string(k) +
                                          "]: expected a bound within single precision (|x| <= 3.4e+38), got " + formatNumber(v));
                    }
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

} // namespace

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
        Reader ir(arr[i], path, source, {"modality", "window", "transfer_function", "clip", "surface"});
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
        if (ir.has("surface")) readSurfaceMaterial(ir.at("surface"), path + ".surface", source, in.surface);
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

} // namespace sparse::scene_json
