// Internal: sparse's own checks of a scan file's header against the bytes it holds, run
// before ITK reads it. ITK's readers zero-fill short data, turn NaN voxels into 0 (NIfTI),
// read "dim = 0" as 1, print on stderr and abort on a non-finite sform; these checks refuse
// all of that with one message, and check the claimed size against the memory budget
// before anything is allocated. No ITK in this TU, so the fuzz targets reach it directly.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace sparse::io::detail {

/// The format a path's name or first bytes say it has.
enum class ScanFormat { Nifti, MetaImage, Nrrd, Unknown };
ScanFormat scanFormat(const std::string& path);

/// @brief A NIfTI-1 or NIfTI-2 header, its fields in host order (NIfTI-1's floats widened).
struct NiftiHeader
{
    int version = 1;                  ///< 1 or 2
    bool swap = false;                ///< the file's byte order is not the host's
    std::vector<std::uint64_t> dims;  ///< dim[1..dim[0]]
    int datatype = 0;
    std::uint64_t bytesPerValue = 0, components = 1;
    int floatBytes = 0;               ///< 4 or 8 for float voxels
    double pixdim[8] = {};
    std::uint64_t voxOffset = 0;
    /// The scaling the voxels take (v x slope + inter): scl_slope 0 or not finite reads as
    /// no scaling (1, 0), as the NIfTI standard and nibabel say.
    double sclSlope = 1.0, sclInter = 0.0;
    double toffset = 0.0;
    int xyztUnits = 0, qformCode = 0, sformCode = 0;
    double quatern[6] = {};           ///< quatern_b, _c, _d, qoffset_x, _y, _z
    double srow[12] = {};             ///< srow_x, srow_y, srow_z
    std::string dataFile;             ///< the file holding the voxels (the .nii, or the .img of a .hdr)

    /// Volumes: the product of the dims beyond the third.
    std::uint64_t frameCount() const;
    std::string shape() const;  ///< "64x64x35x2"
};
/// @brief Read and check a NIfTI header's fields (not its data): dims, datatype, finite voxel
/// sizes and steps, scl_slope/scl_inter (see NiftiHeader::sclSlope), a time axis's step and
/// toffset (not negative, finite), and the transform the voxels are placed by (a singular
/// sform only with a qform to fall back to; that qform's quaternion a rotation).
/// @throw FormatError naming the field.
NiftiHeader readNiftiHeader(const std::string& path);
/// Whether the sform is the transform to use: sform_code > 0 and its 3x3 part invertible.
bool niftiSformUsable(const NiftiHeader& header);
/// Seconds per unit of the time unit of xyzt_units (s, ms, us); 0 when it gives none.
double niftiTimeScale(int xyztUnits);

/// A NRRD header: its fields (lower-case keys, "datafile" also as "data file", etc.), its
/// key/value pairs ("key:=value", keys as written), and its lines as written.
struct NrrdHeader
{
    std::map<std::string, std::string> fields, keyValues;
    std::vector<std::string> lines;
    bool ended = false;               ///< the blank line after the header was found
    std::uint64_t dataStart = 0;      ///< byte after it (attached data)
    std::string field(const std::string& key) const;  ///< empty when absent
};
NrrdHeader readNrrdHeader(const std::string& path);

/// @brief Whether @a path is a NRRD with an axis of a kind that is neither a domain (space, time)
/// nor a colour ("list", "vector", "3-vector", "point", ...): its values are a list of volumes.
bool nrrdHasListAxis(const std::string& path);
/// Whether a NRRD's encoding is one ITK's reader cannot decode (bzip2): decodeNrrd() first.
bool nrrdNeedsDecoding(const std::string& path);
/// @brief Write @a path as a NRRD with raw, attached data to @a out (checked as checkNrrd() does).
void decodeNrrd(const std::string& path, const std::string& out);

/// @brief Check a NIfTI-1/-2 file (.nii, .nii.gz, .hdr/.img pair): header fields, finite
/// transforms, dims >= 1, the voxel data present in full (decompressing .gz), no infinite
/// float voxels (NaN ones are passed on: the conversion's NanPolicy decides), and no bytes after them. @throw FormatError naming the field or byte; ResourceError over budget.
void checkNifti(const std::string& path);
/// @brief Check a MetaImage header (.mha, .mhd) and its data file(s) (LOCAL, a file name or
/// LIST): dims, element type, that the data hold every voxel. @throw FormatError, ResourceError.
void checkMetaImage(const std::string& path);
/// @brief Check a NRRD header (.nrrd, .nhdr) and its data (attached or "data file", raw or
/// ascii, hex, gzip or bzip2). @throw FormatError, ResourceError.
void checkNrrd(const std::string& path);

/// Run the check for @a path's format (nothing for Unknown).
void checkScanFile(const std::string& path);

} // namespace sparse::io::detail
