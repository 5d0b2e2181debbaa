/// @file pipeline/Channels.h
/// @brief The inputs of a fusion read on one reference lattice as float channels, for the
/// object-order renderers (splat, shearwarp): each input's value, gradient, colour, id or
/// pre-classified / pre-shaded model is gathered at the reference voxel centres (exact on
/// the lattice, else trilinear through the input's own transform: on-the-fly alignment),
/// the renderer reconstructs the channels at its samples (a footprint, a bilinear slice),
/// and ChannelLayout::read() hands them to the per-sample pipeline as an input's readings.
/// Which voxels are worth reading (LatticePreparation) follows the raycaster's visibility
/// criteria (ResolvedInput::visibleFrom, labelVisible, field of view, cutaways).
#pragma once

#include <sparse/Camera.h>
#include <sparse/Models.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/pipeline/Classify.h>
#include <sparse/pipeline/Inputs.h>
#include <sparse/pipeline/Sample.h>

#include <openvdb/openvdb.h>

#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

namespace sparse::pipeline {

/// A grid's index-to-world matrix (column vectors, as apply() takes it).
inline openvdb::Mat4d indexToWorldOf(const openvdb::GridBase& grid)
{
    return grid.transform().baseMap()->getAffineMap()->getMat4().transpose();
}

/// The point @a p mapped by the affine matrix @a m (column vectors).
inline openvdb::Vec3d apply(const openvdb::Mat4d& m, const openvdb::Vec3d& p)
{
    const openvdb::Vec4d q = m * openvdb::Vec4d(p.x(), p.y(), p.z(), 1.0);
    return openvdb::Vec3d(q.x(), q.y(), q.z());
}

/// How an input is read at the reference voxel centres, and which channels it fills.
enum class ChannelSource {
    Scalar,     ///< value, gradient (4)
    Colour,     ///< channel value, gradient, RGB (7)
    Label,      ///< indicator gradient (3), the id by nearest voxel
    Materials,  ///< pre-classified: colour+alpha, emission+shininess, phong, gradient, value (15)
    Preshaded,  ///< pre-shaded RGBA, value (5)
};

/// Channels per ChannelSource.
inline int channelCount(ChannelSource s)
{
    switch (s) {
    case ChannelSource::Scalar: return 4;
    case ChannelSource::Colour: return 7;
    case ChannelSource::Label: return 3;
    case ChannelSource::Materials: return 15;
    case ChannelSource::Preshaded: return 5;
    }
    return 0;
}

/// What a frame reads: the values (post-classification) or the session's models.
enum class ChannelPath { Post, PreClassified, Preshaded };

/// One input of a frame read as channels.
struct ChannelInput
{
    const ResolvedInput* res = nullptr;
    ChannelSource source = ChannelSource::Scalar;
    bool readable = false;    ///< it has data somewhere (an empty grid has none)
    bool label = false;       ///< its id is carried (labels, and pre-classified labels)
    bool onLattice = false;   ///< its voxels are the reference's (up to a whole-voxel shift)
    openvdb::Coord shift;     ///< then: its index = reference index + shift
    openvdb::Mat4d worldToIndex;                       ///< its own index space
    openvdb::FloatGrid::ConstPtr scalar;               ///< Scalar, Colour (its channel)
    openvdb::Int32Grid::ConstPtr ids;                  ///< labels
    openvdb::Vec3SGrid::ConstPtr gradient;             ///< world gradient
    openvdb::Vec3SGrid::ConstPtr rgb;                  ///< Colour
    std::shared_ptr<const MaterialGrids> materials;    ///< Materials
    std::shared_ptr<const Vec4SGrid> shaded;           ///< Preshaded
    int channel = 0;          ///< its first channel in the voxel record
    int labelSlot = -1;       ///< its slot among the record's ids
};

/// @brief A frame's inputs as channels: which channels and id slots each fills, and what a
/// voxel without data holds in each. Channels are stored relative to that background, so a
/// record of zeros is empty space.
struct ChannelLayout
{
    std::vector<ResolvedInput> resolved;
    std::vector<ChannelInput> inputs;
    ChannelPath path = ChannelPath::Post;
    int channels = 0;         ///< record channels (the splatter's channel 0 is its weight sum)
    int labels = 0;           ///< record ids
    int dataChannel = -1;     ///< projections: 1 where a voxel holds data
    int padded = 4;           ///< channels rounded up to whole SSE lanes
    std::vector<float> channelBackground;  ///< per channel: what a voxel without data holds

