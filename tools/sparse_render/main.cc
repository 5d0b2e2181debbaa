// sparse_render: render a study with a JSON scene (command-line flags override the common
// fields) to EXR, PNG or JPEG. Renders go through a RenderSession: with --weights given
// several times, one image per weight vector (NAME-1.png, NAME-2.png, ...), re-fused from
// the session's intermediate models under "pipeline": "intermediate"; -v prints, per
// render, which models were found in the cache and which were built, with build times.
#include "ToolSupport.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Numbers.h>
#include <sparse/Resources.h>
#include <sparse/io/OutputFile.h>
#include <sparse/ModelStore.h>
#include <sparse/RenderSession.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/Version.h>
#include <sparse/Renderer.h>
#include <sparse/slice/Slicer.h>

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
    std::string modality, view, size, tf, blend, shading, projection, fusion, fuse, pipeline, renderer, memoryLimit;
    std::vector<std::string> weights;
    double step = 0.0, azimuth = kUnset, elevation = kUnset, cacheMb = 0.0;
    bool force = false, verbose = false, quiet = false, aov = false, clearStore = false, noJitter = false, preintegrate = false;
    std::string modelStore;  ///< empty: ModelStore::defaultDirectory()
    double modelStoreMb = double(ModelStore::kDefaultBudget >> 20);
    std::string fit;
    int threads = 0;
};

/// Constant fusion weights from "B1,B2,...".
WeightFunction parseWeights(const std::string& text, size_t inputs)
{
    WeightFunction w;
    std::stringstream items(text);
    for (std::string item; std::getline(items, item, ',');) {
        const std::optional<double> b = parseNumber(item);
        if (!b || !std::isfinite(float(*b))) {
            throw tool::UsageError("--weights: expected " + std::to_string(inputs) + " numbers B1,B2,..., got '" + text + "'");
        }
        w.constant.push_back(float(*b));
    }
    return w;
}

/// @a output with "-k" before its extension (k from 1), when there are several renders.
std::string numbered(const std::string& output, size_t k, size_t count)
{
    if (count <= 1) return output;
    const fs::path p(output);
    return (p.parent_path() / (p.stem().string() + "-" + std::to_string(k + 1) + p.extension().string())).string();
}

