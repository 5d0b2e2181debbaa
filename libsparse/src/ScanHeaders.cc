#include "ScanHeaders.h"
#include "ScanData.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Resources.h>

#include <zlib.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <vector>

namespace fs = std::filesystem;

namespace sparse::io::detail {

namespace {

// --- NIfTI -----------------------------------------------------------------------------

std::uint64_t niftiBytes(int datatype, int& floatBytes, std::uint64_t& components)
{
    floatBytes = 0;
    components = 1;
    switch (datatype) {
    case 2: case 256: return 1;              // uint8, int8
    case 4: case 512: return 2;              // int16, uint16
    case 8: case 768: return 4;              // int32, uint32
    case 1024: case 1280: return 8;          // int64, uint64
    case 16: floatBytes = 4; return 4;       // float32
    case 64: floatBytes = 8; return 8;       // float64
    case 128: components = 3; return 1;      // RGB24
    case 2304: components = 4; return 1;     // RGBA32
    case 32: components = 2; return 4;       // complex64
    case 1792: components = 2; return 8;     // complex128
    default: return 0;
    }
}

} // namespace

double niftiTimeScale(int xyztUnits)
{
    switch (xyztUnits & 0x38) {
    case 8: return 1.0;      // seconds
    case 16: return 1e-3;    // milliseconds
    case 24: return 1e-6;    // microseconds
    default: return 0.0;     // unknown, Hz, ppm, rad/s: not a time axis
    }
}

bool niftiSformUsable(const NiftiHeader& h)
{
    if (h.sformCode <= 0) return false;
    const double* r = h.srow;
    const double det = r[0] * (r[5] * r[10] - r[6] * r[9]) - r[1] * (r[4] * r[10] - r[6] * r[8]) + r[2] * (r[4] * r[9] - r[5] * r[8]);
    return std::abs(det) >= 1e-12;
}

NiftiHeader readNiftiHeader(const std::string& path)
{
    const std::string where = path;
    std::array<unsigned char, 544> h{};
    gzFile f = gzopen(path.c_str(), "rb");
    if (!f) throw FormatError(where + ": cannot open the NIfTI file");
    const int got = gzread(f, h.data(), unsigned(h.size()));
    int zerr = Z_OK;
    const std::string zmsg = gzerror(f, &zerr);
    gzclose(f);
    if (got < 348 && zerr != Z_OK && zerr != Z_STREAM_END) {
        throw FormatError(where + ": corrupt compressed NIfTI: the header cannot be read (" + zmsg + ")");
    }
    if (got < 348) {
        throw FormatError(where + ": truncated NIfTI: the header needs 348 bytes, the file holds " + std::to_string(std::max(got, 0)));
    }
    auto raw = [&](size_t off, size_t n, bool swap) {
        std::array<unsigned char, 8> v{};
        std::memcpy(v.data(), h.data() + off, n);
        if (swap) std::reverse(v.begin(), v.begin() + long(n));
        return v;
    };
    auto i16 = [&](size_t off, bool s) { auto v = raw(off, 2, s); std::int16_t r; std::memcpy(&r, v.data(), 2); return std::int64_t(r); };
    auto i32 = [&](size_t off, bool s) { auto v = raw(off, 4, s); std::int32_t r; std::memcpy(&r, v.data(), 4); return std::int64_t(r); };
    auto i64 = [&](size_t off, bool s) { auto v = raw(off, 8, s); std::int64_t r; std::memcpy(&r, v.data(), 8); return r; };
    auto f32 = [&](size_t off, bool s) { auto v = raw(off, 4, s); float r; std::memcpy(&r, v.data(), 4); return double(r); };
    auto f64 = [&](size_t off, bool s) { auto v = raw(off, 8, s); double r; std::memcpy(&r, v.data(), 8); return r; };

    NiftiHeader n;
    int& version = n.version;
    bool& swap = n.swap;
    version = 0;
    for (bool s : {false, true}) {
        if (i32(0, s) == 348) { version = 1; swap = s; break; }
        if (i32(0, s) == 540) { version = 2; swap = s; break; }
    }
    if (version == 0) throw FormatError(where + ": not a NIfTI file: the header size field is neither 348 nor 540");
    if (version == 2 && got < 540) {
        throw FormatError(where + ": truncated NIfTI-2: the header needs 540 bytes, the file holds " + std::to_string(got));
    }
    const bool v1 = version == 1;
    const size_t magicAt = v1 ? 344 : 4;
    const char m1 = char(h[magicAt]), m2 = char(h[magicAt + 1]), m3 = char(h[magicAt + 2]);
    const bool single = m2 == '+';
    if (m1 != 'n' || (m2 != '+' && m2 != 'i') || m3 != char('0' + version)) {
        throw FormatError(where + ": not a NIfTI-" + std::to_string(version) + " file: bad magic string");
    }
    std::int64_t dim[8];
    for (int i = 0; i < 8; ++i) dim[i] = v1 ? i16(40 + 2 * size_t(i), swap) : i64(16 + 8 * size_t(i), swap);
    n.datatype = int(v1 ? i16(70, swap) : i16(12, swap));
    const int bitpix = int(v1 ? i16(72, swap) : i16(14, swap));
    double* pixdim = n.pixdim;
    for (int i = 0; i < 8; ++i) pixdim[i] = v1 ? f32(76 + 4 * size_t(i), swap) : f64(104 + 8 * size_t(i), swap);
    const double voxOffset = v1 ? f32(108, swap) : double(i64(168, swap));
    n.sclSlope = v1 ? f32(112, swap) : f64(176, swap);
    n.sclInter = v1 ? f32(116, swap) : f64(184, swap);
    n.toffset = v1 ? f32(132, swap) : f64(216, swap);
    n.xyztUnits = v1 ? int(h[123]) : int(i32(500, swap));
    n.qformCode = int(v1 ? i16(252, swap) : i32(344, swap));
    n.sformCode = int(v1 ? i16(254, swap) : i32(348, swap));
    for (int i = 0; i < 6; ++i) n.quatern[i] = v1 ? f32(256 + 4 * size_t(i), swap) : f64(352 + 8 * size_t(i), swap);
    for (int i = 0; i < 12; ++i) n.srow[i] = v1 ? f32(280 + 4 * size_t(i), swap) : f64(400 + 8 * size_t(i), swap);

    if (dim[0] < 1 || dim[0] > 7) {
        throw FormatError(where + ": NIfTI dim[0] (the number of dimensions) is " + std::to_string(dim[0]) + ": expected 1 to 7");
    }
    for (int i = 1; i <= dim[0]; ++i) {
        if (dim[i] < 1) {
            throw FormatError(where + ": NIfTI dim[" + std::to_string(i) + "] is " + std::to_string(dim[i])
                + ": expected at least 1 voxel on every axis");
        }
        n.dims.push_back(std::uint64_t(dim[i]));
    }
    n.bytesPerValue = niftiBytes(n.datatype, n.floatBytes, n.components);
    if (n.bytesPerValue == 0) throw FormatError(where + ": unsupported NIfTI datatype " + std::to_string(n.datatype));
    if (std::uint64_t(bitpix) != 8 * n.bytesPerValue * n.components) {
        throw FormatError(where + ": NIfTI bitpix is " + std::to_string(bitpix) + ", datatype " + std::to_string(n.datatype)
            + " has " + std::to_string(8 * n.bytesPerValue * n.components) + " bits per voxel");
    }
    for (int i = 1; i <= std::min<std::int64_t>(dim[0], 3); ++i) {
        if (!std::isfinite(pixdim[i]) || pixdim[i] == 0.0) {
            throw FormatError(where + ": NIfTI pixdim[" + std::to_string(i) + "] (voxel size) is " + std::to_string(pixdim[i])
                + ": expected a finite, non-zero size");
        }
    }
    if (!std::isfinite(pixdim[0])) throw FormatError(where + ": NIfTI pixdim[0] (qfac) is not finite");
    if (n.qformCode > 0) {
        for (double q : n.quatern) {
            if (!std::isfinite(q)) throw FormatError(where + ": NIfTI qform (quatern_b..qoffset_z) has a non-finite value");
        }
    }
    if (n.sformCode > 0) {
        for (double s : n.srow) {
            if (!std::isfinite(s)) throw FormatError(where + ": NIfTI sform (srow_x/y/z) has a non-finite value");
        }
    }
    // scl_slope 0 or not finite means no scaling at all, whatever scl_inter says (the NIfTI
    // standard, nibabel); a slope with a non-finite intercept is refused (as nibabel does).
    if (!std::isfinite(n.sclSlope) || n.sclSlope == 0.0) {
        n.sclSlope = 1.0;
        n.sclInter = 0.0;
    } else if (!std::isfinite(n.sclInter)) {
        throw FormatError(where + ": NIfTI scl_inter (the intercept) is " + formatNumber(n.sclInter) + " with scl_slope " + formatNumber(n.sclSlope)
            + ": expected a finite intercept");
    }
    // The axes beyond the three of space: finite steps; a time axis's step, the time between
    // volumes, and its start (toffset) as frame times: not negative, finite.
    for (int i = 4; i <= dim[0]; ++i) {
        if (!std::isfinite(pixdim[i])) {
            throw FormatError(where + ": NIfTI pixdim[" + std::to_string(i) + "] (the step along axis " + std::to_string(i)
                + (i == 4 ? ", the time between volumes" : "") + ") is " + formatNumber(pixdim[i]) + ": expected a finite number");
        }
    }
    if (dim[0] >= 4 && dim[4] > 1 && niftiTimeScale(n.xyztUnits) > 0.0) {
        if (pixdim[4] < 0.0) {
            throw FormatError(where + ": NIfTI pixdim[4] (the time between volumes) is " + formatNumber(pixdim[4])
                + ": expected a duration >= 0 (0: no frame times)");
        }
        if (!std::isfinite(n.toffset)) {
            throw FormatError(where + ": NIfTI toffset (the time of the first volume) is " + formatNumber(n.toffset) + ": expected a finite time");
        }
    }
    // The transform the readers place the voxels by (niftiIndexToWorld()): the sform, unless
    // it is singular (an all-zero sform), then the qform. A singular sform with no qform
    // leaves nothing to say where the voxels are; a qform's quaternion must be a rotation
    // (niftilib normalises any other silently; nibabel refuses it).
    const bool sform = niftiSformUsable(n);
    if (n.sformCode > 0 && !sform && n.qformCode <= 0) {
        throw FormatError(where + ": NIfTI sform (sform_code " + std::to_string(n.sformCode) + ") is singular (srow_x/y/z: "
            + formatNumber(n.srow[0]) + " " + formatNumber(n.srow[1]) + " " + formatNumber(n.srow[2]) + " / " + formatNumber(n.srow[4]) + " " + formatNumber(n.srow[5]) + " "
            + formatNumber(n.srow[6]) + " / " + formatNumber(n.srow[8]) + " " + formatNumber(n.srow[9]) + " " + formatNumber(n.srow[10])
            + ") and qform_code is 0: no transform says where the voxels are (sform_code 0 would place them by their voxel sizes alone)");
    }
    if (!sform && n.qformCode > 0) {
        const double b = n.quatern[0], c = n.quatern[1], d = n.quatern[2];
        const double q2 = b * b + c * c + d * d;
        if (q2 > 1.0 + 1e-6) {
            throw FormatError(where + ": NIfTI qform quaternion (quatern_b, _c, _d) = (" + formatNumber(b) + ", " + formatNumber(c) + ", " + formatNumber(d)
                + ") has b^2 + c^2 + d^2 = " + formatNumber(q2) + ": expected at most 1 (a unit quaternion, a rotation)");
        }
    }
    const size_t headerBytes = v1 ? 348 : 540;
    if (!std::isfinite(voxOffset) || voxOffset < 0 || voxOffset > 1e15
        || (single && voxOffset < double(headerBytes))) {
        throw FormatError(where + ": NIfTI vox_offset is " + std::to_string(voxOffset) + ": expected a byte offset "
            + (single ? "at or after the " + std::to_string(headerBytes) + "-byte header" : std::string(">= 0")));
    }
    n.voxOffset = std::uint64_t(voxOffset);
    n.dataFile = path;
    if (!single) {
        // A .hdr/.img pair: the voxels are in the .img (or .img.gz) beside the header.
        std::string base = path;
        for (const char* ext : {".hdr.gz", ".hdr", ".nii.gz", ".nii"}) {
            if (endsWith(base, ext)) {
                base.resize(base.size() - std::strlen(ext));
                break;
            }
        }
        std::error_code ec;
        n.dataFile = fs::exists(base + ".img", ec) ? base + ".img" : base + ".img.gz";
        if (!fs::exists(n.dataFile, ec)) throw FormatError(where + ": the NIfTI header's image file " + base + ".img is missing");
    }
    return n;
}

std::uint64_t NiftiHeader::frameCount() const
{
    std::uint64_t count = 1;
    for (size_t i = 3; i < dims.size(); ++i) count = saturatingMul(count, dims[i]);
    return count;
}

std::string NiftiHeader::shape() const
{
    std::string s;
    for (std::uint64_t d : dims) s += (s.empty() ? "" : "x") + std::to_string(d);
    return s;
}

void checkNifti(const std::string& path)
{
    const NiftiHeader n = readNiftiHeader(path);
    Claim claim;
    claim.dims = n.dims;
    claim.components = n.components;
    claim.bytesPerValue = n.bytesPerValue;
    claim.floatBytes = n.floatBytes;
    claim.swap = n.swap;
    // sparse reads a NIfTI of several volumes one volume at a time: the budget is one volume's.
    Claim volume = claim;
    if (volume.dims.size() > 3) volume.dims.resize(3);
    volume.checkBudget(path);
    // vox_offset says where the voxels start; nothing may follow them.
    checkData(n.dataFile, n.voxOffset, claim, path, true);
}

// --- MetaImage -------------------------------------------------------------------------

namespace {

std::uint64_t metaBytes(const std::string& type, int& floatBytes)
{
    std::string t = lower(type);
    if (endsWith(t, "_array")) t.resize(t.size() - 6);
    floatBytes = 0;
    if (t == "met_char" || t == "met_uchar") return 1;
    if (t == "met_short" || t == "met_ushort") return 2;
    if (t == "met_int" || t == "met_uint" || t == "met_long" || t == "met_ulong") return 4;
    if (t == "met_long_long" || t == "met_ulong_long") return 8;
    if (t == "met_float") { floatBytes = 4; return 4; }
    if (t == "met_double") { floatBytes = 8; return 8; }
    return 0;
}

/// Key-value header lines ("Key = Value" or "key: value") up to the data.
struct TextHeader
{
    std::map<std::string, std::string> fields;  // lower-case keys
    std::vector<std::string> after;              // lines after the last field (MetaImage LIST)
    std::uint64_t dataStart = 0;                 // byte after the header
};

} // namespace

void checkMetaImage(const std::string& path)
{
    const std::string where = path;
    std::ifstream in(path, std::ios::binary);
    if (!in) throw FormatError(where + ": cannot open the MetaImage header");
    TextHeader hdr;
    std::string line;
    bool sawData = false;
    for (int n = 0; n < 4096 && std::getline(in, line); ++n) {
        const auto eq = line.find('=');
        if (eq == std::string::npos) continue;
        const std::string key = lower(trim(line.substr(0, eq))), value = trim(line.substr(eq + 1));
        hdr.fields[key] = value;
        if (key == "elementdatafile") {
            sawData = true;
            break;
        }
    }
    if (!sawData) throw FormatError(where + ": MetaImage header without ElementDataFile (truncated or not a MetaImage file)");
    hdr.dataStart = in.eof() ? fileSize(path, where) : std::uint64_t(in.tellg());
    auto field = [&](const std::string& k) { auto it = hdr.fields.find(k); return it == hdr.fields.end() ? std::string() : it->second; };

    Claim claim;
    claim.dims = positiveIntegers(field("dimsize"), where + ": MetaImage DimSize");
    const std::string ndims = field("ndims");
    if (claim.dims.empty() || ndims.empty() || std::to_string(claim.dims.size()) != ndims) {
        throw FormatError(where + ": MetaImage DimSize '" + field("dimsize") + "' does not match NDims '" + ndims + "'");
    }
    if (!field("elementnumberofchannels").empty()) {
        const auto c = positiveIntegers(field("elementnumberofchannels"), where + ": MetaImage ElementNumberOfChannels");
        if (c.size() != 1) throw FormatError(where + ": MetaImage ElementNumberOfChannels: expected one number");
        claim.components = c[0];
    }
    claim.bytesPerValue = metaBytes(field("elementtype"), claim.floatBytes);
    if (claim.bytesPerValue == 0) throw FormatError(where + ": unsupported MetaImage ElementType '" + field("elementtype") + "'");
    claim.checkBudget(where);
    const bool compressed = lower(field("compresseddata")) == "true";
    long long headerSize = 0;
    // Without a HeaderSize the voxels are all the data file holds.
    const char* const exact = field("headersize").empty() ? "a HeaderSize" : nullptr;
    if (!field("headersize").empty()) {
        try {
            headerSize = std::stoll(field("headersize"));
        } catch (const std::exception&) {
            throw FormatError(where + ": MetaImage HeaderSize: expected a number, got '" + field("headersize") + "'");
        }
    }
    const std::string dataFile = field("elementdatafile");
    const fs::path dir = fs::path(path).parent_path();
    std::vector<std::string> files;
    std::uint64_t offset = 0;
    if (lower(dataFile) == "local") {
        files.push_back(path);
        offset = hdr.dataStart;
    } else if (lower(dataFile.substr(0, 4)) == "list") {
        for (std::string name; std::getline(in, name);) {
            name = trim(name);
            if (!name.empty()) files.push_back((dir / name).string());
        }
        if (files.empty()) throw FormatError(where + ": MetaImage ElementDataFile = LIST names no files");
    } else if (dataFile.find('%') != std::string::npos) {
        return;  // a numbered file pattern: left to MetaIO, the budget was checked
    } else {
        files.push_back((dir / dataFile).string());
    }
    if (compressed) {
        if (files.size() != 1) return;  // compressed slices: left to MetaIO
        checkInflate(files[0], offset + std::uint64_t(std::max(headerSize, 0LL)), claim.bytes(), where, exact);
        return;
    }
    if (files.size() == 1) {
        if (headerSize == -1) {
            offset = 0;  // the data are the last bytes of the file
        } else {
            offset += std::uint64_t(std::max(headerSize, 0LL));
        }
        checkSize(files[0], offset, claim, where, exact);
        return;
    }
    std::uint64_t total = 0;
    for (const std::string& f : files) total += fileSize(f, where);
    if (total < claim.bytes()) {
        throw FormatError(where + ": truncated: the header (" + claim.shape() + ") needs " + bytesText(claim.bytes())
            + " bytes of voxel data, its " + std::to_string(files.size()) + " listed files hold " + std::to_string(total));
    }
    if (exact && total > claim.bytes()) {
        throw longerData(where, "(" + claim.shape() + ") needs " + bytesText(claim.bytes()) + " bytes of voxel data",
                         "its " + std::to_string(files.size()) + " listed files hold", total, claim.bytes(), nullptr);
    }
}

// --- NRRD ------------------------------------------------------------------------------

namespace {

std::uint64_t nrrdBytes(const std::string& type, int& floatBytes)
{
    static const std::map<std::string, int> kTypes = {
        {"signed char", 1}, {"int8", 1}, {"int8_t", 1}, {"uchar", 1}, {"unsigned char", 1}, {"uint8", 1}, {"uint8_t", 1},
        {"short", 2}, {"short int", 2}, {"signed short", 2}, {"signed short int", 2}, {"int16", 2}, {"int16_t", 2},
        {"ushort", 2}, {"unsigned short", 2}, {"unsigned short int", 2}, {"uint16", 2}, {"uint16_t", 2},
        {"int", 4}, {"signed int", 4}, {"int32", 4}, {"int32_t", 4}, {"uint", 4}, {"unsigned int", 4}, {"uint32", 4},
        {"uint32_t", 4}, {"longlong", 8}, {"long long", 8}, {"long long int", 8}, {"signed long long", 8},
        {"signed long long int", 8}, {"int64", 8}, {"int64_t", 8}, {"ulonglong", 8}, {"unsigned long long", 8},
        {"unsigned long long int", 8}, {"uint64", 8}, {"uint64_t", 8}, {"float", -4}, {"double", -8}};
    const auto it = kTypes.find(lower(type));
    if (it == kTypes.end()) return 0;
    floatBytes = it->second < 0 ? -it->second : 0;
    return std::uint64_t(std::abs(it->second));
}

} // namespace

NrrdHeader readNrrdHeader(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    if (!in) throw FormatError(path + ": cannot open the NRRD header");
    std::string line;
    if (!std::getline(in, line) || line.compare(0, 4, "NRRD") != 0) throw FormatError(path + ": not a NRRD file: no NRRD magic");
    NrrdHeader hdr;
    hdr.lines.push_back(line);
    for (int n = 0; n < 4096 && std::getline(in, line); ++n) {
        if (trim(line).empty()) {
            hdr.ended = true;
            break;
        }
        hdr.lines.push_back(line);
        if (line[0] == '#') continue;
        if (const auto kv = line.find(":="); kv != std::string::npos) {
            hdr.keyValues[trim(line.substr(0, kv))] = trim(line.substr(kv + 2));
            continue;
        }
        const auto colon = line.find(':');
        if (colon == std::string::npos) continue;
        hdr.fields[lower(trim(line.substr(0, colon)))] = trim(line.substr(colon + 1));
    }
    // Both spellings of the two-word fields.
    for (const char* k : {"data file", "byte skip", "line skip"}) {
        std::string joined = k;
        joined.erase(joined.find(' '), 1);
        if (!hdr.field(k).empty() || hdr.field(joined).empty()) continue;
        hdr.fields[k] = hdr.field(joined);
    }
    hdr.dataStart = hdr.ended ? std::uint64_t(in.tellg()) : 0;
    return hdr;
}

std::string NrrdHeader::field(const std::string& key) const
{
    const auto it = fields.find(key);
    return it == fields.end() ? std::string() : it->second;
}

namespace {

/// Where a NRRD's data are and what they should hold; @a decodable false for layouts left to teem.
struct NrrdData
{
    Claim claim;
    std::string encoding, file;
    std::uint64_t offset = 0;
    long long byteSkip = 0;
    const char* skipHint = nullptr;  ///< set when nothing says where the voxels start (exact sizes)
    bool decodable = true;
};

NrrdData nrrdData(const std::string& path, const NrrdHeader& hdr)
{
    const std::string& where = path;
    NrrdData d;
    const std::string dataFile = hdr.field("data file");
    if (!hdr.ended && dataFile.empty()) throw FormatError(where + ": NRRD header without its blank line (truncated)");
    d.claim.dims = positiveIntegers(hdr.field("sizes"), where + ": NRRD sizes");
    if (d.claim.dims.empty() || std::to_string(d.claim.dims.size()) != hdr.field("dimension")) {
        throw FormatError(where + ": NRRD sizes '" + hdr.field("sizes") + "' do not match dimension '" + hdr.field("dimension") + "'");
    }
    d.claim.bytesPerValue = nrrdBytes(hdr.field("type"), d.claim.floatBytes);
    if (d.claim.bytesPerValue == 0) throw FormatError(where + ": unsupported NRRD type '" + hdr.field("type") + "'");
    d.encoding = lower(hdr.field("encoding"));
    if (d.encoding.empty()) throw FormatError(where + ": NRRD header without an encoding");
    if (!hdr.field("byte skip").empty()) {
        try {
            d.byteSkip = std::stoll(hdr.field("byte skip"));
        } catch (const std::exception&) {
            throw FormatError(where + ": NRRD byte skip: expected a number");
        }
    }
    d.file = path;
    d.offset = dataFile.empty() ? hdr.dataStart : 0;
    if (!dataFile.empty()) {
        if (dataFile.find('%') != std::string::npos || lower(dataFile.substr(0, 4)) == "list") d.decodable = false;  // left to teem
        d.file = (fs::path(path).parent_path() / dataFile).string();
    }
    if (!hdr.field("line skip").empty()) d.decodable = false;  // line-based offsets: left to teem
    // Without a byte skip the voxels are all the data holds: more is refused (it would be read
    // from the wrong byte), as well-known NRRD readers do.
    if (hdr.field("byte skip").empty()) d.skipHint = "a byte skip";
    return d;
}

} // namespace

void checkNrrd(const std::string& path)
{
    const NrrdHeader hdr = readNrrdHeader(path);
    NrrdData d = nrrdData(path, hdr);
    d.claim.checkBudget(path);
    if (!d.decodable) return;
    const std::string& e = d.encoding;
    if (e == "raw") {
        if (d.byteSkip == -1) checkSize(d.file, 0, d.claim, path);
        else checkSize(d.file, d.offset + std::uint64_t(std::max(d.byteSkip, 0LL)), d.claim, path, d.skipHint);
    } else if (e == "gzip" || e == "gz") {
        checkInflate(d.file, d.offset, d.claim.bytes(), path, d.skipHint);
    } else if (e == "bzip2" || e == "bz2") {
        inflateBzip2(d.file, d.offset, d.claim.bytes(), path, d.skipHint, nullptr);
    } else if (e == "ascii" || e == "text" || e == "txt" || e == "hex") {
        checkTextData(d.file, d.offset + std::uint64_t(std::max(d.byteSkip, 0LL)), d.claim, e == "hex", path, d.skipHint);
    } else {
        throw FormatError(path + ": unsupported NRRD encoding '" + hdr.field("encoding")
            + "': expected raw, ascii, hex, gzip or bzip2");
    }
}

bool nrrdHasListAxis(const std::string& path)
{
    if (scanFormat(path) != ScanFormat::Nrrd) return false;
    std::istringstream kinds(readNrrdHeader(path).field("kinds"));
    for (std::string k; kinds >> k;) {
        k = lower(k);
        const bool domain = k == "domain" || k == "space" || k == "time" || k == "none" || k == "???";
        const bool colour = k.size() > 6 && k.compare(k.size() - 6, 6, "-color") == 0;
        if (!domain && !colour) return true;
    }
    return false;
}

bool nrrdNeedsDecoding(const std::string& path)
{
    if (scanFormat(path) != ScanFormat::Nrrd) return false;
    const std::string e = lower(readNrrdHeader(path).field("encoding"));
    return e == "bzip2" || e == "bz2";
}

void decodeNrrd(const std::string& path, const std::string& out)
{
    const NrrdHeader hdr = readNrrdHeader(path);
    const NrrdData d = nrrdData(path, hdr);
    std::ofstream o(out, std::ios::binary | std::ios::trunc);
    if (!o) throw IoError(out + ": cannot write the decoded NRRD");
    for (const std::string& line : hdr.lines) {
        const auto colon = line.find(':');
        const std::string key = colon == std::string::npos || line.find(":=") == colon ? "" : lower(trim(line.substr(0, colon)));
        if (key == "encoding") o << "encoding: raw\n";
        else if (key != "data file" && key != "datafile" && key != "byte skip" && key != "byteskip" && key != "line skip"
                 && key != "lineskip") o << line << "\n";
    }
    o << "\n";
    inflateBzip2(d.file, d.offset, d.claim.bytes(), path, d.skipHint, [&](const char* p, size_t n) { o.write(p, std::streamsize(n)); });
    o.close();
    if (!o) throw IoError(out + ": cannot write the decoded NRRD");
}

// --- dispatch --------------------------------------------------------------------------

ScanFormat scanFormat(const std::string& path)
{
    if (endsWith(path, ".nii") || endsWith(path, ".nii.gz") || endsWith(path, ".hdr") || endsWith(path, ".hdr.gz")) {
        return ScanFormat::Nifti;
    }
    if (endsWith(path, ".mha") || endsWith(path, ".mhd")) return ScanFormat::MetaImage;
    if (endsWith(path, ".nrrd") || endsWith(path, ".nhdr")) return ScanFormat::Nrrd;
    return ScanFormat::Unknown;
}

void checkScanFile(const std::string& path)
{
    switch (scanFormat(path)) {
    case ScanFormat::Nifti: checkNifti(path); break;
    case ScanFormat::MetaImage: checkMetaImage(path); break;
    case ScanFormat::Nrrd: checkNrrd(path); break;
    case ScanFormat::Unknown: break;
    }
}

} // namespace sparse::io::detail
