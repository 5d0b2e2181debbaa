#include <sparse/slice/Slicer.h>

#include "Frame.h"

#include <sparse/Exceptions.h>
#include <sparse/Models.h>
#include <sparse/Resources.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <optional>

namespace sparse::slice {

using namespace detail;
using pipeline::apply;

namespace {

const bool kRegistered = registerRenderer("slice", [] { return std::make_unique<Slicer>(); });

/// The camera's pixels as a View.
View eyeView(const Camera& cam)
{
    View v;
    v.width = cam.width();
    v.height = cam.height();
    v.perspective = cam.projection() == Camera::Projection::Perspective;
    openvdb::Vec3d o00, d00, o10, d10, o01, d01;
    cam.ray(0.5, 0.5, o00, d00);
    cam.ray(1.5, 0.5, o10, d10);
    cam.ray(0.5, 1.5, o01, d01);
    if (!v.perspective) {
        v.o0 = o00;
        v.ox = o10 - o00;
        v.oy = o01 - o00;
        v.r0 = d00;
        v.rx = v.ry = openvdb::Vec3d(0.0);
        return v;
    }
    auto unit = [&](const openvdb::Vec3d& d) { return d / d.dot(cam.forward()); };  // forward component 1
    v.o0 = cam.eye();
    v.ox = v.oy = openvdb::Vec3d(0.0);
    v.r0 = unit(d00);
    v.rx = unit(d10) - v.r0;
    v.ry = unit(d01) - v.r0;
    return v;
}

/// The eight world corners of the cells of the brick at @a o.
void brickCorners(const openvdb::Mat4d& toWorld, const openvdb::Coord& o, openvdb::Vec3d* out)
{
    for (int c = 0; c < 8; ++c) {
        out[c] = apply(toWorld, openvdb::Vec3d(o.x() + ((c & 4) ? 8.0 : 0.0), o.y() + ((c & 2) ? 8.0 : 0.0), o.z() + ((c & 1) ? 8.0 : 0.0)));
    }
}

/// The pixels of a box of pixel coordinates [x0, x1] x [y0, y1] (pixel centres on integers),
/// a pixel of margin, within @a width x @a height.
PixelBox pixelBox(double x0, double y0, double x1, double y1, int width, int height)
{
    PixelBox b;
    b.x0 = std::max(0, int(std::floor(x0)) - 1);
    b.y0 = std::max(0, int(std::floor(y0)) - 1);
    b.x1 = std::min(width - 1, int(std::ceil(x1)) + 1);
    b.y1 = std::min(height - 1, int(std::ceil(y1)) + 1);
    return b;
}

/// Build brick @a b of @a f (its 9^3 voxel records and its visible cells).
void buildBrick(const SliceFrame& f, const openvdb::Mat4d& toWorld, const openvdb::Coord& o, Brick& b)
{
    std::vector<pipeline::ChannelReader> readers;
    for (const pipeline::ChannelInput& in : f.inputs) readers.emplace_back(in);
    b.data.assign(size_t(kBrickVoxels) * size_t(f.stride), 0.0f);
    bool visible[kBrickVoxels];
    for (int n = 0; n < kBrickVoxels; ++n) {
        const openvdb::Coord c = o.offsetBy(n / (kSide * kSide), (n / kSide) % kSide, n % kSide);
        visible[n] = f.gatherRecord(readers, c, apply(toWorld, c.asVec3d()), b.data.data() + size_t(n) * size_t(f.stride));
    }
    b.cells.setOff();
    for (int x = 0; x < 8; ++x)
        for (int y = 0; y < 8; ++y)
            for (int z = 0; z < 8; ++z) {
                bool any = false;
                for (int c = 0; c < 8 && !any; ++c) any = visible[((x + (c >> 2)) * kSide + y + ((c >> 1) & 1)) * kSide + z + (c & 1)];
                if (any) b.cells.setOn(openvdb::Index(x * 64 + y * 8 + z));
            }
}

/// @brief The eye's view of @a f's camera and the planes: view-aligned, composited front to
/// back or not as @a frontToBack says, or with shadows normal to the half vector between the
/// view and the light; per pixel (perspective) the direction to the eye and the planes'
/// spacing along the ray over the step.
void setPlanes(SliceFrame& f, bool frontToBack)
{
    const Camera& cam = f.camera;
    f.eye = eyeView(cam);
    const openvdb::Vec3d forward = cam.forward();
    double hf = 1.0;  // |normal . forward|
    if (f.shadows) {
        const openvdb::Vec3d L = -openvdb::Vec3d(f.stage.lights.lights[f.shadowLight].vector).unitSafe();
        // The half vector: planes in the light's order, the eye front to back where the
        // light comes from behind the viewer.
        f.frontToBack = forward.dot(L) > 0.0;
        f.normal = (f.frontToBack ? forward + L : L - forward).unitSafe();
        hf = std::abs(f.normal.dot(forward));
    } else {
        f.frontToBack = frontToBack;
        f.normal = forward;
    }
    f.spacing = f.step * hf;
    f.planeOffset = f.normal.dot(cam.eye());
    const size_t pixels = size_t(f.eye.width) * size_t(f.eye.height);
    if (f.eye.perspective) {
        f.toEye.resize(pixels);
        f.stretch.resize(pixels);
        float lo = HUGE_VALF, hi = 0.0f;
        for (int y = 0; y < f.eye.height; ++y) {
            for (int x = 0; x < f.eye.width; ++x) {
                const openvdb::Vec3d r = f.eye.direction(x, y);
                const size_t p = size_t(y) * size_t(f.eye.width) + size_t(x);
                f.toEye[p] = openvdb::Vec3s(-r.unitSafe());
                // The spacing of the planes along this ray over the step.
                f.stretch[p] = float(hf * r.length() / std::abs(f.normal.dot(r)));
                lo = std::min(lo, f.stretch[p]);
                hi = std::max(hi, f.stretch[p]);
            }
        }
        f.stretchOpacity.reset(lo, hi);
    } else {
        f.toEye.assign(1, openvdb::Vec3s(-forward));
        f.stretch.clear();
    }
}

/// @brief Each brick's pixels in the eye's view (@a f.eyeBoxes), the inputs with data in all
/// of it (@a f.wholeInField), its world corners (@a corners, 8 per brick) and its planes: the
/// items of the bricks the frame's planes cut in the view.
std::vector<Item> brickItems(SliceFrame& f, const pipeline::LatticePreparation::Lattice& lattice, std::vector<openvdb::Vec3d>& corners,
                         bool threaded)
{
    const Camera& cam = f.camera;
    const size_t nb = lattice.leaves.size();
    f.eyeBoxes.assign(nb, PixelBox());
    f.wholeInField.assign(nb, 0);
    std::vector<Item> items(nb);
    corners.assign(nb * 8, openvdb::Vec3d(0.0));
    auto geometry = [&](size_t b) {
        openvdb::Vec3d* c = corners.data() + b * 8;
        brickCorners(lattice.indexToWorld, lattice.leaves[b], c);
        double x0 = HUGE_VAL, y0 = HUGE_VAL, x1 = -HUGE_VAL, y1 = -HUGE_VAL, s0 = HUGE_VAL, s1 = -HUGE_VAL;
        bool behind = false;
        for (int i = 0; i < 8; ++i) {
            double x, y;
            if (!cam.project(c[i], x, y)) behind = true;
            x0 = std::min(x0, x - 0.5);
            x1 = std::max(x1, x - 0.5);
            y0 = std::min(y0, y - 0.5);
            y1 = std::max(y1, y - 0.5);
            const double s = f.normal.dot(c[i]) - f.planeOffset;
            s0 = std::min(s0, s);
            s1 = std::max(s1, s);
        }
        // The inputs with data in every cell of the brick (no per-sample check).
        for (size_t i = 0; i < f.inputs.size(); ++i) {
            const pipeline::ResolvedInput& res = *f.inputs[i].res;
            if (!res.clips.empty()) continue;
            bool inside = true;
            for (int k = 0; k < 8 && inside && res.field != kWholeIndexSpace; ++k) {
                const openvdb::Vec3d q = apply(f.inputs[i].worldToIndex, c[k]);
                for (int e = 0; e < 3; ++e) inside = inside && q[e] >= res.field.min()[e] && q[e] < res.field.max()[e];
            }
            if (inside) f.wholeInField[b] |= 1u << i;
        }
        f.eyeBoxes[b] = behind ? PixelBox{0, 0, f.eye.width - 1, f.eye.height - 1} : pixelBox(x0, y0, x1, y1, f.eye.width, f.eye.height);
        Item& it = items[b];
        it.brick = std::uint32_t(b);
        it.k0 = int(std::ceil(s0 / f.spacing));
        it.k1 = int(std::floor(s1 / f.spacing));
        if (f.eye.perspective && !f.shadows) it.k0 = std::max(it.k0, 1);  // in front of the eye
        const PixelBox& box = f.eyeBoxes[b];
        if (box.x0 > box.x1 || box.y0 > box.y1) it.k1 = it.k0 - 1;
    };
    if (threaded) tbb::parallel_for(size_t(0), nb, geometry);
    else for (size_t b = 0; b < nb; ++b) geometry(b);
    items.erase(std::remove_if(items.begin(), items.end(), [](const Item& it) { return it.k1 < it.k0; }), items.end());
    return items;
}

/// @brief @a batch binned into the tiles of a view (@a tilesX x @a tilesY) by the bricks'
/// pixels @a boxes, their order kept.
std::vector<std::vector<Item>> bin(const std::vector<Item>& batch, const std::vector<PixelBox>& boxes, int tilesX, int tilesY)
{
    std::vector<std::vector<Item>> bins(size_t(tilesX) * size_t(tilesY));
    for (const Item& it : batch) {
        const PixelBox& b = boxes[it.brick];
        if (b.x0 > b.x1 || b.y0 > b.y1) continue;
        for (int ty = b.y0 / kTile; ty <= b.y1 / kTile && ty < tilesY; ++ty)
            for (int tx = b.x0 / kTile; tx <= b.x1 / kTile && tx < tilesX; ++tx) bins[size_t(ty) * size_t(tilesX) + size_t(tx)].push_back(it);
    }
    return bins;
}

/// The bricks of @a batch.
std::vector<std::uint32_t> bricksOf(const std::vector<Item>& batch)
{
    std::vector<std::uint32_t> out;
    for (const Item& it : batch) out.push_back(it.brick);
    return out;
}

} // namespace

/// What the renderer keeps between renders: the lattice's preparation and the resident bricks.
struct Slicer::Prepared
{
    pipeline::LatticePreparation lattice;
    std::vector<Brick> bricks;  ///< per lattice leaf
    std::vector<const void*> key;
    std::uint64_t clock = 0;    ///< batches made resident so far
    size_t resident = 0;        ///< bricks resident
    BrickStats stats;
    Accumulation accumulation;  ///< the last frame's pixels (their memory reused)
    std::vector<openvdb::Vec3s> toEye;  ///< the last frame's per-pixel arrays (their memory reused)
    std::vector<float> stretch;