    /// @brief Input @a i (its resolved input already in resolved[i]) from modality @a m: its
    /// source by the path and the voxel class, its grids (gradients and colour channels from
    /// @a derived unless the models hold them), its channels and id slot.
    void addInput(size_t i, const Modality& m, const IntermediateModels* models, class DerivedGrids& derived,
                  bool threaded);
    /// Projections: the data channel, then the padding (call after every addInput()).
    void finish(bool withDataChannel);

    /// @brief One voxel record at reference voxel @a c (world @a pw): every input's channels
    /// (relative to their backgrounds) and then its ids, through @a readers (one per input,
    /// this thread's), into @a record (channels + labels floats, zeroed). Returns whether
    /// some input can be visible there (projections: whether input 0 has data, which the
    /// data channel then holds).
    bool gatherRecord(std::vector<class ChannelReader>& readers, const openvdb::Coord& c, const openvdb::Vec3d& pw,
                      float* record) const;
    /// @brief What records gathered over @a mask are made of: every grid they read, by
    /// address, and how (the path, the data channel, which inputs share the lattice). Records
    /// kept between renders are rebuilt when it changes.
    std::vector<const void*> recordKey(const void* mask) const;

    /// @brief Fill input @a i of a sample from channels @a a (relative to their backgrounds,
    /// times @a inv: the reconstruction's inverse weight sum) and ids @a ids.
    SPARSE_INLINE void read(size_t i, const float* a, float inv, const int* ids, const StageFrame& stage,
                            InputReadings& r, SampleInputs& s) const
    {
        const ChannelInput& in = inputs[i];
        const ResolvedInput& res = *in.res;
        const float* bg = channelBackground.data() + in.channel;
        const float* c = a + in.channel;
        auto ch = [&](int j) { return bg[j] + c[j] * inv; };
        r.absent[i] = false;
        r.gm[i] = 0.0f;
        r.ids[i] = in.labelSlot >= 0 ? ids[in.labelSlot] : res.labelBackground;
        auto value = [&](float v) {
            r.values[i] = v;
            s.u[i] = in.label ? (r.ids[i] != res.labelBackground ? 1.0f : 0.0f) : (v - res.lo) * res.invRange;
        };
        auto gradient = [&](int j) {
            s.g[i] = openvdb::Vec3s(ch(j), ch(j + 1), ch(j + 2)) * res.invRange;
            if (res.needGradientMagnitude) r.gm[i] = s.g[i].length();
        };
        switch (in.source) {
        case ChannelSource::Scalar:
            value(ch(0));
            gradient(1);
            break;
        case ChannelSource::Colour:
            value(ch(0));
            gradient(1);
            r.rgb[i] = openvdb::Vec3s(ch(4), ch(5), ch(6));
            break;
        case ChannelSource::Label:
            value(res.background);
            gradient(0);
            break;
        case ChannelSource::Materials:
            r.store[i] = materialFromChannels(openvdb::Vec4s(ch(0), ch(1), ch(2), ch(3)), openvdb::Vec4s(ch(4), ch(5), ch(6), ch(7)),
                                              openvdb::Vec3s(ch(8), ch(9), ch(10)));
            s.mats[i] = &r.store[i];
            s.alphas[i] = r.store[i].alpha;
            gradient(11);
            value(ch(14));
            break;
        case ChannelSource::Preshaded:
            s.shaded[i] = openvdb::Vec3s(ch(0), ch(1), ch(2));
            s.alphas[i] = stage.stepOpacity(ch(3));
            value(ch(4));
            break;
        }
    }

    /// Input @a i has no data at this sample.
    SPARSE_INLINE void readAbsent(size_t i, InputReadings& r, SampleInputs& s) const
    {
        const ResolvedInput& res = *inputs[i].res;
        r.setEmpty(res, i, true);
        s.u[i] = res.uEmpty;
        s.g[i] = openvdb::Vec3s(0.0f);
        s.mats[i] = &noDataMaterial();
        s.alphas[i] = 0.0f;
        s.shaded[i] = openvdb::Vec3s(0.0f);
    }

