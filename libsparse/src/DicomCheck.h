// Internal: sparse's own check of a DICOM folder, run before GDCM (through ITK) reads it.
// GDCM aborts the process on some truncated files (an assertion, which no catch stops),
// drops files it cannot read without a word, and stacks whatever a series holds: copies,
// slices of another orientation, gaps. This TU parses each file's data set far enough to
// know that every element fits in the file and the pixel data are all there, reads the
// fields the series is built from, and checks the series is one regular stack of slices.
// No ITK or GDCM here, so a fuzz target reaches it directly.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace sparse::io::detail {

/// @brief What sparse reads of one DICOM file: the fields a series is built from.
struct DicomFile
{
    std::string path;
    std::string transferSyntax;                         ///< (0002,0010); empty without a meta header
    std::string sopClassUid;                            ///< (0008,0016), else the meta header's (0002,0002)
    std::string sopInstanceUid;                         ///< (0008,0018)
    std::string seriesUid;                              ///< SeriesInstanceUID (0020,000E)
    std::optional<long long> instanceNumber;            ///< (0020,0013)
    std::optional<std::array<double, 3>> position;      ///< ImagePositionPatient (0020,0032), mm
    std::optional<std::array<double, 6>> orientation;   ///< ImageOrientationPatient (0020,0037)
    std::optional<std::array<double, 2>> pixelSpacing;  ///< PixelSpacing (0028,0030): rows, columns, mm
    int rows = 0, columns = 0;                          ///< (0028,0010), (0028,0011)
    int bitsAllocated = 0, samplesPerPixel = 1;         ///< (0028,0100), (0028,0002)
    std::uint64_t frames = 1;                           ///< NumberOfFrames (0028,0008)
    bool hasPixels = false;                             ///< a PixelData element (7FE0,0010): an image
    std::uint64_t dataSetEnd = 0;                       ///< where the data set ended, without pixel data
    bool encapsulated = false;                          ///< compressed pixel data (fragments)
    std::uint64_t pixelBytes = 0;                       ///< the pixel data's length (native)
};

/// @brief Parse the DICOM file @a path: the preamble and "DICM" (or a data set without them,
/// as GDCM reads it), the meta header, and every element of the data set up to and including
/// the pixel data, each of which must fit in the file (nested sequences of undefined length
/// are followed; deflated data sets are inflated). @return nothing when the file is not DICOM.
/// @throw FormatError naming the file, the element and the byte for a truncated or corrupt
/// file, pixel data shorter than Rows x Columns x frames need, or a bad PixelSpacing.
std::optional<DicomFile> readDicomFile(const std::string& path);

/// @brief The DICOM files of a folder, grouped by SeriesInstanceUID (in the order of their
/// first file's name), and what else it holds.
struct DicomFolder
{
    struct Series
    {
        std::string uid;
        std::vector<DicomFile> files;
    };
    std::vector<Series> series;
    std::vector<std::string> otherFiles;    ///< names of the files that are not DICOM images
    std::vector<std::string> scanFiles;     ///< of those, NIfTI, NRRD and MetaImage files
    std::vector<std::string> folders;       ///< subfolders (not read)
    std::vector<std::string> nonImages;     ///< DICOM files without pixel data (DICOMDIR, reports)
    /// @brief Why the folder holds no series, in words, or empty when it holds one or more.
    std::string whyNoSeries() const;
    /// "UID (N slices), UID2 (M slices)".
    std::string seriesList() const;
};

/// @brief Read every entry of the folder @a dir with readDicomFile() (subfolders are not
/// read). A file that is not DICOM is set aside (DicomFolder::otherFiles), unless it is named
/// like the folder's DICOM files (.dcm, .dicom, .ima, or the extension, or lack of one, that
/// they share): then it is a damaged slice. So is a DICOM file without pixel data that has
/// what an image has (Rows, Columns), an image's series or SOP class, or no SOP class at all
/// (a slice cut short at an element's end); one without (a DICOMDIR, a report) is set aside
/// (DicomFolder::nonImages). A FIFO or device is never opened.
/// @throw IoError for an unreadable folder; FormatError naming the file for a corrupt DICOM
/// file, or one named like a slice that cannot be read or is not DICOM.
DicomFolder scanDicomFolder(const std::string& dir);

/// @brief Check that @a files (one series of folder @a dir) are one 3-D volume: a single file
/// (of one or more frames), or single-frame slices of one size, orientation and pixel spacing,
/// each at its own place on one line along their normal, evenly spaced, no file a copy of
/// another. @return their paths in stacking order (ascending along the slices' normal; by
/// InstanceNumber when they carry no geometry). @throw FormatError naming the file(s) at fault.
std::vector<std::string> checkDicomSeries(const std::string& dir, const std::vector<DicomFile>& files);

} // namespace sparse::io::detail