    /// @brief Make the bricks @a batch resident: evict the least recently used others while
    /// the budget would be exceeded, then build the missing ones (in parallel).
    void makeResident(const SliceFrame& f, const openvdb::Mat4d& toWorld, const std::vector<std::uint32_t>& batch,
                      size_t budget, bool threaded)
    {
        ++clock;
        std::vector<std::uint32_t> missing;
        for (std::uint32_t b : batch) {
            if (bricks[b].resident()) bricks[b].used = clock;
            else missing.push_back(b);
        }
        const size_t bytes = stats.brickBytes;
        if (budget > 0 && (resident + missing.size()) * bytes > budget) {
            std::vector<std::uint32_t> old;
            for (std::uint32_t b = 0; b < bricks.size(); ++b) {
                if (bricks[b].resident() && bricks[b].used != clock) old.push_back(b);
            }
            std::sort(old.begin(), old.end(), [&](std::uint32_t a, std::uint32_t b) {
                return bricks[a].used != bricks[b].used ? bricks[a].used < bricks[b].used : a < b;
            });
            for (std::uint32_t b : old) {
                if ((resident + missing.size()) * bytes <= budget) break;
                std::vector<float>().swap(bricks[b].data);
                --resident;
                ++stats.evicted;
            }
        }
        auto build = [&](size_t i) {
            Brick& b = bricks[missing[i]];
            buildBrick(f, toWorld, (*f.origins)[missing[i]], b);
            b.used = clock;
        };
        if (threaded) tbb::parallel_for(size_t(0), missing.size(), build);
        else for (size_t i = 0; i < missing.size(); ++i) build(i);
        resident += missing.size();
        stats.uploaded += missing.size();
    }

