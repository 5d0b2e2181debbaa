/// @file Modality.h
/// @brief One scan of a study: a named OpenVDB grid whose transform maps index space to the
/// study's world space (millimetres, LPS), with its metadata stored on the grid itself.
#pragma once

#include <openvdb/openvdb.h>

#include <limits>
#include <optional>
#include <string>
#include <utility>

namespace sparse {

/// An index box that holds every voxel a grid can address: the field of view of a grid that
/// has none of its own (Modality::fieldOfView()).
inline const openvdb::CoordBBox kWholeIndexSpace{openvdb::Coord(std::numeric_limits<int>::min() / 2),
                                                 openvdb::Coord(std::numeric_limits<int>::max() / 2)};

/// @brief What was scanned. Stored as a string in the grid metadata ("MR", "CT", ...).
/// Surface: a level set (a narrow-band signed distance in mm, negative inside; a FloatGrid),
/// rendered as the surface where the distance is zero, not as a density.
enum class ModalityKind { MR, CT, PET, SPECT, MRA, fMRI, Label, Colour, Surface, Other };

/// @brief The canonical name of a kind ("MR", "CT", "PET", "SPECT", "MRA", "fMRI", "label",
/// "colour", "surface", "other").
std::string kindName(ModalityKind kind);

/// @brief Parse a kind name, case-insensitively.
/// @throw ValueError naming the text and listing the accepted names.
ModalityKind parseModalityKind(const std::string& text);

/// How voxels are stored and sampled.
enum class VoxelClass {
    Scalar, ///< openvdb::FloatGrid, sampled trilinearly
    Label,  ///< openvdb::Int32Grid, sampled with nearest neighbour, never interpolated
    Colour  ///< openvdb::Vec3SGrid (RGB scans)
};

/// @brief Where in a 4-D or 5-D scan (an fMRI run, a dynamic PET, a diffusion series) a
/// modality's volume came from, with what the source says about that volume.
struct FrameInfo
{
    int index = 0;                       ///< 0-based, in the file's order of volumes
    int count = 1;                       ///< volumes in the source
    std::optional<double> time;          ///< start of the volume, seconds from the series' start
    std::optional<double> duration;      ///< seconds (dynamic PET: the frame's length)
    std::optional<double> echoTime;      ///< seconds
    std::optional<double> bValue;        ///< diffusion weighting, s/mm^2
    std::optional<openvdb::Vec3d> direction;  ///< diffusion gradient direction, as the source gives it
    std::string origin;                  ///< where the values come from ("NIfTI header", "BIDS sidecar x.json", ...)

    /// One line: "frame 3 of 20: t = 6 s, 2 s long", "frame 1 of 7: b = 1000 s/mm^2, gradient (1, 0, 0)".
    std::string describe() const;
};

/// @brief A named grid with medical metadata.
///
/// The modality does not copy its grid: it is a handle that reads and writes metadata on
/// the grid (keys prefixed "sparse_"), so a study saved with OpenVDB's own tools keeps it.
/// Matrices are in the column-vector convention medical tools write (p' = M p, translation
/// in the last column); OpenVDB's own Mat4 convention is the transpose of that.
///
/// Thread safety: const members may be called concurrently; setters may not.
class Modality
{
public:
    /// An empty modality (no grid); most accessors throw on it.
    Modality() = default;

    /// @brief Wrap @a grid. Its name is the modality's name.
    /// @throw ValueError if the grid is null, unnamed, not a FloatGrid, Int32Grid or
    /// Vec3SGrid, or its transform is not linear.
    explicit Modality(openvdb::GridBase::Ptr grid);

    bool empty() const { return !mGrid; }

    /// @brief Check what a grid read from a file may get wrong: its sparse metadata (kind,
    /// value range, index dims), its transform (finite, invertible, in range) and its
    /// values (finite, background included).
    /// @throw ValueError naming the modality, what is wrong and where.
    void validateContents() const;

    std::string name() const;
    void setName(const std::string& name);

    VoxelClass voxelClass() const;
    /// The kind stored on the grid; without one, by voxel class, and a level-set grid
    /// (GRID_LEVEL_SET, as OpenVDB's own tools write them) is a surface.
    ModalityKind kind() const;
    void setKind(ModalityKind kind);
    /// Whether the modality is a surface (kind() is ModalityKind::Surface).
    bool isSurface() const { return kind() == ModalityKind::Surface; }

