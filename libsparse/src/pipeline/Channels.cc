#include <sparse/pipeline/Channels.h>

#include <sparse/Exceptions.h>
#include <sparse/Fusion.h>
#include <sparse/Lighting.h>
#include <sparse/Gradient.h>
#include <sparse/ModelCache.h>
#include <sparse/Sampling.h>

#include <openvdb/tools/Morphology.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <optional>

namespace sparse::pipeline {

// --- derived grids ----------------------------------------------------------------------

const DerivedGrids::Entry& DerivedGrids::get(const Modality& m, ColourChannel channel, bool withGradient, bool threaded)
{
    auto it = std::find_if(mEntries.begin(), mEntries.end(), [&](const Entry& d) {
        return d.source == m.grid() && (m.voxelClass() != VoxelClass::Colour || d.channel == channel);
    });
    if (it == mEntries.end()) {
        Entry d;
        d.source = m.grid();
        d.channel = channel;
        if (m.voxelClass() == VoxelClass::Colour) d.scalar = colourChannel(*m.gridAs<openvdb::Vec3SGrid>(), channel, threaded);
        else if (m.voxelClass() != VoxelClass::Label) d.scalar = m.gridAs<openvdb::FloatGrid>();
        mEntries.push_back(d);
        it = mEntries.end() - 1;
    }
    if (withGradient && !it->gradient) {
        it->gradient = m.voxelClass() == VoxelClass::Label ? worldGradient(*m.gridAs<openvdb::Int32Grid>(), threaded)
                                                           : worldGradient(*it->scalar, threaded);
    }
    return *it;
}

void DerivedGrids::keep(const std::vector<openvdb::GridBase::ConstPtr>& used)
{
    mEntries.erase(std::remove_if(mEntries.begin(), mEntries.end(), [&](const Entry& d) {
        return std::find(used.begin(), used.end(), d.source) == used.end();
    }), mEntries.end());
}

// --- layout ---------------------------------------------------------------------------------

void ChannelLayout::addInput(size_t i, const Modality& m, const IntermediateModels* models, DerivedGrids& derived,
                             bool threaded)
{
    ResolvedInput& res = resolved[i];
    if (inputs.size() <= i) inputs.resize(i + 1);
    ChannelInput& in = inputs[i];
    in.res = &res;
    in.label = m.voxelClass() == VoxelClass::Label;
    in.worldToIndex = indexToWorldOf(*m.grid()).inverse();
    const bool modelGradient = models && i < models->gradients.size() && models->gradients[i];
    const DerivedGrids::Entry& d = derived.get(m, res.cls.channel, path == ChannelPath::Post && !modelGradient, threaded);
    in.scalar = d.scalar;
    if (in.label) in.ids = m.gridAs<openvdb::Int32Grid>();
    in.gradient = modelGradient ? models->gradients[i] : d.gradient;
    std::vector<float> bg;
    const float vbg = res.background;
    if (path == ChannelPath::PreClassified) {
        in.source = ChannelSource::Materials;
        in.materials = models->materials[i];
        const openvdb::Vec4s ca = in.materials->colourAlpha->background(), em = in.materials->emission->background();
        const openvdb::Vec3s ph = in.materials->phong->background();
        bg = {ca[0], ca[1], ca[2], ca[3], em[0], em[1], em[2], em[3], ph[0], ph[1], ph[2], 0, 0, 0, vbg};
    } else if (path == ChannelPath::Preshaded) {
        in.source = ChannelSource::Preshaded;
        in.shaded = models->shaded[i];
        const openvdb::Vec4s c = in.shaded->background();
        bg = {c[0], c[1], c[2], c[3], vbg};
    } else if (in.label) {
        in.source = ChannelSource::Label;
        bg = {0, 0, 0};
    } else if (m.voxelClass() == VoxelClass::Colour) {
        in.source = ChannelSource::Colour;
        in.rgb = m.gridAs<openvdb::Vec3SGrid>();
        const openvdb::Vec3s c = in.rgb->background();
        bg = {vbg, 0, 0, 0, c[0], c[1], c[2]};
    } else {
        in.source = ChannelSource::Scalar;
        bg = {vbg, 0, 0, 0};
    }
    in.channel = channels;
    channels += channelCount(in.source);
    channelBackground.insert(channelBackground.end(), bg.begin(), bg.end());
    if (in.label) in.labelSlot = labels++;
    in.readable = m.activeVoxelCount() > 0 || m.grid()->baseTree().leafCount() > 0;
}

void ChannelLayout::finish(bool withDataChannel)
{
    if (withDataChannel) {
        dataChannel = channels++;
        channelBackground.push_back(0.0f);
    }
    padded = (channels + 3) & ~3;
}

bool ChannelLayout::gatherRecord(std::vector<ChannelReader>& readers, const openvdb::Coord& c, const openvdb::Vec3d& pw,
                                 float* record) const
{
    float* idf = record + channels;
    for (size_t i = 0; i < inputs.size(); ++i) {
        const ChannelInput& in = inputs[i];
        if (!in.readable) {
            if (in.labelSlot >= 0) idf[in.labelSlot] = float(in.res->labelBackground);
            continue;
        }
        readers[i].gather(c, pw, channelBackground.data() + in.channel, record + in.channel,
                          in.labelSlot >= 0 ? idf + in.labelSlot : nullptr);
    }
    if (dataChannel >= 0) {
        record[dataChannel] = readers[0].active(c) ? 1.0f : 0.0f;
        return record[dataChannel] > 0.0f;
    }
    int ids[kMaxInputs] = {};
    for (int s = 0; s < labels; ++s) ids[s] = int(idf[s]);
    return mayBeVisible(record, 1.0f, ids);
}

std::vector<const void*> ChannelLayout::recordKey(const void* mask) const
{
    auto number = [](std::intptr_t n) { return reinterpret_cast<const void*>(n); };
    std::vector<const void*> key = {mask, number(std::intptr_t(path)), number(dataChannel)};
    for (const ChannelInput& in : inputs) {
        key.insert(key.end(), {in.scalar.get(), in.ids.get(), in.gradient.get(), in.rgb.get(), in.shaded.get(), number(in.onLattice)});
        if (in.materials) key.insert(key.end(), {in.materials->colourAlpha.get(), in.materials->emission.get(), in.materials->phong.get()});
    }
    return key;
}

// --- frames ---------------------------------------------------------------------------------

void LatticeFrame::begin(const Study& study, const Scene& scene, const FusionSpec& spec, bool mono,
                         const IntermediateModels* models, bool postClassify)
{
    if (mono && study.at(spec.inputs[0].modality).activeVoxelCount() == 0) {
        throw ValueError("modality '" + spec.inputs[0].modality + "' has no active voxels to render");
    }
    mode = spec.mode;
    weights = spec.weights;
    aov = scene.aov && !mono;
    settings = scene.settings;
    blend = mono ? scene.settings.blend : BlendMode::Composite;
    if (spec.mode == FusionMode::Property) stage.fused = resolveFusedClassifier(spec);
    stage.setJoint(spec);
    resolved = resolveInputs(study, spec, spec.mode == FusionMode::Property ? &stage.fused : nullptr, scene.clip);
    const size_t n = spec.inputs.size();
    const bool preclassified = models && !postClassify && (spec.mode == FusionMode::Material || spec.mode == FusionMode::Shading) &&
                               models->materials.size() == n && models->gradients.size() == n;
    const bool preshaded = models && !postClassify && spec.mode == FusionMode::Colour && models->shaded.size() == n;
    path = preshaded ? ChannelPath::Preshaded : preclassified ? ChannelPath::PreClassified : ChannelPath::Post;
}

void LatticeFrame::setView(const Study& study, const Scene& scene, const FusionSpec& spec, bool mono, double finest)
{
    camera = resolveCamera(scene, study);
    stage.lights = ShadingLights(resolveLighting(scene, camera));
    stage.shade = scene.shading == ShadingModel::SurfaceAndVolume;
    stage.ramp = SurfaceRamp(scene.surfaceLo, scene.surfaceHi);
    if (mono && inputs[0].label) {
        // Label surfaces: the indicator's gradient is ~0.5 per voxel at a boundary.
        stage.ramp = SurfaceRamp(float(scene.surfaceLo / finest), float(scene.surfaceHi / finest));
    }
    if (mono) {
        const auto [lo, hi] = study.at(spec.inputs[0].modality).valueRange();
        valueLo = float(lo);
        valueHi = float(hi > lo ? hi : lo + 1.0);
    }
}

void LatticeFrame::setStep(double stepMm)
{
    stage.stepOpacity = StepOpacity(float(stepMm / settings.opacityUnitMm));
    if (mode == FusionMode::Property && stage.fused.kind == Classifier::Kind::Function1D) {
        stage.fusedStepAlpha = stage.stepOpacity.exactTable(stage.fused.tf1, TransferFunction1D::kTableSize);
    }
}

// --- readers --------------------------------------------------------------------------------

namespace {

/// One grid's reader in one thread: exact on the reference lattice (voxel @a c), else
/// trilinear at index point @a q through a leaf-cached sampler.
template<typename GridT>
struct GridReader
{
    typename GridT::ConstAccessor acc;
    LeafCachedSampler<typename GridT::TreeType> sampler;
    explicit GridReader(const GridT& grid) : acc(grid.getConstAccessor()), sampler(grid.tree()) {}
    typename GridT::ValueType read(bool exact, const openvdb::Coord& c, const openvdb::Vec3d& q)
    {
        return exact ? acc.getValue(c) : sampler.trilinear(q);
    }
};

} // namespace

struct ChannelReader::Impl
{
    const ChannelInput* in = nullptr;
    std::optional<GridReader<openvdb::FloatGrid>> scalar;
    std::optional<openvdb::Int32Grid::ConstAccessor> ids;
    std::optional<GridReader<openvdb::Vec3SGrid>> gradient, rgb, phong;
    std::optional<GridReader<Vec4SGrid>> colourAlpha, emission, shaded;

