// Medical image readers through ITK. The only TU that includes ITK headers.
#include "DenseScan.h"
#include "ScanHeaders.h"

#include <sparse/Exceptions.h>
#include <sparse/Numbers.h>

#include <itkGDCMImageIO.h>
#include <itkGDCMSeriesFileNames.h>
#include <itkImage.h>
#include <itkImageFileReader.h>
#include <itkImageSeriesReader.h>
#include <itkMetaDataObject.h>
#include <itkMetaImageIO.h>
#include <itkNiftiImageIO.h>
#include <itkNrrdImageIO.h>
#include <itkVectorImage.h>

#include <zlib.h>

#include <unistd.h>

#include <cstdio>
#include <iostream>

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <cstring>
#include <filesystem>

namespace fs = std::filesystem;

namespace sparse::io {

namespace {

/// Copy an ITK image's voxels and geometry into a dense scan (LPS, column convention).
template<typename ImageT>
void copyImage(const ImageT& image, int components, detail::DenseScan& scan)
{
    const auto region = image.GetLargestPossibleRegion();
    const auto size = region.GetSize();
    scan.dims = openvdb::Coord(int(size[0]), int(size[1]), int(size[2]));
    scan.components = components;
    const size_t count = scan.voxelCount() * size_t(components);
    scan.values.resize(count);
    std::memcpy(scan.values.data(), image.GetBufferPointer(), count * sizeof(float));

    // World position of voxel index ijk: origin + Direction * diag(spacing) * (ijk + start).
    const auto& origin = image.GetOrigin();
    const auto& spacing = image.GetSpacing();
    const auto& dir = image.GetDirection();
    const auto start = region.GetIndex();
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    for (int r = 0; r < 3; ++r) {
        double t = origin[r];
        for (int c = 0; c < 3; ++c) {
            m(r, c) = dir[r][c] * spacing[c];
            t += m(r, c) * double(start[c]);
        }
        m(r, 3) = t;
    }
    scan.indexToWorld = m;
}

/// @brief Holds what ITK and the libraries under it (niftilib, MetaIO, teem) print on
/// stderr while it lives, so that a failure is one message and a success prints nothing.
/// Redirects the process's fd 2: readers run one at a time.
class StderrCapture
{
public:
    StderrCapture()
    {
        std::fflush(stderr);
        std::cerr.flush();
        mFile = std::tmpfile();
        mSaved = mFile ? ::dup(2) : -1;
        if (mSaved >= 0) ::dup2(::fileno(mFile), 2);
    }
    ~StderrCapture()
    {
        restore();
        if (mFile) std::fclose(mFile);
    }
    StderrCapture(const StderrCapture&) = delete;
    StderrCapture& operator=(const StderrCapture&) = delete;

