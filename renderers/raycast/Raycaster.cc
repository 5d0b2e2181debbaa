#include <sparse/raycast/Raycaster.h>

#include "FusedMarch.h"
#include "Monomodal.h"
#include "RayRecord.h"

#include <sparse/Exceptions.h>
#include <sparse/Framing.h>
#include <sparse/ModelCache.h>
#include <sparse/Models.h>
#include <sparse/pipeline/Composite.h>
#include <sparse/pipeline/Inputs.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

namespace sparse::raycast {

using namespace detail;

/// Cached preparation of the grids last rendered (bricks, gradients, masks), by grid.
struct Raycaster::Prepared
{
    struct Entry
    {
        openvdb::GridBase::ConstPtr source;
        std::unique_ptr<ScalarVolume> scalar;  ///< scalars; colours: the channel its function reads
        std::unique_ptr<LabelVolume> label;
        std::unique_ptr<Bricks> colour;        ///< colours: the RGB, in the scalar bricks' layout
        ColourChannel channel = ColourChannel::Luminance;  ///< colours: which scalar is held
        const VolumeBase* volume() const
        {
            return scalar ? static_cast<const VolumeBase*>(scalar.get()) : label.get();
        }
    };
    std::vector<Entry> entries;
    /// Where bricks are found and kept between processes (the render context's; null: none).
    ModelStore* store = nullptr;
    /// Where view-independent models of the raycaster's own are kept between renders (the
    /// render context's; null: none, the last one is kept here).
    ModelCache* cache = nullptr;
    std::string preintegratedKey;
    std::shared_ptr<const PreIntegratedFunction> preintegrated;

    /// @a cls's function pre-integrated over segments of @a stepOverReference, for values in
    /// [@a lo, @a hi] (one per function, step and range, from the cache).
    std::shared_ptr<const PreIntegratedFunction> preIntegrate(const Classifier& cls, float stepOverReference, double lo,
                                                              double hi)
    {
        std::ostringstream key;
        key << "preintegrated/tf=" << std::hex << fingerprint(cls) << "/step,range="
            << Fingerprint().add(stepOverReference).add(lo).add(hi).value();
        auto build = [&] { return std::make_shared<const PreIntegratedFunction>(cls.tf1, stepOverReference, lo, hi); };
        if (cache) {
            return cache->get<PreIntegratedFunction>(key.str(), build, [](const PreIntegratedFunction& p) { return p.bytes(); });
        }
        if (key.str() != preintegratedKey) {
            preintegrated = build();
            preintegratedKey = key.str();
        }
        return preintegrated;
    }
    /// The union of the last fused render's spans, and what it was built from: the common
    /// space's span mask, then each visible input's.
    std::vector<openvdb::BoolGrid::ConstPtr> unionKey;
    Spans unionSpans;
    /// Pre-shaded models in bricks (the last intermediate render's), by model grid.
    struct Shaded
    {
        std::shared_ptr<const Vec4SGrid> source;
        const Bricks* layout = nullptr;
        std::unique_ptr<Bricks> bricks;
    };
    std::vector<Shaded> shaded;
    /// The ray-record key of the last fused render (empty: none could be recorded), and of
    /// the last record made.
    std::string lastRayKey, recordKey;

    const Bricks& shadedBricks(const std::shared_ptr<const Vec4SGrid>& model, const Bricks& layout)
    {
        for (const Shaded& s : shaded) if (s.source == model && s.layout == &layout) return *s.bricks;
        // One model per input at a time: a new one replaces the input's old one.
        shaded.erase(std::remove_if(shaded.begin(), shaded.end(), [&](const Shaded& s) { return s.layout == &layout; }),
                     shaded.end());
        shaded.push_back(Shaded{model, &layout, std::make_unique<Bricks>(layout, *model)});
        return *shaded.back().bricks;
    }

