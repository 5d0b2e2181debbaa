// Surfaces: level sets from meshes, labels and isosurfaces, and their measures. The one
// translation unit with OpenVDB's meshing and level-set tools.
#include "MeshCheck.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Resources.h>
#include <sparse/Surface.h>

#include <openvdb/tools/LevelSetMeasure.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <sstream>

namespace sparse {

namespace {

/// Surface voxels from 0.1 micrometre to 10 m, points within 10 km of the origin (as
/// registrations, Registration.h).
constexpr double kMinVoxel = 1e-4, kMaxVoxel = 1e4, kMaxReach = 1e7;

double absMax(const openvdb::Vec3d& v) { return std::max({std::abs(v.x()), std::abs(v.y()), std::abs(v.z())}); }

} // namespace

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
    if (!(voxelSize == 0.0 || (voxelSize >= kMinVoxel && voxelSize <= kMaxVoxel))) {
        throw ValueError("surface '" + name + "': voxel size: expected " + formatNumber(kMinVoxel) + " to " + formatNumber(kMaxVoxel) +
                         " mm (or 0: by its source), got " + formatNumber(voxelSize));
    }
    if (!(halfWidth >= 1.0 && halfWidth <= 64.0)) {
        throw ValueError("surface '" + name + "': half-width: expected 1 to 64 voxels, got " + formatNumber(halfWidth));
    }
}

namespace {

/// The smallest voxel side of @a m (mm).
double finestVoxel(const Modality& m)
{
    const openvdb::Vec3d v = m.voxelSize();
    return std::min(v.x(), std::min(v.y(), v.z()));
}

/// What a level set's narrow band takes per voxel while tools::meshToLevelSet builds it
/// (distances, the closest polygons' indices, the threads' partial trees): measured 29 to
/// 39 bytes of peak memory per estimated band voxel (a 10 mm cube on 0.015 to 0.1 mm voxels).
constexpr double kBandVoxelBytes = 40.0;

/// @brief Refuse a level set of @a mesh on voxels of @a voxel mm whose index coordinates
/// would not fit OpenVDB's, or whose narrow band (the mesh's area over a voxel's face, times
/// the band's width) would not fit the memory budget; before anything is built.
void checkLevelSetSize(const Mesh& mesh, double voxel, const SurfaceOptions& options)
{
    const std::string where = "surface '" + options.name + "'";
    openvdb::BBoxd box;
    for (const openvdb::Vec3s& p : mesh.points) box.expand(openvdb::Vec3d(p));
    const double reach = std::max(absMax(box.min()), absMax(box.max())) / voxel + options.halfWidth;
    if (!(reach <= double(1 << 30))) {
        throw ValueError(where + ": on voxels of " + formatNumber(voxel) + " mm the mesh reaches " + formatNumber(reach) +
                         " voxels from the origin: expected at most 2^30 (a larger voxel size)");
    }
    auto area = [&](const openvdb::Vec3s& a, const openvdb::Vec3s& b, const openvdb::Vec3s& c) {
        return 0.5 * (openvdb::Vec3d(b) - openvdb::Vec3d(a)).cross(openvdb::Vec3d(c) - openvdb::Vec3d(a)).length();
    };
    double total = 0.0;
    for (const openvdb::Vec3I& t : mesh.triangles) total += area(mesh.points[t[0]], mesh.points[t[1]], mesh.points[t[2]]);
    for (const openvdb::Vec4I& q : mesh.quads) {
        total += area(mesh.points[q[0]], mesh.points[q[1]], mesh.points[q[2]]) + area(mesh.points[q[0]], mesh.points[q[2]], mesh.points[q[3]]);
    }
    // The band's voxels: a sheet 2 half-widths thick over the area, and a leaf around each
    // polygon at least.
    const double polygons = double(mesh.triangles.size() + mesh.quads.size());
    const double voxels = total / (voxel * voxel) * 2.0 * options.halfWidth + polygons;
    const double bytes = voxels * kBandVoxelBytes;
    checkMemory(where + ": a level set of " + formatNumber(total) + " mm^2 on voxels of " + formatNumber(voxel) + " mm",
                bytes >= 1.8e19 ? std::numeric_limits<std::uint64_t>::max() : std::uint64_t(bytes));
}

/// The level set of @a mesh on cubic voxels of @a voxel mm, with the metadata of a surface.
Modality levelSetOf(const Mesh& mesh, double voxel, const SurfaceOptions& options)
{
    if (mesh.triangles.empty() && mesh.quads.empty()) {
        throw ValueError("surface '" + options.name + "': expected a mesh with polygons, got none");
    }
    checkLevelSetSize(mesh, voxel, options);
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
    const std::string where = options.sourceFile.empty() ? "surface '" + options.name + "'" : options.sourceFile;
    if (mesh.triangles.empty() && mesh.quads.empty()) throw ValueError(where + ": expected a mesh with polygons, got none");
    for (size_t i = 0; i < mesh.points.size(); ++i) {
        const openvdb::Vec3s& p = mesh.points[i];
        // Written so that NaN fails too.
        if (!(std::abs(p.x()) <= kMaxReach && std::abs(p.y()) <= kMaxReach && std::abs(p.z()) <= kMaxReach)) {
            std::ostringstream msg;
            msg << where << ": point " << i << " of the mesh lies at (" << p.x() << ", " << p.y() << ", " << p.z()
                << "): expected coordinates within " << formatNumber(kMaxReach) << " mm of the world origin";
            throw ValueError(msg.str());
        }
    }
    io::detail::checkClosedMesh(mesh, where);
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
