#include <sparse/shearwarp/ShearWarp.h>

#include "Frame.h"

#include <sparse/Exceptions.h>
#include <sparse/Models.h>
#include <sparse/Sampling.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>

namespace sparse::shearwarp {

using namespace detail;
using pipeline::apply;

namespace {

const bool kRegistered = registerRenderer("shearwarp", [] { return std::make_unique<ShearWarp>(); });

/// Build the records of @a f's inputs over the leaves of @a lattice's mask (see Records).
void buildRecords(const ShearFrame& f, const pipeline::LatticePreparation::Lattice& lattice, bool threaded, Records& out)
{
    const int K = f.channels;
    out.stride = K + f.labels;
    out.empty.assign(size_t(out.stride), 0.0f);
    for (const pipeline::ChannelInput& in : f.inputs) {
        if (in.labelSlot >= 0) out.empty[size_t(K + in.labelSlot)] = float(in.res->labelBackground);
    }
    const std::vector<openvdb::Coord>& origins = lattice.leaves;
    out.leaves.assign(origins.size(), Records::Leaf());
    openvdb::CoordBBox box;
    for (const openvdb::Coord& o : origins) box.expand(openvdb::Coord(o.x() >> 3, o.y() >> 3, o.z() >> 3));
    out.lo = origins.empty() ? openvdb::Coord(0) : box.min();
    out.dims = origins.empty() ? openvdb::Coord(0) : box.dim();
    out.table.assign(size_t(out.dims.x()) * size_t(out.dims.y()) * size_t(out.dims.z()), -1);
    for (size_t l = 0; l < origins.size(); ++l) out.table[size_t(out.slot(origins[l]))] = std::int32_t(l);
    auto build = [&](size_t l) {
        std::vector<pipeline::ChannelReader> readers;
        for (const pipeline::ChannelInput& in : f.inputs) readers.emplace_back(in);
        Records::Leaf& leaf = out.leaves[l];
        leaf.data.assign(size_t(512) * size_t(out.stride), 0.0f);
        for (int n = 0; n < 512; ++n) {
            const openvdb::Coord c = origins[l].offsetBy(n >> 6, (n >> 3) & 7, n & 7);
            float* record = leaf.data.data() + size_t(n) * size_t(out.stride);
            if (f.gatherRecord(readers, c, apply(lattice.indexToWorld, c.asVec3d()), record)) leaf.visible.setOn(openvdb::Index(n));
        }
    };
    if (threaded) tbb::parallel_for(size_t(0), origins.size(), build);
    else for (size_t l = 0; l < origins.size(); ++l) build(l);
}

/// @brief Factor @a f's view: the principal axis, the shear per slice, the intermediate
/// image's extent over the records' box, the slice order, and the warp.
void factorView(ShearFrame& f, const pipeline::LatticePreparation::Lattice& lattice)
{
    const Records& rec = *f.records;
    const openvdb::Mat3d L = lattice.indexToWorld.getMat3(), Linv = lattice.worldToIndex.getMat3();
    const Camera& cam = f.camera;
    const openvdb::Vec3d d = Linv * cam.forward();
    int c = 0;
    for (int e = 1; e < 3; ++e) if (std::abs(d[e]) > std::abs(d[c])) c = e;
    const int a = (c + 1) % 3, b = (c + 2) % 3;
    f.axis[0] = a;
    f.axis[1] = b;
    f.axis[2] = c;
    f.sa = d[a] / d[c];
    f.sb = d[b] / d[c];
    f.aLo = rec.lo[a] * 8;
    f.aHi = (rec.lo[a] + rec.dims[a]) * 8 - 1;
    f.bLo = rec.lo[b] * 8;
    f.bHi = (rec.lo[b] + rec.dims[b]) * 8 - 1;
    const int kLo = rec.lo[c] * 8, kHi = (rec.lo[c] + rec.dims[c]) * 8 - 1;
    // Pixel u of slice k reads voxels u + floor(u0 + k sa) and the next: every voxel from
    // aLo - 1 to aHi must fall on a pixel of every slice.
    f.u0 = int(std::floor(std::min(f.aLo - kLo * f.sa, f.aLo - kHi * f.sa))) - 1;
    f.v0 = int(std::floor(std::min(f.bLo - kLo * f.sb, f.bLo - kHi * f.sb))) - 1;
    f.width = int(std::ceil(std::max(f.aHi - kLo * f.sa, f.aHi - kHi * f.sa))) - f.u0 + 2;
    f.height = int(std::ceil(std::max(f.bHi - kLo * f.sb, f.bHi - kHi * f.sb))) - f.v0 + 2;
    f.k0 = d[c] > 0.0 ? kLo : kHi;
    f.k1 = d[c] > 0.0 ? kHi : kLo;
    f.kStep = d[c] > 0.0 ? 1 : -1;
    auto column = [&](int e) { return openvdb::Vec3d(L(0, e), L(1, e), L(2, e)); };
    openvdb::Vec3d origin(0.0);
    origin[a] = f.u0;
    origin[b] = f.v0;
    f.w0 = apply(lattice.indexToWorld, origin);
    f.wu = column(a);
    f.wv = column(b);
    f.wk = f.sa * column(a) + f.sb * column(b) + column(c);
    f.dz = f.wk.length();
    // The warp: orthographic projection of slice 0's sample positions.
    const double focal = cam.height() / cam.orthoHeight();
    const openvdb::Vec3d e = f.w0 - cam.eye();
    double* w = f.warp;
    w[0] = 0.5 * cam.width() + e.dot(cam.right()) * focal;
    w[1] = f.wu.dot(cam.right()) * focal;
    w[2] = f.wv.dot(cam.right()) * focal;
    w[3] = 0.5 * cam.height() - e.dot(cam.up()) * focal;
    w[4] = -f.wu.dot(cam.up()) * focal;
    w[5] = -f.wv.dot(cam.up()) * focal;
    const double det = w[1] * w[5] - w[2] * w[4];
    double* u = f.unwarp;
    u[1] = w[5] / det;
    u[2] = -w[2] / det;
    u[4] = -w[4] / det;
    u[5] = w[1] / det;
    u[0] = -(u[1] * w[0] + u[2] * w[3]);
    u[3] = -(u[4] * w[0] + u[5] * w[3]);
}

} // namespace

/// What the renderer keeps between renders: the lattice's preparation and the voxel records.
struct ShearWarp::Prepared
{
    pipeline::LatticePreparation lattice;
    Records records;
    std::vector<const void*> recordKey;
};

ShearWarp::ShearWarp() : mPrepared(std::make_unique<Prepared>()) {}
ShearWarp::~ShearWarp() = default;

ShearWarp::Memory ShearWarp::memory() const
{
    Memory m;
    m.traversal = mPrepared->lattice.memUsage() + mPrepared->records.indexBytes();
    m.records = mPrepared->records.recordBytes();
    return m;
}

void ShearWarp::configure(const RendererOptions& options)
{
    options.expectOnly({"reference", "classification"}, name());
    mReference = options.string("reference", "");
    mPostClassify = options.string("classification", "pre", {"pre", "post"}) == "post";
}

Image ShearWarp::renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* statsOut,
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
    const IntermediateModels* models = intermediate ? context.models.get() : nullptr;

