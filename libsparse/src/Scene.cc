#include "SceneReader.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

namespace sparse {

namespace scene_json {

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

void readSurfaceMaterial(const json& j, const std::string& path, const std::string& source, ControlPoint& p)
{
    Reader r(j, path, source, {"colour", "alpha", "ke", "ka", "kd", "ks", "shininess"});
    readMaterialFields(r, p);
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

} // namespace scene_json

using namespace scene_json;

namespace {

/// The fields of a scene's renderer block that every renderer reads (RenderSettings).
const std::vector<const char*> kCommonRendererFields{"name", "step", "blend", "early_termination", "opacity_unit_mm",
                                                     "depth_threshold", "jitter", "preintegration"};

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
        std::string list;
        for (const char* k : kCommonRendererFields) list += std::string(list.empty() ? "" : ", ") + k;
        for (const std::string& k : known) list += ", " + k;
        throw FormatError(mWhere + "." + kv.first + ": unknown field for renderer '" + renderer + "' (expected one of " +
                          list + ")");
    }
}

void RenderSettings::validate() const
{
    if (!(step >= 1e-3 && step <= 16.0)) throw ValueError("renderer.step: expected 0.001 to 16 voxels, got " + formatNumber(step));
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
                                  "pipeline", "clip", "surface"});
    r.string("comment", "");  // free text for the reader of the file: checked to be a string, unused
    s.modality = r.string("modality", "");
    if (r.has("transfer_function")) readClassification(r.at("transfer_function"), "transfer_function", source, s.classification);
    if (r.has("surface")) readSurfaceMaterial(r.at("surface"), "surface", source, s.surface);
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
            for (auto it = block.begin(); it != block.end(); ++it) {
                if (std::find(kCommonRendererFields.begin(), kCommonRendererFields.end(), it.key()) !=
                    kCommonRendererFields.end()) {
                    common[it.key()] = it.value();
                }
                else s.rendererOptions.set(it.key(), it.value().dump());
            }
        }
        Reader rr(block.is_object() ? common : block, "renderer", source, kCommonRendererFields);
        s.renderer = rr.string("name", s.renderer);
        RenderSettings& rc = s.settings;
        rc.step = rr.number("step", rc.step, 1e-3, 16.0);
        const std::string blend = rr.choice("blend", "composite", "composite", "mip", "minip", "average");
        rc.blend = blend == "mip" ? BlendMode::Maximum : blend == "minip" ? BlendMode::Minimum
                 : blend == "average" ? BlendMode::Average : BlendMode::Composite;
        rc.earlyTermination = float(rr.number("early_termination", rc.earlyTermination, 1e-3, 1.0));
        rc.opacityUnitMm = float(rr.number("opacity_unit_mm", rc.opacityUnitMm, 1e-6));
        rc.depthThreshold = float(rr.number("depth_threshold", rc.depthThreshold, 1e-3, 1.0));
        rc.jitter = rr.boolean("jitter", rc.jitter);
        rc.preintegration = rr.boolean("preintegration", rc.preintegration);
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

ControlPoint defaultSurfaceMaterial()
{
    ControlPoint p;
    p.colour = openvdb::Vec3s(0.9f, 0.8f, 0.7f);
    p.alpha = 1.0f;
    p.ke = 0.0f;
    p.ka = 0.15f;
    p.kd = 0.75f;
    p.ks = 0.3f;
    p.shininess = 30.0f;
    return p;
}

Scene surfacesAsFusion(const Scene& scene, const Study& study)
{
    if (scene.fusion || !sceneModality(scene, study).isSurface()) return scene;
    if (scene.settings.blend != BlendMode::Composite) {
        // A projection of signed distances shows nothing of the surface.
        const char* blend = scene.settings.blend == BlendMode::Maximum ? "mip" : scene.settings.blend == BlendMode::Minimum ? "minip" : "average";
        throw ValueError("renderer.blend: modality '" + sceneModality(scene, study).name() +
                         "' is a surface (a level set), drawn by composition only: expected composite, got " + blend);
    }
    Scene out = scene;
    FusionInput in;
    in.modality = sceneModality(scene, study).name();
    in.classification = scene.classification;
    in.surface = scene.surface;
    out.fusion.emplace();
    out.fusion->mode = FusionMode::Material;
    out.fusion->inputs.push_back(in);
    return out;
}

bool drawsSurfaces(const Scene& scene, const Study& study)
{
    if (!scene.fusion) return sceneModality(scene, study).isSurface();
    return std::any_of(scene.fusion->inputs.begin(), scene.fusion->inputs.end(),
                       [&](const FusionInput& in) { return study.at(in.modality).isSurface(); });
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
