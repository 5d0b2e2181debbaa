// sparse_bench: benchmarks of the renderers (see bench/ for the side-by-side comparisons).
//
//   sparse_bench render STUDY.vdb [-s SCENE] [--renderer NAME] [-m T1] [--size 512x512] [--step 0.5]
//                                 [--frames 12] [--threads N] [--json]
//   sparse_bench alignment STUDY.vdb --reference NAME [-s SCENE] [--size 256x256] [--step 0.5]
//   sparse_bench sampler STUDY.vdb [-m T1] [--inputs T1,AAL,SPECT] [--modes pf,pgf,mf,sf,cf]
//                                 [--size 512x512] [--frames 12] [--step 0.5]
//   sparse_bench table1 STUDY.vdb [--renderer NAME] [--inputs T1,AAL,SPECT] [--modes pf,pgf,mf,sf,cf]
//                                 [--size 512x512] [--repeats 5] [--json F]
//
// render (alias: raycast) renders a camera orbit with any registered renderer (load
// excluded, per-modality setup reported apart) and prints ms per frame: min and median. table1 is the paper's Table 1 through a
// RenderSession: per fusion mode the full-pipeline render after a change of beta, the
// re-fusion from intermediate models (beta changed, models built), the models' one-off
// build time and the image difference between the two paths; then the cost of a camera and
// of a transfer-function change. sampler prints samples per second on one thread of the
// raycaster (monomodal and per fusion mode) beside plain dense trilinear sampling of the
// same grid along the same kind of rays: the distance to the machine's limit as a number.
#include "DenseGather.h"
#include "ToolSupport.h"

#include <sparse/Exceptions.h>
#include <sparse/Resources.h>
#include <sparse/io/OutputFile.h>
#include <sparse/RenderSession.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/Version.h>
#include <sparse/Renderer.h>
#include <sparse/pipeline/Channels.h>
#include <sparse/shearwarp/ShearWarp.h>
#include <sparse/slice/Slicer.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <numeric>
#include <optional>
#include <sstream>

using namespace sparse;

namespace {

struct MinMedian
{
    double min = 0.0, median = 0.0;
};

MinMedian minMedian(std::vector<double> v)
{
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return {v.front(), n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2])};
}

