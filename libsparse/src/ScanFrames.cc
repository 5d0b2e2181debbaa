// The volumes (frames) of 4-D and 5-D scans: sparse's own NIfTI-1/NIfTI-2 reader (ITK 5.2
// reads no NIfTI-2 and drops a NIfTI's fifth dimension), and what headers and sidecars say
// about each frame (times, b-values, gradients). No ITK in this TU.
#include "DenseScan.h"
#include "ScanData.h"
#include "ScanHeaders.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Numbers.h>

#include <nlohmann/json.hpp>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <sstream>

namespace fs = std::filesystem;

namespace sparse::io::detail {

namespace {

/// The VoxelType of a NIfTI datatype (RGB24: its bytes).
VoxelType niftiVoxelType(int datatype, const std::string& path)
{
    switch (datatype) {
    case 2: case 128: return VoxelType::UInt8;
    case 256: return VoxelType::Int8;
    case 4: return VoxelType::Int16;
    case 512: return VoxelType::UInt16;
    case 8: return VoxelType::Int32;
    case 768: return VoxelType::UInt32;
    case 1024: return VoxelType::Int64;
    case 1280: return VoxelType::UInt64;
    case 16: return VoxelType::Float32;
    case 64: return VoxelType::Float64;
    default:
        throw FormatError(path + ": unsupported NIfTI datatype " + std::to_string(datatype)
            + ": expected an integer, float or RGB24 scalar type");
    }
}

/// The path without its scan extension: the stem sidecars share.
std::string sidecarBase(const std::string& path)
{
    std::string base = path;
    for (const char* ext : {".nii.gz", ".nii", ".hdr.gz", ".hdr", ".nrrd", ".nhdr", ".mha", ".mhd"}) {
        if (endsWith(base, ext)) {
            base.resize(base.size() - std::strlen(ext));
            break;
        }
    }
    return base;
}

/// Numbers on the lines of a text file (FSL's .bval, .bvec).
std::vector<std::vector<double>> numberRows(const std::string& path)
{
    std::ifstream in(path);
    std::vector<std::vector<double>> rows;
    for (std::string line; std::getline(in, line);) {
        std::istringstream words(line);
        std::vector<double> row;
        for (std::string w; words >> w;) {
            const std::optional<double> v = parseNumber(w);
            if (!v) throw FormatError(path + ": expected numbers, got '" + w + "'");
            row.push_back(*v);
        }
        if (!row.empty()) rows.push_back(row);
    }
    return rows;
}

void expectCount(const std::string& where, const std::string& what, size_t got, int count)
{
    if (got != size_t(count)) {
        throw FormatError(where + ": " + what + " has " + std::to_string(got) + " values, the scan has " + std::to_string(count)
            + " frames: expected one per frame");
    }
}

/// FSL's NAME.bval / NAME.bvec beside a scan.
void readBvalBvec(const std::string& base, std::vector<FrameInfo>& frames)
{
    std::error_code ec;
    const std::string bval = base + ".bval", bvec = base + ".bvec";
    const int count = int(frames.size());
    if (fs::exists(bval, ec)) {
        std::vector<double> all;
        for (const auto& row : numberRows(bval)) all.insert(all.end(), row.begin(), row.end());
        expectCount(bval, "the b-value list", all.size(), count);
        for (int i = 0; i < count; ++i) frames[size_t(i)].bValue = all[size_t(i)];
        for (auto& f : frames) f.origin = fs::path(bval).filename().string();
    }
    if (fs::exists(bvec, ec)) {
        const auto rows = numberRows(bvec);
        if (rows.size() != 3) {
            throw FormatError(bvec + ": expected 3 rows (x, y, z of each gradient), got " + std::to_string(rows.size()));
        }
        for (const auto& r : rows) expectCount(bvec, "a gradient row", r.size(), count);
        for (int i = 0; i < count; ++i) frames[size_t(i)].direction = openvdb::Vec3d(rows[0][size_t(i)], rows[1][size_t(i)], rows[2][size_t(i)]);
        const std::string names = fs::path(bvec).filename().string();
        for (auto& f : frames) f.origin = f.origin.empty() ? names : f.origin + ", " + names;
    }
}

/// A BIDS sidecar NAME.json beside a scan: FrameTimesStart, FrameDuration (PET),
/// RepetitionTime (fMRI, when the frames have no start times), EchoTime.
void readBidsSidecar(const std::string& base, std::vector<FrameInfo>& frames)
{
    const std::string path = base + ".json";
    std::error_code ec;
    if (!fs::exists(path, ec)) return;
    nlohmann::json j;
    try {
        std::ifstream in(path);
        j = nlohmann::json::parse(in);
    } catch (const std::exception& e) {
        throw FormatError(path + ": not a JSON sidecar: " + e.what());
    }
    if (!j.is_object()) return;
    const int count = int(frames.size());
    // Times and durations in seconds: finite, and (but a start time) not negative.
    auto number = [&](const char* key, const nlohmann::json& v, int frame, bool signedTime) {
        const double x = v.get<double>();
        if (!std::isfinite(x) || (!signedTime && x < 0.0)) {
            throw FormatError(path + ": " + key + (frame >= 0 ? " of frame " + std::to_string(frame) : std::string()) + " is " + formatNumber(x)
                + ": expected " + (signedTime ? "a finite time (s)" : "a duration >= 0 (s)"));
        }
        return x;
    };
    auto list = [&](const char* key, bool signedTime, auto set) {
        if (!j.contains(key)) return false;
        const auto& v = j[key];
        if (v.is_number()) {
            const double x = number(key, v, -1, signedTime);
            for (int i = 0; i < count; ++i) set(frames[size_t(i)], i, x);
            return true;
        }
        if (!v.is_array()) throw FormatError(path + ": " + key + ": expected a number or a list of numbers");
        expectCount(path, key, v.size(), count);
        for (int i = 0; i < count; ++i) {
            if (!v[size_t(i)].is_number()) throw FormatError(path + ": " + key + ": expected numbers");
            set(frames[size_t(i)], i, number(key, v[size_t(i)], i, signedTime));
        }
        return true;
    };
    bool any = list("FrameTimesStart", true, [](FrameInfo& f, int, double v) { f.time = v; });
    any |= list("FrameDuration", false, [](FrameInfo& f, int, double v) { f.duration = v; });
    if (!j.contains("FrameTimesStart") && j.contains("RepetitionTime")) {
        if (!j["RepetitionTime"].is_number() || !(number("RepetitionTime", j["RepetitionTime"], -1, false) > 0.0)) {
            throw FormatError(path + ": RepetitionTime is " + j["RepetitionTime"].dump() + ": expected a time > 0 (s)");
        }
        const double tr = j["RepetitionTime"].get<double>();
        for (int i = 0; i < count; ++i) frames[size_t(i)].time = i * tr;
        any = true;
    }
    any |= list("EchoTime", false, [](FrameInfo& f, int, double v) { f.echoTime = v; });
    if (any) {
        for (auto& f : frames) f.origin = fs::path(path).filename().string();
    }
}

/// NIfTI: toffset + t x pixdim[4] along the time axis, in seconds, when xyzt_units gives a time unit.
void niftiTimes(const NiftiHeader& h, std::vector<FrameInfo>& frames)
{
    if (h.dims.size() < 4 || h.dims[3] < 2) return;
    const double scale = niftiTimeScale(h.xyztUnits);
    // readNiftiHeader() refused a negative or non-finite step and a non-finite toffset; a step of 0 gives no times.
    if (scale == 0.0 || !(h.pixdim[4] > 0.0)) return;
    for (auto& f : frames) {
        const auto t = std::uint64_t(f.index) % h.dims[3];
        f.time = (h.toffset + double(t) * h.pixdim[4]) * scale;
        f.origin = "NIfTI header";
    }
}

/// NRRD: DWMRI_b-value and DWMRI_gradient_NNNN (b = b-value x |g|^2, direction g / |g|), or a
/// time axis's axis mins + i x spacings.
void nrrdFrames(const NrrdHeader& h, std::vector<FrameInfo>& frames)
{
    const auto b = h.keyValues.find("DWMRI_b-value");
    if (b != h.keyValues.end()) {
        const std::optional<double> bValue = parseNumber(b->second);
        for (auto& f : frames) {
            char key[32];
            std::snprintf(key, sizeof key, "DWMRI_gradient_%04d", f.index);
            const auto g = h.keyValues.find(key);
            if (!bValue || g == h.keyValues.end()) continue;
            std::istringstream in(g->second);
            openvdb::Vec3d v(0.0);
            in >> v[0] >> v[1] >> v[2];
            if (!in) throw FormatError(std::string("NRRD key ") + key + ": expected 3 numbers, got '" + g->second + "'");
            const double len2 = v.lengthSqr();
            f.bValue = *bValue * len2;
            f.direction = len2 > 0.0 ? v / std::sqrt(len2) : v;
            f.origin = "NRRD DWMRI keys";
        }
        return;
    }
    // The one axis whose kind is "time".
    auto words = [](const std::string& text) {
        std::vector<std::string> out;
        std::istringstream in(text);
        for (std::string w; in >> w;) out.push_back(w);
        return out;
    };
    const auto kinds = words(h.field("kinds"));
    const auto spacings = words(h.field("spacings")), mins = words(h.field("axis mins"));
    for (size_t a = 0; a < kinds.size(); ++a) {
        if (lower(kinds[a]) != "time") continue;
        const double nan = std::numeric_limits<double>::quiet_NaN();
        const double step = a < spacings.size() ? parseNumber(spacings[a]).value_or(nan) : nan;
        double start = a < mins.size() ? parseNumber(mins[a]).value_or(0.0) : 0.0;
        if (!std::isfinite(step)) return;
        if (!std::isfinite(start)) start = 0.0;
        for (auto& f : frames) {
            f.time = start + f.index * step;
            f.origin = "NRRD time axis";
        }
        return;
    }
}

} // namespace

int frameCount(std::uint64_t volumes, const std::string& path, const std::string& shape)
{
    constexpr std::uint64_t kMaxFrames = 1u << 20;
    if (volumes > kMaxFrames) {
        throw FormatError(path + ": a " + shape + " image of " + std::to_string(volumes) + " volumes: expected at most "
            + std::to_string(kMaxFrames));
    }
    return int(volumes);
}

openvdb::Mat4d niftiIndexToWorld(const NiftiHeader& h)
{
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    const double dx = std::abs(h.pixdim[1]), dy = std::abs(h.pixdim[2]), dz = std::abs(h.pixdim[3]);
    bool done = false;
    if (h.sformCode > 0) {
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 4; ++c) m(r, c) = h.srow[4 * r + c];
        }
        done = niftiSformUsable(h);  // singular (all zero): the qform
    }
    if (!done && h.qformCode > 0) {
        // The unit quaternion (a, b, c, d), a from the other three, as niftilib does.
        double b = h.quatern[0], c = h.quatern[1], d = h.quatern[2];
        double a = 1.0 - (b * b + c * c + d * d);
        if (a < 1e-7) {
            a = 1.0 / std::sqrt(b * b + c * c + d * d);
            b *= a; c *= a; d *= a;
            a = 0.0;
        } else {
            a = std::sqrt(a);
        }
        const double zd = h.pixdim[0] < 0.0 ? -dz : dz;  // qfac
        const double r[3][3] = {{a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)},
                                {2 * (b * c + a * d), a * a + c * c - b * b - d * d, 2 * (c * d - a * b)},
                                {2 * (b * d - a * c), 2 * (c * d + a * b), a * a + d * d - c * c - b * b}};
        const double scale[3] = {dx, dy, zd};
        for (int i = 0; i < 3; ++i) {
            for (int k = 0; k < 3; ++k) m(i, k) = r[i][k] * scale[k];
            m(i, 3) = h.quatern[3 + i];
        }
        done = true;
    }
    if (!done) {
        // Neither transform: the voxel sizes along LPS, as ITK reads such a NIfTI-1 (niftilib
        // would say RAS, nibabel flips x: there is no agreed frame; sparse's NIfTI-1 and NIfTI-2 agree).
        m = openvdb::Mat4d::identity();
        m(0, 0) = dx;
        m(1, 1) = dy;
        m(2, 2) = dz;
        return m;
    }
    // RAS -> LPS: negate the first two rows.
    for (int c = 0; c < 4; ++c) {
        m(0, c) = -m(0, c);
        m(1, c) = -m(1, c);
    }
    return m;
}