    int id(bool exact, const openvdb::Coord& c, const openvdb::Vec3d& q)
    {
        return exact ? ids->getValue(c)
                     : ids->getValue(openvdb::Coord(floorToInt(q.x() + 0.5), floorToInt(q.y() + 0.5), floorToInt(q.z() + 0.5)));
    }
};

ChannelReader::ChannelReader(const ChannelInput& input) : mImpl(std::make_unique<Impl>())
{
    Impl& r = *mImpl;
    r.in = &input;
    if (input.scalar) r.scalar.emplace(*input.scalar);
    if (input.ids) r.ids.emplace(input.ids->getConstAccessor());
    if (input.gradient) r.gradient.emplace(*input.gradient);
    if (input.rgb) r.rgb.emplace(*input.rgb);
    if (input.materials) {
        r.colourAlpha.emplace(*input.materials->colourAlpha);
        r.emission.emplace(*input.materials->emission);
        r.phong.emplace(*input.materials->phong);
    }
    if (input.shaded) r.shaded.emplace(*input.shaded);
}

ChannelReader::~ChannelReader() = default;
ChannelReader::ChannelReader(ChannelReader&&) noexcept = default;

bool ChannelReader::active(const openvdb::Coord& ref) const
{
    const Impl& r = *mImpl;
    const openvdb::Coord c = ref + r.in->shift;
    return r.scalar ? r.scalar->acc.isValueOn(c) : r.ids ? r.ids->isValueOn(c) : false;
}

bool ChannelReader::visibleAt(const openvdb::Coord& ref, const openvdb::Vec3d& pw)
{
    Impl& r = *mImpl;
    const ResolvedInput& res = *r.in->res;
    const bool exact = r.in->onLattice;
    const openvdb::Coord c = ref + r.in->shift;
    const openvdb::Vec3d q = exact ? openvdb::Vec3d(0.0) : apply(r.in->worldToIndex, pw);
    if (r.ids) return res.labelVisible(r.id(exact, c, q));
    if (res.visibleFrom == -HUGE_VAL) return true;
    if (res.visibleFrom == HUGE_VAL || !r.scalar) return false;
    return double(r.scalar->read(exact, c, q)) >= res.visibleFrom;
}

void ChannelReader::gather(const openvdb::Coord& ref, const openvdb::Vec3d& pw, const float* bg, float* ch, float* idOut)
{
    Impl& r = *mImpl;
    const bool exact = r.in->onLattice;
    const openvdb::Coord c = ref + r.in->shift;
    const openvdb::Vec3d q = exact ? openvdb::Vec3d(0.0) : apply(r.in->worldToIndex, pw);
    int k = 0;
    auto put = [&](float v) { ch[k] = v - bg[k]; ++k; };
    auto put3 = [&](const openvdb::Vec3s& v) { put(v[0]); put(v[1]); put(v[2]); };
    auto put4 = [&](const openvdb::Vec4s& v) { put(v[0]); put(v[1]); put(v[2]); put(v[3]); };
    float value = 0.0f;
    if (r.scalar) value = float(r.scalar->read(exact, c, q));
    if (r.ids && idOut) *idOut = float(r.id(exact, c, q));
    switch (r.in->source) {
    case ChannelSource::Scalar:
        put(value);
        put3(r.gradient->read(exact, c, q));
        break;
    case ChannelSource::Colour:
        put(value);
        put3(r.gradient->read(exact, c, q));
        put3(r.rgb->read(exact, c, q));
        break;
    case ChannelSource::Label:
        put3(r.gradient->read(exact, c, q));
        break;
    case ChannelSource::Materials:
        put4(r.colourAlpha->read(exact, c, q));
        put4(r.emission->read(exact, c, q));
        put3(r.phong->read(exact, c, q));
        put3(r.gradient->read(exact, c, q));
        put(value);
        break;
    case ChannelSource::Preshaded:
        put4(r.shaded->read(exact, c, q));
        put(value);
        break;
    }
}

// --- preparation ----------------------------------------------------------------------------

bool LatticePreparation::VisibleKey::operator==(const VisibleKey& o) const
{
    return grid == o.grid && from == o.from && (labelFrom == o.labelFrom || (std::isnan(labelFrom) && std::isnan(o.labelFrom))) &&
           classifier == o.classifier && field == o.field && clips == o.clips;
}

namespace {

/// The reference voxels among the leaves at @a candidates where some input can be visible,
/// dilated by @a dilation voxels (26 neighbours).
openvdb::BoolTree::Ptr visibleVoxels(const ChannelLayout& layout, const openvdb::Mat4d& refIndexToWorld,
                                     const std::vector<openvdb::Coord>& candidates, int dilation, bool threaded)
{
    std::vector<openvdb::BoolTree::LeafNodeType*> leaves(candidates.size(), nullptr);
    auto build = [&](size_t begin, size_t end) {
        std::vector<ChannelReader> readers;
        for (const ChannelInput& in : layout.inputs) readers.emplace_back(in);
        for (size_t l = begin; l < end; ++l) {
            auto* leaf = new openvdb::BoolTree::LeafNodeType(candidates[l], false);
            for (int n = 0; n < 512; ++n) {
                const openvdb::Coord c = candidates[l].offsetBy(n >> 6, (n >> 3) & 7, n & 7);
                const openvdb::Vec3d pw = apply(refIndexToWorld, c.asVec3d());
                for (size_t i = 0; i < layout.inputs.size(); ++i) {
                    if (layout.inputs[i].readable && readers[i].visibleAt(c, pw)) {
                        leaf->setValueOn(openvdb::Index(n));
                        break;
                    }
                }
            }
            leaves[l] = leaf;
        }
    };
    if (threaded) {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, candidates.size(), 16),
                          [&](const tbb::blocked_range<size_t>& r) { build(r.begin(), r.end()); });
    } else {
        build(0, candidates.size());
    }
    auto mask = std::make_shared<openvdb::BoolTree>(false);
    for (auto* leaf : leaves) {
        if (leaf->isEmpty()) delete leaf;
        else mask->addLeaf(leaf);
    }
    if (dilation > 0) {
        openvdb::tools::dilateActiveValues(*mask, dilation, openvdb::tools::NN_FACE_EDGE_VERTEX, openvdb::tools::IGNORE_TILES);
    }
    return mask;
}

} // namespace