    /// @brief The camera fit's visible box of each input from the store when it holds it
    /// (keyed by the input's bricks, so by its grid's content, and by what makes its voxels
    /// visible), else computed and stored.
    VisibleBoxHook storedBoxes()
    {
        return [this](const Modality& m, const std::string& key, const std::function<openvdb::BBoxd()>& compute) {
            const VolumeBase* volume = nullptr;
            for (const Entry& e : entries) if (e.source == m.grid()) volume = e.volume();
            if (!store || !volume || volume->storeKey.empty()) return compute();
            constexpr std::uint32_t kFormat = 1;
            const ModelKey k = ModelKey(volume->storeKey).add(std::uint32_t(0x46495442)).add(kFormat).bytes(key.data(), key.size());  // "FITB"
            return findOrBuild<openvdb::BBoxd>(
                store, "raycast-boxes", k,
                [](StoredModel& in) {
                    const openvdb::BBoxd box = *in.read<openvdb::BBoxd>();
                    if (!in.atEnd()) throw FormatError("stored visible box: bytes after the box");
                    return box;
                },
                compute, [](const openvdb::BBoxd& box, ModelWriter& out) { out.write(&box); });
        };
    }

    /// The preparation of modality @a m (colours: read on @a channel).
    Entry& get(const Modality& m, ColourChannel channel)
    {
        for (Entry& e : entries) if (e.source == m.grid() && (!e.colour || e.channel == channel)) return e;
        // A colour read on another channel is prepared anew.
        entries.erase(std::remove_if(entries.begin(), entries.end(), [&](const Entry& e) { return e.source == m.grid(); }),
                      entries.end());
        Entry e;
        e.source = m.grid();
        if (m.voxelClass() == VoxelClass::Label) {
            e.label = std::make_unique<LabelVolume>(m.gridAs<openvdb::Int32Grid>(), m.indexBBox(), store);
        } else if (m.voxelClass() == VoxelClass::Colour) {
            const auto rgb = m.gridAs<openvdb::Vec3SGrid>();
            e.channel = channel;
            e.scalar = std::make_unique<ScalarVolume>(colourChannel(*rgb, channel), m.indexBBox(), store);
            e.colour = std::make_unique<Bricks>(*e.scalar->bricks, *rgb);
        } else {
            e.scalar = std::make_unique<ScalarVolume>(m.gridAs<openvdb::FloatGrid>(), m.indexBBox(), store);
        }
        (e.scalar ? static_cast<VolumeBase&>(*e.scalar) : *e.label).dataField = m.fieldOfView();
        entries.push_back(std::move(e));
        return entries.back();
    }