    /// The channel holding input @a i's value (labels: none, their id is read).
    int valueChannel(size_t i) const
    {
        const ChannelInput& in = inputs[i];
        return in.channel + (in.source == ChannelSource::Materials ? 14 : in.source == ChannelSource::Preshaded ? 4 : 0);
    }

    /// Whether any input can be visible where the channels are @a a (times @a inv) and the
    /// ids @a ids: the value or id alone, before anything else is read.
    SPARSE_INLINE bool mayBeVisible(const float* a, float inv, const int* ids) const
    {
        for (size_t i = 0; i < inputs.size(); ++i) {
            const ChannelInput& in = inputs[i];
            const ResolvedInput& res = *in.res;
            if (in.labelSlot >= 0) {
                if (res.labelVisible(ids[in.labelSlot])) return true;
                continue;
            }
            const int c = valueChannel(i);
            if (double(channelBackground[size_t(c)] + a[c] * inv) >= res.visibleFrom) return true;
        }
        return false;
    }

    /// Whether input @a i, read into @a r, can be visible (its value reaches visibleFrom;
    /// labels: a visible id).
    SPARSE_INLINE bool visible(size_t i, const InputReadings& r) const
    {
        const ChannelInput& in = inputs[i];
        if (in.label) return in.res->labelVisible(r.ids[i]);
        return double(r.values[i]) >= in.res->visibleFrom;
    }

    /// Projections (one input): its value (labels: its id) from channels @a a times @a inv.
    double projectedValue(const float* a, float inv, const int* ids) const
    {
        const ChannelInput& in = inputs[0];
        if (in.labelSlot >= 0) return double(ids[in.labelSlot]);
        return double(channelBackground[size_t(in.channel)]) + double(a[in.channel]) * double(inv);
    }
};

/// @brief Call @a fn(mode, path) with @a mode and @a path as compile-time constants
/// (std::integral_constant), so that a renderer's sample loop is compiled per pair: the
/// post-classified path in every mode, the pre-classified one in mf and sf (materials), the
/// pre-shaded one in cf (the pairs LatticeFrame::begin() makes). Image fusion calls
/// nothing: it is rendered as separate monomodal renders.
template<typename Fn>
void dispatchModePath(FusionMode mode, ChannelPath path, const Fn& fn)
{
    using PF = std::integral_constant<FusionMode, FusionMode::Property>;
    using PGF = std::integral_constant<FusionMode, FusionMode::PropertyGradient>;
    using MF = std::integral_constant<FusionMode, FusionMode::Material>;
    using SF = std::integral_constant<FusionMode, FusionMode::Shading>;
    using CF = std::integral_constant<FusionMode, FusionMode::Colour>;
    using Post = std::integral_constant<ChannelPath, ChannelPath::Post>;
    switch (path) {
    case ChannelPath::Post:
        switch (mode) {
        case FusionMode::Property: fn(PF{}, Post{}); break;
        case FusionMode::PropertyGradient: fn(PGF{}, Post{}); break;
        case FusionMode::Material: fn(MF{}, Post{}); break;
        case FusionMode::Shading: fn(SF{}, Post{}); break;
        case FusionMode::Colour: fn(CF{}, Post{}); break;
        case FusionMode::Image: break;
        }
        break;
    case ChannelPath::PreClassified:
        if (mode == FusionMode::Shading) fn(SF{}, std::integral_constant<ChannelPath, ChannelPath::PreClassified>{});
        else fn(MF{}, std::integral_constant<ChannelPath, ChannelPath::PreClassified>{});
        break;
    case ChannelPath::Preshaded: fn(CF{}, std::integral_constant<ChannelPath, ChannelPath::Preshaded>{}); break;
    }
}

/// @brief What an object-order renderer's frame reads besides its own traversal: the inputs
/// as channels and the per-frame constants of the shared stages.
struct LatticeFrame : ChannelLayout
{
    /// @brief One sample from channels @a a (times @a inv) and ids @a ids: every input read
    /// (input i has no data where @a hasData(i) is false), then, unless no input can be
    /// visible there (false: nothing to fuse), classified, weighed and (sf, cf, when @a Shade)
    /// shaded for mode @a M on path @a P under @a stage (@a every: see classifyAndWeigh()).
    template<FusionMode M, ChannelPath P, bool Shade = true, typename HasDataFn>
    SPARSE_INLINE bool classifyChannels(const ResolvedInput* const* res, const float* a, float inv, const int* ids,
                                        const HasDataFn& hasData, const StageFrame& stage, bool every,
                                        const openvdb::Vec3s& toEye, const openvdb::Vec3s& pw, InputReadings& r,
                                        SampleInputs& s) const
    {
        bool anyVisible = false;
        for (size_t i = 0; i < inputs.size(); ++i) {
            if (hasData(i)) {
                read(i, a, inv, ids, stage, r, s);
                anyVisible = anyVisible || visible(i, r);
            } else {
                readAbsent(i, r, s);
            }
        }
        if (!anyVisible) return false;
        if constexpr (P == ChannelPath::Post) {
            classifyAndWeigh<M, true, Shade>(res, inputs.size(), weights, stage, every, toEye, pw, r, s);
        } else if constexpr (P == ChannelPath::PreClassified) {
            classifyAndWeigh<M, false, Shade>(res, inputs.size(), weights, stage, every, toEye, pw, r, s);
        } else {
            weights.evaluate(s.u, r.gm, r.ids, s.alphas, s.beta, inputs.size());
        }
        return true;
    }

