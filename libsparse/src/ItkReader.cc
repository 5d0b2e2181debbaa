// Medical image readers through ITK. The only TU that includes ITK headers.
#include "DenseScan.h"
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

void readImageFrames(const std::string& path, const FrameSelection& sel, const FrameSink& each)
{
    // sparse's own checks first: ITK zero-fills short data and aborts on some headers.
    detail::checkScanFile(path);
    if (detail::scanFormat(path) == detail::ScanFormat::Nifti) {
        // NIfTI-2, and the volumes of 4-D/5-D NIfTI, by sparse's reader (ITK 5.2 reads no
        // NIfTI-2, and drops a fifth dimension); a 3-D NIfTI-1 through ITK.
        const detail::NiftiHeader h = detail::readNiftiHeader(path);
        if (h.version == 2 || h.frameCount() > 1) {
            checkSelection(path, h.shape(), detail::frameCount(h.frameCount(), path, h.shape()), sel);
            detail::readNiftiFrames(path, sel.first, sel.last, each);
            return;
        }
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
    // sparse follows a NIfTI's sform where ITK 5.2 prefers the qform: neuroimaging tools
    // (SPM, FSL, nibabel) prefer the sform, and files exist whose two transforms disagree
    // (mricron's JHU-WhiteMatter-labels-2mm has a z-flipped qform).
    std::optional<openvdb::Mat4d> sform;
    if (dynamic_cast<itk::NiftiImageIO*>(io.GetPointer())) {
        const detail::NiftiHeader h = detail::readNiftiHeader(path);
        if (h.sformCode > 0) sform = detail::niftiIndexToWorld(h);
    }
    const FrameSink withSform = [&](int frame, detail::DenseScan& scan) {
        if (sform) scan.indexToWorld = *sform;
        each(frame, scan);
    };
    switch (shape.dimensions) {
    case 3: readItkFrames<3>(file, path, io, shape, sel, printed, withSform); break;
    case 4: readItkFrames<4>(file, path, io, shape, sel, printed, withSform); break;
    default: readItkFrames<5>(file, path, io, shape, sel, printed, withSform); break;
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
        out.shape = "DICOM series";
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