    ShearFrame f;
    f.begin(study, scene, spec, mono, models, mPostClassify);
    // Bilinear reconstruction reaches one voxel: the records hold the voxels within one of a
    // visible one.
    const pipeline::LatticePreparation::Lattice& lattice =
        mPrepared->lattice.prepare(study, spec, f, models, mReference, f.blend != BlendMode::Composite, 1.0, 1, threaded());
    f.finish(f.blend != BlendMode::Composite);

    f.setView(study, scene, spec, mono, lattice.reference >= 0 ? lattice.finest : 1.0);

    Image image(scene.width, scene.height);
    if (f.aov) for (const FusionInput& in : spec.inputs) image.addLayer(in.modality);
    if (lattice.reference >= 0 && !lattice.leaves.empty()) {
        Prepared& prep = *mPrepared;
        const std::vector<const void*> key = f.recordKey(lattice.mask.get());
        if (key != prep.recordKey) {
            buildRecords(f, lattice, threaded(), prep.records);
            prep.recordKey = key;
        }
        f.records = &prep.records;
        factorView(f, lattice);
        // Samples no more than the scene's step apart along a ray: one sample per slice
        // (1 / cos of the view's angle to the principal axis apart) shows the slices as
        // rings on surfaces seen obliquely, as a raycast at that step does.
        const double stepMm = scene.settings.step * (lattice.reference >= 0 ? lattice.finest : 1.0);
        f.subSlices = std::max(1, int(std::ceil(f.dz / stepMm - 1e-9)));
        f.setStep(f.dz / f.subSlices);
        stats.setupSeconds = secondsSince(setupStart);
        const auto renderStart = std::chrono::steady_clock::now();
        Intermediate buffer;
        stats.samples = compositeSlices(f, threaded(), buffer, progress);
        warpImage(f, buffer, threaded(), image);
        stats.renderSeconds = secondsSince(renderStart);
        stats.rays = std::uint64_t(f.width) * std::uint64_t(f.height);
        for (std::uint32_t s : buffer.samples) stats.raysHit += s > 0;
    } else {
        stats.setupSeconds = secondsSince(setupStart);
    }
    if (progress) progress(1.0);
    if (mono && scene.aov) pipeline::addImageLayer(image, spec.inputs[0].modality, image, 1.0f);
    if (statsOut) *statsOut = stats;
    return image;
}

} // namespace sparse::shearwarp
