// sparse_bench: benchmarks of the renderers (see bench/ for the side-by-side comparisons).
//
//   sparse_bench raycast STUDY.vdb [-m T1] [--size 512x512] [--step 0.5] [--frames 12]
//
// Renders a camera orbit (load excluded, per-modality setup reported apart) and prints ms
// per frame: min and median.
#include "ToolSupport.h"

#include <sparse/Exceptions.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/Version.h>
#include <sparse/raycast/Raycaster.h>

#include <algorithm>
#include <cstdio>
#include <iostream>

using namespace sparse;

namespace {

int run(int argc, char** argv)
{
    std::string study, modality, size = "512x512", tf, scenePath;
    double step = 0.5, elevation = 15.0;
    int frames = 12, threads = 0;
    bool json = false;
    CLI::App app("sparse_bench " SPARSE_VERSION_STRING ": renderer benchmarks", "sparse_bench");
    app.require_subcommand(1);
    CLI::App* rc = app.add_subcommand("raycast", "raycast a camera orbit; print ms per frame");
    rc->add_option("study", study, "study file (.vdb)")->required();
    rc->add_option("-m,--modality", modality, "modality (default: first)");
    rc->add_option("-s,--scene", scenePath, "JSON scene (default: the default scene)");
    rc->add_option("--size", size, "image size WIDTHxHEIGHT");
    rc->add_option("--step", step, "sample step in voxels of the finest grid");
    rc->add_option("--tf", tf, "transfer-function preset");
    rc->add_option("--elevation", elevation, "orbit elevation in degrees");
    rc->add_option("--frames", frames, "frames over a full orbit (>= 1)")->check(CLI::Range(1, 10000));
    rc->add_option("--threads", threads, "worker threads (0 = all cores)");
    rc->add_flag("--json", json, "print one JSON line");
    app.set_version_flag("--version", SPARSE_VERSION_STRING);
    if (!tool::parseArgs(app, std::vector<std::string>(argv + 1, argv + argc))) return tool::kOk;
    auto threadLimit = tool::limitThreads(threads);

    Scene scene = scenePath.empty() ? defaultScene() : loadScene(scenePath);
    if (!modality.empty()) scene.modality = modality;
    const auto x = size.find('x');
    if (x == std::string::npos) throw tool::UsageError("--size: expected WIDTHxHEIGHT, got '" + size + "'");
    scene.width = std::stoi(size.substr(0, x));
    scene.height = std::stoi(size.substr(x + 1));
    scene.raycast.step = step;
    if (!tf.empty()) {
        scene.classification = ClassificationSpec{};
        scene.classification.preset = tf;
    }
    scene.camera.view.clear();
    scene.camera.elevation = elevation;
    scene.validate();

    const Study s = Study::load(study);
    raycast::Raycaster renderer;
    std::vector<double> ms;
    double setup = 0.0;
    std::uint64_t samples = 0;
    for (int i = 0; i < frames; ++i) {
        scene.camera.azimuth = 360.0 * i / frames;
        RenderStats stats;
        renderer.render(s, scene, &stats);
        if (i == 0) setup = stats.setupSeconds;
        ms.push_back(1000.0 * stats.renderSeconds);
        samples += stats.samples;
    }
    std::vector<double> sorted = ms;
    std::sort(sorted.begin(), sorted.end());
    const double median = sorted.size() % 2 ? sorted[sorted.size() / 2]
                                            : 0.5 * (sorted[sorted.size() / 2 - 1] + sorted[sorted.size() / 2]);
    if (json) {
        std::printf("{\"renderer\": \"sparse raycast\", \"frames\": %d, \"min_ms\": %.2f, \"median_ms\": %.2f, "
                    "\"setup_ms\": %.2f, \"samples_per_frame\": %.0f}\n",
                    frames, sorted.front(), median, 1000.0 * setup, double(samples) / frames);
    } else {
        std::printf("sparse raycast: %d frames %dx%d step %.2f: min %.1f ms, median %.1f ms per frame "
                    "(setup %.1f ms once, %.2f M samples per frame)\n",
                    frames, scene.width, scene.height, step, sorted.front(), median, 1000.0 * setup,
                    1e-6 * double(samples) / frames);
    }
    return tool::kOk;
}

} // namespace

int main(int argc, char** argv)
{
    return tool::runTool("sparse_bench", [&] { return run(argc, argv); });
}
