// sparse_info: describe a study: per modality grid type, dims, voxel size, transform, world
// box, active voxels, memory, value range and metadata (surfaces: area and enclosed volume); which modalities overlap, how much;
// and, with --histogram2d, the joint histogram of two modalities as an image.
#include "ToolSupport.h"

#include <sparse/Exceptions.h>
#include <sparse/JointHistogram.h>
#include <sparse/Resources.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/Surface.h>
#include <sparse/Version.h>
#include <sparse/io/ScanReader.h>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <optional>
#include <sstream>

using namespace sparse;
using nlohmann::json;

namespace {

struct Settings
{
    std::string study;
    std::vector<std::string> modalities;
    bool json = false;
    bool noOverlap = false;
    int threads = 0;
    std::string histogram;  ///< "A,B"
    std::string output, scene;
    int bins = 256;
    bool logScale = false, force = false;
};

/// The joint histogram of the two modalities of @a st.histogram, drawn to st.output with the
/// joint function of st.scene over it (and that fusion's windows on its axes).
int writeHistogram(const Settings& st, const Study& study)
{
    const size_t comma = st.histogram.find(',');
    if (comma == std::string::npos || st.histogram.find(',', comma + 1) != std::string::npos) {
        throw ValueError("--histogram2d: expected two modalities as A,B, got '" + st.histogram + "'");
    }
    if (st.output.empty()) throw ValueError("--histogram2d: needs -o IMAGE.{png,exr,jpg}");
    const Modality& a = study.at(st.histogram.substr(0, comma));
    const Modality& b = study.at(st.histogram.substr(comma + 1));
    std::optional<Scene> scene;
    if (!st.scene.empty()) scene = loadScene(st.scene);
    // No output over a file this run reads: the study, the scene, the scene's lookup image.
    std::vector<std::string> inputs = {st.study, st.scene};
    if (scene && scene->fusion && scene->fusion->joint && scene->fusion->joint->lookup) inputs.push_back(scene->fusion->joint->lookup->path);
    for (const std::string& in : inputs) {
        if (!in.empty() && tool::samePath(st.output, in)) {
            throw tool::UsageError("--histogram2d: output " + st.output + " is also an input: refusing to write over it");
        }
    }
    // The scene's fusion windows, so that the axes are the joint function's coordinates.
    auto window = [&](const Modality& m, int& axis) -> std::optional<std::pair<double, double>> {
        axis = -1;
        if (!scene || !scene->fusion) return std::nullopt;
        const FusionSpec& f = *scene->fusion;
        for (size_t i = 0; i < f.inputs.size(); ++i) {
            if (f.inputs[i].modality != m.name()) continue;
            if (f.joint) {
                for (size_t k = 0; k < f.joint->axes.size(); ++k) {
                    if (f.joint->axes[k].input == int(i) && f.joint->axes[k].quantity == JointAxis::Quantity::Value) axis = int(k);
                }
            }
            if (m.voxelClass() != VoxelClass::Label) return fusionWindow(f.inputs[i], m);
        }
        return std::nullopt;
    };
    int axisA, axisB;
    const auto wa = window(a, axisA), wb = window(b, axisB);
    const JointHistogram h = jointHistogram(a, b, st.bins, wa, wb);
    const JointFunction* joint = scene && scene->fusion && scene->fusion->joint ? &*scene->fusion->joint : nullptr;
    drawJointHistogram(h, st.logScale, 512, joint, axisA, axisB).write(st.output, openvdb::Vec4s(0.0f), st.force);
    std::cout << "wrote " << st.output << ": " << a.name() << " x " << b.name() << ", " << st.bins << "x" << st.bins
              << " bins, " << h.samples << " points" << (joint ? ", the scene's joint regions drawn" : "") << "\n";
    return tool::kOk;
}

json vec3(const openvdb::Vec3d& v) { return json::array({v.x(), v.y(), v.z()}); }

json frameJson(const FrameInfo& f)
{
    json j = {{"index", f.index}, {"count", f.count}, {"text", f.describe()}};
    if (f.time) j["time_s"] = *f.time;
    if (f.duration) j["duration_s"] = *f.duration;
    if (f.echoTime) j["echo_time_s"] = *f.echoTime;
    if (f.bValue) j["b_value"] = *f.bValue;
    if (f.direction) j["gradient"] = vec3(*f.direction);
    if (!f.origin.empty()) j["from"] = f.origin;
    return j;
}

/// sparse_info --list-frames SCAN: the volumes of a scan file, from its header and sidecars.
int listFrames(const std::string& path, bool asJson)
{
    const io::ScanFrames frames = io::listFrames(path);
    json j = {{"file", path}, {"shape", frames.shape}, {"axis", frames.axis}, {"frames", json::array()}};
    for (const FrameInfo& f : frames.frames) j["frames"].push_back(frameJson(f));
    if (asJson) {
        std::cout << j.dump(2) << "\n";
        return tool::kOk;
    }
    const size_t n = frames.frames.size();
    std::cout << path << ": " << frames.shape << ", " << n << (n == 1 ? " volume" : " volumes")
              << (frames.axis.empty() ? "" : " along " + frames.axis) << "\n";
    if (n > 1) {
        for (const FrameInfo& f : frames.frames) std::cout << "  " << f.describe() << "\n";
    }
    return tool::kOk;
}

json describe(const Modality& m)
{
    json j;
    j["name"] = m.name();
    j["kind"] = kindName(m.kind());
    j["grid_type"] = m.grid()->type();
    const openvdb::Coord d = m.indexDims();
    j["index_dims"] = json::array({d.x(), d.y(), d.z()});
    j["voxel_size"] = vec3(m.voxelSize());
    const openvdb::Mat4d a = m.indexToWorld();
    json rows = json::array();
    for (int r = 0; r < 4; ++r) rows.push_back(json::array({a(r, 0), a(r, 1), a(r, 2), a(r, 3)}));
    j["index_to_world"] = rows;
    const openvdb::BBoxd wb = m.worldBBox();
    j["world_bbox"] = {{"min", vec3(wb.min())}, {"max", vec3(wb.max())}};
    const openvdb::CoordBBox ab = m.grid()->evalActiveVoxelBoundingBox();
    j["active_index_bbox"] = {{"min", {ab.min().x(), ab.min().y(), ab.min().z()}},
                              {"max", {ab.max().x(), ab.max().y(), ab.max().z()}}};
    j["active_voxels"] = m.activeVoxelCount();
    const std::uint64_t voxels = std::uint64_t(d.x()) * d.y() * d.z();
    j["active_fraction"] = voxels ? double(m.activeVoxelCount()) / double(voxels) : 0.0;
    j["memory_bytes"] = m.memoryBytes();
    openvdb::Index64 leaves = 0, tiles = 0;
    auto countNodes = [&](const auto& grid) {
        leaves = grid.tree().leafCount();
        tiles = grid.tree().activeTileCount();
    };
    switch (m.voxelClass()) {
    case VoxelClass::Scalar: countNodes(*m.gridAs<openvdb::FloatGrid>()); break;
    case VoxelClass::Label: countNodes(*m.gridAs<openvdb::Int32Grid>()); break;
    case VoxelClass::Colour: countNodes(*m.gridAs<openvdb::Vec3SGrid>()); break;
    }
    j["leaf_nodes"] = leaves;
    j["active_tiles"] = tiles;
    j["dense_float_bytes"] = voxels * 4u;
    const auto range = m.valueRange();
    j["value_range"] = json::array({range.first, range.second});
    if (m.voxelClass() == VoxelClass::Scalar) {
        const auto robust = m.robustRange();
        j["robust_range"] = json::array({robust.first, robust.second});
    }
    j["background"] = m.backgroundNote();
    j["nan_voxels"] = m.nanVoxelCount();
    if (m.isSurface()) {
        const SurfaceMeasures s = measureSurface(m);
        j["surface_area_mm2"] = s.area;
        j["enclosed_volume_mm3"] = s.volume;
    }
    j["units"] = m.units();
    j["source"] = m.sourceFile();
    if (const auto f = m.frame()) j["frame"] = frameJson(*f);
    const openvdb::Mat4d reg = m.registration();
    if (!reg.eq(openvdb::Mat4d::identity())) {
        json rr = json::array();
        for (int r = 0; r < 4; ++r) rr.push_back(json::array({reg(r, 0), reg(r, 1), reg(r, 2), reg(r, 3)}));
        j["registration"] = rr;
    }
    j["save_float_as_half"] = m.grid()->saveFloatAsHalf();
    return j;
}

std::string fmt(const char* f, double v)
{
    char buf[64];
    std::snprintf(buf, sizeof buf, f, v);
    return buf;
}

std::string fmtVec(const json& v, const char* f = "%.4g")
{
    std::string s;
    for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + fmt(f, v[i].get<double>());
    return s;
}

void printText(const json& info)
{
    std::cout << "study " << info["file"].get<std::string>() << ": " << info["modalities"].size()
              << " modalities, " << formatBytes(info["memory_bytes"]) << " in memory (dense float: "
              << formatBytes(info["dense_float_bytes"]) << ")\n";
    std::cout << "  world bbox (LPS mm): [" << fmtVec(info["world_bbox"]["min"], "%.1f") << "] .. ["
              << fmtVec(info["world_bbox"]["max"], "%.1f") << "]\n";
    for (const auto& m : info["modalities"]) {
        std::cout << "\n" << m["name"].get<std::string>() << " (" << m["kind"].get<std::string>() << ", "
                  << m["grid_type"].get<std::string>() << ")\n";
        const auto& d = m["index_dims"];
        std::cout << "  index dims     " << d[0] << " x " << d[1] << " x " << d[2] << "\n";
        std::cout << "  voxel size     " << fmtVec(m["voxel_size"]) << " mm\n";
        std::cout << "  index->world   ";
        for (int r = 0; r < 3; ++r) {
            std::cout << (r ? "                 " : "") << "[" << fmtVec(m["index_to_world"][r], "%9.4f") << "]\n";
        }
        std::cout << "  world bbox     [" << fmtVec(m["world_bbox"]["min"], "%.1f") << "] .. ["
                  << fmtVec(m["world_bbox"]["max"], "%.1f") << "] mm (voxel centres)\n";
        std::cout << "  active voxels  " << m["active_voxels"].get<std::uint64_t>() << " ("
                  << fmt("%.1f", 100.0 * m["active_fraction"].get<double>()) << "% of the grid)\n";
        std::cout << "  memory         " << formatBytes(m["memory_bytes"]) << " (dense float "
                  << formatBytes(m["dense_float_bytes"]) << "); " << m["leaf_nodes"].get<std::uint64_t>()
                  << " leaf nodes, " << m["active_tiles"].get<std::uint64_t>() << " active tiles\n";
        std::cout << "  value range    " << fmtVec(m["value_range"]) 
                  << (m["units"].get<std::string>().empty() ? "" : " " + m["units"].get<std::string>()) << "\n";
        if (m.contains("robust_range")) {
            std::cout << "  robust range   " << fmtVec(m["robust_range"]) << " (0.5th..99.5th percentile of the active voxels)\n";
        }
        if (!m["background"].get<std::string>().empty()) std::cout << "  background     " << m["background"].get<std::string>() << "\n";
        if (const auto nan = m["nan_voxels"].get<std::uint64_t>()) {
            std::cout << "  NaN voxels     " << nan << " (no data: inactive, left out of the value range)\n";
        }
        if (m.contains("surface_area_mm2")) {
            char line[160];
            std::snprintf(line, sizeof line, "  surface        area %.6g mm^2, enclosed volume %.6g mm^3 (%.6g mL)\n",
                          m["surface_area_mm2"].get<double>(), m["enclosed_volume_mm3"].get<double>(),
                          m["enclosed_volume_mm3"].get<double>() / 1000.0);
            std::cout << line;
        }
        if (!m["source"].get<std::string>().empty()) std::cout << "  source         " << m["source"].get<std::string>() << "\n";
        if (m.contains("frame")) std::cout << "  frame          " << m["frame"]["text"].get<std::string>() << "\n";
        if (m.contains("registration")) {
            std::cout << "  registration   ";
            for (int r = 0; r < 3; ++r) {
                std::cout << (r ? "                 " : "") << "[" << fmtVec(m["registration"][r], "%9.4f") << "]\n";
            }
        }
        if (m["save_float_as_half"].get<bool>()) std::cout << "  stored as      half float\n";
    }
    if (info.contains("overlaps") && !info["overlaps"].empty()) {
        std::cout << "\noverlaps in world space (bbox intersection; share of A's active voxels inside B's "
                     "field of view / on B's active voxels):\n";
        for (const auto& o : info["overlaps"]) {
            std::cout << "  " << o["a"].get<std::string>() << " & " << o["b"].get<std::string>() << ": "
                      << fmt("%.0f", o["bbox_volume_mm3"].get<double>() / 1000.0) << " cm^3 ("
                      << fmt("%.0f", 100 * o["bbox_fraction_a"].get<double>()) << "% of "
                      << o["a"].get<std::string>() << "'s box, "
                      << fmt("%.0f", 100 * o["bbox_fraction_b"].get<double>()) << "% of "
                      << o["b"].get<std::string>() << "'s); active "
                      << o["a"].get<std::string>() << " in " << o["b"].get<std::string>() << ": "
                      << fmt("%.1f", 100 * o["active_a_in_field_b"].get<double>()) << "% / "
                      << fmt("%.1f", 100 * o["active_a_on_active_b"].get<double>()) << "%, "
                      << o["b"].get<std::string>() << " in " << o["a"].get<std::string>() << ": "
                      << fmt("%.1f", 100 * o["active_b_in_field_a"].get<double>()) << "% / "
                      << fmt("%.1f", 100 * o["active_b_on_active_a"].get<double>()) << "%"
                      << (o["bbox_volume_mm3"].get<double>() > 0 ? "" : "  (disjoint)") << "\n";
        }
    }
}

int run(int argc, char** argv)
{
    Settings st;
    CLI::App app("sparse_info " SPARSE_VERSION_STRING ": describe a sparse study", "sparse_info");
    app.add_option("study", st.study, "study file (.vdb); with --list-frames, a scan file")->required();
    bool frames = false;
    app.add_flag("--list-frames", frames, "list the volumes (frames) of a 4-D or 5-D scan file with their times, "
                 "b-values and gradients, from its header and sidecars");
    app.add_option("-m,--modality", st.modalities, "describe only these modalities (repeatable)");
    app.add_flag("--json", st.json, "print JSON on stdout instead of text");
    app.add_flag("--no-overlap", st.noOverlap, "skip the overlap analysis");
    app.add_option("--threads", st.threads, "worker threads (0 = all cores)");
    app.add_option("--histogram2d", st.histogram,
                   "A,B: write the joint histogram of modalities A (horizontal) and B (vertical) over their overlap to -o");
    app.add_option("-o,--output", st.output, "--histogram2d: the image to write (.png, .jpg or .exr)");
    app.add_option("--bins", st.bins, "--histogram2d: bins per axis (2 to 4096, default 256)");
    app.add_flag("--log", st.logScale, "--histogram2d: log(1 + count) intensities");
    app.add_option("--scene", st.scene, "--histogram2d: draw this scene's joint transfer function over it (and use its fusion windows)");
    app.add_flag("--force", st.force, "--histogram2d: overwrite an existing image");
    std::string memoryLimit;
    tool::addMemoryLimitOption(app, memoryLimit);
    app.set_version_flag("--version", SPARSE_VERSION_STRING);
    if (!tool::parseArgs(app, std::vector<std::string>(argv + 1, argv + argc))) return tool::kOk;
    auto threadLimit = tool::limitThreads(st.threads);
    tool::applyMemoryLimit(memoryLimit);
    if (frames) return listFrames(st.study, st.json);

    const Study study = Study::load(st.study);
    if (!st.histogram.empty()) return writeHistogram(st, study);
    if (!st.output.empty() || !st.scene.empty()) throw ValueError("-o and --scene go with --histogram2d");
    std::vector<const Modality*> chosen;
    if (st.modalities.empty()) {
        for (const auto& m : study.modalities()) chosen.push_back(&m);
    } else {
        for (const auto& n : st.modalities) chosen.push_back(&study.at(n));
    }

    json info;
    info["file"] = st.study;
    info["modalities"] = json::array();
    std::uint64_t dense = 0;
    openvdb::BBoxd box;
    for (const Modality* m : chosen) {
        json j = describe(*m);
        dense += j["dense_float_bytes"].get<std::uint64_t>();
        info["modalities"].push_back(j);
        box.expand(m->worldBBox().min());
        box.expand(m->worldBBox().max());
    }
    info["memory_bytes"] = study.memoryBytes();
    info["dense_float_bytes"] = dense;
    info["world_bbox"] = {{"min", vec3(box.min())}, {"max", vec3(box.max())}};
    info["overlaps"] = json::array();
    if (!st.noOverlap) {
        for (size_t i = 0; i < chosen.size(); ++i) {
            for (size_t k = i + 1; k < chosen.size(); ++k) {
                const Overlap o = computeOverlap(*chosen[i], *chosen[k]);
                info["overlaps"].push_back({{"a", chosen[i]->name()}, {"b", chosen[k]->name()},
                    {"bbox_volume_mm3", o.bboxVolume}, {"bbox_fraction_a", o.bboxFractionA},
                    {"bbox_fraction_b", o.bboxFractionB}, {"active_a_in_field_b", o.activeInFieldA},
                    {"active_a_on_active_b", o.activeOnActiveA}, {"active_b_in_field_a", o.activeInFieldB},
                    {"active_b_on_active_a", o.activeOnActiveB}});
            }
        }
    }
    if (st.json) std::cout << info.dump(2) << "\n";
    else printText(info);
    return tool::kOk;
}

} // namespace

int main(int argc, char** argv)
{
    return tool::runTool("sparse_info", [&] { return run(argc, argv); });
}