    /// What was printed, on one line.
    std::string text()
    {
        restore();
        std::string out;
        if (!mFile) return out;
        std::rewind(mFile);
        for (int c; (c = std::fgetc(mFile)) != EOF && out.size() < 400;) out += (c == '\n' || c == '\r') ? ' ' : char(c);
        while (!out.empty() && out.back() == ' ') out.pop_back();
        return out;
    }

private:
    void restore()
    {
        if (mSaved < 0) return;
        std::fflush(stderr);
        std::cerr.flush();
        ::dup2(mSaved, 2);
        ::close(mSaved);
        mSaved = -1;
    }
    std::FILE* mFile = nullptr;
    int mSaved = -1;
};

[[noreturn]] void rethrow(const std::string& path, const itk::ExceptionObject& e, StderrCapture& printed)
{
    std::string what = e.GetDescription();
    std::replace(what.begin(), what.end(), '\n', ' ');
    const std::string extra = printed.text();
    throw FormatError(path + ": cannot read image: " + what + (extra.empty() ? "" : " (reader said: " + extra + ")"));
}

/// The DICOM pixel padding value (0028,0120) of @a dict, rescaled to the image's units by
/// the slope and intercept (0028,1053), (0028,1052), when the file has one.
std::optional<double> dicomPaddingValue(const itk::MetaDataDictionary& dict)
{
    auto number = [&](const char* tag) -> std::optional<double> {
        std::string text;
        if (!itk::ExposeMetaData<std::string>(dict, tag, text)) return std::nullopt;
        // DICOM pads its strings with spaces.
        const size_t first = text.find_first_not_of(" \t\0"), last = text.find_last_not_of(" \t\0");
        return first == std::string::npos ? std::nullopt : parseNumber(text.substr(first, last - first + 1));
    };
    const std::optional<double> raw = number("0028|0120");
    if (!raw) return std::nullopt;
    return *raw * number("0028|1053").value_or(1.0) + number("0028|1052").value_or(0.0);
}

detail::DenseScan readDicomSeries(const std::string& dir, const std::string& seriesUid)
{
    // ITK prints warnings (e.g. "No Series were found") on stderr; a library must not.
    itk::Object::GlobalWarningDisplayOff();
    auto names = itk::GDCMSeriesFileNames::New();
    names->SetUseSeriesDetails(true);
    names->SetDirectory(dir);
    const std::vector<std::string> uids = names->GetSeriesUIDs();
    if (uids.empty()) throw FormatError(dir + ": no DICOM series found in this directory");
    std::string uid = seriesUid;
    if (uid.empty()) {
        if (uids.size() > 1) {
            std::string list;
            for (const auto& u : uids) list += (list.empty() ? "" : ", ") + u;
            throw FormatError(dir + ": the directory holds " + std::to_string(uids.size())
                + " DICOM series (" + list + "): choose one with --dicom-series UID");
        }
        uid = uids.front();
    } else if (std::find(uids.begin(), uids.end(), uid) == uids.end()) {
        throw FormatError(dir + ": no DICOM series '" + uid + "' in this directory");
    }
    const std::vector<std::string> files = names->GetFileNames(uid);

    using ImageT = itk::Image<float, 3>;
    auto reader = itk::ImageSeriesReader<ImageT>::New();
    reader->SetImageIO(itk::GDCMImageIO::New());
    reader->SetFileNames(files);
    StderrCapture printed;
    try {
        reader->Update();
    } catch (const itk::ExceptionObject& e) {
        rethrow(dir, e, printed);
    }
    detail::DenseScan scan;
    scan.source = dir;
    copyImage(*reader->GetOutput(), 1, scan);
    if (const auto* dicts = reader->GetMetaDataDictionaryArray(); dicts && !dicts->empty() && dicts->front()) {
        scan.paddingValue = dicomPaddingValue(*dicts->front());
    }
    return scan;
}

/// @brief The NIfTI-1 sform (RAS, column convention), when the header's sform_code is set.
///
/// ITK 5.2 prefers the qform when both are set; NIfTI readers in neuroimaging (SPM, FSL,
/// nibabel) prefer the sform, and files exist whose two transforms disagree (mricron's
/// JHU-WhiteMatter-labels-2mm has a z-flipped qform). We follow the sform, as those tools do.
std::optional<openvdb::Mat4d> niftiSform(const std::string& path)
{
    gzFile f = gzopen(path.c_str(), "rb");
    if (!f) return std::nullopt;
    std::array<unsigned char, 348> h{};
    const int got = gzread(f, h.data(), unsigned(h.size()));
    gzclose(f);
    if (got != int(h.size())) return std::nullopt;
    auto i32 = [&](size_t off, bool swap) {
        std::uint32_t v;
        std::memcpy(&v, h.data() + off, 4);
        if (swap) v = __builtin_bswap32(v);
        std::int32_t r;
        std::memcpy(&r, &v, 4);
        return r;
    };
    bool swap = false;
    if (i32(0, false) != 348) {
        if (i32(0, true) != 348) return std::nullopt;  // not NIfTI-1 (NIfTI-2 is left to ITK)
        swap = true;
    }
    if (!(h[344] == 'n' && (h[345] == '+' || h[345] == 'i') && h[346] == '1')) return std::nullopt;
    std::uint16_t code;
    std::memcpy(&code, h.data() + 254, 2);
    if (swap) code = __builtin_bswap16(code);
    if (code == 0) return std::nullopt;
    auto f32 = [&](size_t off) {
        std::uint32_t v;
        std::memcpy(&v, h.data() + off, 4);
        if (swap) v = __builtin_bswap32(v);
        float r;
        std::memcpy(&r, &v, 4);
        return double(r);
    };
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 4; ++c) m(r, c) = f32(280 + size_t(16 * r + 4 * c));
    }
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 4; ++c) {
            if (!std::isfinite(m(r, c))) return std::nullopt;
        }
    }
    if (std::abs(m.getMat3().det()) < 1e-12) return std::nullopt;  // unusable: fall back to qform
    return m;
}

