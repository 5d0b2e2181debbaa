/// @file io/ScanReader.h
/// @brief Conversion of medical and raw scans into modalities.
///
/// Readers: NIfTI-1 and NIfTI-2 (.nii, .nii.gz, .hdr/.img; scl_slope/scl_inter applied, a
/// slope of 0 or NaN meaning no scaling, sform/qform honoured, oblique grids kept oblique) by
/// sparse's own reader; NRRD (.nrrd, .nhdr; raw, ascii, hex, gzip and bzip2, concatenated
/// streams read whole), MetaImage (.mha, .mhd) and DICOM series (a directory, every file
/// checked by sparse before GDCM reads any) through ITK; headerless raw binary.
/// A 4-D or 5-D scan (fMRI, dynamic PET, diffusion) is read one volume (frame) at a time.
/// The resulting grid's transform maps index space to world space in millimetres, LPS (the
/// scanner frame as ITK reads it).
/// Voxels within a tolerance of the background become inactive, so empty space is empty, and
/// so do NaN voxels (no data: resampled scans from SPM, FSL and nibabel carry NaN outside their
/// field of view or mask); infinite values are refused.
#pragma once

#include <sparse/Modality.h>

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace sparse::io {

/// @brief What a NaN voxel of a scan means.
enum class NanPolicy {
    /// No data, like a voxel outside the field of view: it becomes inactive (it reads back as
    /// the background), and the value range, the quantiles and the background rule ignore it.
    /// The count is stored on the modality (Modality::nanVoxelCount()).
    NoData,
    /// An error: a scan holding NaN is refused (FormatError).
    Error
};

/// @brief Parse "no-data" (also "nodata", "inactive") or "error". @throw ValueError otherwise.
NanPolicy parseNanPolicy(const std::string& text);

/// @brief How the voxels of a scan become a modality.
struct ConversionOptions
{
    /// Modality name; empty means the file name without its extensions.
    std::string name;
    /// Kind; Label stores an Int32Grid (values must be integers), Colour or any 3-component
    /// scan a Vec3SGrid, anything else a FloatGrid. Unset: Colour for 3-component scans,
    /// Other otherwise.
    std::optional<ModalityKind> kind;
    std::string units;
    /// Voxels with |value - background| <= tolerance (after windowing) become inactive and
    /// read back as the background. For colour scans the test is per channel. Unset: chosen
    /// for the kind (see chooseBackground()); a value given without the other takes 0 for
    /// the tolerance and the kind's background.
    std::optional<double> background;
    std::optional<double> tolerance;
    /// If set, values are clamped to [lo, hi] before the background test.
    std::optional<std::pair<double, double>> window;
    /// Store float grids as 16-bit half floats in the .vdb file.
    bool half = false;
    /// For a DICOM directory holding several series, the one to read: its SeriesInstanceUID
    /// (0020,000E) or ITK's decorated id.
    std::string dicomSeries;
    /// The volume of a 4-D or 5-D scan to read (0-based, in file order; see listFrames()).
    /// Unset: the scan must hold one volume.
    std::optional<int> frame;
    /// What a NaN voxel means (infinite values are refused whatever it says; a scan whose
    /// every voxel is NaN is refused too: it holds no data).
    NanPolicy nan = NanPolicy::NoData;

    /// @throw ValueError for a negative tolerance, an empty window, a NaN, or a background
    /// beyond float range.
    void validate() const;
};

/// @brief The background a conversion uses: its value, the tolerance, the test, and why.
struct BackgroundChoice
{
    double value = 0.0;
    double tolerance = 0.0;
    /// true: a voxel at or below value + tolerance is inactive (air and what lies below it,
    /// such as the padding outside a CT's reconstruction circle, or an MR's noise floor);
    /// false: a voxel within the tolerance of the value either side.
    bool atOrBelow = false;
    std::string note;  ///< in words, for sparse_convert -v and sparse_info
};

/// @brief The background of a scan of @a kind, unless @a options give one:
/// - CT: air, inactive at or below air + min(200 HU, 5 % of the range). Air is the DICOM
///   pixel padding value @a padding where that is at least -1024 HU and in the scan's range
///   (padding far below air marks the outside of the reconstruction circle instead); else
///   -1024 HU, or the scan's minimum where that is higher (a CT not stored in HU).
/// - MR, MRA, PET, SPECT: the noise floor: the median of the voxels of the scan's six faces
///   (two voxels deep), inactive at or below it + 5 x (their upper quartile - it), unless that lies above
///   half way from the scan's minimum to its 99.5th percentile (the faces are not darker
///   than its content: it is cropped to it): then 0, tolerance 0.
/// - Others (fMRI maps, labels, colours, other): 0, within a tolerance of 0.
/// @a values: the scan's voxels (x fastest; @a components per voxel), @a dims its size,
/// @a range their smallest and largest value. NaN values are no data: the rules skip them (the
/// faces of a masked scan, all NaN, say nothing of its noise: then 0, tolerance 0).
BackgroundChoice chooseBackground(ModalityKind kind, const float* values, const openvdb::Coord& dims, int components,
                                  std::pair<double, double> range, std::optional<double> padding,
                                  const ConversionOptions& options);

/// Voxel types of raw files.
enum class VoxelType { UInt8, Int8, UInt16, Int16, UInt32, Int32, UInt64, Int64, Float32, Float64 };

/// @brief Parse "u8", "i8", "u16", "i16", "u32", "i32", "u64", "i64", "f32" or "f64" (also "uint8",
/// "int16", "float", "double", ...). @throw ValueError listing the accepted names.
VoxelType parseVoxelType(const std::string& text);
size_t voxelTypeSize(VoxelType type);

enum class Endian { Little, Big };
/// @brief Parse "little"/"le" or "big"/"be". @throw ValueError otherwise.
Endian parseEndian(const std::string& text);

/// @brief Layout of a headerless raw file: x varies fastest, then y, then z.
struct RawLayout
{
    openvdb::Coord dims{0, 0, 0};
    VoxelType type = VoxelType::UInt8;
    Endian endian = Endian::Little;
    /// Voxel size (mm) and world position (LPS, mm) of voxel (0,0,0); axes are aligned.
    openvdb::Vec3d spacing{1.0, 1.0, 1.0};
    openvdb::Vec3d origin{0.0, 0.0, 0.0};
    /// Bytes to skip at the start of the file.
    std::uint64_t headerOffset = 0;

    /// @throw ValueError for non-positive dims or spacing.
    void validate() const;
};

/// @brief Read a raw binary scan.
/// @throw IoError if the file is missing or unreadable; FormatError if it is shorter
/// ("truncated") or longer than header offset + dims x voxel size, or for values the
/// conversion refuses (see readScan()).
Modality readRaw(const std::string& path, const RawLayout& layout,
                 const ConversionOptions& options);

/// @brief Read a NIfTI, NRRD or MetaImage file, or the DICOM series in a directory.
/// A scan of several volumes needs options.frame; the modality records its frame (Modality::frame()).
/// @throw IoError if the path is missing; FormatError for an unrecognised, corrupt or
/// unsupported file, one of several volumes without options.frame (the message says how to
/// pick one), a directory without (or with several) DICOM series or whose slices are damaged,
/// unreadable, missing, copied, tilted or off the stack (named), infinite voxel values,
/// float64 values beyond float range, NaN ones under NanPolicy::Error, a scan of NaN only;
/// ValueError for a frame out of range.
Modality readScan(const std::string& path, const ConversionOptions& options);

/// @brief Read frames @a first to @a last (both included; 0-based) of a 4-D or 5-D scan, each
/// as its own modality named NAME_t003 (NAME: options.name or the file's name; the number
/// padded to 3 digits or to the digits of the last frame), carrying its frame's time, echo time,
/// b-value or gradient where the source says them. options.frame is ignored.
/// @throw as readScan(); ValueError for a range outside the scan's frames.
std::vector<Modality> readScanFrames(const std::string& path, const ConversionOptions& options, int first, int last);

/// @brief The volumes of a scan, from its header (and sidecars), without reading voxels.
struct ScanFrames
{
    std::string shape;               ///< all dims, "128x96x24x2"
    std::string axis;                ///< what the frames are along: "time", "gradient", "volume"
    std::vector<FrameInfo> frames;   ///< one for a 3-D scan
};
/// @brief Where a frame's values come from, beside the header: a BIDS sidecar (NAME.json:
/// FrameTimesStart, FrameDuration, RepetitionTime, EchoTime), FSL's NAME.bval and NAME.bvec,
/// NRRD's DWMRI_b-value and DWMRI_gradient_NNNN keys, NIfTI's toffset + frame x pixdim[4]
/// (in the time unit of xyzt_units), a NRRD time axis's "axis mins" + frame x "spacings". A
/// DICOM directory's shape is "COLSxROWSxSLICES (DICOM series, N files)".
/// @throw IoError, FormatError (also for a sidecar whose lists do not match the frames, and a
/// directory that is empty, holds no DICOM, holds scan files instead, or several series).
ScanFrames listFrames(const std::string& path);

/// The default modality name for a path: its file name without ".nii.gz", ".nii", etc.
std::string defaultModalityName(const std::string& path);

} // namespace sparse::io
