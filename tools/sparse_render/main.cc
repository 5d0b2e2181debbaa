// sparse_render: render a study with a JSON scene (command-line flags override the common
// fields) to EXR, PNG or JPEG.
#include "ToolSupport.h"

#include <sparse/Exceptions.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/Version.h>
#include <sparse/raycast/Raycaster.h>

#include <cctype>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <unistd.h>

namespace fs = std::filesystem;
using namespace sparse;

#include <sstream>

namespace {

/// Marks an angle not given on the command line.
constexpr double kUnset = 1e9;

struct Settings
{
    std::string study, scene, output;
    std::string modality, view, size, tf, blend, shading, projection, fusion, fuse;
    double step = 0.0, azimuth = kUnset, elevation = kUnset;
    bool force = false, verbose = false, quiet = false;
    int threads = 0;
};

void parseSize(const std::string& text, int& w, int& h)
{
    const auto x = text.find('x');
    size_t used1 = 0, used2 = 0;
    try {
        if (x == std::string::npos) throw std::invalid_argument("no x");
        w = std::stoi(text.substr(0, x), &used1);
        h = std::stoi(text.substr(x + 1), &used2);
    } catch (const std::exception&) {
        used1 = 0;
    }
    if (used1 == 0 || used1 != x || used2 != text.size() - x - 1 || w < 1 || h < 1 || w > 32768 || h > 32768) {
        throw tool::UsageError("--size: expected WIDTHxHEIGHT (e.g. 512x512), got '" + text + "'");
    }
}

int run(int argc, char** argv)
{
    Settings st;
    CLI::App app("sparse_render " SPARSE_VERSION_STRING ": render a sparse study to an image\n"
                 "usage: sparse_render STUDY.vdb -o IMAGE.{png,exr,jpg} [--scene SCENE.json] [overrides]",
                 "sparse_render");
    app.add_option("study", st.study, "study file (.vdb)")->required();
    app.add_option("-o,--output", st.output, "image to write: .png, .jpg (8-bit sRGB) or .exr (half RGBA + Z)")->required();
    app.add_option("-s,--scene", st.scene, "JSON scene file (every field has a default)");
    app.add_option("-m,--modality", st.modality, "modality to render (default: the scene's, else the first)");
    app.add_option("--fusion", st.fusion, "fusion mode: pf, pgf, mf, sf, cf or image (the scene's inputs, or --fuse)");
    app.add_option("--fuse", st.fuse, "fuse these modalities (comma-separated), default transfer functions, equal weights");
    app.add_option("--view", st.view, "anterior, posterior, left, right, superior or inferior");
    app.add_option("--azimuth", st.azimuth, "orbit azimuth in degrees (0 = anterior, 90 = left)");
    app.add_option("--elevation", st.elevation, "orbit elevation in degrees");
    app.add_option("--size", st.size, "image size WIDTHxHEIGHT");
    app.add_option("--step", st.step, "sample step in voxels of the finest grid");
    app.add_option("--tf", st.tf, "transfer-function preset: ct-bone, ct-skin, mr-skin, mr-brain, hot-metal, grey");
    app.add_option("--blend", st.blend, "composite, mip, minip or average");
    app.add_option("--shading", st.shading, "volume or surface-and-volume");
    app.add_option("--projection", st.projection, "perspective or orthographic");
    app.add_flag("--force", st.force, "overwrite an existing output image");
    app.add_flag("-v,--verbose", st.verbose, "print a timing breakdown and the samples taken");
    app.add_flag("-q,--quiet", st.quiet, "print nothing on success");
    app.add_option("--threads", st.threads, "worker threads (0 = all cores)");
    app.set_version_flag("--version", SPARSE_VERSION_STRING);
    if (!tool::parseArgs(app, std::vector<std::string>(argv + 1, argv + argc))) return tool::kOk;

    if (tool::samePath(st.output, st.study) || (!st.scene.empty() && tool::samePath(st.output, st.scene))) {
        throw tool::UsageError("output " + st.output + " is also an input: refusing to write over it");
    }
    std::error_code ec;
    if (fs::exists(st.output, ec) && !st.force) {
        throw IoError(st.output + ": output exists; use --force to overwrite it");
    }
    auto threadLimit = tool::limitThreads(st.threads);
    tool::PhaseTimer timer;

    // Scene first: a bad scene fails before the study is loaded.
    Scene scene = st.scene.empty() ? defaultScene() : loadScene(st.scene);
    if (!st.modality.empty()) scene.modality = st.modality;
    if (!st.fuse.empty()) {
        FusionSpec f;
        if (scene.fusion) f.mode = scene.fusion->mode;
        std::stringstream names(st.fuse);
        for (std::string name; std::getline(names, name, ',');) {
            if (name.empty()) throw tool::UsageError("--fuse: expected NAME,NAME,..., got '" + st.fuse + "'");
            FusionInput in;
            in.modality = name;
            f.inputs.push_back(in);
        }
        if (f.inputs.size() > 8) throw tool::UsageError("--fuse: at most 8 modalities, got " + std::to_string(f.inputs.size()));
        scene.fusion = f;
    }
    if (!st.fusion.empty()) {
        if (!scene.fusion) throw tool::UsageError("--fusion: the scene has no fusion block; name the modalities with --fuse");
        try {
            scene.fusion->mode = parseFusionMode(st.fusion);
        } catch (const ValueError& e) {
            throw tool::UsageError(std::string("--fusion: ") + e.what());
        }
    }
    if (!st.view.empty()) {
        Camera::namedView(st.view, openvdb::Vec3d(0), 1.0);  // validates the name
        scene.camera.view = st.view;
        scene.camera.eye.reset();
        scene.camera.target.reset();
    }
    if (st.azimuth != kUnset || st.elevation != kUnset) {
        scene.camera.view.clear();
        scene.camera.eye.reset();
        scene.camera.target.reset();
        if (st.azimuth != kUnset) scene.camera.azimuth = st.azimuth;
        if (st.elevation != kUnset) scene.camera.elevation = st.elevation;
    }
    if (!st.size.empty()) parseSize(st.size, scene.width, scene.height);
    if (st.step != 0.0) scene.raycast.step = st.step;
    if (!st.tf.empty()) {
        makePreset(st.tf, 0.0, 1.0);  // validates the name
        scene.classification = ClassificationSpec{};
        scene.classification.preset = st.tf;
    }
    if (!st.blend.empty()) {
        if (st.blend == "composite") scene.raycast.blend = BlendMode::Composite;
        else if (st.blend == "mip") scene.raycast.blend = BlendMode::Maximum;
        else if (st.blend == "minip") scene.raycast.blend = BlendMode::Minimum;
        else if (st.blend == "average") scene.raycast.blend = BlendMode::Average;
        else throw tool::UsageError("--blend: expected composite, mip, minip or average, got '" + st.blend + "'");
    }
    if (!st.shading.empty()) {
        if (st.shading == "volume") scene.shading = ShadingModel::Volume;
        else if (st.shading == "surface-and-volume") scene.shading = ShadingModel::SurfaceAndVolume;
        else throw tool::UsageError("--shading: expected volume or surface-and-volume, got '" + st.shading + "'");
    }
    if (!st.projection.empty()) {
        if (st.projection != "perspective" && st.projection != "orthographic") {
            throw tool::UsageError("--projection: expected perspective or orthographic, got '" + st.projection + "'");
        }
        scene.camera.orthographic = st.projection == "orthographic";
    }
    scene.validate();
    {
        // Refuse an unknown output format before any work.
        std::string ext = fs::path(st.output).extension().string();
        for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
        if (ext != ".png" && ext != ".exr" && ext != ".jpg" && ext != ".jpeg") {
            throw tool::UsageError("output " + st.output + ": expected a .png, .jpg or .exr file name");
        }
    }

    const Study study = Study::load(st.study);
    sceneModality(scene, study);  // unknown modality: one clear error before rendering
    const double loadSeconds = timer.lap();

    raycast::Raycaster renderer;
    RenderStats stats;
    ProgressFn progress;
    const bool bar = !st.quiet && ::isatty(2);
    int lastPercent = -1;
    if (bar) {
        progress = [&](double fraction) {
            const int percent = int(fraction * 100.0);
            if (percent == lastPercent) return;
            lastPercent = percent;
            const int filled = percent / 5;
            std::fprintf(stderr, "\rrendering [%.*s%*s] %3d%%", filled, "####################", 20 - filled, "", percent);
            std::fflush(stderr);
        };
    }
    const Image image = renderer.render(study, scene, &stats, progress);
    if (bar) std::fprintf(stderr, "\n");
    timer.lap();
    image.write(st.output, scene.background, st.force, scene.raycast.blend != BlendMode::Composite);
    const double writeSeconds = timer.lap();

    if (st.verbose) {
        std::fprintf(stderr,
                     "load %.3f s, setup %.3f s, render %.3f s, write %.3f s\n"
                     "rays %llu (%llu hit), samples %llu (%.1f per hit ray)\n",
                     loadSeconds, stats.setupSeconds, stats.renderSeconds, writeSeconds,
                     (unsigned long long)stats.rays, (unsigned long long)stats.raysHit,
                     (unsigned long long)stats.samples,
                     stats.raysHit ? double(stats.samples) / double(stats.raysHit) : 0.0);
    }
    if (!st.quiet) std::cout << "wrote " << st.output << " (" << scene.width << "x" << scene.height << ")\n";
    return tool::kOk;
}

} // namespace

int main(int argc, char** argv)
{
    return tool::runTool("sparse_render", [&] { return run(argc, argv); });
}