itk::ImageIOBase::Pointer pickImageIO(const std::string& path)
{
    const itk::ImageIOBase::Pointer candidates[] = {
        itk::NiftiImageIO::New().GetPointer(),
        itk::NrrdImageIO::New().GetPointer(),
        itk::MetaImageIO::New().GetPointer(),
    };
    for (const auto& io : candidates) {
        if (io->CanReadFile(path.c_str())) return io;
    }
    return nullptr;
}

detail::DenseScan readImageFile(const std::string& path)
{
    // sparse's own checks first: ITK zero-fills short data and aborts on some headers.
    detail::checkScanFile(path);
    StderrCapture printed;
    itk::ImageIOBase::Pointer io = pickImageIO(path);
    if (!io) {
        throw FormatError(path + ": not a readable image: expected NIfTI (.nii, .nii.gz), NRRD "
            "(.nrrd, .nhdr), MetaImage (.mha, .mhd), a DICOM directory, or a raw file with --raw-dims");
    }
    try {
        io->SetFileName(path);
        io->ReadImageInformation();
    } catch (const itk::ExceptionObject& e) {
        rethrow(path, e, printed);
    }
    const unsigned nd = io->GetNumberOfDimensions();
    std::string shape;
    for (unsigned i = 0; i < nd; ++i) shape += (i ? "x" : "") + std::to_string(io->GetDimensions(i));
    if (nd < 3) throw FormatError(path + ": expected a 3-D volume, got a " + std::to_string(nd) + "-D image (" + shape + ")");
    for (unsigned i = 3; i < nd; ++i) {
        if (io->GetDimensions(i) > 1) {
            throw FormatError(path + ": expected a 3-D volume, got a " + std::to_string(nd)
                + "-D image (" + shape + ")");
        }
    }
    const unsigned components = io->GetNumberOfComponents();
    if (components != 1 && components != 3) {
        throw FormatError(path + ": unsupported voxels with " + std::to_string(components)
            + " components: expected 1 (scalar) or 3 (RGB colour)");
    }

    using ImageT = itk::VectorImage<float, 3>;
    auto reader = itk::ImageFileReader<ImageT>::New();
    reader->SetImageIO(io);
    reader->SetFileName(path);
    try {
        reader->Update();
    } catch (const itk::ExceptionObject& e) {
        rethrow(path, e, printed);
    }
    detail::DenseScan scan;
    scan.source = path;
    const ImageT& image = *reader->GetOutput();
    copyImage(image, int(image.GetNumberOfComponentsPerPixel()), scan);
    if (dynamic_cast<itk::NiftiImageIO*>(io.GetPointer())) {
        if (auto sform = niftiSform(path)) {
            // RAS -> LPS: negate the first two rows.
            for (int c = 0; c < 4; ++c) {
                (*sform)(0, c) = -(*sform)(0, c);
                (*sform)(1, c) = -(*sform)(1, c);
            }
            scan.indexToWorld = *sform;
        }
    }
    return scan;
}

} // namespace

Modality readScan(const std::string& path, const ConversionOptions& options)
{
    options.validate();
    std::error_code ec;
    if (!fs::exists(path, ec)) throw IoError(path + ": no such file or directory");
    detail::DenseScan scan = fs::is_directory(path, ec) ? readDicomSeries(path, options.dicomSeries)
                                                        : readImageFile(path);
    return detail::buildModality(scan, options);
}

} // namespace sparse::io