void readNiftiFrames(const std::string& path, int first, int last, const std::function<void(int, DenseScan&)>& each)
{
    const NiftiHeader h = readNiftiHeader(path);
    if (h.dims.size() < 3) {
        throw FormatError(path + ": expected a 3-D volume, got a " + std::to_string(h.dims.size()) + "-D image (" + h.shape() + ")");
    }
    const int count = frameCount(h.frameCount(), path, h.shape());  // the caller checked first..last against it
    const int components = int(h.components);
    if (components != 1 && components != 3) {
        throw FormatError(path + ": unsupported voxels with " + std::to_string(components)
            + " components: expected 1 (scalar) or 3 (RGB colour)");
    }
    const VoxelType type = niftiVoxelType(h.datatype, path);
    const openvdb::Coord dims(int(h.dims[0]), int(h.dims[1]), int(h.dims[2]));
    const size_t values = size_t(dims.x()) * size_t(dims.y()) * size_t(dims.z()) * size_t(components);
    const size_t frameBytes = values * size_t(h.bytesPerValue);
    const openvdb::Mat4d indexToWorld = niftiIndexToWorld(h);
    // readNiftiHeader() made a slope of 0 (or NaN) no scaling; colours are not scaled.
    const bool scale = components == 1 && !(h.sclSlope == 1.0 && h.sclInter == 0.0);
    const std::vector<FrameInfo> info = frameMetadata(path, count);

    const std::unique_ptr<gzFile_s, int (*)(gzFile)> file(gzopen(h.dataFile.c_str(), "rb"), gzclose);
    gzFile f = file.get();
    if (!f) throw IoError(h.dataFile + ": cannot open for reading");
    gzbuffer(f, 1 << 17);
    std::vector<unsigned char> bytes(frameBytes);
    const std::uint64_t start = h.voxOffset + std::uint64_t(first) * frameBytes;
    if (gzseek(f, z_off_t(start), SEEK_SET) != z_off_t(start)) {
        throw FormatError(path + ": cannot seek to frame " + std::to_string(first) + " at byte " + std::to_string(start));
    }
    for (int frame = first; frame <= last; ++frame) {
        size_t got = 0;
        while (got < frameBytes) {
            const unsigned ask = unsigned(std::min<size_t>(frameBytes - got, 1u << 30));
            const int n = gzread(f, bytes.data() + got, ask);
            if (n <= 0) break;
            got += size_t(n);
        }
        if (got != frameBytes) {
            throw FormatError(path + ": truncated: frame " + std::to_string(frame) + " needs " + std::to_string(frameBytes)
                + " bytes, " + std::to_string(got) + " were read");
        }
        DenseScan scan;
        scan.source = path;
        scan.dims = dims;
        scan.components = components;
        scan.indexToWorld = indexToWorld;
        scan.values.resize(values);
        decodeValues(bytes.data(), values, type, h.swap, scan.values.data());
        if (scale) {
            for (float& v : scan.values) v = float(double(v) * h.sclSlope + h.sclInter);
        }
        if (count > 1) scan.frame = info[size_t(frame)];
        each(frame, scan);
    }
}

std::vector<FrameInfo> frameMetadata(const std::string& path, int count)
{
    std::vector<FrameInfo> frames(size_t(std::max(count, 1)));
    for (size_t i = 0; i < frames.size(); ++i) {
        frames[i].index = int(i);
        frames[i].count = int(frames.size());
    }
    if (count <= 1) return frames;
    switch (scanFormat(path)) {
    case ScanFormat::Nifti: niftiTimes(readNiftiHeader(path), frames); break;
    case ScanFormat::Nrrd: nrrdFrames(readNrrdHeader(path), frames); break;
    default: break;
    }
    const std::string base = sidecarBase(path);
    readBidsSidecar(base, frames);
    readBvalBvec(base, frames);
    return frames;
}

} // namespace sparse::io::detail