    /// Drop the grids not in @a used.
    void keep(const std::vector<openvdb::GridBase::ConstPtr>& used)
    {
        entries.erase(std::remove_if(entries.begin(), entries.end(), [&](const Entry& e) {
            return std::find(used.begin(), used.end(), e.source) == used.end();
        }), entries.end());
        // Pre-shaded bricks live as long as the bricks whose layout they share.
        shaded.erase(std::remove_if(shaded.begin(), shaded.end(), [&](const Shaded& s) {
            return std::none_of(entries.begin(), entries.end(),
                                [&](const Entry& e) { return e.volume()->bricks.get() == s.layout; });
        }), shaded.end());
    }
};

Raycaster::Raycaster() : mPrepared(std::make_unique<Prepared>()) {}
Raycaster::~Raycaster() = default;

namespace {

const bool kRegistered = registerRenderer("raycast", [] { return std::make_unique<Raycaster>(); });

/// Colour modalities read their channel with a 1D transfer function.
void checkColourClassifier(const Modality& m, const Classifier& cls)
{
    if (m.voxelClass() == VoxelClass::Colour && cls.kind != Classifier::Kind::Function1D) {
        throw ValueError("modality '" + m.name() + "' holds colours: expected a 1D transfer function on its channel, got a " +
                         (cls.kind == Classifier::Kind::Function2D ? "2D function" : "label table"));
    }
}

/// Per-frame camera, lights and step, for a frame whose finest voxel is @a finest.
Frame makeFrame(const Scene& scene, const Study& study, double finest, const VisibleBoxHook& boxes)
{
    Frame frame;
    frame.camera = resolveCamera(scene, study, boxes);
    frame.stage.lights = ShadingLights(resolveLighting(scene, frame.camera));
    frame.stage.shade = scene.shading == ShadingModel::SurfaceAndVolume;
    frame.settings = scene.settings;
    frame.step = scene.settings.step * finest;
    frame.window = 32.0 * finest;
    frame.stage.stepOpacity = pipeline::StepOpacity(float(frame.step / scene.settings.opacityUnitMm));
    return frame;
}

/// @brief The union of @a inputs' spans in the index space of @a common (unionLeaves()), from
/// @a store when it holds them (keyed by the inputs' mask leaves and transforms), else made
/// and stored.
Spans storedUnion(const std::vector<const VolumeBase*>& inputs, const VolumeBase& common, ModelStore* store)
{
    ModelKey key;
    if (store) {
        constexpr std::uint32_t kFormat = 1;  // bump when what the union or its store holds changes
        key.add(std::uint32_t(0x554e494f)).add(kFormat);  // "UNIO"
        key.bytes(common.spans.worldToIndex.asPointer(), 16 * sizeof(double));
        std::vector<openvdb::Coord> origins;
        for (const VolumeBase* in : inputs) {
            origins.clear();
            for (auto leaf = in->spans.mask->tree().cbeginLeaf(); leaf; ++leaf) origins.push_back(leaf->origin());
            key.bytes(in->indexToWorld.asPointer(), 16 * sizeof(double));
            key.add(std::uint64_t(origins.size())).add(hashBytes(origins.data(), origins.size() * sizeof(openvdb::Coord)));
        }
    }
    auto make = [&] {
        Spans s;
        s.worldToIndex = common.spans.worldToIndex;
        return s;
    };
    std::vector<openvdb::Coord> origins;  // kept until the store has written them
    return findOrBuild<Spans>(
        key.empty() ? nullptr : store, "raycast-spans", key,
        [&](StoredModel& in) {
            Spans s = make();
            s.loadAllOn(in);
            if (!in.atEnd()) throw FormatError("stored spans: bytes after the proximity cloud");
            return s;
        },
        [&] {
            Spans s = make();
            s.set(unionLeaves(inputs, common));
            return s;
        },
        [&](const Spans& s, ModelWriter& out) { s.saveAllOn(out, origins); });
}

/// @brief The cache key of a fused frame's ray record: what the fusion stage's inputs along
/// each ray depend on (the weights only by what they read). Grids and models are named by
/// address; @a keyed receives them, for the record to hold.
std::string rayRecordKey(const Study& study, const Scene& scene, const FusedFrame& fusedFrame, const Frame& frame,
                         const IntermediateModels* models, std::vector<std::shared_ptr<const void>>& keyed)
{
    const FusionSpec& spec = *scene.fusion;
    const bool shadedBefore = spec.mode == FusionMode::Shading || spec.mode == FusionMode::Colour;
    Fingerprint fp;
    fp.add(scene.width).add(scene.height).add(frame.step).add(frame.stage.stepOpacity.stepOverReference())
        .add(frame.settings.earlyTermination).add(frame.settings.depthThreshold).add(frame.settings.jitter)
        .add(fusedFrame.weightsReadValues)
        .add(spec.weights.usesGradients()).add(frame.stage.shade).add(fusedFrame.preshaded);
    if (shadedBefore) {
        fp.add(fingerprint(resolveLighting(scene, frame.camera))).add(frame.stage.ramp.lo).add(frame.stage.ramp.hi);
    }
    std::ostringstream key;
    key << "rays/" << fusionModeName(spec.mode) << "/camera=" << std::hex << fingerprint(frame.camera);
    // A joint function decides the samples' materials and which are recorded.
    if (frame.stage.joint) key << "/joint=" << fingerprint(*frame.stage.joint);
    for (size_t i = 0; i < fusedFrame.inputs.size(); ++i) {
        const Modality& m = study.at(spec.inputs[i].modality);
        const pipeline::ResolvedInput& in = fusedFrame.inputs[i].resolved;
        keyed.push_back(m.grid());
        key << "/" << m.name() << "@" << static_cast<const void*>(m.grid().get()) << ",tf=" << fingerprint(in.cls);
        fp.add(in.lo).add(in.invRange);
        if (fusedFrame.preshaded && models) {
            keyed.push_back(models->shaded[i]);
            key << ",shaded@" << static_cast<const void*>(models->shaded[i].get());
        }
    }
    key << "/" << fp.value();
    return key.str();
}

} // namespace

ModelNeeds Raycaster::modelNeeds(FusionMode mode) const
{
    ModelNeeds n;
    n.fusedProperty = mode == FusionMode::Property;
    n.shaded = mode == FusionMode::Colour;
    return n;
}

Image Raycaster::renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* statsOut,
                             const ProgressFn& progress)
{
    mPrepared->store = context.store;
    mPrepared->cache = context.cache;
    if (scene.fusion) return renderFused(study, scene, context, statsOut, progress);
    if (sceneModality(scene, study).isSurface()) return renderFused(study, surfacesAsFusion(scene, study), context, statsOut, progress);
    Image image = renderMonomodal(study, scene, statsOut, progress);
    mPrepared->keep({sceneModality(scene, study).grid()});
    return image;
}

