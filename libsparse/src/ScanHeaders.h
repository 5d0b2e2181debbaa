// Internal: sparse's own checks of a scan file's header against the bytes it holds, run
// before ITK reads it. ITK's readers zero-fill short data, turn NaN voxels into 0 (NIfTI),
// read "dim = 0" as 1, print on stderr and abort on a non-finite sform; these checks refuse
// all of that with one message, and check the claimed size against the memory budget
// before anything is allocated. No ITK in this TU, so the fuzz targets reach it directly.
#pragma once

#include <cstdint>
#include <string>

namespace sparse::io::detail {

/// The format a path's name or first bytes say it has.
enum class ScanFormat { Nifti, MetaImage, Nrrd, Unknown };
ScanFormat scanFormat(const std::string& path);

/// @brief Check a NIfTI-1/-2 file (.nii, .nii.gz, .hdr/.img pair): header fields, finite
/// transforms, dims >= 1, the voxel data present in full (decompressing .gz), and finite
/// float voxels. @throw FormatError naming the field or byte; ResourceError over budget.
void checkNifti(const std::string& path);
/// @brief Check a MetaImage header (.mha, .mhd) and its data file(s) (LOCAL, a file name or
/// LIST): dims, element type, that the data hold every voxel. @throw FormatError, ResourceError.
void checkMetaImage(const std::string& path);
/// @brief Check a NRRD header (.nrrd, .nhdr) and its data (attached or "data file", raw or
/// gzip). @throw FormatError, ResourceError.
void checkNrrd(const std::string& path);

/// Run the check for @a path's format (nothing for Unknown).
void checkScanFile(const std::string& path);

} // namespace sparse::io::detail