    /// @brief Composite @a items (every brick's planes) in a visibility order, in batches
    /// that fit @a budget; the samples composited.
    std::uint64_t renderInOrder(const SliceFrame& f, const pipeline::LatticePreparation::Lattice& lattice, std::vector<Item>& items,
                                size_t budget, bool threaded, const ProgressFn& progress)
    {
        const Camera& cam = f.camera;
        const openvdb::Vec3d forward = cam.forward();
        const size_t nb = lattice.leaves.size();
        const size_t perBatch = std::max<size_t>(1, budget / stats.brickBytes);
        std::uint64_t samples = 0;
        // Bricks in a visibility order: the Manhattan distance (in bricks, in the
        // lattice's index space) from the eye's brick grows by one at every brick face a
        // ray crosses; orthographic: the bricks' index along the view in each axis.
        const openvdb::Vec3d eyeIndex = apply(lattice.worldToIndex, cam.eye());
        const openvdb::Vec3d dir = apply(lattice.worldToIndex, cam.eye() + forward) - eyeIndex;
        std::vector<std::int64_t> order(nb);
        for (const Item& it : items) {
            const openvdb::Coord& o = lattice.leaves[it.brick];
            std::int64_t key = 0;
            for (int e = 0; e < 3; ++e) {
                const std::int64_t i = o[e] >> 3;
                if (f.eye.perspective) key += std::abs(i - std::int64_t(std::floor(eyeIndex[e] / 8.0)));
                else key += dir[e] > 0.0 ? i : dir[e] < 0.0 ? -i : 0;
            }
            order[it.brick] = key;
        }
        std::stable_sort(items.begin(), items.end(), [&](const Item& a, const Item& b) {
            return f.frontToBack ? order[a.brick] < order[b.brick] : order[a.brick] > order[b.brick];
        });
        if (!f.frontToBack) for (Item& it : items) std::swap(it.k0, it.k1);  // each brick's planes far to near
        for (size_t at = 0; at < items.size(); at += perBatch) {
            const std::vector<Item> batch(items.begin() + std::ptrdiff_t(at),
                                          items.begin() + std::ptrdiff_t(std::min(items.size(), at + perBatch)));
            makeResident(f, lattice.indexToWorld, bricksOf(batch), budget, threaded);
            samples += compositeItems(f, bin(batch, f.eyeBoxes, accumulation.tilesX, accumulation.tilesY), nullptr, threaded, accumulation);
            ++stats.batches;
            if (progress) progress(0.95 * double(std::min(items.size(), at + perBatch)) / double(items.size()));
        }
        int k0 = INT_MAX, k1 = INT_MIN;
        for (const Item& it : items) {
            k0 = std::min({k0, it.k0, it.k1});
            k1 = std::max({k1, it.k0, it.k1});
        }
        stats.planes = items.empty() ? 0 : k1 - k0 + 1;
        return samples;
    }