Image Raycaster::renderMonomodal(const Study& study, const Scene& scene, RenderStats* statsOut, const ProgressFn& progress)
{
    RenderStats stats;
    const auto setupStart = std::chrono::steady_clock::now();
    const Modality& m = sceneModality(scene, study);
    if (m.activeVoxelCount() == 0) throw ValueError("modality '" + m.name() + "' has no active voxels to render");
    const Classifier cls = resolveClassifier(scene, m);
    checkColourClassifier(m, cls);
    Prepared::Entry& e = mPrepared->get(m, cls.channel);
    const double finest = e.volume()->finestVoxel;
    Frame frame = makeFrame(scene, study, finest, mPrepared->storedBoxes());
    const auto [lo, hi] = m.valueRange();
    const double range = hi > lo ? hi - lo : 1.0;
    // Label surfaces: the indicator's gradient is ~0.5 per voxel at a boundary.
    const double gradScale = m.voxelClass() == VoxelClass::Label ? 1.0 / finest : range;
    frame.stage.ramp = pipeline::SurfaceRamp(float(scene.surfaceLo * gradScale), float(scene.surfaceHi * gradScale));
    if (cls.kind == Classifier::Kind::Function1D && m.voxelClass() != VoxelClass::Label) {
        frame.stepAlpha = frame.stage.stepOpacity.exactTable(cls.tf1, TransferFunction1D::kTableSize);
        if (scene.settings.preintegration && scene.settings.blend == BlendMode::Composite) {
            frame.preintegrated = mPrepared->preIntegrate(cls, frame.stage.stepOpacity.stepOverReference(), lo, hi);
        }
    }
    frame.valueLo = float(lo);
    frame.valueHi = float(hi > lo ? hi : lo + 1.0);

    // Composition with a 1D function samples only leaves that reach its first opaque value.
    const bool leap = scene.settings.blend == BlendMode::Composite && cls.kind == Classifier::Kind::Function1D;
    const double threshold = leap ? cls.tf1.firstOpaqueValue() : -HUGE_VAL;
    bool anything;
    if (e.scalar) {
        anything = e.scalar->setSpanThreshold(threshold, scene.clip, mPrepared->store);
    } else if (scene.settings.blend == BlendMode::Composite) {
        anything = e.label->setVisibleLabels([&](int id) { return cls.labels.classify(id).alpha > 0.0f; }, scene.clip,
                                             mPrepared->store);
    } else {
        anything = e.label->setVisibleLabels([](int) { return true; }, scene.clip, mPrepared->store);
    }
    frame.clip = scene.clip;
    stats.setupSeconds = secondsSince(setupStart);

    const auto renderStart = std::chrono::steady_clock::now();
    Image image(scene.width, scene.height);
    if (!anything) {
        // Nothing can be visible: the image stays transparent.
    } else if (e.scalar) {
        renderVolume(*e.scalar, cls, frame, threaded(), image, stats, progress, e.colour.get());
    } else {
        renderVolume(*e.label, cls, frame, threaded(), image, stats, progress);
    }
    stats.renderSeconds = secondsSince(renderStart);
    if (scene.aov) pipeline::addImageLayer(image, m.name(), image, 1.0f);  // one input: its layer is the image
    if (statsOut) *statsOut = stats;
    return image;
}

