#include "Sheets.h"

#include <sparse/Sampling.h>

#include <openvdb/tools/Morphology.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <optional>

namespace sparse::splat::detail {

// --- footprints ---------------------------------------------------------------------

LatticeKernel::LatticeKernel(const openvdb::Mat3d& a, const Camera& camera, double s) : sigma(s)
{
    // M = R A: the index axes in camera space (rows of R: right, up, forward).
    const openvdb::Vec3d rows[3] = {camera.right(), camera.up(), camera.forward()};
    double m[3][3];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) m[r][c] = rows[r].dot(openvdb::Vec3d(a(0, c), a(1, c), a(2, c)));
    double cov[3][3];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) cov[r][c] = s * s * (m[r][0] * m[c][0] + m[r][1] * m[c][1] + m[r][2] * m[c][2]);
    szz = cov[2][2];
    mx = cov[0][2] / szz;
    my = cov[1][2] / szz;
    cxx = cov[0][0] - cov[0][2] * cov[0][2] / szz;
    cxy = cov[0][1] - cov[0][2] * cov[1][2] / szz;
    cyy = cov[1][1] - cov[1][2] * cov[1][2] / szz;
    zReach = kCut * std::sqrt(szz);
    peak = std::pow(2.0 * M_PI * s * s, -1.5);
}

SheetFootprint::SheetFootprint(const LatticeKernel& k, double depth, double s, double lowpass) : z(depth), scale(s)
{
    // Screen y points down: the cross term changes sign.
    const double ax = s * s * k.cxx, bxy = -s * s * k.cxy, cy = s * s * k.cyy;
    const double l2 = lowpass * lowpass;
    const double fx = ax + l2, fxy = bxy, fy = cy + l2;
    const double det = fx * fy - fxy * fxy, det0 = ax * cy - bxy * bxy;
    qxx = float(fy / det);
    qxy = float(-fxy / det);
    qyy = float(fx / det);
    ixx = float(fx);
    iyy = float(fy);
    sx = float(std::sqrt(fx));
    sy = float(std::sqrt(fy));
    const double d0 = std::max(det0, 1e-300);
    rxx = float(cy / d0);
    rxy = float(-bxy / d0);
    ryy = float(ax / d0);
    amp = float(k.peak * std::sqrt(d0 / det));
}

void SplatFrame::setCamera(const Camera& c)
{
    camera = c;
    focal = c.projection() == Camera::Projection::Orthographic ? c.height() / c.orthoHeight()
                                                                : c.height() / (2.0 * std::tan(0.5 * c.fovDeg() * M_PI / 180.0));
}

// --- voxel records --------------------------------------------------------------------

namespace {

/// One input's readers in one thread.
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

struct InputReader
{
    const SplatInput* in = nullptr;
    std::optional<GridReader<openvdb::FloatGrid>> scalar;
    std::optional<openvdb::Int32Grid::ConstAccessor> ids;
    std::optional<GridReader<openvdb::Vec3SGrid>> gradient, rgb, phong;
    std::optional<GridReader<Vec4SGrid>> colourAlpha, emission, shaded;

    explicit InputReader(const SplatInput& input) : in(&input)
    {
        if (input.scalar) scalar.emplace(*input.scalar);
        if (input.ids) ids.emplace(input.ids->getConstAccessor());
        if (input.gradient) gradient.emplace(*input.gradient);
        if (input.rgb) rgb.emplace(*input.rgb);
        if (input.materials) {
            colourAlpha.emplace(*input.materials->colourAlpha);
            emission.emplace(*input.materials->emission);
            phong.emplace(*input.materials->phong);
        }
        if (input.shaded) shaded.emplace(*input.shaded);
    }

    template<typename ReaderT>
    static auto read(ReaderT& r, bool exact, const openvdb::Coord& c, const openvdb::Vec3d& q)
    {
        return r.read(exact, c, q);
    }

    /// Whether the voxel @a ref + shift is active (inputs on the reference lattice).
    bool active(const openvdb::Coord& ref) const
    {
        const openvdb::Coord c = ref + in->shift;
        return scalar ? scalar->acc.isValueOn(c) : ids ? ids->isValueOn(c) : false;
    }

    /// Whether this input can be visible at the reference voxel @a ref (world @a pw): its
    /// value there reaches visibleFrom (labels: its id is visible).
    bool visibleAt(const openvdb::Coord& ref, const openvdb::Vec3d& pw)
    {
        const pipeline::ResolvedInput& res = *in->res;
        const bool exact = in->onLattice;
        const openvdb::Coord c = ref + in->shift;
        const openvdb::Vec3d q = exact ? openvdb::Vec3d(0.0) : apply(in->worldToIndex, pw);
        if (ids) {
            const int id = exact ? ids->getValue(c)
                                 : ids->getValue(openvdb::Coord(floorToInt(q.x() + 0.5), floorToInt(q.y() + 0.5), floorToInt(q.z() + 0.5)));
            return res.labelVisible(id);
        }
        if (res.visibleFrom == -HUGE_VAL) return true;
        if (res.visibleFrom == HUGE_VAL || !scalar) return false;
        return double(read(*scalar, exact, c, q)) >= res.visibleFrom;
    }

