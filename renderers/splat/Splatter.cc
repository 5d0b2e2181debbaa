#include <sparse/splat/Splatter.h>

#include "Sheets.h"

#include <sparse/Exceptions.h>
#include <sparse/Gradient.h>
#include <sparse/ModelCache.h>
#include <sparse/Models.h>
#include <sparse/Sampling.h>
#include <sparse/pipeline/Composite.h>
#include <sparse/pipeline/Inputs.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <sstream>

namespace sparse::splat {

using namespace detail;

namespace {

const bool kRegistered = registerRenderer("splat", [] { return std::make_unique<Splatter>(); });

} // namespace

/// What the splatter keeps between renders: the lattice's preparation, and the last frame's
/// sheet-record key with the record kept.
struct Splatter::Prepared
{
    pipeline::LatticePreparation lattice;
    std::string lastSheetKey, recordKey;
};

Splatter::Splatter() : mPrepared(std::make_unique<Prepared>()) {}
Splatter::~Splatter() = default;

void Splatter::configure(const RendererOptions& options)
{
    options.expectOnly({"reference", "kernel", "lowpass", "classification", "tile"}, name());
    mReference = options.string("reference", "");
    mKernel = options.number("kernel", 0.4, 0.3, 1.5);
    mLowpass = options.number("lowpass", 0.3, 0.0, 4.0);
    mPostClassify = options.string("classification", "pre", {"pre", "post"}) == "post";
    mTile = int(options.number("tile", 64, 8, 64));
}

namespace {

/// @brief The cache key of a frame's sheet record (empty: the frame keeps none): what the
/// fusion stage's inputs at each sheet pixel depend on, the weights only by what they read.
/// Grids and models are named by address (the record holds them).
std::string sheetRecordKey(const Study& study, const Scene& scene, const FusionSpec& spec, const SplatFrame& f,
                           const IntermediateModels* models, bool cache)
{
    const bool recordable = cache && models && !f.aov && f.blend == BlendMode::Composite && !f.leaves.empty() &&
                            (f.path == Path::Preshaded || (f.path == Path::PreClassified && spec.mode == FusionMode::Shading)) &&
                            std::all_of(f.resolved.begin(), f.resolved.end(), [](const pipeline::ResolvedInput& r) { return r.clips.empty(); });
    if (!recordable) return "";
    Fingerprint fp;
    fp.add(scene.width).add(scene.height).add(f.dz).add(f.stage.stepOpacity.stepOverReference())
        .add(f.settings.earlyTermination).add(f.settings.depthThreshold).add(f.stage.shade).add(f.stage.ramp.lo)
        .add(f.stage.ramp.hi).add(f.kernel.sigma).add(f.lowpass).add(f.tile).add(int(f.path))
        .add(spec.weights.kind == WeightFunction::Kind::Rules || spec.weights.kind == WeightFunction::Kind::Table)
        .add(spec.weights.usesGradients());
    std::ostringstream key;
    key << "sheets/" << fusionModeName(spec.mode) << "/camera=" << std::hex << fingerprint(f.camera)
        << "/lights=" << fingerprint(resolveLighting(scene, f.camera));
    for (size_t i = 0; i < f.inputs.size(); ++i) {
        const pipeline::ResolvedInput& res = f.resolved[i];
        key << "/" << spec.inputs[i].modality << "@" << static_cast<const void*>(study.at(spec.inputs[i].modality).grid().get())
            << ",tf=" << fingerprint(res.cls);
        if (f.path == Path::Preshaded) key << ",shaded@" << static_cast<const void*>(models->shaded[i].get());
        else key << ",materials@" << static_cast<const void*>(models->materials[i].get()) << ",gradient@"
                 << static_cast<const void*>(models->gradients[i].get());
        fp.add(res.lo).add(res.invRange);
    }
    key << "/" << fp.value();
    return key.str();
}

} // namespace

Image Splatter::renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* statsOut,
                            const ProgressFn& progress)
{
    refuseRaycasterOnly(study, scene, name());
    if (std::optional<Image> derived = renderDerived(study, scene, context, statsOut, progress)) {
        return std::move(*derived);
    }
    const bool intermediate = scene.pipeline == Scene::Pipeline::Intermediate;

    RenderStats stats;
    const auto setupStart = std::chrono::steady_clock::now();
    const bool mono = !scene.fusion;
    const FusionSpec spec = mono ? monomodalFusion(scene, study) : *scene.fusion;
    const size_t n = spec.inputs.size();
    const IntermediateModels* models = intermediate ? context.models.get() : nullptr;

    auto frame = std::make_unique<SplatFrame>();
    SplatFrame& f = *frame;
    f.begin(study, scene, spec, mono, models, mPostClassify);
    f.lowpass = mLowpass;
    f.tile = mTile;

    f.channels = 1;  // channel 0: the weight sum
    f.channelBackground = {0.0f};
    const double reach = kCut * mKernel;
    const pipeline::LatticePreparation::Lattice& lattice =
        mPrepared->lattice.prepare(study, spec, f, models, mReference, f.blend != BlendMode::Composite, reach,
                                   int(std::ceil(2.0 * reach)), threaded());
    const int reference = lattice.reference;
    double finest = lattice.finest;
    f.finish(f.blend != BlendMode::Composite);
    f.recordStride = 3 + f.labels + f.padded;

    // Frame constants: camera, lights, step.
    if (finest == HUGE_VAL) finest = 1.0;  // nothing to show: any step
    f.setView(study, scene, spec, mono, finest);
    f.setCamera(f.camera);
    f.dz = scene.settings.step * finest;
    f.setStep(f.dz);
    if (f.camera.projection() == Camera::Projection::Perspective) {
        for (int c = 0; c < 4; ++c) {
            openvdb::Vec3d o, d;
            f.camera.ray((c & 1) * f.camera.width(), (c >> 1) * f.camera.height(), o, d);
            f.opacityStretchMax = std::max(f.opacityStretchMax, 1.0 / d.dot(f.camera.forward()));
        }
    }

    Image image(scene.width, scene.height);
    if (f.aov) for (const FusionInput& in : spec.inputs) image.addLayer(in.modality);
    if (reference >= 0) {
        f.refIndexToWorld = lattice.indexToWorld;
        f.refWorldToIndex = lattice.worldToIndex;
        f.kernel = LatticeKernel(f.refIndexToWorld.getMat3(), f.camera, mKernel);
        f.mask = lattice.mask;
        // Each leaf's screen box and depths under this camera.
        const std::vector<openvdb::Coord>& origins = lattice.leaves;
        f.leaves.resize(origins.size());
        const Camera& cam = f.camera;
        const double r = kCut * mKernel;
        const bool persp = cam.projection() == Camera::Projection::Perspective;
        const double lp = kCut * mLowpass + 1.0;
        auto box = [&](size_t i) {
            SplatLeaf& l = f.leaves[i];
            l.origin = origins[i];
            double x0 = HUGE_VAL, y0 = HUGE_VAL, x1 = -HUGE_VAL, y1 = -HUGE_VAL, z0 = HUGE_VAL, z1 = -HUGE_VAL;
            bool behind = false;
            for (int c = 0; c < 8; ++c) {
                const openvdb::Vec3d corner(l.origin.x() + ((c >> 2) & 1) * 7.0, l.origin.y() + ((c >> 1) & 1) * 7.0, l.origin.z() + (c & 1) * 7.0);
                const openvdb::Vec3d d = apply(f.refIndexToWorld, corner) - cam.eye();
                const double z = d.dot(cam.forward());
                z0 = std::min(z0, z);
                z1 = std::max(z1, z);
                for (int e = 0; e < 8; ++e) {
                    const openvdb::Vec3d off(((e >> 2) & 1) ? r : -r, ((e >> 1) & 1) ? r : -r, (e & 1) ? r : -r);
                    const openvdb::Vec3d q = apply(f.refIndexToWorld, corner + off) - cam.eye();
                    const double Z = q.dot(cam.forward());
                    if (persp && Z <= 1e-3) { behind = true; continue; }
                    const double s = f.pixelsPerMm(Z);
                    const double x = 0.5 * cam.width() + q.dot(cam.right()) * s, y = 0.5 * cam.height() - q.dot(cam.up()) * s;
                    x0 = std::min(x0, x); x1 = std::max(x1, x);
                    y0 = std::min(y0, y); y1 = std::max(y1, y);
                }
            }
            if (behind) {
                x0 = y0 = -1.0;
                x1 = cam.width() + 1.0;
                y1 = cam.height() + 1.0;
            }
            l.x0 = float(x0 - lp); l.y0 = float(y0 - lp); l.x1 = float(x1 + lp); l.y1 = float(y1 + lp);
            l.z0 = float(z0);
            l.z1 = float(z1);
            if (persp && z1 + f.kernel.zReach <= 1e-3) l.x1 = l.y1 = -1.0f;  // wholly behind the eye
        };
        if (threaded()) tbb::parallel_for(size_t(0), origins.size(), box);
        else for (size_t i = 0; i < origins.size(); ++i) box(i);
        f.records.reset(new LeafRecords[f.leaves.size()]);
    }
    stats.setupSeconds = secondsSince(setupStart);

    const auto renderStart = std::chrono::steady_clock::now();
    // SF and CF from the models keep a sheet record in the session's cache: a change of the
    // weights alone re-fuses from it. It is made by the second render of the same sheets, so
    // that a camera orbit never pays for one, and replayed by every later render of them.
    const std::string sheetKey = sheetRecordKey(study, scene, spec, f, models, context.cache != nullptr);
    bool rendered = f.leaves.empty();
    if (!rendered && !sheetKey.empty() && context.cache->contains(sheetKey)) {
        const auto record = context.cache->get<SheetRecord>(sheetKey, [] { return std::shared_ptr<const SheetRecord>(); },
                                                            [](const SheetRecord& r) { return r.memUsage(); });
        RenderStats replayStats;
        rendered = renderSheets(f, threaded(), image, replayStats, progress, nullptr, record.get());
        if (rendered) {
            stats.samples += replayStats.samples;
            stats.replayed += replayStats.replayed;
            stats.rays += replayStats.rays;
            stats.raysHit += replayStats.raysHit;
        } else {
            image = Image(scene.width, scene.height);  // other weights see past the record: sweep
        }
    } else if (!rendered && !sheetKey.empty() && sheetKey == mPrepared->lastSheetKey) {
        if (!mPrepared->recordKey.empty()) context.cache->erase(mPrepared->recordKey);  // one record at a time
        mPrepared->recordKey = sheetKey;
        context.cache->get<SheetRecord>(sheetKey, [&] {
            auto record = std::make_shared<SheetRecord>();
            record->values = spec.weights.kind == WeightFunction::Kind::Rules || spec.weights.kind == WeightFunction::Kind::Table ||
                             spec.weights.usesGradients();
            record->stride = 1 + int(n) * (record->values ? 7 : 4);
            for (size_t i = 0; i < n; ++i) {
                record->keyed.push_back(study.at(spec.inputs[i].modality).grid());
                if (f.path == Path::Preshaded) record->keyed.push_back(models->shaded[i]);
                else record->keyed.insert(record->keyed.end(), {models->materials[i], models->gradients[i]});
            }
            renderSheets(f, threaded(), image, stats, progress, record.get());
            return std::shared_ptr<const SheetRecord>(std::move(record));
        }, [](const SheetRecord& r) { return r.memUsage(); });
        rendered = true;
    }
    if (!rendered) renderSheets(f, threaded(), image, stats, progress);
    mPrepared->lastSheetKey = sheetKey;
    stats.renderSeconds = secondsSince(renderStart);
    if (mono && scene.aov) pipeline::addImageLayer(image, spec.inputs[0].modality, image, 1.0f);
    if (statsOut) *statsOut = stats;
    return image;
}

} // namespace sparse::splat