const Spans* Raycaster::prepareInputs(const Study& study, const FusionSpec& spec, const pipeline::Clipping& clip,
                                      const IntermediateModels* models, const Classifier* fused, FusedFrame& fusedFrame,
                                      double& finest)
{
    std::vector<openvdb::GridBase::ConstPtr> used;
    for (const FusionInput& input : spec.inputs) used.push_back(study.at(input.modality).grid());
    std::vector<pipeline::ResolvedInput> resolved = pipeline::resolveInputs(study, spec, fused, clip);
    finest = HUGE_VAL;
    double finestSurface = HUGE_VAL;
    for (size_t i = 0; i < spec.inputs.size(); ++i) {
        const Modality& m = study.at(spec.inputs[i].modality);
        if (spec.mode != FusionMode::Property) checkColourClassifier(m, resolved[i].cls);
        Prepared::Entry& e = mPrepared->get(m, resolved[i].cls.channel);
        FusedInput in;
        in.resolved = std::move(resolved[i]);
        in.volume = e.volume();
        in.colour = e.colour.get();
        const pipeline::ResolvedInput& res = in.resolved;
        in.visible = res.surface ? e.scalar->setCrossings(res.clips, mPrepared->store)
                   : e.scalar ? e.scalar->setSpanThreshold(res.visibleFrom, res.clips, mPrepared->store)
                              : e.label->setVisibleLabels([&](int id) { return res.labelVisible(id); }, res.clips,
                                                          mPrepared->store);
        if (fusedFrame.preshaded) {
            const auto& model = models->shaded[i];
            in.shaded = &mPrepared->shadedBricks(model, *in.volume->bricks);
            const openvdb::Vec4s bg = model->background();
            in.shadedEmpty = openvdb::Vec3s(bg[0], bg[1], bg[2]);
            in.shadedEmptyAlpha = bg[3];  // corrected for the step by the caller
        }
        // The step follows the finest grid with something to show; surfaces only where
        // nothing else shows (their crossings are found exactly between lattice points,
        // whatever the step: it bounds only the thinnest feature a ray can find).
        in.readable = in.volume->bricks->size() > 0;
        if (res.surface) in.distances = e.scalar->grid.get();
        if (in.visible) {
            double& f = res.surface ? finestSurface : finest;
            f = std::min(f, in.volume->finestVoxel);
        }
        fusedFrame.inputs.push_back(std::move(in));
    }
    mPrepared->keep(used);
    if (finest == HUGE_VAL) finest = finestSurface;
    if (finest == HUGE_VAL) finest = 1.0;  // nothing to show: any step
    // One set of spans for all inputs, in the index space of the finest.
    const VolumeBase* common = nullptr;
    std::vector<const VolumeBase*> visible;
    for (const FusedInput& in : fusedFrame.inputs) {
        if (!in.visible) continue;
        visible.push_back(in.volume);
        if (!common || in.volume->finestVoxel < common->finestVoxel) common = in.volume;
    }
    if (!common) return nullptr;
    std::vector<openvdb::BoolGrid::ConstPtr> key{common->spans.mask};
    for (const VolumeBase* v : visible) key.push_back(v->spans.mask);
    Prepared& p = *mPrepared;
    if (key != p.unionKey) {
        p.unionSpans = storedUnion(visible, *common, p.store);
        p.unionKey = key;
    }
    return &p.unionSpans;
}

