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
#include <sstream>

namespace sparse::splat {

using namespace detail;

namespace {

const bool kRegistered = registerRenderer("splat", [] { return std::make_unique<Splatter>(); });

double seconds(std::chrono::steady_clock::time_point since)
{
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

/// The leaves of @a tree (in its index space) holding a value @a visible accepts, and the
/// leaves inside its active tiles of such a value, inside @a field.
template<typename TreeT, typename VisibleFn>
std::vector<openvdb::Coord> visibleLeaves(const TreeT& tree, const openvdb::CoordBBox& field, const VisibleFn& visible)
{
    std::vector<openvdb::Coord> out;
    const openvdb::CoordBBox cells(field.min().offsetBy(-8), field.max().offsetBy(8));
    for (auto leaf = tree.cbeginLeaf(); leaf; ++leaf) {
        if (!cells.hasOverlap(leaf->getNodeBoundingBox())) continue;
        bool any = false;
        for (openvdb::Index i = 0; i < TreeT::LeafNodeType::SIZE && !any; ++i) any = visible(leaf->getValue(i));
        if (any) out.push_back(leaf->origin());
    }
    auto tiles = tree.cbeginValueOn();
    tiles.setMaxDepth(TreeT::ValueOnCIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) {
        if (!visible(*tiles)) continue;
        openvdb::CoordBBox box = tiles.getBoundingBox();
        box.intersect(cells);
        if (box.empty()) continue;
        for (int x = box.min().x() & ~7; x <= box.max().x(); x += 8)
            for (int y = box.min().y() & ~7; y <= box.max().y(); y += 8)
                for (int z = box.min().z() & ~7; z <= box.max().z(); z += 8) out.emplace_back(x, y, z);
    }
    return out;
}

} // namespace

/// What the splatter keeps between renders: gradients and colour channels by grid, and the
/// last frame's leaves to splat with what they were made of.
struct Splatter::Prepared
{
    struct Derived
    {
        openvdb::GridBase::ConstPtr source;
        ColourChannel channel = ColourChannel::Luminance;
        openvdb::FloatGrid::ConstPtr scalar;   ///< colours: the channel
        openvdb::Vec3SGrid::ConstPtr gradient;
    };
    std::vector<Derived> derived;

    struct LeafKey
    {
        std::vector<const void*> grids;
        std::vector<double> numbers;
        std::vector<pipeline::Clipping> clips;
        bool operator==(const LeafKey& o) const { return grids == o.grids && numbers == o.numbers && clips == o.clips; }
    };
    /// An input's leaves whose cells can be visible, and what they depend on.
    struct VisibleKey
    {
        const void* grid;
        double from, labelFrom;
        std::uint64_t classifier;
        openvdb::CoordBBox field;
        pipeline::Clipping clips;
        bool operator==(const VisibleKey& o) const
        {
            return grid == o.grid && from == o.from && (labelFrom == o.labelFrom || (std::isnan(labelFrom) && std::isnan(o.labelFrom))) &&
                   classifier == o.classifier && field == o.field && clips == o.clips;
        }
    };
    std::vector<std::pair<VisibleKey, std::vector<openvdb::Coord>>> visible;

    /// The visible leaves under @a key, scanned by @a scan if not kept (one entry per grid).
    template<typename ScanFn>
    std::vector<openvdb::Coord> visibleLeaves(const VisibleKey& key, const ScanFn& scan)
    {
        for (auto& e : visible) if (e.first == key) return e.second;
        visible.erase(std::remove_if(visible.begin(), visible.end(), [&](const auto& e) { return e.first.grid == key.grid; }),
                      visible.end());
        visible.emplace_back(key, scan());
        return visible.back().second;
    }

    LeafKey leafKey;
    std::string lastSheetKey, recordKey;  ///< the last frame's sheet-record key, and the record kept
    std::shared_ptr<const openvdb::BoolTree> mask;  ///< the voxels worth splatting
    std::vector<openvdb::Coord> leafOrigins;        ///< its leaves

