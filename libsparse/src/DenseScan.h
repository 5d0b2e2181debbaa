// Internal: a scan read into a dense buffer, before it becomes a sparse grid.
#pragma once

#include <sparse/io/ScanReader.h>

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

    size_t voxelCount() const { return size_t(dims.x()) * size_t(dims.y()) * size_t(dims.z()); }
};

/// Turn a dense scan into a modality following @a options; consumes scan.values.
Modality buildModality(DenseScan& scan, const ConversionOptions& options);

} // namespace sparse::io::detail