Image Raycaster::renderFused(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* statsOut,
                             const ProgressFn& progress)
{
    const FusionSpec& spec = *scene.fusion;
    if (spec.mode == FusionMode::Image) {
        std::vector<openvdb::GridBase::ConstPtr> used;
        Image out = sparse::renderImageFusion(study, scene, statsOut, progress, [&](const Scene& one, RenderStats* s) {
            used.push_back(study.at(one.modality).grid());
            if (study.at(one.modality).isSurface()) return renderFused(study, surfacesAsFusion(one, study), context, s, {});
            return renderMonomodal(study, one, s, {});
        });
        mPrepared->keep(used);
        return out;
    }
    const bool intermediate = scene.pipeline == Scene::Pipeline::Intermediate;
    const IntermediateModels* models = context.models.get();
    if (intermediate && (spec.mode == FusionMode::Property || spec.mode == FusionMode::Colour)) {
        const bool fits = models && (spec.mode == FusionMode::Property ? models->fusedProperty != nullptr
                                                                        : models->shaded.size() == spec.inputs.size());
        if (!fits) {
            throw ValueError(std::string("raycast: the intermediate pipeline of ") + fusionModeName(spec.mode) +
                             " reads the models modelNeeds() names; expected them in the render context, got none");
        }
        if (spec.mode == FusionMode::Property) {
            Study one;
            Scene s;
            fusedPropertyScene(study, scene, models->fusedProperty, name(), one, s);
            Image image = renderMonomodal(one, s, statsOut, progress);
            std::vector<openvdb::GridBase::ConstPtr> used{models->fusedProperty};
            for (const FusionInput& in : spec.inputs) used.push_back(study.at(in.modality).grid());
            mPrepared->keep(used);
            return image;
        }
    }

    RenderStats stats;
    const auto setupStart = std::chrono::steady_clock::now();
    FusedFrame fusedFrame;
    fusedFrame.mode = spec.mode;
    fusedFrame.weights = spec.weights;
    fusedFrame.preshaded = intermediate && spec.mode == FusionMode::Colour;
    fusedFrame.weightsReadValues = spec.weights.kind == WeightFunction::Kind::Rules || spec.weights.kind == WeightFunction::Kind::Table;
    fusedFrame.recordValues = fusedFrame.weightsReadValues || (spec.mode == FusionMode::PropertyGradient && spec.joint);
    fusedFrame.aov = scene.aov;
    Classifier fused;  // pf: the fused property's transfer function
    if (spec.mode == FusionMode::Property) fused = resolveFusedClassifier(spec);
    double finest = 1.0;
    fusedFrame.spans = prepareInputs(study, spec, scene.clip, models, spec.mode == FusionMode::Property ? &fused : nullptr, fusedFrame, finest);
    Frame frame = makeFrame(scene, study, finest, mPrepared->storedBoxes());
    frame.stage.fused = std::move(fused);
    frame.stage.setJoint(spec);
    for (FusedInput& in : fusedFrame.inputs) in.shadedEmptyAlpha = frame.stage.stepOpacity(in.shadedEmptyAlpha);
    // Pre-integration classifies each input's segments where each input is classified on its
    // own (pgf without a joint function, mf, sf, cf from the grids): 1D functions through
    // their tables, labels by halves.
    const bool preintegrate = scene.settings.preintegration && !fusedFrame.preshaded && spec.mode != FusionMode::Property &&
                              !frame.stage.joint;
    for (size_t i = 0; preintegrate && i < fusedFrame.inputs.size(); ++i) {
        pipeline::ResolvedInput& res = fusedFrame.inputs[i].resolved;
        if (res.surface || !fusedFrame.inputs[i].readable) continue;
        if (res.label) {
            res.preintegrate = true;
        } else if (res.cls.kind == Classifier::Kind::Function1D) {
            const auto [lo, hi] = study.at(spec.inputs[i].modality).valueRange();
            fusedFrame.preintegrated.push_back(
                mPrepared->preIntegrate(res.cls, frame.stage.stepOpacity.stepOverReference(), lo, hi));
            res.preintegrated = fusedFrame.preintegrated.back().get();
            res.preintegrate = true;
        }
    }
    // Gradients on the common scale (value windows mapped to [0, 1]), per mm.
    frame.stage.ramp = pipeline::SurfaceRamp(scene.surfaceLo, scene.surfaceHi);
    if (spec.mode == FusionMode::Property && frame.stage.fused.kind == Classifier::Kind::Function1D) {
        frame.stage.fusedStepAlpha = frame.stage.stepOpacity.exactTable(frame.stage.fused.tf1, TransferFunction1D::kTableSize);
    }
    stats.setupSeconds = secondsSince(setupStart);

    const auto renderStart = std::chrono::steady_clock::now();
    Image image(scene.width, scene.height);
    if (scene.aov) for (const FusionInput& in : spec.inputs) image.addLayer(in.modality);
    // The intermediate pipeline of pgf, mf, sf and cf keeps a ray record in the session's
    // cache; re-fusion (only the weights changed) replays it. Per-input outputs are made by
    // marching (the record's replays have no per-input shares).
    // Rays through surfaces are marched: a record keeps samples, not crossings.
    const bool surfaces = std::any_of(fusedFrame.inputs.begin(), fusedFrame.inputs.end(),
                                      [](const FusedInput& in) { return in.resolved.surface; });
    const bool recordable = intermediate && context.cache && spec.mode != FusionMode::Property && !scene.aov && !surfaces &&
        !preintegrate &&  // a record's samples are classified alone
        (spec.mode == FusionMode::Shading || spec.mode == FusionMode::Colour ||
         frame.stage.joint ||  // pgf with a joint function: the record keeps the joint points
         std::none_of(fusedFrame.inputs.begin(), fusedFrame.inputs.end(), [](const FusedInput& in) {
             // pgf and mf record table indices: a colour's material is not one of them.
             return in.resolved.cls.kind == Classifier::Kind::Function2D || in.resolved.colour;
         }));
    std::vector<std::shared_ptr<const void>> keyed;
    const std::string rayKey = fusedFrame.spans && recordable ? rayRecordKey(study, scene, fusedFrame, frame, models, keyed) : "";
    if (!rayKey.empty()) {
        renderRecorded(fusedFrame, frame, rayKey, std::move(keyed), *context.cache, image, stats, progress);
    } else if (fusedFrame.spans) {
        renderFusedImage(fusedFrame, frame, threaded(), image, stats, progress);
    }
    mPrepared->lastRayKey = rayKey;
    stats.renderSeconds = secondsSince(renderStart);
    if (statsOut) *statsOut = stats;
    return image;
}