    std::string units() const;
    void setUnits(const std::string& units);

    /// The volume of a 4-D or 5-D source this modality is (none for a 3-D source).
    std::optional<FrameInfo> frame() const;
    void setFrame(const FrameInfo& frame);

    /// The file or directory the scan was converted from (empty if synthetic).
    std::string sourceFile() const;
    void setSourceFile(const std::string& path);

    /// @brief The value range of the original scan, after any rescale slope/intercept and
    /// before windowing. For colour scans, the range over all channels.
    std::pair<double, double> valueRange() const;
    void setValueRange(double lo, double hi);

    /// @brief A robust value range: the 0.5th and 99.5th percentiles of the active voxels
    /// (scalars), which relative presets are placed on so that outliers do not spoil them.
    /// Falls back to valueRange() when none was stored (see computeRobustRange()).
    std::pair<double, double> robustRange() const;
    void setRobustRange(double lo, double hi);
    /// Scalars: compute robustRange() from the active voxels and store it.
    void computeRobustRange();

    /// @brief The voxels of the source scan that were NaN: no data, made inactive at conversion
    /// like voxels outside the field of view (io::NanPolicy::NoData). 0 when none, or unknown
    /// (a grid from another tool). Stored as the grid metadata "sparse_nan_voxels" (int64).
    openvdb::Index64 nanVoxelCount() const;
    /// Store @a count (0 removes the metadata).
    void setNanVoxelCount(openvdb::Index64 count);

    /// @brief How the background was chosen at conversion, in words ("CT air: -1024 HU,
    /// inactive at or below -824 HU"); empty when unknown.
    std::string backgroundNote() const;
    void setBackgroundNote(const std::string& note);

    /// @brief Index dimensions of the scanned field of view (the dense source grid).
    /// Falls back to the active-voxel bounding box when unknown.
    openvdb::Coord indexDims() const;
    /// The scanned field of view in index space, from (0,0,0) to indexDims()-1, or the
    /// active-voxel bounding box when the dims are unknown.
    openvdb::CoordBBox indexBBox() const;
    void setIndexDims(const openvdb::Coord& dims);
    /// @brief Where the grid has data: indexBBox() when the scanned dims are known, else
    /// everywhere (a grid built in memory has no field of view beyond its values).
    openvdb::CoordBBox fieldOfView() const;

    /// @brief Index-to-world matrix of the grid's transform (column-vector convention).
    openvdb::Mat4d indexToWorld() const;
    /// Voxel edge lengths in world units (mm).
    openvdb::Vec3d voxelSize() const;

    /// @brief World-space axis-aligned box of the voxel centres of indexBBox(), from all 8
    /// corners (so rotated grids are bounded correctly).
    openvdb::BBoxd worldBBox() const;

    openvdb::Index64 activeVoxelCount() const;
    /// In-memory size of the grid in bytes.
    openvdb::Index64 memoryBytes() const;

    /// @brief The accumulated world-to-world registration applied so far (identity if none).
    openvdb::Mat4d registration() const;

    /// @brief Compose a world-to-world transform onto the grid's index-to-world transform:
    /// the new index-to-world map is @a worldToWorld * indexToWorld().
    /// @throw ValueError if the matrix is not affine, not finite or singular.
    void applyRegistration(const openvdb::Mat4d& worldToWorld);

    openvdb::GridBase::Ptr grid() { return mGrid; }
    openvdb::GridBase::ConstPtr grid() const { return mGrid; }

    /// The grid cast to its concrete type, or null if it is of another type.
    template<typename GridT>
    typename GridT::Ptr gridAs() const { return openvdb::gridPtrCast<GridT>(mGrid); }

private:
    void requireGrid() const;
    openvdb::GridBase::Ptr mGrid;
};

/// @brief Convert between the column-vector convention (medical tools) and OpenVDB's
/// row-vector Mat4 convention; the operation is its own inverse (a transpose).
inline openvdb::Mat4d toVdbConvention(const openvdb::Mat4d& m) { return m.transpose(); }

} // namespace sparse
