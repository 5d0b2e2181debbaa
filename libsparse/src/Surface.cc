// Surfaces: level sets from meshes, labels and isosurfaces, and their measures. The one
// translation unit with OpenVDB's meshing and level-set tools.
#include <sparse/Exceptions.h>
#include <sparse/Surface.h>

#include <openvdb/tools/LevelSetMeasure.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

namespace sparse {

void Mesh::transform(const openvdb::Mat4d& m)
{
    for (openvdb::Vec3s& p : points) {
        const openvdb::Vec4d q = m * openvdb::Vec4d(p.x(), p.y(), p.z(), 1.0);
        p = openvdb::Vec3s(float(q.x()), float(q.y()), float(q.z()));
    }
}

void SurfaceOptions::validate() const
{
    if (name.empty()) throw ValueError("surface: expected a modality name, got none");
    if (!(std::isfinite(voxelSize) && voxelSize >= 0.0)) {
        throw ValueError("surface '" + name + "': voxel size: expected a positive number of mm (or 0: by its source), got " +
                         std::to_string(voxelSize));
    }
    if (!(halfWidth >= 1.0 && halfWidth <= 64.0)) {
        throw ValueError("surface '" + name + "': half-width: expected 1 to 64 voxels, got " + std::to_string(halfWidth));
    }
}

namespace {

/// The smallest voxel side of @a m (mm).
double finestVoxel(const Modality& m)
{
    const openvdb::Vec3d v = m.voxelSize();
    return std::min(v.x(), std::min(v.y(), v.z()));
}

/// The level set of @a mesh on cubic voxels of @a voxel mm, with the metadata of a surface.
Modality levelSetOf(const Mesh& mesh, double voxel, const SurfaceOptions& options)
{
    if (mesh.triangles.empty() && mesh.quads.empty()) {
        throw ValueError("surface '" + options.name + "': expected a mesh with polygons, got none");
    }
    const auto xform = openvdb::math::Transform::createLinearTransform(voxel);
    openvdb::FloatGrid::Ptr grid =
        openvdb::tools::meshToLevelSet<openvdb::FloatGrid>(*xform, mesh.points, mesh.triangles, mesh.quads, float(options.halfWidth));
    if (grid->activeVoxelCount() == 0) {
        throw ValueError("surface '" + options.name + "': the mesh gave an empty level set (is it smaller than a voxel of " +
                         std::to_string(voxel) + " mm?)");
    }
    grid->setName(options.name);
    grid->setGridClass(openvdb::GRID_LEVEL_SET);
    Modality m(grid);
    m.setKind(ModalityKind::Surface);
    m.setUnits("mm");
    m.setSourceFile(options.sourceFile);
    const double band = grid->background();
    m.setValueRange(-band, band);
    std::ostringstream note;
    note << "level set: signed distance in mm within " << options.halfWidth << " voxels of " << voxel << " mm of the surface";
    m.setBackgroundNote(note.str());
    return m;
}

/// The surface of the isosurface at @a iso of @a grid (world space), made from modality
/// @a source: on its finest voxel unless the options give one, named after its file unless
/// they give another.
Modality isosurfaceOf(const openvdb::FloatGrid& grid, double iso, const Modality& source, const SurfaceOptions& options)
{
    Mesh mesh;
    openvdb::tools::volumeToMesh(grid, mesh.points, mesh.triangles, mesh.quads, iso);
    SurfaceOptions o = options;
    if (o.sourceFile.empty()) o.sourceFile = source.sourceFile();
    return levelSetOf(mesh, options.voxelSize > 0.0 ? options.voxelSize : finestVoxel(source), o);
}

} // namespace

Modality meshToSurface(const Mesh& mesh, const SurfaceOptions& options)
{
    options.validate();
    double voxel = options.voxelSize;
    if (voxel == 0.0) {
        openvdb::BBoxd box;
        for (const openvdb::Vec3s& p : mesh.points) box.expand(openvdb::Vec3d(p));
        const openvdb::Vec3d extent = mesh.points.empty() ? openvdb::Vec3d(1.0) : box.extents();
        voxel = std::max(1e-3, std::max(extent.x(), std::max(extent.y(), extent.z())) / 256.0);
    }
    return levelSetOf(mesh, voxel, options);
}

Modality labelToSurface(const Modality& labels, const std::vector<int>& ids, const SurfaceOptions& options)
{
    options.validate();
    const auto grid = labels.gridAs<openvdb::Int32Grid>();
    if (!grid) {
        throw ValueError("surface '" + options.name + "' from labels: '" + labels.name() + "' is a " + kindName(labels.kind()) +
                         " modality: expected a label volume");
    }
    if (ids.empty()) throw ValueError("surface '" + options.name + "' from labels: expected one or more ids, got none");
    const std::set<int> wanted(ids.begin(), ids.end());
    // The indicator of the ids on the labels' own grid: 1 in their voxels (active), 0 elsewhere.
    auto indicator = openvdb::FloatGrid::create(0.0f);
    indicator->setTransform(grid->transform().copy());
    auto acc = indicator->getAccessor();
    for (auto it = grid->cbeginValueOn(); it; ++it) {
        if (!wanted.count(*it)) continue;
        if (it.isVoxelValue()) acc.setValue(it.getCoord(), 1.0f);
        else indicator->tree().fill(it.getBoundingBox(), 1.0f, true);
    }
    if (indicator->activeVoxelCount() == 0) {
        std::string list;
        for (int id : ids) list += (list.empty() ? "" : ",") + std::to_string(id);
        throw ValueError("surface '" + options.name + "' from labels: '" + labels.name() + "' has no voxel with id " + list);
    }
    return isosurfaceOf(*indicator, 0.5, labels, options);
}

Modality isoToSurface(const Modality& scalars, double iso, const SurfaceOptions& options)
{
    options.validate();
    const auto grid = scalars.gridAs<openvdb::FloatGrid>();
    if (!grid || scalars.isSurface()) {
        throw ValueError("surface '" + options.name + "' at an isovalue: '" + scalars.name() + "' is a " +
                         kindName(scalars.kind()) + " modality: expected a scalar scan");
    }
    const auto [lo, hi] = scalars.valueRange();
    if (!std::isfinite(iso) || !(iso > lo && iso < hi)) {
        std::ostringstream got;
        got << "surface '" << options.name << "' at an isovalue: expected a value inside the range of '" << scalars.name()
            << "' (" << lo << " to " << hi << "), got " << iso;
        throw ValueError(got.str());
    }
    return isosurfaceOf(*grid, iso, scalars, options);
}

SurfaceMeasures measureSurface(const Modality& surface)
{
    const auto grid = surface.gridAs<openvdb::FloatGrid>();
    if (!grid || !surface.isSurface()) {
        throw ValueError("modality '" + surface.name() + "' is not a surface: expected a level set to measure");
    }
    SurfaceMeasures out;
    out.area = openvdb::tools::levelSetArea(*grid, true);
    out.volume = openvdb::tools::levelSetVolume(*grid, true);
    return out;
}

} // namespace sparse