void Raycaster::renderRecorded(const FusedFrame& fusedFrame, const Frame& frame, const std::string& rayKey,
                               std::vector<std::shared_ptr<const void>> keyed, ModelCache& cache, Image& image,
                               RenderStats& stats, const ProgressFn& progress)
{
    // A record is made by the second render of the same rays, so that a camera orbit never
    // pays for one, and replayed by every later render of them.
    if (rayKey != mPrepared->lastRayKey && !cache.contains(rayKey)) {
        renderFusedImage(fusedFrame, frame, threaded(), image, stats, progress);
        return;
    }
    // The renderer keeps one record, its current rays': records of other views are seldom
    // seen again, and each is the size of several grid models.
    bool rendered = false;
    const std::shared_ptr<const RayRecord> record = cache.get<RayRecord>(rayKey,
        [&]() -> std::shared_ptr<const RayRecord> {
            if (!mPrepared->recordKey.empty()) cache.erase(mPrepared->recordKey);
            mPrepared->recordKey = rayKey;
            auto out = std::make_shared<RayRecord>(fusedFrame, image.width(), image.height());
            renderFusedImage(fusedFrame, frame, threaded(), image, stats, progress, out.get());
            out->shrink();
            out->keyed = std::move(keyed);
            rendered = true;
            return out;
        },
        [](const RayRecord& r) { return r.memUsage(); });
    if (!rendered) renderFusedImage(fusedFrame, frame, threaded(), image, stats, progress, nullptr, record.get());
}

} // namespace sparse::raycast