const LatticePreparation::Lattice& LatticePreparation::prepare(const Study& study, const FusionSpec& spec, ChannelLayout& layout,
                                                               const IntermediateModels* models, const std::string& reference,
                                                               bool projections, double reachVoxels, int dilation, bool threaded)
{
    const size_t n = spec.inputs.size();
    std::vector<openvdb::GridBase::ConstPtr> used;
    std::vector<std::vector<openvdb::Coord>> visible(n);
    double finest = HUGE_VAL;
    int ref = -1;
    for (size_t i = 0; i < n; ++i) {
        const Modality& m = study.at(spec.inputs[i].modality);
        ResolvedInput& res = layout.resolved[i];
        if (projections) {
            res.visibleFrom = -HUGE_VAL;  // projections read every value
            res.labelVisibleFrom = 0.0;
        }
        if (m.voxelClass() == VoxelClass::Colour && res.cls.kind != Classifier::Kind::Function1D && spec.mode != FusionMode::Property) {
            throw ValueError("modality '" + m.name() + "' holds colours: expected a 1D transfer function on its channel");
        }
        used.push_back(m.grid());
        layout.addInput(i, m, models, derived, threaded);
        const ChannelInput& in = layout.inputs[i];
        if (!in.readable) continue;
        // The leaves whose cells can be visible under this input's function (scanned again
        // only when what they depend on changes).
        const VisibleKey key{m.grid().get(), res.visibleFrom, res.labelVisibleFrom, fingerprint(res.cls), res.field, res.clips};
        auto kept = std::find_if(mVisible.begin(), mVisible.end(), [&](const auto& e) { return e.first == key; });
        if (kept == mVisible.end()) {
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
                    for (int c = 0; c < 8; ++c) {
                        corners[c] = apply(toWorld, o.asVec3d() + openvdb::Vec3d(8.0 * ((c >> 2) & 1), 8.0 * ((c >> 1) & 1), 8.0 * (c & 1)));
                    }
                    return cutsAway(res.clips, corners);
                }), leaves.end());
            }
            mVisible.erase(std::remove_if(mVisible.begin(), mVisible.end(), [&](const auto& e) { return e.first.grid == key.grid; }),
                           mVisible.end());
            mVisible.emplace_back(key, std::move(leaves));
            kept = mVisible.end() - 1;
        }
        visible[i] = kept->second;
        if (m.name() == reference) ref = int(i);  // the named lattice, visible or not
        if (visible[i].empty()) continue;
        const openvdb::Vec3d vs = m.voxelSize();
        const double v = std::min(vs.x(), std::min(vs.y(), vs.z()));
        if (reference.empty() && v < finest) ref = int(i);
        finest = std::min(finest, v);
    }
    if (finest == HUGE_VAL) ref = -1;  // nothing can be visible
    derived.keep(used);
    mVisible.erase(std::remove_if(mVisible.begin(), mVisible.end(), [&](const auto& e) {
        return std::none_of(used.begin(), used.end(), [&](const auto& g) { return g.get() == e.first.grid; });
    }), mVisible.end());
    if (!reference.empty() && std::none_of(spec.inputs.begin(), spec.inputs.end(), [&](const FusionInput& in) { return in.modality == reference; })) {
        throw ValueError("renderer.reference: expected one of the rendered modalities, got '" + reference + "'");
    }

    Lattice& lat = mLattice;
    lat.reference = ref;
    lat.finest = finest;
    lat.rebuilt = false;
    if (ref < 0) {
        lat.mask.reset();
        lat.leaves.clear();
        mMaskKey = MaskKey();
        return lat;
    }
    lat.indexToWorld = indexToWorldOf(*used[size_t(ref)]);
    lat.worldToIndex = lat.indexToWorld.inverse();
    // Inputs on the reference lattice (up to whole voxels) are read, not sampled.
    for (ChannelInput& in : layout.inputs) {
        const openvdb::Mat4d m = in.worldToIndex * lat.indexToWorld;
        bool lattice = true;
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) lattice = lattice && std::abs(m(r, c) - (r == c ? 1.0 : 0.0)) < 1e-9;
            lattice = lattice && std::abs(m(r, 3) - std::round(m(r, 3))) < 1e-6;
        }
        in.onLattice = lattice;
        if (lattice) in.shift = openvdb::Coord(int(std::lround(m(0, 3))), int(std::lround(m(1, 3))), int(std::lround(m(2, 3))));
    }
    // The voxels worth reading: every input's visible leaves in the reference index space,
    // reached by their cells (kept while nothing they depend on changes).
    MaskKey key;
    key.numbers = {double(ref), reachVoxels, double(dilation)};
    for (size_t i = 0; i < n; ++i) {
        const ResolvedInput& res = layout.resolved[i];
        key.grids.push_back(used[i].get());
        // NaN (no label threshold) as a number that compares equal to itself.
        const double labelFrom = std::isnan(res.labelVisibleFrom) ? -1e300 : res.labelVisibleFrom;
        key.numbers.insert(key.numbers.end(), {res.visibleFrom, labelFrom, double(fingerprint(res.cls))});
        key.clips.push_back(res.clips);
    }
    if (key == mMaskKey && lat.mask) return lat;
    openvdb::BoolTree touched(false);
    const double reach = reachVoxels + 1.0;
    for (size_t i = 0; i < n; ++i) {
        const openvdb::Mat4d toRef = lat.worldToIndex * layout.inputs[i].worldToIndex.inverse();
        for (const openvdb::Coord& o : visible[i]) {
            openvdb::Vec3d lo(HUGE_VAL), hi(-HUGE_VAL);
            for (int c = 0; c < 8; ++c) {
                // The leaf's cells reach one voxel past it.
                const openvdb::Vec3d p = apply(toRef, o.asVec3d() + openvdb::Vec3d(-1.0 + 10.0 * ((c >> 2) & 1), -1.0 + 10.0 * ((c >> 1) & 1),
                                                                                   -1.0 + 10.0 * (c & 1)));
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
    lat.mask = visibleVoxels(layout, lat.indexToWorld, candidates, dilation, threaded);
    lat.leaves.clear();
    for (auto leaf = lat.mask->cbeginLeaf(); leaf; ++leaf) lat.leaves.push_back(leaf->origin());
    lat.rebuilt = true;
    mMaskKey = key;
    return lat;
}

size_t LatticePreparation::memUsage() const
{
    size_t bytes = sizeof(*this);
    if (mLattice.mask) bytes += mLattice.mask->memUsage();
    bytes += mLattice.leaves.capacity() * sizeof(openvdb::Coord);
    for (const auto& e : mVisible) bytes += e.second.capacity() * sizeof(openvdb::Coord);
    return bytes;
}

} // namespace sparse::pipeline