/// A cache key without the addresses that name grids in it.
std::string readableKey(const std::string& key)
{
    std::string out;
    for (size_t i = 0; i < key.size(); ++i) {
        if (key.compare(i, 3, "@0x") == 0) {
            i += 3;
            while (i < key.size() && std::isxdigit(static_cast<unsigned char>(key[i]))) ++i;
            --i;
            continue;
        }
        out += key[i];
    }
    return out;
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
    app.add_option("--azimuth", st.azimuth, "orbit azimuth in degrees (0 = anterior, 90 = left)")->check(tool::Finite);
    app.add_option("--elevation", st.elevation, "orbit elevation in degrees")->check(tool::Finite);
    app.add_option("--size", st.size, "image size WIDTHxHEIGHT");
    app.add_option("--step", st.step, "sample step in voxels of the finest grid (0.001 to 16)")->check(tool::Finite);
    app.add_flag("--no-jitter", st.noJitter, "start every ray's samples on the same lattice (the scene's renderer.jitter: false)");
    app.add_flag("--preintegrate", st.preintegrate, "pre-integrated classification (the scene's renderer.preintegration: true)");
    app.add_option("--tf", st.tf, "transfer-function preset: ct-bone, ct-skin, mr-skin, mr-brain, hot-metal, grey");
    app.add_option("--blend", st.blend, "composite, mip, minip or average");
    app.add_option("--shading", st.shading, "volume or surface-and-volume");
    app.add_option("--projection", st.projection, "perspective or orthographic");
    app.add_option("--weights", st.weights,
                   "constant fusion weights B1,B2,...; give it several times for several renders (NAME-1.png, ...)");
    app.add_flag("--aov", st.aov, "EXR only: add per-input layers: NAME.R/G/B/A (its share of the image), NAME.Z "
                                  "(its first-hit depth) and weights.NAME (its mean fusion weight)");
    app.add_option("--fit", st.fit, "what the default camera frames: visible (the cells the transfer functions show; "
                                    "default) or study (the study's box)");
    app.add_option("--renderer", st.renderer, "renderer by name (default: the scene's, else raycast); -h lists them");
    app.add_option("--pipeline", st.pipeline, "full, or intermediate: fused renders read the session's intermediate models");
    app.add_option("--cache-mb", st.cacheMb, "memory budget of the intermediate-model cache in MiB (0: half the --memory-limit budget)")
        ->check(CLI::NonNegativeNumber);
    app.add_option("--model-store", st.modelStore,
                   "directory of the persistent model store (the raycaster's bricks, found by the grids' content), or off "
                   "(default: $SPARSE_MODEL_STORE, else $XDG_CACHE_HOME/sparse/models or ~/.cache/sparse/models)");
    // At most 2^44 - 1 MiB, so that the bound in bytes fits 64 bits.
    constexpr double kMaxStoreMb = double((std::uint64_t(1) << 44) - 1);
    app.add_option("--model-store-mb", st.modelStoreMb, "size bound of the model store on disk in MiB (default 4096; least recently used out)")
        ->check(CLI::Validator(
            [](std::string& text) -> std::string {
                const std::optional<double> mb = parseNumber(text);
                return mb && *mb > 0.0 && *mb <= kMaxStoreMb
                           ? std::string()
                           : "expected a size in MiB above 0 and at most 17592186044415 (16 EiB), got '" + text + "'";
            },
            "MIB"));
    app.add_flag("--clear-model-store", st.clearStore,
                 "remove every entry of the model store before rendering (its own entries only: any other file stays)");
    app.add_flag("--force", st.force, "overwrite an existing output image");
    app.add_flag("-v,--verbose", st.verbose,
                 "print a timing breakdown, the samples taken, and the intermediate models found and built");
    app.add_flag("-q,--quiet", st.quiet, "print nothing on success");
    app.add_option("--threads", st.threads, "worker threads (0 = all cores)");
    tool::addMemoryLimitOption(app, st.memoryLimit);
    app.set_version_flag("--version", SPARSE_VERSION_STRING);
    std::string names;
    for (const std::string& n : registeredRenderers()) names += (names.empty() ? "" : ", ") + n;
    app.footer("renderers: " + names);
    if (!tool::parseArgs(app, std::vector<std::string>(argv + 1, argv + argc))) return tool::kOk;

    // No output may name a file the render reads: the study, the scene, its lookup image.
    const size_t renders = std::max<size_t>(1, st.weights.size());
    auto refuseAsOutput = [&](const std::string& input) {
        for (size_t k = 0; k < renders; ++k) {
            for (const std::string& out : {numbered(st.output, k, renders), st.output}) {
                if (tool::samePath(out, input)) throw tool::UsageError("output " + out + " is also an input: refusing to write over it");
            }
        }
    };
    refuseAsOutput(st.study);
    if (!st.scene.empty()) refuseAsOutput(st.scene);
    for (size_t k = 0; k < renders; ++k) io::checkOutputPath(numbered(st.output, k, renders), st.force);
    if (app.count("--step") > 0 && !(st.step >= 1e-3 && st.step <= 16.0)) {
        throw tool::UsageError("--step: expected 0.001 to 16 voxels, got " + formatNumber(st.step));
    }
    auto threadLimit = tool::limitThreads(st.threads);
    tool::applyMemoryLimit(st.memoryLimit);
    tool::showProgressOnTerminal(!st.quiet);
    tool::PhaseTimer timer;

    // Scene first: a bad scene fails before the study is loaded.
    Scene scene = st.scene.empty() ? defaultScene() : loadScene(st.scene);
    if (scene.fusion && scene.fusion->joint && scene.fusion->joint->lookup) refuseAsOutput(scene.fusion->joint->lookup->path);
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
        if (f.inputs.size() > kMaxInputs) {
            throw tool::UsageError("--fuse: at most " + std::to_string(kMaxInputs) + " modalities, got " + std::to_string(f.inputs.size()));
        }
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
    if (!st.size.empty()) tool::parseImageSize(st.size, scene.width, scene.height);
    if (!st.renderer.empty()) {
        // A renderer named apart from the scene's takes none of the scene's options.
        if (st.renderer != scene.renderer) scene.rendererOptions = RendererOptions();
        scene.renderer = st.renderer;
    }
    std::unique_ptr<Renderer> renderer;
    try {
        renderer = makeRenderer(scene.renderer);
    } catch (const KeyError& e) {
        throw tool::UsageError(std::string(st.renderer.empty() ? "scene: renderer.name: " : "--renderer: ") + e.what());
    }
    if (app.count("--step") > 0) scene.settings.step = st.step;
    if (st.noJitter) scene.settings.jitter = false;
    if (st.preintegrate) scene.settings.preintegration = true;
    if (!st.tf.empty()) {
        makePreset(st.tf, 0.0, 1.0);  // validates the name
        scene.classification = ClassificationSpec{};
        scene.classification.preset = st.tf;
    }
    if (!st.blend.empty()) {
        if (st.blend == "composite") scene.settings.blend = BlendMode::Composite;
        else if (st.blend == "mip") scene.settings.blend = BlendMode::Maximum;
        else if (st.blend == "minip") scene.settings.blend = BlendMode::Minimum;
        else if (st.blend == "average") scene.settings.blend = BlendMode::Average;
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
    if (!st.pipeline.empty()) {
        if (st.pipeline == "full") scene.pipeline = Scene::Pipeline::Full;
        else if (st.pipeline == "intermediate") scene.pipeline = Scene::Pipeline::Intermediate;
        else throw tool::UsageError("--pipeline: expected full or intermediate, got '" + st.pipeline + "'");
    }
    std::vector<WeightFunction> weights;
    for (const std::string& text : st.weights) {
        if (!scene.fusion) throw tool::UsageError("--weights: the scene has no fusion block; name the modalities with --fuse");
        weights.push_back(parseWeights(text, scene.fusion->inputs.size()));
        try {
            weights.back().validate(scene.fusion->inputs.size(), scene.fusion->mode, "weights");
        } catch (const ValueError& e) {
            throw tool::UsageError("--weights " + text + ": " + e.what());
        }
    }
    if (!st.fit.empty()) {
        if (st.fit != "visible" && st.fit != "study") throw tool::UsageError("--fit: expected visible or study, got '" + st.fit + "'");
        scene.camera.fit = st.fit == "study" ? CameraSpec::Fit::Study : CameraSpec::Fit::Visible;
    }
    if (st.aov) scene.aov = true;
    scene.validate();
    {
        // Refuse an unknown output format before any work.
        std::string ext = fs::path(st.output).extension().string();
        for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
        if (ext != ".png" && ext != ".exr" && ext != ".jpg" && ext != ".jpeg") {
            throw tool::UsageError("output " + st.output + ": expected a .png, .jpg or .exr file name");
        }
        if (scene.aov && ext != ".exr") {
            throw tool::UsageError("--aov: per-input layers need an .exr output, got " + st.output);
        }
    }

    checkMemory("an image of " + std::to_string(scene.width) + "x" + std::to_string(scene.height) + " pixels",
                Image::memoryBytes(scene.width, scene.height));
    // The outputs are claimed (and locked) before the work, so a second writer fails now.
    std::vector<std::unique_ptr<io::OutputFile>> outputs;
    for (size_t k = 0; k < renders; ++k) outputs.push_back(std::make_unique<io::OutputFile>(numbered(st.output, k, renders), st.force));

    const Study study = Study::load(st.study);
    sceneModality(scene, study);  // unknown modality: one clear error before rendering
    const double loadSeconds = timer.lap();

    // The model cache lives within the memory budget: half of it unless --cache-mb says.
    const std::uint64_t cacheBytes = st.cacheMb > 0.0 ? std::uint64_t(st.cacheMb * 1024.0 * 1024.0) : memoryBudget() / 2;
    checkMemory("--cache-mb " + std::to_string(st.cacheMb) + " (the model cache)", cacheBytes);
    const size_t budget = size_t(cacheBytes);
    RenderSession session(study, scene, std::move(renderer), budget);
    const std::string storeDir = st.modelStore.empty() ? ModelStore::defaultDirectory() : st.modelStore;
    std::unique_ptr<ModelStore> store;
    if (storeDir != "off") {
        store = std::make_unique<ModelStore>(storeDir, std::uint64_t(st.modelStoreMb * 1048576.0));
        if (st.clearStore) {
            const size_t n = store->clear();
            if (st.verbose) std::fprintf(stderr, "model store %s: cleared %zu entries\n", storeDir.c_str(), n);
        }
        session.setModelStore(store.get());
    }
    const bool bar = !st.quiet && ::isatty(2);
    for (size_t k = 0; k < renders; ++k) {
        if (!weights.empty()) session.setWeights(weights[k]);
        RenderStats stats;
        ProgressFn progress;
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
        timer.lap();
        const Image image = session.render(&stats, progress);
        if (bar) std::fprintf(stderr, "\n");
        const double renderWall = timer.lap();
        const std::string output = numbered(st.output, k, renders);
        image.write(*outputs[k], scene.background, scene.settings.blend != BlendMode::Composite);
        const double writeSeconds = timer.lap();

        if (st.verbose) {
            if (renders > 1) std::fprintf(stderr, "render %zu of %zu (%s)\n", k + 1, renders, st.weights[k].c_str());
            std::fprintf(stderr,
                         "load %.3f s, setup %.3f s, render %.3f s (%.3f s with models), write %.3f s\n"
                         "rays %llu (%llu hit), samples %llu (%.1f per hit ray; %llu re-fused from a ray record)\n",
                         loadSeconds, stats.setupSeconds, stats.renderSeconds, renderWall, writeSeconds,
                         (unsigned long long)stats.rays, (unsigned long long)stats.raysHit,
                         (unsigned long long)stats.samples,
                         stats.raysHit ? double(stats.samples) / double(stats.raysHit) : 0.0,
                         (unsigned long long)stats.replayed);
            if (const auto* sl = dynamic_cast<const slice::Slicer*>(&session.renderer())) {
                const slice::Slicer::BrickStats& b = sl->brickStats();
                std::fprintf(stderr, "  bricks %zu cut by %d planes in %zu batches: %zu uploaded, %zu evicted, %zu resident (%.1f of %.1f MiB)\n",
                             b.bricks, b.planes, b.batches, b.uploaded, b.evicted, b.resident, double(b.residentBytes) / 1048576.0,
                             double(b.budgetBytes) / 1048576.0);
            }
            for (const ModelCache::Event& e : session.lastEvents()) {
                if (e.hit) {
                    std::fprintf(stderr, "  model hit   %s (%.1f MiB)\n", readableKey(e.key).c_str(), double(e.bytes) / 1048576.0);
                } else {
                    std::fprintf(stderr, "  model built %s in %.3f s (%.1f MiB)\n", readableKey(e.key).c_str(), e.seconds,
                                 double(e.bytes) / 1048576.0);
                }
            }
            if (store) {
                const ModelStore::Stats& ms = store->stats();
                std::fprintf(stderr, "  model store %s: %zu found (%.1f MiB), %zu built and stored (%.1f MiB), %zu rejected, "
                                     "%.3f s; %zu entries, %.1f of %.0f MiB\n",
                             storeDir.c_str(), ms.hits, double(ms.bytesRead) / 1048576.0, ms.written, double(ms.bytesWritten) / 1048576.0,
                             ms.rejected, ms.seconds, store->entries(), double(store->bytesOnDisk()) / 1048576.0,
                             double(store->budget()) / 1048576.0);
                if (!ms.lastProblem.empty()) std::fprintf(stderr, "  model store: %s\n", ms.lastProblem.c_str());
            }
            if (session.cache().size() > 0) {
                std::fprintf(stderr, "  cache %.1f MiB in %zu models\n", double(session.cache().bytes()) / 1048576.0,
                             session.cache().size());
            }
        }
        if (!st.quiet) std::cout << "wrote " << output << " (" << scene.width << "x" << scene.height << ")\n";
    }
    return tool::kOk;
}

} // namespace

int main(int argc, char** argv)
{
    return tool::runTool("sparse_render", [&] { return run(argc, argv); });
}
