// Internal: a scan read into a dense buffer, before it becomes a sparse grid.
#pragma once

#include <sparse/io/ScanReader.h>

#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace sparse::io::detail {

struct DenseScan
{
    openvdb::Coord dims{0, 0, 0};
    int components = 1;        ///< 1 (scalar) or 3 (colour), interleaved
    std::vector<float> values; ///< x fastest, then y, then z; size = voxels * components
    openvdb::Mat4d indexToWorld = openvdb::Mat4d::identity(); ///< column convention, LPS mm
    std::string source;        ///< file or directory read
    std::optional<double> paddingValue;  ///< DICOM pixel padding value, rescaled, when the file has one
    std::optional<FrameInfo> frame;      ///< the volume of a 4-D/5-D source this is

    size_t voxelCount() const { return size_t(dims.x()) * size_t(dims.y()) * size_t(dims.z()); }
};

/// Turn a dense scan into a modality following @a options; consumes scan.values.
Modality buildModality(DenseScan& scan, const ConversionOptions& options);

/// @brief @a volumes as a frame count. @throw FormatError beyond 2^20 volumes (no scan has
/// that many; a header that says so would have its frames listed without end).
int frameCount(std::uint64_t volumes, const std::string& path, const std::string& shape);

/// Decode @a n values of @a type (swapping bytes when asked) into floats.
void decodeValues(const unsigned char* bytes, size_t n, VoxelType type, bool swap, float* out);

struct NiftiHeader;
/// @brief The index-to-world matrix (LPS mm) of a NIfTI header, by the rules sparse reads
/// NIfTI-1 with: the sform when sform_code > 0 (and it is invertible), else the qform when
/// qform_code > 0 (RAS negated to LPS), else the voxel sizes along LPS (as ITK reads such a file).
openvdb::Mat4d niftiIndexToWorld(const NiftiHeader& header);
/// @brief Volumes @a first..@a last (0-based, included) of a NIfTI-1 or NIfTI-2 file, which
/// the caller has checked with checkNifti() (its data are all there, none infinite), scaled by scl_slope/scl_inter, with their frames' metadata, given
/// to @a each one at a time with their frame numbers.
void readNiftiFrames(const std::string& path, int first, int last, const std::function<void(int, DenseScan&)>& each);
/// @brief The metadata of the @a count frames of @a path (see listFrames()).
std::vector<FrameInfo> frameMetadata(const std::string& path, int count);

} // namespace sparse::io::detail