    /// @brief Half-angle slicing of @a items (bricks with world corners @a corners): plane by
    /// plane in the light's order, the eye's samples lit by the light buffer, then the light
    /// buffer dimmed by the plane; the samples composited.
    std::uint64_t renderHalfAngle(SliceFrame& f, const pipeline::LatticePreparation::Lattice& lattice, std::vector<Item>& items,
                                  const std::vector<openvdb::Vec3d>& corners, double finest, size_t budget, bool threaded,
                                  const ProgressFn& progress)
    {
        const size_t nb = lattice.leaves.size();
        const size_t perBatch = std::max<size_t>(1, budget / stats.brickBytes);
        std::uint64_t samples = 0;
        const openvdb::Vec3d L = -openvdb::Vec3d(f.stage.lights.lights[f.shadowLight].vector).unitSafe();
        openvdb::Vec3d e1 = L.cross(std::abs(L.x()) < 0.9 ? openvdb::Vec3d(1, 0, 0) : openvdb::Vec3d(0, 1, 0)).unitSafe();
        const openvdb::Vec3d e2 = L.cross(e1).unitSafe();
        double u0 = HUGE_VAL, u1 = -HUGE_VAL, v0 = HUGE_VAL, v1 = -HUGE_VAL, w0 = HUGE_VAL;
        for (const Item& it : items) {
            for (int i = 0; i < 8; ++i) {
                const openvdb::Vec3d& c = corners[size_t(it.brick) * 8 + size_t(i)];
                u0 = std::min(u0, c.dot(e1));
                u1 = std::max(u1, c.dot(e1));
                v0 = std::min(v0, c.dot(e2));
                v1 = std::max(v1, c.dot(e2));
                w0 = std::min(w0, c.dot(L));
            }
        }
        double texel = finest;
        constexpr int kMaxTexels = 2048;
        texel = std::max({texel, (u1 - u0) / (kMaxTexels - 2), (v1 - v0) / (kMaxTexels - 2)});
        View& lv = f.light;
        lv.perspective = false;
        lv.width = items.empty() ? 0 : int(std::ceil((u1 - u0) / texel)) + 2;
        lv.height = items.empty() ? 0 : int(std::ceil((v1 - v0) / texel)) + 2;
        lv.o0 = e1 * (u0 - 0.5 * texel) + e2 * (v0 - 0.5 * texel) + L * (w0 - 1.0);
        lv.ox = e1 * texel;
        lv.oy = e2 * texel;
        lv.r0 = L;
        lv.rx = lv.ry = openvdb::Vec3d(0.0);
        f.lightBoxes.assign(nb, PixelBox());
        for (const Item& it : items) {
            double x0 = HUGE_VAL, y0 = HUGE_VAL, x1 = -HUGE_VAL, y1 = -HUGE_VAL;
            for (int i = 0; i < 8; ++i) {
                const openvdb::Vec3d d = corners[size_t(it.brick) * 8 + size_t(i)] - lv.o0;
                x0 = std::min(x0, d.dot(e1) / texel);
                x1 = std::max(x1, d.dot(e1) / texel);
                y0 = std::min(y0, d.dot(e2) / texel);
                y1 = std::max(y1, d.dot(e2) / texel);
            }
            f.lightBoxes[it.brick] = pixelBox(x0, y0, x1, y1, lv.width, lv.height);
        }
        std::vector<float> light(size_t(lv.width) * size_t(lv.height), 1.0f);
        const int ltx = (lv.width + kTile - 1) / kTile, lty = (lv.height + kTile - 1) / kTile;
        int k0 = INT_MAX, k1 = INT_MIN;
        for (const Item& it : items) {
            k0 = std::min(k0, it.k0);
            k1 = std::max(k1, it.k1);
        }
        std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) { return a.k0 != b.k0 ? a.k0 < b.k0 : a.brick < b.brick; });
        std::vector<Item> active;
        size_t next = 0;
        for (int k = k0; k <= k1 && !items.empty(); ++k) {
            // The bricks plane k cuts, by index.
            active.erase(std::remove_if(active.begin(), active.end(), [&](const Item& it) { return it.k1 < k; }), active.end());
            const size_t before = active.size();
            for (; next < items.size() && items[next].k0 <= k; ++next) active.push_back(items[next]);
            std::inplace_merge(active.begin(), active.begin() + std::ptrdiff_t(before), active.end(),
                               [](const Item& a, const Item& b) { return a.brick < b.brick; });
            if (active.empty()) continue;
            ++stats.planes;
            std::vector<std::vector<Item>> chunks;
            for (size_t at = 0; at < active.size(); at += perBatch) {
                chunks.emplace_back(active.begin() + std::ptrdiff_t(at), active.begin() + std::ptrdiff_t(std::min(active.size(), at + perBatch)));
                for (Item& it : chunks.back()) it.k0 = it.k1 = k;
            }
            for (const std::vector<Item>& chunk : chunks) {
                makeResident(f, lattice.indexToWorld, bricksOf(chunk), budget, threaded);
                samples += compositeItems(f, bin(chunk, f.eyeBoxes, accumulation.tilesX, accumulation.tilesY), &light, threaded, accumulation);
                ++stats.batches;
            }
            for (auto c = chunks.rbegin(); c != chunks.rend(); ++c) {
                if (chunks.size() > 1) makeResident(f, lattice.indexToWorld, bricksOf(*c), budget, threaded);
                attenuateLight(f, bin(*c, f.lightBoxes, ltx, lty), threaded, light);
            }
            if (progress) progress(0.95 * double(k - k0 + 1) / double(k1 - k0 + 1));
        }
        return samples;
    }
};

