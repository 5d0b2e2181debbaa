#include "ScanHeaders.h"

#include <sparse/Exceptions.h>
#include <sparse/Resources.h>

#include <bzlib.h>
#include <zlib.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <sstream>
#include <vector>

namespace fs = std::filesystem;

namespace sparse::io::detail {

namespace {

std::string lower(std::string s)
{
    for (char& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

bool endsWith(const std::string& s, const std::string& tail)
{
    return s.size() >= tail.size() && lower(s.substr(s.size() - tail.size())) == tail;
}

std::string trim(const std::string& s)
{
    const auto b = s.find_first_not_of(" \t\r\n");
    if (b == std::string::npos) return "";
    return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

std::uint64_t fileSize(const std::string& path, const std::string& what)
{
    std::error_code ec;
    const std::uint64_t size = fs::file_size(path, ec);
    if (ec) throw FormatError(what + ": its data file " + path + " cannot be read: " + ec.message());
    return size;
}

/// What a header says the voxel data are.
struct Claim
{
    std::vector<std::uint64_t> dims;
    std::uint64_t components = 1;
    std::uint64_t bytesPerValue = 1;
    int floatBytes = 0;  ///< 4 or 8 when the values are IEEE floats (checked for NaN/Inf)
    bool swap = false;

    std::uint64_t values() const
    {
        std::uint64_t n = components;
        for (std::uint64_t d : dims) n = saturatingMul(n, d);
        return n;
    }
    std::uint64_t bytes() const { return saturatingMul(values(), bytesPerValue); }
    std::string shape() const
    {
        std::string s;
        for (std::uint64_t d : dims) s += (s.empty() ? "" : "x") + std::to_string(d);
        if (components > 1) s += " x " + std::to_string(components) + " components";
        return s;
    }
    /// The budget check, before anything is allocated: ITK's buffer, sparse's copy, the file's values.
    void checkBudget(const std::string& where) const
    {
        checkMemory(where + ": " + shape() + " voxels", saturatingMul(values(), 8 + bytesPerValue));
    }
};

std::string bytesText(std::uint64_t n)
{
    return n == std::numeric_limits<std::uint64_t>::max() ? std::string("more than 2^64") : std::to_string(n);
}

/// @brief The error for data longer than their header says: "the header NEEDS, HOLDER HOLDS
/// (N more[; SKIPHINT says where the voxels start])".
FormatError longerData(const std::string& where, const std::string& needs, const std::string& holder, std::uint64_t holds,
                       std::uint64_t need, const char* skipHint)
{
    return FormatError(where + ": the size of the data does not equal the product of the dimensions: the header " + needs
        + ", " + holder + " " + std::to_string(holds) + " (" + std::to_string(holds - need) + " more"
        + (skipHint ? std::string("; ") + skipHint + " says where the voxels start" : std::string()) + ")");
}

/// What a claim needs, in words: "(5x4x3, 2 bytes per value) needs 120 bytes of voxel data from byte 352".
std::string needsText(const Claim& claim, std::uint64_t offset)
{
    return "(" + claim.shape() + ", " + std::to_string(claim.bytesPerValue) + " bytes per value) needs " + bytesText(claim.bytes())
        + " bytes of voxel data from byte " + std::to_string(offset);
}

/// @brief Stream @a claim.bytes() bytes of @a path from @a offset (through zlib, which reads
/// plain and gzip files alike), checking that they are all there, the stream is not
/// corrupt and, for float data, that every value is finite; with @a exact, that nothing
/// follows them.
void checkData(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
               bool exact = false)
{
    const std::uint64_t need = claim.bytes();
    gzFile f = gzopen(path.c_str(), "rb");
    if (!f) throw FormatError(where + ": cannot open its data file " + path);
    gzbuffer(f, 1 << 17);
    std::vector<unsigned char> buf(1 << 20);
    std::uint64_t skipped = 0, got = 0, nonFinite = 0, firstBad = 0;
    auto fail = [&](const std::string& what) {
        gzclose(f);
        throw FormatError(what);
    };
    while (skipped < offset) {
        const int n = gzread(f, buf.data(), unsigned(std::min<std::uint64_t>(buf.size(), offset - skipped)));
        if (n <= 0) break;
        skipped += std::uint64_t(n);
    }
    const size_t fb = size_t(claim.floatBytes);
    while (skipped == offset && got < need) {
        const int n = gzread(f, buf.data(), unsigned(std::min<std::uint64_t>(buf.size(), need - got)));
        if (n <= 0) break;
        // gzread returns less than asked only at the end of the data, so reads of a whole
        // number of values stay aligned to values.
        if (fb) {
            for (size_t i = 0; i + fb <= size_t(n); i += fb) {
                unsigned char v[8];
                std::memcpy(v, buf.data() + i, fb);
                if (claim.swap) std::reverse(v, v + fb);
                double x;
                if (fb == 4) {
                    float y;
                    std::memcpy(&y, v, 4);
                    x = y;
                } else {
                    std::memcpy(&x, v, 8);
                }
                if (!std::isfinite(x)) {
                    if (nonFinite++ == 0) firstBad = (got + i) / fb / claim.components;
                }
            }
        }
        got += std::uint64_t(n);
    }
    std::uint64_t extra = 0;
    if (exact && got == need) {
        for (int n; (n = gzread(f, buf.data(), unsigned(buf.size()))) > 0;) extra += std::uint64_t(n);
    }
    int err = Z_OK;
    const char* message = gzerror(f, &err);
    const std::string zmsg = message ? message : "";
    if (err != Z_OK && err != Z_STREAM_END) {
        fail(where + (err == Z_BUF_ERROR ? ": truncated" : ": corrupt") + " compressed data (" + zmsg + ") after "
             + std::to_string(skipped + got) + " bytes of header and voxel data");
    }
    if (skipped < offset) {
        fail(where + ": the voxel data start at byte " + std::to_string(offset) + ", past the end of " + path
             + " (" + std::to_string(skipped) + " bytes)");
    }
    if (got < need) {
        fail(where + ": truncated: the header " + needsText(claim, offset) + ", " + path + " holds " + std::to_string(got));
    }
    gzclose(f);
    if (extra > 0) {
        throw longerData(where, needsText(claim, offset), path + " holds", need + extra, need, nullptr);
    }
    if (nonFinite > 0) {
        throw FormatError(where + ": " + std::to_string(nonFinite) + " voxel values are NaN or infinite (the first at voxel "
            + std::to_string(firstBad) + " in file order): expected finite values");
    }
}

/// Check that @a path holds @a claim's bytes from @a offset, by its size (uncompressed data);
/// with a @a skipHint (no skip says where the voxels start: the hint names the field that
/// would), no more than them either.
void checkSize(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
               const char* skipHint = nullptr)
{
    const std::uint64_t size = fileSize(path, where);
    const std::uint64_t need = claim.bytes();
    if (offset > size || size - offset < need) {
        throw FormatError(where + ": truncated: the header " + needsText(claim, offset) + ", " + path + " has "
            + std::to_string(size) + " bytes in all");
    }
    if (skipHint && size - offset > need) {
        throw longerData(where, needsText(claim, offset), path + " holds", size - offset, need, skipHint);
    }
}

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

std::vector<std::uint64_t> positiveIntegers(const std::string& text, const std::string& what)
{
    std::vector<std::uint64_t> out;
    std::istringstream in(text);
    for (std::string tok; in >> tok;) {
        size_t used = 0;
        long long v = 0;
        try {
            v = std::stoll(tok, &used);
        } catch (const std::exception&) {
            used = 0;
        }
        if (used != tok.size() || v < 1) throw FormatError(what + ": expected whole numbers >= 1, got '" + text + "'");
        out.push_back(std::uint64_t(v));
    }
    return out;
}

/// Inflate a zlib or gzip stream of @a path from @a offset, checking it yields @a need bytes
/// (with a @a skipHint, as checkSize(), no more either: the whole stream is inflated).
void checkInflate(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                  const char* skipHint = nullptr)
{
    std::ifstream in(path, std::ios::binary);
    in.seekg(std::streamoff(offset));
    z_stream z{};
    if (inflateInit2(&z, 15 + 32) != Z_OK) throw FormatError(where + ": cannot start zlib");
    std::vector<unsigned char> src(1 << 16), dst(1 << 18);
    std::uint64_t out = 0;
    int rc = Z_OK;
    const bool exact = skipHint != nullptr;
    while ((out < need || exact) && rc != Z_STREAM_END) {
        if (z.avail_in == 0) {
            in.read(reinterpret_cast<char*>(src.data()), std::streamsize(src.size()));
            z.next_in = src.data();
            z.avail_in = unsigned(in.gcount());
            if (z.avail_in == 0) break;
        }
        z.next_out = dst.data();
        z.avail_out = unsigned(dst.size());
        rc = inflate(&z, Z_NO_FLUSH);
        out += dst.size() - z.avail_out;
        if (rc != Z_OK && rc != Z_STREAM_END) break;
    }
    inflateEnd(&z);
    if (rc != Z_OK && rc != Z_STREAM_END) {
        throw FormatError(where + ": corrupt compressed data (zlib error " + std::to_string(rc) + ") after "
            + std::to_string(out) + " bytes");
    }
    if (out < need) {
        throw FormatError(where + ": truncated: the header needs " + bytesText(need) + " bytes of voxel data, the compressed data hold "
            + std::to_string(out));
    }
    if (exact && out > need) {
        throw longerData(where, "needs " + bytesText(need) + " bytes of voxel data", "the compressed data hold", out, need, skipHint);
    }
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

/// @brief Count the values of an ascii (whitespace- or comma-separated numbers) or hex (two
/// digits per byte) NRRD encoding in @a path from @a offset, against @a claim.
void checkTextData(const std::string& path, std::uint64_t offset, const Claim& claim, bool hex, const std::string& where,
                   const char* skipHint)
{
    std::ifstream in(path, std::ios::binary);
    in.seekg(std::streamoff(offset));
    const std::uint64_t need = hex ? saturatingMul(claim.bytes(), 2) : claim.values();
    std::uint64_t got = 0;
    std::string token;
    auto endToken = [&] {
        if (token.empty()) return;
        char* end = nullptr;
        std::strtod(token.c_str(), &end);
        if (end != token.c_str() + token.size()) {
            throw FormatError(where + ": NRRD ascii data: expected a number, got '" + token + "' (value "
                + std::to_string(got) + ")");
        }
        ++got;
        token.clear();
    };
    for (int c; (c = in.get()) != EOF;) {
        if (hex) {
            if (std::isxdigit(c)) ++got;
            else if (!std::isspace(c)) {
                throw FormatError(where + ": NRRD hex data: expected hexadecimal digits, got '" + std::string(1, char(c))
                    + "' after " + std::to_string(got) + " digits");
            }
        } else if (std::isspace(c) || c == ',') {
            endToken();
        } else {
            token += char(c);
        }
    }
    endToken();
    const std::string unit = hex ? " hex digits" : " values";
    if (got < need) {
        throw FormatError(where + ": truncated: the header (" + claim.shape() + ") needs " + bytesText(need) + unit + ", "
            + path + " holds " + std::to_string(got));
    }
    if (skipHint && got > need) {
        throw longerData(where, "(" + claim.shape() + ") needs " + bytesText(need) + unit, path + " holds", got, need, skipHint);
    }
}

/// @brief Decompress the bzip2 stream of @a path from @a offset, giving each block of bytes
/// to @a sink (none: only count them); checks that it yields @a need bytes (with a
/// @a skipHint, no more either). @return the bytes it yields.
std::uint64_t inflateBzip2(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                           const char* skipHint, const std::function<void(const char*, size_t)>& sink)
{
    std::ifstream in(path, std::ios::binary);
    in.seekg(std::streamoff(offset));
    bz_stream z{};
    if (BZ2_bzDecompressInit(&z, 0, 0) != BZ_OK) throw FormatError(where + ": cannot start bzip2");
    std::vector<char> src(1 << 16), dst(1 << 18);
    std::uint64_t out = 0;
    int rc = BZ_OK;
    while ((out < need || skipHint) && rc != BZ_STREAM_END) {
        if (z.avail_in == 0) {
            in.read(src.data(), std::streamsize(src.size()));
            z.next_in = src.data();
            z.avail_in = unsigned(in.gcount());
            if (z.avail_in == 0) break;
        }
        z.next_out = dst.data();
        z.avail_out = unsigned(dst.size());
        rc = BZ2_bzDecompress(&z);
        const size_t n = dst.size() - z.avail_out;
        if (sink && n) sink(dst.data(), size_t(std::min<std::uint64_t>(n, need > out ? need - out : 0)));
        out += n;
        if (rc != BZ_OK && rc != BZ_STREAM_END) break;
    }
    BZ2_bzDecompressEnd(&z);
    if (rc != BZ_OK && rc != BZ_STREAM_END) {
        throw FormatError(where + ": corrupt bzip2 data (bzip2 error " + std::to_string(rc) + ") after " + std::to_string(out)
            + " bytes");
    }
    if (out < need) {
        throw FormatError(where + ": truncated: the header needs " + bytesText(need) + " bytes of voxel data, the bzip2 data hold "
            + std::to_string(out));
    }
    if (skipHint && out > need) {
        throw longerData(where, "needs " + bytesText(need) + " bytes of voxel data", "the bzip2 data hold", out, need, skipHint);
    }
    return out;
}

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
