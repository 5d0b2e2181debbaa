// The camera a scene resolves to on a study: what the transfer functions show
// (visibleWorldBBox()) and the view that fits it (resolveCamera()).
#include <sparse/Framing.h>
#include <sparse/ModelCache.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/pipeline/Inputs.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

namespace sparse {

namespace {

/// The index box of the active voxels of @a grid inside @a in's field of view whose value
/// @a in can show (empty if none), leaf-parallel.
template<typename GridT, typename VisibleFn>
openvdb::CoordBBox visibleIndexBox(const GridT& grid, const openvdb::CoordBBox& field, const VisibleFn& visible)
{
    using LeafT = typename GridT::TreeType::LeafNodeType;
    std::vector<const LeafT*> leaves;
    grid.tree().getNodes(leaves);
    auto merge = [](openvdb::CoordBBox a, const openvdb::CoordBBox& b) {
        if (b.empty()) return a;
        if (a.empty()) return b;
        a.expand(b);
        return a;
    };
    openvdb::CoordBBox box = tbb::parallel_reduce(tbb::blocked_range<size_t>(0, leaves.size(), 16), openvdb::CoordBBox(),
        [&](const tbb::blocked_range<size_t>& r, openvdb::CoordBBox acc) {
            for (size_t i = r.begin(); i != r.end(); ++i) {
                const LeafT& leaf = *leaves[i];
                const openvdb::CoordBBox leafBox = leaf.getNodeBoundingBox();
                // A leaf inside the box so far cannot grow it (most leaves, once it is large).
                if (!field.hasOverlap(leafBox) || (!acc.empty() && acc.isInside(leafBox))) continue;
                for (auto it = leaf.cbeginValueOn(); it; ++it) {
                    const openvdb::Coord c = it.getCoord();
                    if (!field.isInside(c) || acc.isInside(c) || !visible(*it)) continue;
                    if (acc.empty()) acc = openvdb::CoordBBox(c, c);
                    else acc.expand(c);
                }
            }
            return acc;
        },
        merge);
    auto tiles = grid.tree().cbeginValueOn();
    tiles.setMaxDepth(GridT::TreeType::ValueOnCIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) {
        if (!visible(*tiles)) continue;
        openvdb::CoordBBox tb;
        tiles.getBoundingBox(tb);
        tb.intersect(field);
        box = merge(box, tb);
    }
    return box;
}

/// What visibleWorldBBox() last computed, by grid and by what makes a voxel visible.
struct VisibleBoxCache
{
    struct Entry
    {
        std::weak_ptr<const openvdb::GridBase> grid;
        const void* address = nullptr;
        openvdb::Index64 active = 0;
        std::string key;
        openvdb::BBoxd box;
    };
    std::mutex mutex;
    std::vector<Entry> entries;  ///< most recent last
};

/// What, besides the grid, decides which of @a in's voxels are visible.
std::string visibleKey(const pipeline::ResolvedInput& in)
{
    std::ostringstream key;
    key.precision(17);
    key << in.visibleFrom << "/" << in.labelVisibleFrom << "/" << int(in.cls.channel) << "/" << in.field;
    if (in.label) key << "/" << std::hex << fingerprint(in.cls);
    if (in.surface) key << "/surface";
    return key.str();
}

openvdb::BBoxd visibleBox(const Modality& m, const pipeline::ResolvedInput& in, const std::string& key)
{
    static VisibleBoxCache cache;
    const openvdb::GridBase::ConstPtr grid = m.grid();
    const openvdb::Index64 active = grid->activeVoxelCount();
    {
        std::lock_guard<std::mutex> lock(cache.mutex);
        for (const auto& e : cache.entries) {
            if (e.address == grid.get() && !e.grid.expired() && e.active == active && e.key == key) return e.box;
        }
    }
    openvdb::CoordBBox b;
    if (const auto labels = m.gridAs<openvdb::Int32Grid>()) {
        b = visibleIndexBox(*labels, in.field, [&](int id) { return in.labelVisible(id); });
    } else if (const auto colours = m.gridAs<openvdb::Vec3SGrid>()) {
        b = visibleIndexBox(*colours, in.field, [&](const openvdb::Vec3s& v) { return colourScalar(v, in.cls.channel) >= in.visibleFrom; });
    } else if (const auto scalars = m.gridAs<openvdb::FloatGrid>()) {
        // A surface shows where its distance crosses zero: the box of its inside voxels.
        b = in.surface ? visibleIndexBox(*scalars, in.field, [&](float v) { return v <= 0.0f; })
                       : visibleIndexBox(*scalars, in.field, [&](float v) { return double(v) >= in.visibleFrom; });
    }
    // The world box of the voxel centres (Transform maps all eight corners).
    const openvdb::BBoxd box = b.empty() ? openvdb::BBoxd() : grid->transform().indexToWorld(b);
    std::lock_guard<std::mutex> lock(cache.mutex);
    cache.entries.push_back({grid, grid.get(), active, key, box});
    if (cache.entries.size() > 16) cache.entries.erase(cache.entries.begin());
    return box;
}

openvdb::BBoxd visibleWorldBBox(const Scene& scene, const Study& study, const VisibleBoxHook& hook)
{
    if (!scene.fusion && sceneModality(scene, study).isSurface()) {
        return visibleWorldBBox(surfacesAsFusion(scene, study), study, hook);
    }
    std::vector<const Modality*> modalities;
    std::vector<pipeline::ResolvedInput> inputs;
    if (scene.fusion) {
        Classifier fused;
        if (scene.fusion->mode == FusionMode::Property) fused = resolveFusedClassifier(*scene.fusion);
        inputs = pipeline::resolveInputs(study, *scene.fusion, scene.fusion->mode == FusionMode::Property ? &fused : nullptr);
        for (const FusionInput& in : scene.fusion->inputs) modalities.push_back(&study.at(in.modality));
    } else {
        const Modality& m = sceneModality(scene, study);
        const auto [lo, hi] = m.voxelClass() == VoxelClass::Label ? std::pair<double, double>(0.0, 1.0) : m.valueRange();
        inputs.push_back(pipeline::resolveInput(*m.grid(), lo, hi > lo ? hi : lo + 1.0, resolveClassifier(scene, m),
                                                FusionMode::Material, nullptr, false));
        inputs.back().field = m.fieldOfView();
        // Projections (mip, minip, average) show every active voxel.
        if (scene.settings.blend != BlendMode::Composite) {
            inputs.back().visibleFrom = -HUGE_VAL;
            inputs.back().labelVisibleFrom = -HUGE_VAL;
        }
        modalities.push_back(&m);
    }
    openvdb::BBoxd out;
    for (size_t i = 0; i < inputs.size(); ++i) {
        const std::string key = visibleKey(inputs[i]);
        auto compute = [&] { return visibleBox(*modalities[i], inputs[i], key); };
        const openvdb::BBoxd b = hook ? hook(*modalities[i], key, compute) : compute();
        if (b.max().x() >= b.min().x()) out.expand(b);
    }
    return out;
}

} // namespace

openvdb::BBoxd visibleWorldBBox(const Scene& scene, const Study& study) { return visibleWorldBBox(scene, study, {}); }

Camera resolveCamera(const Scene& scene, const Study& study) { return resolveCamera(scene, study, {}); }

Camera resolveCamera(const Scene& scene, const Study& study, const VisibleBoxHook& hook)
{
    const CameraSpec& c = scene.camera;
    openvdb::BBoxd box = study.worldBBox();
    if (c.fit == CameraSpec::Fit::Visible) {
        const openvdb::BBoxd visible = visibleWorldBBox(scene, study, hook);
        if (visible.max().x() >= visible.min().x()) box = visible;
    }
    const openvdb::Vec3d centre = box.getCenter();
    const double radius = std::max(1e-3, 0.5 * (box.max() - box.min()).length());
    Camera cam;
    // The view's direction first (a unit distance), then the distance or height that fits
    // the box's eight corners inside the image less the margin.
    if (c.eye) {
        cam = Camera::lookAt(*c.eye, *c.target, c.up.value_or(openvdb::Vec3d(0, 0, 1)));
    } else if (!c.view.empty()) {
        cam = Camera::namedView(c.view, centre, 1.0);
    } else {
        cam = Camera::orbit(centre, c.azimuth, c.elevation, 1.0);
    }
    const double aspect = double(scene.width) / double(scene.height);
    const double keep = 1.0 - 2.0 * CameraSpec::kFitMargin;
    const double tanV = std::tan(0.5 * c.fov * M_PI / 180.0) * keep, tanH = tanV * aspect;
    double fitDistance = 0.0, halfHeight = 0.0;
    for (int i = 0; i < 8; ++i) {
        const openvdb::Vec3d p((i & 4) ? box.max().x() : box.min().x(), (i & 2) ? box.max().y() : box.min().y(),
                               (i & 1) ? box.max().z() : box.min().z());
        const openvdb::Vec3d q = p - centre;
        const double x = std::abs(q.dot(cam.right())), y = std::abs(q.dot(cam.up())), z = q.dot(cam.forward());
        fitDistance = std::max(fitDistance, std::max(x / tanH, y / tanV) - z);
        halfHeight = std::max(halfHeight, std::max(y, x / aspect));
    }
    if (!c.eye) {
        const double distance = c.distance > 0.0 ? c.distance : (c.orthographic ? 3.0 * radius : std::max(fitDistance, 1e-3));
        cam = c.view.empty() ? Camera::orbit(centre, c.azimuth, c.elevation, distance) : Camera::namedView(c.view, centre, distance);
    }
    cam.setImageSize(scene.width, scene.height);
    if (c.orthographic) cam.setOrthographic(c.orthoHeight > 0.0 ? c.orthoHeight : std::max(2.0 * halfHeight / keep, 1e-3));
    else cam.setPerspective(c.fov);
    cam.validate();
    return cam;
}

} // namespace sparse