double wallMs(const std::function<void()>& fn)
{
    const auto start = std::chrono::steady_clock::now();
    fn();
    return 1000.0 * std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

/// PSNR (dB, RGB on [0, 1]) and max abs difference (RGBA) of two images.
std::pair<double, double> compare(const Image& a, const Image& b)
{
    double se = 0.0, worst = 0.0;
    for (int y = 0; y < a.height(); ++y) for (int x = 0; x < a.width(); ++x) {
        for (int c = 0; c < 4; ++c) {
            const double d = double(a.rgba(x, y)[c]) - double(b.rgba(x, y)[c]);
            if (c < 3) se += d * d;
            worst = std::max(worst, std::abs(d));
        }
    }
    const double mse = se / (3.0 * a.width() * a.height());
    return {mse > 0.0 ? 10.0 * std::log10(1.0 / mse) : HUGE_VAL, worst};
}

/// The paper's Table 1 on @a study (see the file comment).
int table1(const std::string& studyPath, const std::string& rendererName, const std::string& inputList,
           const std::string& modeList, int width, int height, int repeats, const std::string& jsonPath, bool force)
{
    makeRenderer(rendererName);  // an unknown name fails before the study loads
    // The JSON output is claimed before the work: never over the study, an existing file
    // (without --force) or anything but a regular file.
    std::unique_ptr<io::OutputFile> out;
    if (!jsonPath.empty()) {
        if (tool::samePath(jsonPath, studyPath)) {
            throw tool::UsageError("--json " + jsonPath + " is the study: refusing to write over an input");
        }
        out = std::make_unique<io::OutputFile>(jsonPath, force);
    }
    std::vector<FusionMode> modes;
    std::stringstream modeNames(modeList);
    for (std::string name; std::getline(modeNames, name, ',');) modes.push_back(parseFusionMode(name));
    Study study = Study::load(studyPath);
    Scene base = defaultScene();
    base.renderer = rendererName;
    base.width = width;
    base.height = height;
    FusionSpec f;
    std::stringstream names(inputList);
    for (std::string name; std::getline(names, name, ',');) {
        const Modality& m = study.at(name);  // KeyError names what is missing
        FusionInput in;
        in.modality = name;
        in.classification.preset = m.voxelClass() == VoxelClass::Label ? "" : m.kind() == ModalityKind::MR ? "mr-skin" : "hot-metal";
        f.inputs.push_back(in);
    }
    const size_t n = f.inputs.size();
    // Two constant weight vectors, alternated so that every timed render follows a change.
    std::vector<float> b1(n, 1.0f / float(n)), b2(n);
    // (2, 1, 1, ...) / (n + 1): (0.5, 0.25, 0.25) for three inputs, and never the uniform vector.
    for (size_t i = 0; i < n; ++i) b2[i] = (i == 0 ? 2.0f : 1.0f) / float(n + 1);
    b1.back() = 1.0f - std::accumulate(b1.begin(), b1.end() - 1, 0.0f);
    f.weights.constant = b1;
    f.fused = f.inputs[0].classification;
    f.fusedGiven = true;
    WeightFunction w1 = f.weights, w2 = f.weights;
    w2.constant = b2;

    struct Row
    {
        FusionMode mode;
        MinMedian full, refuse, camera, tf, cameraPre, tfPre;
        double build = 0.0, psnr = 0.0, maxAbs = 0.0;
    };
    std::vector<Row> rows;
    for (FusionMode mode : modes) {
        Row row;
        row.mode = mode;
        Image fullImage;
        for (Scene::Pipeline pipeline : {Scene::Pipeline::Full, Scene::Pipeline::Intermediate}) {
            Scene scene = base;
            scene.fusion = f;
            scene.fusion->mode = mode;
            scene.pipeline = pipeline;
            RenderSession session(study, scene, makeRenderer(rendererName));
            // The first render builds the preparation and, for the intermediate path, the grid
            // models; the second the renderer's own (the raycaster's ray record).
            double built = 0.0;
            for (int i = 0; i < 2; ++i) {
                session.render();
                for (const auto& e : session.lastEvents()) built += e.hit ? 0.0 : e.seconds;
            }
            std::vector<double> refuse, camera, tf;
            for (int r = 0; r < repeats; ++r) {
                session.setWeights(r % 2 ? w1 : w2);
                refuse.push_back(wallMs([&] { session.render(); }));
            }
            session.setWeights(w1);
            const Image last = session.render();
            for (int r = 0; r < repeats; ++r) {
                CameraSpec cam = session.scene().camera;
                cam.azimuth += 7.0;
                session.setCamera(cam);
                camera.push_back(wallMs([&] { session.render(); }));
            }
            for (int r = 0; r < repeats; ++r) {
                // A new function each time (the cache would find an old one): a skin ramp
                // whose foot moves.
                ClassificationSpec c;
                c.kind = ClassificationSpec::Kind::Points;
                c.relative = true;
                ControlPoint p0, p1, p2;
                p0.value = 0.0;
                p1.value = 0.2 + 0.005 * r;
                p2.value = 0.45;
                p2.alpha = 0.8f;
                p2.colour = openvdb::Vec3s(0.9f, 0.7f, 0.6f);
                p2.ke = 0.2f;
                c.points = {p0, p1, p2};
                session.setTransferFunction(0, c);
                tf.push_back(wallMs([&] { session.render(); }));
            }
            if (pipeline == Scene::Pipeline::Full) {
                row.full = minMedian(refuse);
                row.camera = minMedian(camera);
                row.tf = minMedian(tf);
                fullImage = last;
            } else {
                row.refuse = minMedian(refuse);
                row.cameraPre = minMedian(camera);
                row.tfPre = minMedian(tf);
                row.build = 1000.0 * built;
                std::tie(row.psnr, row.maxAbs) = compare(fullImage, last);
            }
        }
        rows.push_back(row);
    }
    std::printf("Table 1 (%s, %dx%d, %zu modalities, %d repeats; wall ms of RenderSession::render, min / median)\n\n",
                inputList.c_str(), width, height, n, repeats);
    std::printf("| mode | full pipeline, beta changed | from intermediate models, beta changed | full / intermediate (median) "
                "| built once (grid models + ray record) | PSNR / max abs |\n|---|---|---|---|---|---|\n");
    for (const Row& r : rows) {
        std::printf("| %s | %.1f / %.1f | %.1f / %.1f | %.2fx | %.0f ms | %.1f dB / %.3f |\n", fusionModeName(r.mode),
                    r.full.min, r.full.median, r.refuse.min, r.refuse.median, r.full.median / r.refuse.median, r.build,
                    r.psnr, r.maxAbs);
    }
    // The paper's qualitative result: the full pipeline costs more, and re-fusion less, the
    // later the fusion.
    std::printf("\nOrder of the medians, cheapest first: full pipeline ");
    std::vector<const Row*> order;
    for (const Row& r : rows) order.push_back(&r);
    std::sort(order.begin(), order.end(), [](const Row* a, const Row* b) { return a->full.median < b->full.median; });
    for (const Row* r : order) std::printf("%s ", fusionModeName(r->mode));
    std::sort(order.begin(), order.end(), [](const Row* a, const Row* b) { return a->refuse.median < b->refuse.median; });
    std::printf("; re-fusion from models ");
    for (const Row* r : order) std::printf("%s ", fusionModeName(r->mode));
    std::printf("\n");
    std::printf("\n| mode | camera changed: full | intermediate | transfer function changed: full | intermediate |\n|---|---|---|---|---|\n");
    for (const Row& r : rows) {
        std::printf("| %s | %.1f / %.1f | %.1f / %.1f | %.1f / %.1f | %.1f / %.1f |\n", fusionModeName(r.mode), r.camera.min,
                    r.camera.median, r.cameraPre.min, r.cameraPre.median, r.tf.min, r.tf.median, r.tfPre.min, r.tfPre.median);
    }
    if (!jsonPath.empty()) {
        std::ostringstream js;
        js << "{\"study\": \"" << studyPath << "\", \"inputs\": \"" << inputList << "\", \"width\": " << width
           << ", \"height\": " << height << ", \"repeats\": " << repeats << ", \"modes\": [";
        for (size_t i = 0; i < rows.size(); ++i) {
            const Row& r = rows[i];
            js << (i ? ", " : "") << "{\"mode\": \"" << fusionModeName(r.mode) << "\", \"full_ms\": [" << r.full.min << ", "
               << r.full.median << "], \"camera_full_ms\": [" << r.camera.min << ", " << r.camera.median
               << "], \"tf_full_ms\": [" << r.tf.min << ", " << r.tf.median << "]"
               << ", \"refusion_ms\": [" << r.refuse.min << ", " << r.refuse.median << "], \"build_ms\": " << r.build
               << ", \"psnr_db\": " << r.psnr << ", \"max_abs\": " << r.maxAbs << ", \"camera_intermediate_ms\": ["
               << r.cameraPre.min << ", " << r.cameraPre.median << "], \"tf_intermediate_ms\": [" << r.tfPre.min << ", "
               << r.tfPre.median << "]}";
        }
        js << "]}\n";
        out->write(js.str().data(), js.str().size());
        out->commit();
    }
    return tool::kOk;
}

/// @brief Plain dense trilinear sampling of @a grid's index box, one thread: the baseline of
/// `sparse_bench sampler`. Rays of an orbit of @a frames orthographic views, @a width x
/// @a height of them across the box's bounding sphere, @a step voxels apart; each sample
/// is eight loads and seven lerps from a dense float copy, summed so that none is dropped.
/// With @a gather, eight samples of a ray at a time by AVX2 gathers (DenseGather.cc).
/// Returns samples per second.
double denseTrilinearRate(const openvdb::FloatGrid& grid, const openvdb::CoordBBox& box, int width, int height, int frames,
                          double step, double elevation, std::uint64_t& count, bool gather = false)
{
    const openvdb::Coord dim = box.dim();
    const size_t nx = size_t(dim.x()), ny = size_t(dim.y()), nz = size_t(dim.z());
    checkMemory("the dense baseline", saturatingMul(saturatingMul(nx * 4, ny), nz));
    std::vector<float> dense(nx * ny * nz);
    openvdb::FloatGrid::ConstAccessor acc = grid.getConstAccessor();
    for (size_t x = 0; x < nx; ++x) for (size_t y = 0; y < ny; ++y) for (size_t z = 0; z < nz; ++z) {
        dense[(x * ny + y) * nz + z] = acc.getValue(box.min().offsetBy(int(x), int(y), int(z)));
    }
    const float hi[3] = {float(nx - 1), float(ny - 1), float(nz - 1)};
    const openvdb::Vec3d centre(0.5 * hi[0], 0.5 * hi[1], 0.5 * hi[2]);
    const double radius = 0.5 * std::sqrt(double(hi[0]) * hi[0] + double(hi[1]) * hi[1] + double(hi[2]) * hi[2]);
    double sum = 0.0, seconds = 0.0;
    count = 0;
    for (int f = 0; f < frames; ++f) {
        const double a = 2.0 * M_PI * f / frames, e = elevation * M_PI / 180.0;
        const openvdb::Vec3d d(std::cos(e) * std::sin(a), std::sin(e), std::cos(e) * std::cos(a));
        openvdb::Vec3d u = d.cross(openvdb::Vec3d(0, 1, 0));
        u.normalize();
        const openvdb::Vec3d v = u.cross(d);
        const auto start = std::chrono::steady_clock::now();
        for (int j = 0; j < height; ++j) for (int i = 0; i < width; ++i) {
            const openvdb::Vec3d o = centre + u * (radius * (2.0 * (i + 0.5) / width - 1.0)) +
                                     v * (radius * (2.0 * (j + 0.5) / height - 1.0)) - d * radius;
            // The ray's part inside the box (slabs), then samples step apart.
            double t0 = 0.0, t1 = 2.0 * radius;
            for (int k = 0; k < 3; ++k) {
                if (std::abs(d[k]) < 1e-12) {
                    if (o[k] < 0.0 || o[k] > hi[k]) t1 = -1.0;
                    continue;
                }
                double a0 = (0.0 - o[k]) / d[k], a1 = (hi[k] - o[k]) / d[k];
                if (a0 > a1) std::swap(a0, a1);
                t0 = std::max(t0, a0);
                t1 = std::min(t1, a1 - 1e-6);
            }
            float acc1 = 0.0f;
            if (gather) {
                const int n = t1 > t0 ? int(std::ceil((t1 - t0) / step)) : 0;
                const float of[3] = {float(o[0]), float(o[1]), float(o[2])}, df[3] = {float(d[0]), float(d[1]), float(d[2])};
                sum += bench::denseGatherRay(dense.data(), int(nx), int(ny), int(nz), of, df, float(t0), float(step), n);
                count += std::uint64_t(n);
                continue;
            }
            for (double t = t0; t < t1; t += step) {
                const float px = float(o[0] + t * d[0]), py = float(o[1] + t * d[1]), pz = float(o[2] + t * d[2]);
                const int x = std::min(int(px), int(nx) - 2), y = std::min(int(py), int(ny) - 2), z = std::min(int(pz), int(nz) - 2);
                const float fx = px - float(x), fy = py - float(y), fz = pz - float(z);
                const float* c = dense.data() + (size_t(x) * ny + size_t(y)) * nz + size_t(z);
                const size_t X = ny * nz, Y = nz;
                const float c00 = c[0] + (c[1] - c[0]) * fz, c01 = c[Y] + (c[Y + 1] - c[Y]) * fz;
                const float c10 = c[X] + (c[X + 1] - c[X]) * fz, c11 = c[X + Y] + (c[X + Y + 1] - c[X + Y]) * fz;
                const float c0 = c00 + (c01 - c00) * fy, c1 = c10 + (c11 - c10) * fy;
                acc1 += c0 + (c1 - c0) * fx;
                ++count;
            }
            sum += acc1;
        }
        seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    }
    if (sum == 1234.5678) std::printf(" ");  // keeps the sum live
    return double(count) / seconds;
}

/// `sparse_bench sampler`: samples per second per core of the raycaster (monomodal and each
/// fusion mode), beside the dense trilinear baseline, in one run.
int sampler(const std::string& studyPath, const std::string& modality, const std::string& inputList, const std::string& modeList,
            int width, int height, int frames, double step, double elevation)
{
    const Study study = Study::load(studyPath);
    const Modality& m = study.at(modality.empty() ? study[0].name() : modality);
    if (m.voxelClass() != VoxelClass::Scalar) throw ValueError("sampler: modality '" + m.name() + "' is not scalar");
    // One thread: per-core rates.
    auto renderer = makeRenderer("raycast");
    renderer->setThreaded(false);
    auto orbit = [&](Scene scene) {
        scene.width = width;
        scene.height = height;
        scene.settings.step = step;
        scene.camera.view.clear();
        scene.camera.elevation = elevation;
        scene.validate();
        std::uint64_t samples = 0;
        double seconds = 0.0;
        for (int f = 0; f < frames; ++f) {
            scene.camera.azimuth = 360.0 * f / frames;
            RenderStats stats;
            renderer->render(study, scene, &stats);
            samples += stats.samples;
            seconds += stats.renderSeconds;
        }
        return std::make_pair(samples, seconds);
    };
    std::uint64_t baseCount = 0;
    const double base = denseTrilinearRate(*m.gridAs<openvdb::FloatGrid>(), m.indexBBox(), width, height, frames, step, elevation, baseCount);
    std::printf("| sampler (1 thread, %dx%d, %d frames, step %.2f) | M samples/s | of dense trilinear | samples per frame |\n"
                "|---|---|---|---|\n", width, height, frames, step);
    std::printf("| dense trilinear baseline (%s, plain scalar code, no classification) | %.1f | 1.00 | %.0f |\n",
                m.name().c_str(), 1e-6 * base, double(baseCount) / frames);
    if (__builtin_cpu_supports("avx2")) {
        std::uint64_t gatherCount = 0;
        const double gathered = denseTrilinearRate(*m.gridAs<openvdb::FloatGrid>(), m.indexBBox(), width, height, frames, step,
                                                   elevation, gatherCount, true);
        std::printf("| dense trilinear baseline, AVX2 gathers (8 samples of a ray at a time) | %.1f | %.2f | %.0f |\n",
                    1e-6 * gathered, gathered / base, double(gatherCount) / frames);
    }
    Scene mono = defaultScene();
    mono.modality = m.name();
    const auto [ms, mt] = orbit(mono);
    const double monoRate = double(ms) / mt;
    std::printf("| sparse raycast %s (classify, shade, composite) | %.1f | %.3f | %.0f |\n", m.name().c_str(), 1e-6 * monoRate,
                monoRate / base, double(ms) / frames);
    auto names = [](const std::string& list) {
        std::vector<std::string> out;
        std::stringstream in(list);
        for (std::string t; std::getline(in, t, ',');) if (!t.empty()) out.push_back(t);
        return out;
    };
    const std::vector<std::string> inputs = names(inputList);
    for (const std::string& mode : names(modeList)) {
        Scene fused = defaultScene();
        FusionSpec spec;
        spec.mode = parseFusionMode(mode);
        for (const std::string& name : inputs) {
            FusionInput in;
            in.modality = study.at(name).name();
            spec.inputs.push_back(in);
        }
        fused.fusion = spec;
        const auto [fs, ft] = orbit(fused);
        const double rate = double(fs) / ft;
        std::printf("| sparse raycast %s of %s (per fused sample) | %.1f | %.3f | %.0f |\n", mode.c_str(), inputList.c_str(),
                    1e-6 * rate, rate / base, double(fs) / frames);
    }
    return tool::kOk;
}

int run(int argc, char** argv)
{
    std::string study, modality, size = "512x512", tf, scenePath, rendererName;
    double step = 0.5, elevation = 15.0;
    int frames = 12, threads = 0;
    bool json = false;
    CLI::App app("sparse_bench " SPARSE_VERSION_STRING ": renderer benchmarks", "sparse_bench");
    app.require_subcommand(1);
    CLI::App* rc = app.add_subcommand("render", "render a camera orbit with any renderer; print ms per frame");
    rc->alias("raycast");
    rc->add_option("--renderer", rendererName, "renderer by name (default: the scene's, else raycast)");
    rc->add_option("study", study, "study file (.vdb)")->required();
    rc->add_option("-m,--modality", modality, "modality (default: first)");
    rc->add_option("-s,--scene", scenePath, "JSON scene (default: the default scene)");
    rc->add_option("--size", size, "image size WIDTHxHEIGHT");
    rc->add_option("--step", step, "sample step in voxels of the finest grid");
    rc->add_option("--tf", tf, "transfer-function preset");
    rc->add_option("--elevation", elevation, "orbit elevation in degrees")->check(tool::Finite);
    rc->add_option("--frames", frames, "frames over a full orbit (>= 1)")->check(CLI::Range(1, 10000));
    rc->add_option("--threads", threads, "worker threads (0 = all cores)");
    rc->add_flag("--json", json, "print one JSON line");
    std::string fit = "visible", imagePath;
    double distance = 0.0;
    CLI::Option* fitOption = rc->add_option("--fit", fit, "what the orbit frames: the visible cells or the study's box (default: the scene's)")
        ->check(CLI::IsMember({"visible", "study"}));
    CLI::Option* distanceOption =
        rc->add_option("--distance", distance, "eye distance from the framed box's centre in mm (default: the scene's; 0: fit the box)")
            ->check(CLI::NonNegativeNumber);
    rc->add_option("--image", imagePath, "write the first frame (azimuth 0) to this image (PNG, EXR, JPEG)");
    std::string inputs = "T1,AAL,SPECT", modeList = "pf,pgf,mf,sf,cf", jsonPath;
    int repeats = 5;
    CLI::App* t1 = app.add_subcommand("table1", "the paper's Table 1: full vs intermediate pipeline per fusion mode");
    t1->add_option("study", study, "study file (.vdb)")->required();
    t1->add_option("--renderer", rendererName, "renderer by name (default: raycast)");
    t1->add_option("--inputs", inputs, "modalities to fuse, comma-separated");
    t1->add_option("--size", size, "image size WIDTHxHEIGHT");
    t1->add_option("--modes", modeList, "fusion modes, comma-separated");
    t1->add_option("--repeats", repeats, "renders per measurement (>= 1)")->check(CLI::Range(1, 1000));
    t1->add_option("--threads", threads, "worker threads (0 = all cores)");
    t1->add_option("--json", jsonPath, "also write the tables as JSON to this file");
    bool force = false;
    t1->add_flag("--force", force, "overwrite an existing --json file");
    CLI::App* sa = app.add_subcommand("sampler", "samples per second per core, monomodal and fused, beside a dense trilinear baseline");
    sa->add_option("study", study, "study file (.vdb)")->required();
    sa->add_option("-m,--modality", modality, "the monomodal modality and the baseline's grid (default: first)");
    sa->add_option("--inputs", inputs, "modalities to fuse, comma-separated");
    sa->add_option("--modes", modeList, "fusion modes, comma-separated (empty: none)");
    sa->add_option("--size", size, "image size WIDTHxHEIGHT");
    sa->add_option("--step", step, "sample step in voxels of the finest grid");
    sa->add_option("--frames", frames, "frames over a full orbit (>= 1)")->check(CLI::Range(1, 10000));
    sa->add_option("--elevation", elevation, "orbit elevation in degrees")->check(tool::Finite);
    std::string reference;
    CLI::App* al = app.add_subcommand("alignment", "the error the object-order renderers' on-the-fly alignment (splat, shearwarp) adds, per modality");
    al->add_option("study", study, "study file (.vdb)")->required();
    al->add_option("--reference", reference, "the grid the others are aligned to")->required();
    al->add_option("-s,--scene", scenePath, "JSON scene whose camera casts the rays (default: the default view)");
    al->add_option("--size", size, "rays WIDTHxHEIGHT");
    al->add_option("--step", step, "sample step in mm")->check(CLI::PositiveNumber);
    al->add_option("--threads", threads, "worker threads (0 = all cores)");
    std::string memoryLimit;
    tool::addMemoryLimitOption(*rc, memoryLimit);
    tool::addMemoryLimitOption(*t1, memoryLimit);
    tool::addMemoryLimitOption(*al, memoryLimit);
    app.set_version_flag("--version", SPARSE_VERSION_STRING);
    if (!tool::parseArgs(app, std::vector<std::string>(argv + 1, argv + argc))) return tool::kOk;
    auto threadLimit = tool::limitThreads(threads);
    tool::applyMemoryLimit(memoryLimit);

    int width = 0, height = 0;
    tool::parseImageSize(size, width, height);
    if (al->parsed()) {
        const Study s = Study::load(study);
        Scene scene = scenePath.empty() ? defaultScene() : loadScene(scenePath);
        scene.width = width;
        scene.height = height;
        const Camera camera = resolveCamera(scene, s);
        std::printf("| modality | aligned to | mean relative difference | max | samples |\n|---|---|---|---|---|\n");
        for (const pipeline::AlignmentError& e : pipeline::alignmentError(s, reference, camera, step)) {
            std::printf("| %s | %s | %.4f | %.4f | %llu |\n", e.modality.c_str(), reference.c_str(), e.meanRelative,
                        e.maxRelative, static_cast<unsigned long long>(e.samples));
        }
        return tool::kOk;
    }
    if (sa->parsed()) return sampler(study, modality, inputs, modeList, width, height, frames, step, elevation);
    if (t1->parsed()) {
        return table1(study, rendererName.empty() ? "raycast" : rendererName, inputs, modeList, width, height, repeats,
                      jsonPath, force);
    }
    Scene scene = scenePath.empty() ? defaultScene() : loadScene(scenePath);
    if (!modality.empty()) scene.modality = modality;
    if (!rendererName.empty()) {
        if (rendererName != scene.renderer) scene.rendererOptions = RendererOptions();
        scene.renderer = rendererName;
    }
    scene.width = width;
    scene.height = height;
    scene.settings.step = step;
    if (!tf.empty()) {
        scene.classification = ClassificationSpec{};
        scene.classification.preset = tf;
    }
    scene.camera.view.clear();
    scene.camera.elevation = elevation;
    if (fitOption->count()) scene.camera.fit = fit == "study" ? CameraSpec::Fit::Study : CameraSpec::Fit::Visible;
    if (distanceOption->count()) scene.camera.distance = distance;
    scene.validate();

    const Study s = Study::load(study);
    // The intermediate pipeline renders through a session, whose models are built by the
    // first frame (their time is not the frame's) and kept; CF's pre-shaded colours without
    // the view-dependent terms, so that the orbit keeps them.
    std::optional<RenderSession> session;
    std::unique_ptr<Renderer> renderer;
    if (scene.pipeline == Scene::Pipeline::Intermediate && scene.fusion) {
        session.emplace(s, scene, makeRenderer(scene.renderer));
        session->setPreshadeSpecular(false);
    } else {
        renderer = makeRenderer(scene.renderer);
    }
    std::vector<double> ms;
    double setup = 0.0;
    std::uint64_t samples = 0;
    const Renderer& used = session ? session->renderer() : *renderer;
    const auto* slicer = dynamic_cast<const slice::Slicer*>(&used);
    size_t uploaded = 0, evicted = 0;  // the slicer's bricks, after the first frame
    for (int i = 0; i < frames; ++i) {
        scene.camera.azimuth = 360.0 * i / frames;
        RenderStats stats;
        Image image;
        if (session) {
            session->setCamera(scene.camera);
            image = session->render(&stats);
        } else {
            image = renderer->render(s, scene, &stats);
        }
        if (i == 0 && !imagePath.empty()) image.write(imagePath, scene.background, true);
        if (i == 0) setup = stats.setupSeconds;
        if (slicer && i > 0) {
            uploaded += slicer->brickStats().uploaded;
            evicted += slicer->brickStats().evicted;
        }
        ms.push_back(1000.0 * stats.renderSeconds);
        samples += stats.samples;
    }
    std::vector<double> sorted = ms;
    std::sort(sorted.begin(), sorted.end());
    const double median = sorted.size() % 2 ? sorted[sorted.size() / 2]
                                            : 0.5 * (sorted[sorted.size() / 2 - 1] + sorted[sorted.size() / 2]);
    // The shear-warp renderer's traversal structures and voxel records, as kept after the orbit.
    std::string memory;
    if (const auto* sw = dynamic_cast<const shearwarp::ShearWarp*>(&used)) {
        const shearwarp::ShearWarp::Memory m = sw->memory();
        memory = ", \"traversal_bytes\": " + std::to_string(m.traversal) + ", \"records_bytes\": " + std::to_string(m.records);
    }
    // The slicer's bricks: per frame after the first (which builds them all).
    if (slicer) {
        const slice::Slicer::BrickStats& b = slicer->brickStats();
        const double later = frames > 1 ? double(frames - 1) : 1.0;
        char text[256];
        std::snprintf(text, sizeof text, ", \"bricks\": %zu, \"uploaded_per_frame\": %.1f, \"evicted_per_frame\": %.1f, "
                      "\"resident_bytes\": %zu, \"budget_bytes\": %zu, \"planes\": %d",
                      b.bricks, double(uploaded) / later, double(evicted) / later, b.residentBytes, b.budgetBytes, b.planes);
        memory += text;
    }
    if (json) {
        std::printf("{\"renderer\": \"sparse %s\", \"frames\": %d, \"min_ms\": %.2f, \"median_ms\": %.2f, "
                    "\"setup_ms\": %.2f, \"samples_per_frame\": %.0f%s}\n",
                    scene.renderer.c_str(), frames, sorted.front(), median, 1000.0 * setup, double(samples) / frames,
                    memory.c_str());
    } else {
        std::printf("sparse %s: %d frames %dx%d step %.2f: min %.1f ms, median %.1f ms per frame "
                    "(setup %.1f ms once, %.2f M samples per frame)\n",
                    scene.renderer.c_str(), frames, scene.width, scene.height, step, sorted.front(), median, 1000.0 * setup,
                    1e-6 * double(samples) / frames);
    }
    return tool::kOk;
}

} // namespace

int main(int argc, char** argv)
{
    return tool::runTool("sparse_bench", [&] { return run(argc, argv); });
}
