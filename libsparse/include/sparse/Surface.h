/// @file Surface.h
/// @brief Surface modalities (ModalityKind::Surface): OpenVDB level sets, narrow-band signed
/// distances in mm (negative inside) on a grid of cubic voxels axis-aligned in world space,
/// made from meshes, labels or a scalar's isosurface; and their area and enclosed volume.
#pragma once

#include <sparse/Modality.h>

#include <openvdb/openvdb.h>

#include <string>
#include <vector>

namespace sparse {

/// @brief A polygon mesh in world space (LPS mm): triangles and quads indexing its points.
struct Mesh
{
    std::vector<openvdb::Vec3s> points;
    std::vector<openvdb::Vec3I> triangles;
    std::vector<openvdb::Vec4I> quads;

    /// Map every point by @a worldToWorld (column convention, p' = M p).
    void transform(const openvdb::Mat4d& worldToWorld);
};

/// @brief How a level set is made.
struct SurfaceOptions
{
    std::string name;         ///< the modality's name (required)
    double voxelSize = 0.0;   ///< mm; 0: the source's finest voxel (a mesh: its largest extent / 256)
    double halfWidth = 3.0;   ///< half the narrow band, in voxels (at least 1)
    std::string sourceFile;   ///< where it came from, for the metadata

    /// @throw ValueError for an empty name, a voxel size that is not 0 or 1e-4 to 1e4 mm,
    /// or a half-width below 1 or above 64.
    void validate() const;
};

namespace io {
/// @brief Read every mesh of a model file with Assimp (STL, OBJ, PLY and the other formats
/// it reads), node transforms applied, polygons triangulated. Coordinates are taken as
/// they are (the caller maps them to LPS).
/// A PLY or binary STL header that claims more elements than the file holds is refused, and
/// the import is budgeted (Resources.h) from the header's counts, before Assimp reads it.
/// @throw IoError if the file cannot be read; FormatError if it holds no polygons, a
/// coordinate is not finite or a header claims more than the file holds; ResourceError
/// beyond the memory budget.
Mesh readMesh(const std::string& path);
} // namespace io

/// @brief A surface modality from a closed mesh (tools::meshToLevelSet; the sign comes from
/// the mesh's inside, not its winding). @throw ValueError for options that do not validate,
/// a mesh with no polygons, an open one (an edge borders a single face), one that encloses
/// no volume, or a point beyond 1e7 mm; ResourceError for a narrow band beyond the memory
/// budget (the label and isosurface surfaces below are budgeted alike).
Modality meshToSurface(const Mesh& mesh, const SurfaceOptions& options);

/// @brief A surface modality around the voxels of label modality @a labels whose id is one
/// of @a ids: the isosurface at 1/2 of their indicator (the faces between them and the
/// other voxels, corners rounded), made a level set on cubic world-aligned voxels, so that
/// anisotropic and oblique label grids give true distances. @throw ValueError for a
/// modality that is not a label volume, or ids none of whose voxels it holds.
Modality labelToSurface(const Modality& labels, const std::vector<int>& ids, const SurfaceOptions& options);

/// @brief A surface modality at the isosurface @a iso of scalar modality @a scalars (inside:
/// the values above it, e.g. a CT's bone above 300 HU). @throw ValueError for a modality
/// that is not scalar, or an isovalue no voxel reaches.
Modality isoToSurface(const Modality& scalars, double iso, const SurfaceOptions& options);

/// @brief A surface's area (mm^2) and enclosed volume (mm^3), by tools::levelSetArea and
/// tools::levelSetVolume. @throw ValueError for a modality that is not a surface.
struct SurfaceMeasures
{
    double area = 0.0, volume = 0.0;
};
SurfaceMeasures measureSurface(const Modality& surface);

} // namespace sparse
