// Medical image readers through ITK. The only TU that includes ITK headers.
#include "DenseScan.h"
#include "DicomCheck.h"
#include "ScanHeaders.h"

#include <sparse/Exceptions.h>
#include <sparse/Numbers.h>
#include <sparse/Resources.h>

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

#include <stdlib.h>
#include <unistd.h>

#include <cstdio>
#include <iostream>

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>

namespace fs = std::filesystem;

namespace sparse::io {

namespace {

/// The geometry of an ITK image's first three axes into a dense scan (LPS, column convention).
template<typename ImageT>
void copyGeometry(const ImageT& image, detail::DenseScan& scan)
{
    const auto region = image.GetLargestPossibleRegion();
    const auto size = region.GetSize();
    scan.dims = openvdb::Coord(int(size[0]), int(size[1]), int(size[2]));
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

/// The ITK image IO for @a file (the scan @a path, or a decoded copy of it), its header read.
itk::ImageIOBase::Pointer openImage(const std::string& path, const std::string& file, StderrCapture& printed)
{
    itk::ImageIOBase::Pointer io = pickImageIO(file);
    if (!io) {
        throw FormatError(path + ": not a readable image: expected NIfTI (.nii, .nii.gz), NRRD "
            "(.nrrd, .nhdr), MetaImage (.mha, .mhd), a DICOM directory, or a raw file with --raw-dims");
    }
    try {
        io->SetFileName(file);
        io->ReadImageInformation();
    } catch (const itk::ExceptionObject& e) {
        rethrow(path, e, printed);
    }
    return io;
}

/// A directory of its own for decoded copies of files, removed with it.
class TempDirectory
{
public:
    TempDirectory()
    {
        std::string pattern = (fs::temp_directory_path() / "sparse-XXXXXX").string();
        if (!::mkdtemp(pattern.data())) throw IoError("cannot make a temporary directory in " + fs::temp_directory_path().string());
        mPath = pattern;
    }
    ~TempDirectory()
    {
        std::error_code ec;
        fs::remove_all(mPath, ec);
    }
    TempDirectory(const TempDirectory&) = delete;
    TempDirectory& operator=(const TempDirectory&) = delete;
    fs::path path() const { return mPath; }

private:
    fs::path mPath;
};

/// @brief The ids ITK's GDCMSeriesFileNames gives the series of @a folder (with series details:
/// the SeriesInstanceUID followed by the series number, sequence name, slice thickness, rows
/// and columns), each with its files. GDCM is shown only the files sparse checked (links to
/// them in a folder of their own): it aborts on some damaged files, and would open a FIFO.
std::vector<std::pair<std::string, std::vector<std::string>>> itkSeriesIds(const detail::DicomFolder& folder)
{
    TempDirectory links;
    std::map<std::string, std::string> original;
    for (const auto& s : folder.series) {
        for (const auto& f : s.files) {
            const fs::path name = fs::path(f.path).filename();
            std::error_code ec;
            fs::create_symlink(fs::absolute(f.path, ec), links.path() / name, ec);
            if (ec) throw IoError((links.path() / name).string() + ": cannot link to " + f.path + ": " + ec.message());
            original[name.string()] = f.path;
        }
    }
    auto names = itk::GDCMSeriesFileNames::New();
    names->SetUseSeriesDetails(true);
    names->SetDirectory(links.path().string());
    std::vector<std::pair<std::string, std::vector<std::string>>> out;
    for (const std::string& id : names->GetSeriesUIDs()) {
        std::vector<std::string> files;
        for (const std::string& f : names->GetFileNames(id)) {
            const auto it = original.find(fs::path(f).filename().string());
            if (it != original.end()) files.push_back(it->second);
        }
        out.emplace_back(id, files);
    }
    return out;
}

/// "UID (N files; ITK's id ID)" for each series of @a folder.
std::string describeSeries(const detail::DicomFolder& folder)
{
    std::vector<std::pair<std::string, std::vector<std::string>>> ids;
    try {
        ids = itkSeriesIds(folder);
    } catch (const std::exception&) {
        // Only the ids are missing from the message.
    }
    std::string out;
    for (const auto& s : folder.series) {
        std::string itkIds;
        for (const auto& [id, files] : ids) {
            const bool ofThis = !files.empty() && std::any_of(s.files.begin(), s.files.end(), [&](const auto& f) { return f.path == files.front(); });
            if (ofThis && id != s.uid) itkIds += (itkIds.empty() ? "" : ", ") + id;
        }
        out += (out.empty() ? "" : "; ") + (s.uid.empty() ? std::string("(no SeriesInstanceUID)") : s.uid) + " ("
            + std::to_string(s.files.size()) + (s.files.size() == 1 ? " file" : " files") + (itkIds.empty() ? "" : "; ITK's id " + itkIds) + ")";
    }
    return out;
}

/// @brief The files of the series of @a folder that @a wanted names: its SeriesInstanceUID
/// (0020,000E), or the id ITK gives it (see itkSeriesIds()); none: the folder's only series.
/// @a hint says how to choose one, for the error when the folder holds several.
std::vector<detail::DicomFile> chooseDicomSeries(const std::string& dir, const detail::DicomFolder& folder, const std::string& wanted,
                                                 const std::string& hint)
{
    if (folder.series.empty()) throw FormatError(dir + ": no DICOM series found in this directory: " + folder.whyNoSeries());
    if (wanted.empty()) {
        if (folder.series.size() == 1) return folder.series.front().files;
        throw FormatError(dir + ": the directory holds " + std::to_string(folder.series.size()) + " DICOM series ("
            + describeSeries(folder) + "): " + hint);
    }
    for (const auto& s : folder.series) {
        if (s.uid == wanted) return s.files;
    }
    for (const auto& [id, files] : itkSeriesIds(folder)) {
        if (id != wanted) continue;
        std::vector<detail::DicomFile> out;
        for (const auto& s : folder.series) {
            for (const auto& f : s.files) {
                if (std::find(files.begin(), files.end(), f.path) != files.end()) out.push_back(f);
            }
        }
        if (!out.empty()) return out;
    }
    throw FormatError(dir + ": no DICOM series '" + wanted + "' in this directory: it holds " + describeSeries(folder)
        + " (give the SeriesInstanceUID, or ITK's id)");
}

detail::DenseScan readDicomSeries(const std::string& dir, const std::string& seriesUid)
{
    // ITK and GDCM print warnings and notes on stderr (e.g. "No Series were found"); a library must not.
    // GDCM's notes go to std::cerr, which the capture holds: they are shown only in an error.
    itk::Object::GlobalWarningDisplayOff();
    StderrCapture printed;
    // sparse's own check of every file first: GDCM aborts on some damaged ones, and drops the
    // files it cannot read without a word.
    const detail::DicomFolder folder = detail::scanDicomFolder(dir);
    const std::vector<std::string> files = detail::checkDicomSeries(
        dir, chooseDicomSeries(dir, folder, seriesUid, "choose one with --dicom-series UID (ConversionOptions::dicomSeries)"));

    using ImageT = itk::Image<float, 3>;
    auto reader = itk::ImageSeriesReader<ImageT>::New();
    reader->SetImageIO(itk::GDCMImageIO::New());
    reader->SetFileNames(files);
    try {
        reader->Update();
    } catch (const itk::ExceptionObject& e) {
        rethrow(dir, e, printed);
    }
    detail::DenseScan scan;
    scan.source = dir;
    const ImageT& image = *reader->GetOutput();
    copyGeometry(image, scan);
    scan.values.assign(image.GetBufferPointer(), image.GetBufferPointer() + scan.voxelCount());
    if (const auto* dicts = reader->GetMetaDataDictionaryArray(); dicts && !dicts->empty() && dicts->front()) {
        scan.paddingValue = dicomPaddingValue(*dicts->front());
    }
    return scan;
}

/// Which volumes of a scan to read: frames first..last (0-based, included), or, when not
/// requested, the one volume a 3-D scan has.
struct FrameSelection
{
    bool requested = false;
    int first = 0, last = 0;
};

/// Refuse a selection that does not fit @a count volumes of a scan of @a shape.
void checkSelection(const std::string& path, const std::string& shape, int count, const FrameSelection& sel)
{
    if (!sel.requested && count > 1) {
        throw FormatError(path + ": a " + shape + " image holds " + std::to_string(count) + " volumes: expected one 3-D volume: "
            "pick one with --frame N (0 to " + std::to_string(count - 1) + "; ConversionOptions::frame), or several with "
            "--frames A:B; sparse_info --list-frames " + path + " lists them");
    }
    if (sel.first < 0 || sel.last < sel.first || sel.last >= count) {
        const std::string asked = sel.first == sel.last ? "frame " + std::to_string(sel.first)
            : "frames " + std::to_string(sel.first) + " to " + std::to_string(sel.last);
        throw ValueError(path + ": " + asked + (sel.first == sel.last ? " is" : " are") + " out of range: the scan holds "
            + std::to_string(count) + (count == 1 ? " volume (frame 0)" : " volumes (frames 0 to " + std::to_string(count - 1) + ")"));
    }
}

/// What an ITK image IO says about a file's shape: its dims, components, and how the
/// volumes are laid out.
struct ItkShape
{
    std::string shape;
    unsigned dimensions = 3;
    int components = 1;
    int volumes = 1;            ///< the product of the dims beyond the third
    bool overComponents = false;  ///< the frames are the components (a DWI's gradient list)
    int frames() const { return overComponents ? volumes * components : volumes; }
};

ItkShape itkShape(const std::string& path, itk::ImageIOBase& io, bool framesRequested)
{
    // A NRRD says what its component axis is: a colour, or a list (a DWI's gradients, the
    // volumes of a 4-D series) even of three.
    ItkShape s;
    s.dimensions = io.GetNumberOfDimensions();
    for (unsigned i = 0; i < s.dimensions; ++i) s.shape += (i ? "x" : "") + std::to_string(io.GetDimensions(i));
    s.components = int(io.GetNumberOfComponents());
    if (s.components > 1) s.shape += " x " + std::to_string(s.components) + " components";
    if (s.dimensions < 3) {
        throw FormatError(path + ": expected a 3-D volume, got a " + std::to_string(s.dimensions) + "-D image (" + s.shape + ")");
    }
    if (s.dimensions > 5) {
        throw FormatError(path + ": expected a 3-D, 4-D or 5-D image, got a " + std::to_string(s.dimensions) + "-D image ("
            + s.shape + ")");
    }
    std::uint64_t volumes = 1;
    for (unsigned i = 3; i < s.dimensions; ++i) volumes = saturatingMul(volumes, io.GetDimensions(i));
    s.volumes = detail::frameCount(volumes, path, s.shape);
    detail::frameCount(saturatingMul(volumes, std::uint64_t(s.components)), path, s.shape);
    // Three components are a colour, unless frames are asked of a single volume; any other
    // count is a list of volumes (a DWI's gradients, a NRRD "list" axis).
    s.overComponents = s.components != 1
        && (s.components != 3 || (framesRequested && s.volumes == 1) || detail::nrrdHasListAxis(path));
    return s;
}

/// Each volume a reader makes, in order, with its frame number.
using FrameSink = std::function<void(int frame, detail::DenseScan& scan)>;

/// Read frames sel.first..sel.last of an image of @a Dim dimensions through ITK.
template<unsigned Dim>
void readItkFrames(const std::string& path, const std::string& source, itk::ImageIOBase* io, const ItkShape& shape,
                   const FrameSelection& sel, StderrCapture& printed, const FrameSink& each)
{
    using ImageT = itk::VectorImage<float, Dim>;
    auto reader = itk::ImageFileReader<ImageT>::New();
    reader->SetImageIO(io);
    reader->SetFileName(path);
    try {
        reader->UpdateOutputInformation();
        if constexpr (Dim == 4) {
            // Only the volumes asked for, where the format streams (MetaImage does; NRRD reads all).
            if (!shape.overComponents) {
                auto region = reader->GetOutput()->GetLargestPossibleRegion();
                region.SetIndex(3, sel.first);
                region.SetSize(3, size_t(sel.last - sel.first + 1));
                reader->GetOutput()->SetRequestedRegion(region);
            }
        }
        reader->Update();
    } catch (const itk::ExceptionObject& e) {
        rethrow(source, e, printed);
    }
    const ImageT& image = *reader->GetOutput();
    const auto buffered = image.GetBufferedRegion();
    const int c = int(image.GetNumberOfComponentsPerPixel());
    const int perFrame = shape.overComponents ? 1 : c;
    const std::vector<FrameInfo> info = shape.frames() > 1 ? detail::frameMetadata(source, shape.frames()) : std::vector<FrameInfo>();
    for (int frame = sel.first; frame <= sel.last; ++frame) {
        detail::DenseScan scan;
        scan.source = source;
        copyGeometry(image, scan);
        scan.components = perFrame;
        // Frame f is volume f % volumes (and, over components, component f / volumes).
        const size_t voxels = scan.voxelCount();
        const size_t volume = size_t(frame % shape.volumes), component = shape.overComponents ? size_t(frame / shape.volumes) : 0;
        // The volume's place in the buffer: its index on the axes beyond the third, from the
        // buffered region's start, flattened over the buffered sizes.
        size_t offset = 0, stride = 1, rest = volume;
        for (unsigned a = 3; a < Dim; ++a) {
            const size_t n = image.GetLargestPossibleRegion().GetSize(a);
            offset += (rest % n - size_t(buffered.GetIndex(a))) * stride;
            stride *= buffered.GetSize(a);
            rest /= n;
        }
        const float* src = image.GetBufferPointer() + offset * voxels * size_t(c);
        scan.values.resize(voxels * size_t(perFrame));
        if (shape.overComponents) {
            for (size_t i = 0; i < voxels; ++i) scan.values[i] = src[i * size_t(c) + component];
        } else {
            std::copy(src, src + voxels * size_t(c), scan.values.begin());
        }
        if (!info.empty()) scan.frame = info[size_t(frame)];
        each(frame, scan);
    }
}

void readImageFrames(const std::string& path, const FrameSelection& sel, const FrameSink& each)
{
    // sparse's own checks first: ITK zero-fills short data and aborts on some headers.
    detail::checkScanFile(path);
    if (detail::scanFormat(path) == detail::ScanFormat::Nifti) {
        // Every NIfTI by sparse's reader, so that one set of rules reads them: ITK 5.2 reads
        // no NIfTI-2 and drops a fifth dimension; its niftilib turns NaN voxels (no data)
        // into 0, reads scl_slope 0 as "the intercept alone" (the standard says: no scaling)
        // and prefers the qform to the sform (SPM, FSL and nibabel prefer the sform; files
        // exist whose two transforms disagree: mricron's JHU-WhiteMatter-labels-2mm has a
        // z-flipped qform).
        const detail::NiftiHeader h = detail::readNiftiHeader(path);
        checkSelection(path, h.shape(), detail::frameCount(h.frameCount(), path, h.shape()), sel);
        detail::readNiftiFrames(path, sel.first, sel.last, each);
        return;
    }
    // Encodings ITK's NRRD reader lacks (bzip2): a raw copy in a temporary directory.
    std::optional<TempDirectory> temp;
    std::string file = path;
    if (detail::nrrdNeedsDecoding(path)) {
        temp.emplace();
        file = (temp->path() / "decoded.nrrd").string();
        detail::decodeNrrd(path, file);
    }
    StderrCapture printed;
    itk::ImageIOBase::Pointer io = openImage(path, file, printed);
    const ItkShape shape = itkShape(path, *io, sel.requested);
    checkSelection(path, shape.shape, shape.frames(), sel);
    if (!shape.overComponents && shape.components != 1 && shape.components != 3) {
        throw FormatError(path + ": unsupported voxels with " + std::to_string(shape.components)
            + " components: expected 1 (scalar) or 3 (RGB colour)");
    }
    switch (shape.dimensions) {
    case 3: readItkFrames<3>(file, path, io, shape, sel, printed, each); break;
    case 4: readItkFrames<4>(file, path, io, shape, sel, printed, each); break;
    default: readItkFrames<5>(file, path, io, shape, sel, printed, each); break;
    }
}

/// @brief The modalities of the frames @a sel of @a path (a file or a DICOM directory), each
/// named by @a name (its frame number; none: the options' name). Each volume becomes its
/// modality before the next is decoded, so a long series need not fit in memory densely.
std::vector<Modality> readFrames(const std::string& path, const ConversionOptions& options, const FrameSelection& sel,
                                 const std::function<std::string(int)>& name = nullptr)
{
    options.validate();
    std::error_code ec;
    if (!fs::exists(path, ec)) throw IoError(path + ": no such file or directory");
    std::vector<Modality> out;
    ConversionOptions named = options;
    const FrameSink build = [&](int frame, detail::DenseScan& scan) {
        if (name) named.name = name(frame);
        out.push_back(detail::buildModality(scan, named));
    };
    if (fs::is_directory(path, ec)) {
        checkSelection(path, "DICOM series", 1, sel);
        detail::DenseScan scan = readDicomSeries(path, options.dicomSeries);
        build(0, scan);
    } else {
        readImageFrames(path, sel, build);
    }
    return out;
}

} // namespace

Modality readScan(const std::string& path, const ConversionOptions& options)
{
    FrameSelection sel;
    if (options.frame) sel = {true, *options.frame, *options.frame};
    return readFrames(path, options, sel).front();
}

std::vector<Modality> readScanFrames(const std::string& path, const ConversionOptions& options, int first, int last)
{
    const std::string base = options.name.empty() ? defaultModalityName(path) : options.name;
    const int digits = std::max<int>(3, int(std::to_string(std::max(last, 0)).size()));
    return readFrames(path, options, FrameSelection{true, first, last}, [&](int frame) {
        std::string number = std::to_string(frame);
        number.insert(0, size_t(std::max(0, digits - int(number.size()))), '0');
        return base + "_t" + number;
    });
}

ScanFrames listFrames(const std::string& path)
{
    std::error_code ec;
    if (!fs::exists(path, ec)) throw IoError(path + ": no such file or directory");
    ScanFrames out;
    int count = 1;
    if (fs::is_directory(path, ec)) {
        StderrCapture printed;
        const detail::DicomFolder folder = detail::scanDicomFolder(path);
        const std::vector<detail::DicomFile> series = chooseDicomSeries(path, folder, "",
            "sparse reads one series at a time: list the folder of one (or convert one with sparse_convert --dicom-series UID)");
        const std::vector<std::string> files = detail::checkDicomSeries(path, series);
        const detail::DicomFile& first = series.front();
        const std::uint64_t slices = files.size() == 1 ? first.frames : files.size();
        out.shape = std::to_string(first.columns) + "x" + std::to_string(first.rows) + "x" + std::to_string(slices) + " (DICOM series, "
            + std::to_string(files.size()) + (files.size() == 1 ? " file)" : " files)");
    } else if (detail::scanFormat(path) == detail::ScanFormat::Nifti) {
        const detail::NiftiHeader h = detail::readNiftiHeader(path);
        out.shape = h.shape();
        count = detail::frameCount(h.frameCount(), path, h.shape());
    } else {
        // The header only (ITK reads a bzip2 NRRD's header without its data).
        StderrCapture printed;
        const ItkShape shape = itkShape(path, *openImage(path, path, printed), true);
        out.shape = shape.shape;
        count = shape.frames();
    }
    out.frames = detail::frameMetadata(path, count);
    const FrameInfo& f = out.frames.front();
    if (count > 1) out.axis = f.bValue || f.direction ? "gradient" : f.time ? "time" : "volume";
    return out;
}

} // namespace sparse::io