    /// The scalar and (@a withGradient) the gradient of @a m (colours: read on @a channel).
    const Derived& get(const Modality& m, ColourChannel channel, bool withGradient, bool threaded)
    {
        auto it = std::find_if(derived.begin(), derived.end(), [&](const Derived& d) {
            return d.source == m.grid() && (m.voxelClass() != VoxelClass::Colour || d.channel == channel);
        });
        if (it == derived.end()) {
            Derived d;
            d.source = m.grid();
            d.channel = channel;
            if (m.voxelClass() == VoxelClass::Colour) d.scalar = colourChannel(*m.gridAs<openvdb::Vec3SGrid>(), channel, threaded);
            else if (m.voxelClass() != VoxelClass::Label) d.scalar = m.gridAs<openvdb::FloatGrid>();
            derived.push_back(d);
            it = derived.end() - 1;
        }
        if (withGradient && !it->gradient) {
            it->gradient = m.voxelClass() == VoxelClass::Label ? worldGradient(*m.gridAs<openvdb::Int32Grid>(), threaded)
                                                               : worldGradient(*it->scalar, threaded);
        }
        return *it;
    }

    void keep(const std::vector<openvdb::GridBase::ConstPtr>& used)
    {
        derived.erase(std::remove_if(derived.begin(), derived.end(), [&](const Derived& d) {
            return std::find(used.begin(), used.end(), d.source) == used.end();
        }), derived.end());
        visible.erase(std::remove_if(visible.begin(), visible.end(), [&](const auto& e) {
            return std::none_of(used.begin(), used.end(), [&](const auto& g) { return g.get() == e.first.grid; });
        }), visible.end());
    }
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

/// The monomodal render of @a scene as a fusion of one input with weight 1.
FusionSpec monomodalFusion(const Scene& scene, const Study& study)
{
    FusionSpec f;
    f.mode = FusionMode::Material;
    FusionInput in;
    in.modality = sceneModality(scene, study).name();
    in.classification = scene.classification;
    f.inputs = {in};
    f.weights.constant = {1.0f};
    return f;
}

} // namespace

Image Splatter::renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* statsOut,
                            const ProgressFn& progress)
{
    const bool intermediate = scene.pipeline == Scene::Pipeline::Intermediate;
    if (scene.fusion && scene.fusion->mode == FusionMode::Image) {
        return renderImageFusion(study, scene, statsOut, progress,
                                 [&](const Scene& one, RenderStats* s) { return renderScene(study, one, context, s, {}); });
    }
    if (scene.fusion && intermediate && scene.fusion->mode == FusionMode::Property) {
        if (!context.models || !context.models->fusedProperty) {
            throw ValueError("splat: the intermediate pipeline of pf reads the fused property model; expected it in the "
                             "render context, got none");
        }
        Study one;
        Scene s;
        fusedPropertyScene(study, scene, context.models->fusedProperty, name(), one, s);
        return renderScene(one, s, {}, statsOut, progress);
    }

    RenderStats stats;
    const auto setupStart = std::chrono::steady_clock::now();
    const bool mono = !scene.fusion;
    const FusionSpec spec = mono ? monomodalFusion(scene, study) : *scene.fusion;
    const size_t n = spec.inputs.size();
    const IntermediateModels* models = intermediate ? context.models.get() : nullptr;

    auto frame = std::make_unique<SplatFrame>();
    SplatFrame& f = *frame;
    f.mode = spec.mode;
    f.weights = spec.weights;
    f.aov = scene.aov && !mono;
    f.settings = scene.settings;
    f.blend = mono ? scene.settings.blend : BlendMode::Composite;
    f.lowpass = mLowpass;
    f.tile = mTile;
    Classifier fused;
    if (spec.mode == FusionMode::Property) fused = resolveFusedClassifier(spec);
    f.resolved = pipeline::resolveInputs(study, spec, spec.mode == FusionMode::Property ? &fused : nullptr, scene.clip);
    // Which classification order: the models where the intermediate pipeline hands them.
    const bool preclassified = models && !mPostClassify && (spec.mode == FusionMode::Material || spec.mode == FusionMode::Shading) &&
                               models->materials.size() == n && models->gradients.size() == n;
    const bool preshaded = models && !mPostClassify && spec.mode == FusionMode::Colour && models->shaded.size() == n;
    f.path = preshaded ? Path::Preshaded : preclassified ? Path::PreClassified : Path::Post;

    std::vector<openvdb::GridBase::ConstPtr> used;
    double finest = HUGE_VAL;
    int reference = -1;
    f.inputs.resize(n);
    f.channelBackground = {0.0f};
    std::vector<std::vector<openvdb::Coord>> visible(n);
    for (size_t i = 0; i < n; ++i) {
        const Modality& m = study.at(spec.inputs[i].modality);
        pipeline::ResolvedInput& res = f.resolved[i];
        if (f.blend != BlendMode::Composite) {
            res.visibleFrom = -HUGE_VAL;  // projections read every value
            res.labelVisibleFrom = 0.0;
        }
        if (m.voxelClass() == VoxelClass::Colour && res.cls.kind != Classifier::Kind::Function1D && spec.mode != FusionMode::Property) {
            throw ValueError("modality '" + m.name() + "' holds colours: expected a 1D transfer function on its channel");
        }
        used.push_back(m.grid());
        SplatInput& in = f.inputs[i];
        in.res = &res;
        in.label = m.voxelClass() == VoxelClass::Label;
        in.worldToIndex = indexToWorldOf(*m.grid()).inverse();
        const bool modelGradient = models && i < models->gradients.size() && models->gradients[i];
        const Prepared::Derived& d = mPrepared->get(m, res.cls.channel, f.path == Path::Post && !modelGradient, threaded());
        in.scalar = d.scalar;
        if (in.label) in.ids = m.gridAs<openvdb::Int32Grid>();
        in.gradient = modelGradient ? models->gradients[i] : d.gradient;
        std::vector<float> bg;
        const float vbg = res.background;
        if (f.path == Path::PreClassified) {
            in.source = Source::Materials;
            in.materials = models->materials[i];
            const openvdb::Vec4s ca = in.materials->colourAlpha->background(), em = in.materials->emission->background();
            const openvdb::Vec3s ph = in.materials->phong->background();
            bg = {ca[0], ca[1], ca[2], ca[3], em[0], em[1], em[2], em[3], ph[0], ph[1], ph[2], 0, 0, 0, vbg};
        } else if (f.path == Path::Preshaded) {
            in.source = Source::Preshaded;
            in.shaded = models->shaded[i];
            const openvdb::Vec4s c = in.shaded->background();
            bg = {c[0], c[1], c[2], c[3], vbg};
        } else if (in.label) {
            in.source = Source::Label;
            bg = {0, 0, 0};
        } else if (m.voxelClass() == VoxelClass::Colour) {
            in.source = Source::Colour;
            in.rgb = m.gridAs<openvdb::Vec3SGrid>();
            const openvdb::Vec3s c = in.rgb->background();
            bg = {vbg, 0, 0, 0, c[0], c[1], c[2]};
        } else {
            in.source = Source::Scalar;
            bg = {vbg, 0, 0, 0};
        }
        in.channel = f.channels;
        f.channels += channelCount(in.source);
        f.channelBackground.insert(f.channelBackground.end(), bg.begin(), bg.end());
        if (in.label) in.labelSlot = f.labels++;
        in.readable = m.activeVoxelCount() > 0 || m.grid()->baseTree().leafCount() > 0;
        if (!in.readable) continue;
        // The leaves whose cells can be visible under this input's function (scanned again
        // only when what they depend on changes).
        Prepared::VisibleKey vkey{m.grid().get(), res.visibleFrom, res.labelVisibleFrom, fingerprint(res.cls), res.field, res.clips};
        visible[i] = mPrepared->visibleLeaves(vkey, [&] {
            std::vector<openvdb::Coord> leaves;
            if (in.label) {
                leaves = visibleLeaves(in.ids->tree(), res.field, [&](int id) { return res.labelVisible(id); });
            } else if (res.visibleFrom != HUGE_VAL) {
                const double from = res.visibleFrom;
                leaves = visibleLeaves(in.scalar->tree(), res.field, [&](float v) { return v >= from; });
            }
            if (!res.clips.empty()) {
                const openvdb::Mat4d toWorld = indexToWorldOf(*m.grid());
                leaves.erase(std::remove_if(leaves.begin(), leaves.end(), [&](const openvdb::Coord& o) {
                    openvdb::Vec3d corners[8];
                    for (int c = 0; c < 8; ++c) corners[c] = apply(toWorld, o.asVec3d() + openvdb::Vec3d(8.0 * ((c >> 2) & 1), 8.0 * ((c >> 1) & 1), 8.0 * (c & 1)));
                    return pipeline::cutsAway(res.clips, corners);
                }), leaves.end());
            }
            return leaves;
        });
        if (m.name() == mReference) reference = int(i);  // the named lattice, visible or not
        if (visible[i].empty()) continue;
        const openvdb::Vec3d vs = m.voxelSize();
        const double v = std::min(vs.x(), std::min(vs.y(), vs.z()));
        if (mReference.empty() && v < finest) reference = int(i);
        finest = std::min(finest, v);
    }
    if (finest == HUGE_VAL) reference = -1;  // nothing can be visible
    mPrepared->keep(used);
    if (!mReference.empty() && std::none_of(spec.inputs.begin(), spec.inputs.end(), [&](const FusionInput& in) { return in.modality == mReference; })) {
        throw ValueError("renderer.reference: expected one of the rendered modalities, got '" + mReference + "'");
    }
    if (mono && study.at(spec.inputs[0].modality).activeVoxelCount() == 0) {
        throw ValueError("modality '" + spec.inputs[0].modality + "' has no active voxels to render");
    }
    if (f.blend != BlendMode::Composite) {
        f.dataChannel = f.channels++;
        f.channelBackground.push_back(0.0f);
    }
    f.padded = (f.channels + 3) & ~3;
    f.recordStride = 3 + f.labels + f.padded;

    // Frame constants: camera, lights, step.
    f.setCamera(resolveCamera(scene, study));
    f.stage.lights = ShadingLights(resolveLighting(scene, f.camera));
    f.stage.shade = scene.shading == ShadingModel::SurfaceAndVolume;
    if (finest == HUGE_VAL) finest = 1.0;  // nothing to show: any step
    f.dz = scene.settings.step * finest;
    f.stage.stepOpacity = pipeline::StepOpacity(float(f.dz / scene.settings.opacityUnitMm));
    f.stage.ramp = pipeline::SurfaceRamp(scene.surfaceLo, scene.surfaceHi);
    if (mono && f.inputs[0].label) {
        // Label surfaces: the indicator's gradient is ~0.5 per voxel at a boundary.
        f.stage.ramp = pipeline::SurfaceRamp(float(scene.surfaceLo / finest), float(scene.surfaceHi / finest));
    }
    f.stage.fused = std::move(fused);
    if (spec.mode == FusionMode::Property && f.stage.fused.kind == Classifier::Kind::Function1D) {
        f.stage.fusedStepAlpha = f.stage.stepOpacity.exactTable(f.stage.fused.tf1, TransferFunction1D::kTableSize);
    }
    if (mono) {
        const auto [lo, hi] = study.at(spec.inputs[0].modality).valueRange();
        f.valueLo = float(lo);
        f.valueHi = float(hi > lo ? hi : lo + 1.0);
    }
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
        const Modality& ref = study.at(spec.inputs[size_t(reference)].modality);
        f.refIndexToWorld = indexToWorldOf(*ref.grid());
        f.refWorldToIndex = f.refIndexToWorld.inverse();
        f.kernel = LatticeKernel(f.refIndexToWorld.getMat3(), f.camera, mKernel);
        // Inputs on the reference lattice (up to whole voxels) are read, not sampled.
        for (SplatInput& in : f.inputs) {
            const openvdb::Mat4d m = in.worldToIndex * f.refIndexToWorld;
            bool lattice = true;
            for (int r = 0; r < 3; ++r) {
                for (int c = 0; c < 3; ++c) lattice = lattice && std::abs(m(r, c) - (r == c ? 1.0 : 0.0)) < 1e-9;
                lattice = lattice && std::abs(m(r, 3) - std::round(m(r, 3))) < 1e-6;
            }
            in.onLattice = lattice;
            if (lattice) in.shift = openvdb::Coord(int(std::lround(m(0, 3))), int(std::lround(m(1, 3))), int(std::lround(m(2, 3))));
        }
        // The leaves to splat: every input's visible leaves in the reference index space,
        // reached by their cells and the kernel (kept while nothing they depend on changes).
        Prepared::LeafKey key;
        key.numbers = {double(reference), mKernel};
        for (size_t i = 0; i < n; ++i) {
            const pipeline::ResolvedInput& res = f.resolved[i];
            key.grids.push_back(used[i].get());
            key.numbers.insert(key.numbers.end(), {res.visibleFrom, res.labelVisibleFrom, double(fingerprint(res.cls))});
            key.clips.push_back(res.clips);
        }
        if (!(key == mPrepared->leafKey)) {
            openvdb::BoolTree touched(false);
            const double reach = kCut * mKernel + 1.0;
            for (size_t i = 0; i < n; ++i) {
                const openvdb::Mat4d toRef = f.refWorldToIndex * f.inputs[i].worldToIndex.inverse();
                for (const openvdb::Coord& o : visible[i]) {
                    openvdb::Vec3d lo(HUGE_VAL), hi(-HUGE_VAL);
                    for (int c = 0; c < 8; ++c) {
                        // The leaf's cells reach one voxel past it.
                        const openvdb::Vec3d p = apply(toRef, o.asVec3d() + openvdb::Vec3d(-1.0 + 10.0 * ((c >> 2) & 1), -1.0 + 10.0 * ((c >> 1) & 1), -1.0 + 10.0 * (c & 1)));
                        lo = openvdb::math::minComponent(lo, p);
                        hi = openvdb::math::maxComponent(hi, p);
                    }
                    const openvdb::Coord a(floorToInt(lo.x() - reach), floorToInt(lo.y() - reach), floorToInt(lo.z() - reach));
                    const openvdb::Coord b(floorToInt(hi.x() + reach), floorToInt(hi.y() + reach), floorToInt(hi.z() + reach));
                    for (int x = a.x() >> 3; x <= b.x() >> 3; ++x)
                        for (int y = a.y() >> 3; y <= b.y() >> 3; ++y)
                            for (int z = a.z() >> 3; z <= b.z() >> 3; ++z) touched.touchLeaf(openvdb::Coord(x * 8, y * 8, z * 8));
                }
            }
            std::vector<openvdb::Coord> candidates;
            for (auto leaf = touched.cbeginLeaf(); leaf; ++leaf) candidates.push_back(leaf->origin());
            mPrepared->mask = splatMask(f, candidates, int(std::ceil(2.0 * kCut * mKernel)), threaded());
            mPrepared->leafOrigins.clear();
            for (auto leaf = mPrepared->mask->cbeginLeaf(); leaf; ++leaf) mPrepared->leafOrigins.push_back(leaf->origin());
            mPrepared->leafKey = key;
        }
        f.mask = mPrepared->mask;
        // Each leaf's screen box and depths under this camera.
        const std::vector<openvdb::Coord>& origins = mPrepared->leafOrigins;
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
    stats.setupSeconds = seconds(setupStart);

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
                record->keyed.push_back(used[i]);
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
    stats.renderSeconds = seconds(renderStart);
    if (mono && scene.aov) pipeline::addImageLayer(image, spec.inputs[0].modality, image, 1.0f);
    if (statsOut) *statsOut = stats;
    return image;
}

} // namespace sparse::splat