Slicer::Slicer() : mPrepared(std::make_unique<Prepared>()) {}
Slicer::~Slicer() = default;

const Slicer::BrickStats& Slicer::brickStats() const { return mPrepared->stats; }

void Slicer::configure(const RendererOptions& options)
{
    options.expectOnly({"reference", "classification", "order", "brickBudgetMB", "shadows"}, name());
    mReference = options.string("reference", "");
    mPostClassify = options.string("classification", "pre", {"pre", "post"}) == "post";
    mFrontToBack = options.string("order", "back-to-front", {"back-to-front", "front-to-back"}) == "front-to-back";
    mBudgetBytes = size_t(options.number("brickBudgetMB", 0.0, 0.0, 1.0e6) * 1024.0 * 1024.0);
    mShadows = options.boolean("shadows", false);
}

Image Slicer::renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* statsOut,
                          const ProgressFn& progress)
{
    refuseRaycasterOnly(study, scene, name());
    if (std::optional<Image> derived = renderDerived(study, scene, context, statsOut, progress)) {
        return std::move(*derived);
    }
    const bool intermediate = scene.pipeline == Scene::Pipeline::Intermediate;
    Prepared& prep = *mPrepared;
    prep.stats = BrickStats();
    // No budget of its own: at most half of the process's memory budget (--memory-limit).
    const size_t budget = mBudgetBytes > 0 ? mBudgetBytes : size_t(memoryBudget() / 2);
    prep.stats.budgetBytes = budget;

    RenderStats stats;
    const auto setupStart = std::chrono::steady_clock::now();
    const bool mono = !scene.fusion;
    const FusionSpec spec = mono ? monomodalFusion(scene, study) : *scene.fusion;
    const IntermediateModels* models = intermediate ? context.models.get() : nullptr;

    SliceFrame f;
    f.begin(study, scene, spec, mono, models, mPostClassify);
    f.project = f.blend != BlendMode::Composite;
    // Trilinear cells reach one voxel: the bricks hold the voxels within one of a visible one.
    const pipeline::LatticePreparation::Lattice& lattice =
        prep.lattice.prepare(study, spec, f, models, mReference, f.project, 1.0, 1, threaded());
    f.finish(f.project);
    f.stride = f.channels + f.labels;
    const double finest = lattice.reference >= 0 ? lattice.finest : 1.0;
    f.setView(study, scene, spec, mono, finest);
    f.shadows = mShadows && !f.project;
    if (f.shadows) {
        const auto& lights = f.stage.lights.lights;
        const auto light = std::find_if(lights.begin(), lights.end(), [](const ShadingLights::Entry& e) { return !e.point; });
        if (light == lights.end()) {
            throw ValueError("renderer.shadows: expected a directional light in the scene's lighting, got " +
                             std::string(lights.empty() ? "no light" : "point lights only"));
        }
        f.shadowLight = size_t(light - lights.begin());
    }

    Image image(scene.width, scene.height);
    if (f.aov) for (const FusionInput& in : spec.inputs) image.addLayer(in.modality);
    if (lattice.reference >= 0 && !lattice.leaves.empty()) {
        const std::vector<const void*> key = f.recordKey(lattice.mask.get());
        if (key != prep.key) {
            prep.bricks.assign(lattice.leaves.size(), Brick());
            prep.resident = 0;
            prep.key = key;
        }
        f.worldToIndex = lattice.worldToIndex;
        f.indexToWorld = lattice.indexToWorld;
        f.origins = &lattice.leaves;
        f.bricks = &prep.bricks;
        prep.stats.brickBytes = size_t(kBrickVoxels) * size_t(f.stride) * sizeof(float);

        f.step = scene.settings.step * finest;
        f.setStep(f.step);
        f.toEye.swap(prep.toEye);  // their memory reused
        f.stretch.swap(prep.stretch);
        setPlanes(f, mFrontToBack);
        const size_t pixels = size_t(f.eye.width) * size_t(f.eye.height);

        std::vector<openvdb::Vec3d> corners;
        std::vector<Item> items = brickItems(f, lattice, corners, threaded());
        prep.stats.bricks = items.size();
        stats.setupSeconds = secondsSince(setupStart);
        const auto renderStart = std::chrono::steady_clock::now();

        Accumulation& acc = prep.accumulation;
        resetAccumulation(f, acc);
        stats.samples = f.shadows ? prep.renderHalfAngle(f, lattice, items, corners, finest, budget, threaded(), progress)
                                  : prep.renderInOrder(f, lattice, items, budget, threaded(), progress);
        resolveImage(f, acc, threaded(), image);
        stats.renderSeconds = secondsSince(renderStart);
        stats.rays = std::uint64_t(pixels);
        for (std::uint32_t s : acc.samples) stats.raysHit += s > 0;
        f.toEye.swap(prep.toEye);
        f.stretch.swap(prep.stretch);
        prep.stats.resident = prep.resident;
        prep.stats.residentBytes = prep.resident * prep.stats.brickBytes;
    } else {
        stats.setupSeconds = secondsSince(setupStart);
    }
    if (progress) progress(1.0);
    if (mono && scene.aov) pipeline::addImageLayer(image, spec.inputs[0].modality, image, 1.0f);
    if (statsOut) *statsOut = stats;
    return image;
}

} // namespace sparse::slice