    Camera camera;
    RenderSettings settings;
    StageFrame stage;               ///< stage.fused: pf's fused classifier
    FusionMode mode = FusionMode::Material;
    WeightFunction weights;
    bool aov = false;               ///< per-input outputs (fused renders)
    BlendMode blend = BlendMode::Composite;
    float valueLo = 0.0f, valueHi = 1.0f;  ///< projections: the grey window

    /// @brief Start the frame of @a spec (@a mono: the monomodal render of @a scene): mode,
    /// weights, outputs, settings, the resolved inputs (cutaways included) and the path: the
    /// session's models where the intermediate pipeline hands them (@a models) for mf, sf
    /// (materials) and cf (pre-shaded), unless @a postClassify.
    /// @throw ValueError for a monomodal render of a grid without active voxels.
    void begin(const Study& study, const Scene& scene, const FusionSpec& spec, bool mono, const IntermediateModels* models,
               bool postClassify);
    /// @brief The view of @a scene: camera, lights, shading, the surface ramp (a monomodal
    /// label render: per voxel of @a finest mm) and the projections' window.
    void setView(const Study& study, const Scene& scene, const FusionSpec& spec, bool mono, double finest);
    /// Opacities corrected for samples @a stepMm apart (pf's fused table too).
    void setStep(double stepMm);
};

/// @brief The grids the post-classified path reads besides the modalities' own: colour
/// channels and world gradients, built once per grid and kept between renders.
class DerivedGrids
{
public:
    struct Entry
    {
        openvdb::GridBase::ConstPtr source;
        ColourChannel channel = ColourChannel::Luminance;
        openvdb::FloatGrid::ConstPtr scalar;   ///< scalars: the grid; colours: the channel
        openvdb::Vec3SGrid::ConstPtr gradient;
    };
    /// The scalar and (@a withGradient) the gradient of @a m (colours: read on @a channel).
    const Entry& get(const Modality& m, ColourChannel channel, bool withGradient, bool threaded);
    /// Drop what no grid of @a used needs.
    void keep(const std::vector<openvdb::GridBase::ConstPtr>& used);

private:
    std::vector<Entry> mEntries;
};

/// @brief One input's reader in one thread: its channels at the reference voxels (exact on
/// the lattice, else trilinear at the voxel centre's position in its own index space;
/// labels nearest).
class ChannelReader
{
public:
    explicit ChannelReader(const ChannelInput& input);
    ~ChannelReader();
    ChannelReader(ChannelReader&&) noexcept;