    /// Fill this input's channels (relative to @a bg) and id at the reference voxel @a ref
    /// (world position @a pw).
    void gather(const openvdb::Coord& ref, const openvdb::Vec3d& pw, const float* bg, float* ch, float* idOut)
    {
        const bool exact = in->onLattice;
        const openvdb::Coord c = ref + in->shift;
        const openvdb::Vec3d q = exact ? openvdb::Vec3d(0.0) : apply(in->worldToIndex, pw);
        int k = 0;
        auto put = [&](float v) { ch[k] = v - bg[k]; ++k; };
        auto put3 = [&](const openvdb::Vec3s& v) { put(v[0]); put(v[1]); put(v[2]); };
        auto put4 = [&](const openvdb::Vec4s& v) { put(v[0]); put(v[1]); put(v[2]); put(v[3]); };
        float value = 0.0f;
        if (scalar) value = float(read(*scalar, exact, c, q));
        if (ids) {
            const int id = exact ? ids->getValue(c)
                                 : ids->getValue(openvdb::Coord(floorToInt(q.x() + 0.5), floorToInt(q.y() + 0.5), floorToInt(q.z() + 0.5)));
            *idOut = float(id);
        }
        switch (in->source) {
        case Source::Scalar:
            put(value);
            put3(read(*gradient, exact, c, q));
            break;
        case Source::Colour:
            put(value);
            put3(read(*gradient, exact, c, q));
            put3(read(*rgb, exact, c, q));
            break;
        case Source::Label:
            put3(read(*gradient, exact, c, q));
            break;
        case Source::Materials:
            put4(read(*colourAlpha, exact, c, q));
            put4(read(*emission, exact, c, q));
            put3(read(*phong, exact, c, q));
            put3(read(*gradient, exact, c, q));
            put(value);
            break;
        case Source::Preshaded:
            put4(read(*shaded, exact, c, q));
            put(value);
            break;
        }
    }
};

} // namespace

openvdb::BoolTree::Ptr splatMask(const SplatFrame& f, const std::vector<openvdb::Coord>& candidates, int reach, bool threaded)
{
    // A sample is visible only where some input's value reaches its first visible value, and
    // the reconstruction is a convex combination of the voxels within the kernel's reach: so
    // a sample can be visible only within that reach of a visible voxel, and a voxel matters
    // only within twice the reach of one.
    std::vector<openvdb::BoolTree::LeafNodeType*> leaves(candidates.size(), nullptr);
    auto build = [&](size_t begin, size_t end) {
        std::vector<InputReader> readers;
        for (const SplatInput& in : f.inputs) readers.emplace_back(in);
        for (size_t l = begin; l < end; ++l) {
            auto* leaf = new openvdb::BoolTree::LeafNodeType(candidates[l], false);
            for (int n = 0; n < 512; ++n) {
                const openvdb::Coord c = candidates[l].offsetBy(n >> 6, (n >> 3) & 7, n & 7);
                const openvdb::Vec3d pw = apply(f.refIndexToWorld, c.asVec3d());
                for (size_t i = 0; i < f.inputs.size(); ++i) {
                    if (f.inputs[i].readable && readers[i].visibleAt(c, pw)) {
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
    if (reach > 0) openvdb::tools::dilateActiveValues(*mask, reach, openvdb::tools::NN_FACE_EDGE_VERTEX, openvdb::tools::IGNORE_TILES);
    return mask;
}

void buildLeafRecords(const SplatFrame& f, size_t leafIndex, LeafRecords& out)
{
    std::vector<InputReader> readers;
    for (const SplatInput& in : f.inputs) readers.emplace_back(in);
    const openvdb::Coord origin = f.leaves[leafIndex].origin;
    const openvdb::BoolTree::LeafNodeType* mask = f.mask ? f.mask->probeConstLeaf(origin) : nullptr;
    std::vector<float> rec(static_cast<size_t>(f.recordStride), 0.0f);
    float* ids = rec.data() + 3;
    float* ch = ids + f.labels;
    ch[0] = 1.0f;  // the weight
    const Camera& cam = f.camera;
    out.data.clear();
    for (int n = 0; n < 512; ++n) {
        if (mask && !mask->isValueOn(openvdb::Index(n))) continue;
        const openvdb::Coord c = origin.offsetBy(n >> 6, (n >> 3) & 7, n & 7);
        const openvdb::Vec3d pw = apply(f.refIndexToWorld, c.asVec3d());
        for (size_t i = 0; i < f.inputs.size(); ++i) {
            const SplatInput& in = f.inputs[i];
            if (!in.readable) {
                std::fill(ch + in.channel, ch + in.channel + channelCount(in.source), 0.0f);
                if (in.labelSlot >= 0) ids[in.labelSlot] = float(in.res->labelBackground);
                continue;
            }
            readers[i].gather(c, pw, f.channelBackground.data() + in.channel, ch + in.channel,
                              in.labelSlot >= 0 ? ids + in.labelSlot : nullptr);
        }
        const int last = f.dataChannel > 0 ? f.dataChannel : f.channels;
        bool any = std::any_of(ch + 1, ch + last, [](float v) { return v != 0.0f; });
        for (size_t i = 0; i < f.inputs.size() && !any; ++i) {
            const SplatInput& in = f.inputs[i];
            if (in.labelSlot >= 0 && int(ids[in.labelSlot]) != in.res->labelBackground) any = true;
        }
        // Projections (one input, the reference): where its voxels are active.
        if (f.dataChannel > 0) ch[f.dataChannel] = readers[0].active(c) ? 1.0f : 0.0f;
        // Inside the mask every voxel is splatted, data or not, so that the weights sum to
        // the kernel's whole lattice sum wherever a sample can be visible.
        if (!any && !mask) continue;
        const openvdb::Vec3d d = pw - cam.eye();
        rec[0] = float(d.dot(cam.right()));
        rec[1] = float(d.dot(cam.up()));
        rec[2] = float(d.dot(cam.forward()));
        out.data.insert(out.data.end(), rec.begin(), rec.end());
    }
}

} // namespace sparse::splat::detail