    /// Whether the voxel @a ref + shift is active (inputs on the reference lattice).
    bool active(const openvdb::Coord& ref) const;
    /// Whether the input can be visible at the reference voxel @a ref (world @a pw).
    bool visibleAt(const openvdb::Coord& ref, const openvdb::Vec3d& pw);
    /// Fill the input's channels (relative to @a bg) and id (@a idOut, if it has a slot) at
    /// the reference voxel @a ref (world @a pw).
    void gather(const openvdb::Coord& ref, const openvdb::Vec3d& pw, const float* bg, float* ch, float* idOut);

private:
    struct Impl;
    std::unique_ptr<Impl> mImpl;
};

/// @brief The leaves of @a tree (in its index space) holding a value @a visible accepts, and
/// the leaves inside its active tiles of such a value, near @a field.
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

/// @brief What an object-order renderer keeps between renders of a study: derived grids, each
/// input's visible leaves, and the reference lattice's voxels worth reading, each rebuilt
/// only when what it depends on changes (a camera orbit rebuilds nothing).
class LatticePreparation
{
public:
    DerivedGrids derived;

    /// The frame's reference and its lattice, chosen by prepare().
    struct Lattice
    {
        int reference = -1;          ///< the input whose lattice is read; -1: nothing can be visible
        double finest = HUGE_VAL;    ///< the finest voxel size (mm) among the visible inputs
        openvdb::Mat4d indexToWorld = openvdb::Mat4d::identity(), worldToIndex = openvdb::Mat4d::identity();
        /// The reference voxels within the dilation of one where some input can be visible.
        std::shared_ptr<const openvdb::BoolTree> mask;
        std::vector<openvdb::Coord> leaves;  ///< the mask's leaves
        bool rebuilt = false;        ///< the mask was built by this prepare()
    };

    /// @brief Set up every input of @a layout (resolved inputs in place, @a spec's modalities
    /// of @a study; @a projections: every value is read), choose the reference (@a reference
    /// by name, else the finest input that can be visible), find the inputs on its lattice,
    /// and (re)build the mask: the reference voxels within @a dilation voxels of a voxel
    /// where some input can be visible, looked for among the leaves within @a reachVoxels of
    /// an input's visible leaf.
    /// @throw ValueError for a reference not among the inputs, a colour grid without a 1D
    /// function, a monomodal render of an empty grid.
    const Lattice& prepare(const Study& study, const FusionSpec& spec, ChannelLayout& layout, const IntermediateModels* models,
                           const std::string& reference, bool projections, double reachVoxels, int dilation, bool threaded);

    /// Bytes held by the mask and the leaf lists (the traversal's own structures).
    size_t memUsage() const;

private:
    struct VisibleKey
    {
        const void* grid;
        double from, labelFrom;
        std::uint64_t classifier;
        openvdb::CoordBBox field;
        Clipping clips;
        bool operator==(const VisibleKey& o) const;
    };
    std::vector<std::pair<VisibleKey, std::vector<openvdb::Coord>>> mVisible;
    struct MaskKey
    {
        std::vector<const void*> grids;
        std::vector<double> numbers;
        std::vector<Clipping> clips;
        bool operator==(const MaskKey& o) const { return grids == o.grids && numbers == o.numbers && clips == o.clips; }
    };
    MaskKey mMaskKey;
    Lattice mLattice;
};

/// @brief The error on-the-fly alignment adds (the paper's measure, section 5): per input,
/// the mean relative difference between ray samples interpolated in its own grid and in the
/// aligned model, its values at the voxel centres of @a reference interpolated trilinearly
/// on that lattice (labels: nearest, a sample counting 1 where the ids differ).
struct AlignmentError
{
    std::string modality;
    double meanRelative = 0.0;  ///< mean |original - aligned| / (value range), over the samples
    double maxRelative = 0.0;
    std::uint64_t samples = 0;  ///< samples where either reading holds data
};

/// @brief Measure AlignmentError for every modality of @a study but @a reference, along the
/// rays of @a camera (its image size) at steps of @a step mm through each modality's field
/// of view. Samples count where either reading differs from the modality's background.
/// @throw KeyError for an unknown reference.
std::vector<AlignmentError> alignmentError(const Study& study, const std::string& reference, const Camera& camera,
                                           double step);

} // namespace sparse::pipeline
