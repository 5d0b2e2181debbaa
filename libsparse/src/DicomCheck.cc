#include "DicomCheck.h"
#include "ScanData.h"
#include "ScanHeaders.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Numbers.h>
#include <sparse/Resources.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <set>

namespace fs = std::filesystem;

namespace sparse::io::detail {

namespace {

std::string tagText(unsigned group, unsigned elem)
{
    char buf[16];
    std::snprintf(buf, sizeof buf, "(%04X,%04X)", group & 0xFFFF, elem & 0xFFFF);
    return buf;
}

/// The bytes of a file (read where asked: a multi-frame file need not fit in memory), or of a
/// buffer (an inflated data set).
class ByteSource
{
public:
    ByteSource(int fd, std::uint64_t size) : mFd(fd), mSize(size) {}
    explicit ByteSource(std::vector<unsigned char> bytes) : mBytes(std::move(bytes)), mSize(mBytes.size()) {}
    std::uint64_t size() const { return mSize; }
    /// @a n bytes at @a at into @a out; false when they are not all there.
    bool read(std::uint64_t at, void* out, size_t n) const
    {
        if (at > mSize || n > mSize - at) return false;
        if (mFd < 0) {
            std::memcpy(out, mBytes.data() + at, n);
            return true;
        }
        size_t got = 0;
        while (got < n) {
            const ssize_t r = ::pread(mFd, static_cast<char*>(out) + got, n - got, off_t(at + got));
            if (r < 0 && errno == EINTR) continue;
            if (r <= 0) return false;
            got += size_t(r);
        }
        return true;
    }

private:
    int mFd = -1;
    std::vector<unsigned char> mBytes;
    std::uint64_t mSize = 0;
};

struct Syntax
{
    bool explicitVr = true;
    bool bigEndian = false;
};

constexpr std::uint32_t kUndefined = 0xFFFFFFFFu;

bool isVr(const unsigned char* v)
{
    static const char* const kVrs[] = {"AE", "AS", "AT", "CS", "DA", "DS", "DT", "FL", "FD", "IS", "LO", "LT", "OB", "OD",
                                       "OF", "OL", "OV", "OW", "PN", "SH", "SL", "SQ", "SS", "ST", "SV", "TM", "UC", "UI",
                                       "UL", "UN", "UR", "US", "UT", "UV"};
    for (const char* k : kVrs) {
        if (v[0] == k[0] && v[1] == k[1]) return true;
    }
    return false;
}

/// VRs whose explicit encoding has 2 reserved bytes and a 4-byte length.
bool longVr(const char* v)
{
    static const char* const kLong[] = {"OB", "OD", "OF", "OL", "OV", "OW", "SQ", "SV", "UC", "UN", "UR", "UT", "UV"};
    for (const char* k : kLong) {
        if (v[0] == k[0] && v[1] == k[1]) return true;
    }
    return false;
}

struct Element
{
    unsigned group = 0, elem = 0;
    char vr[3] = {0, 0, 0};   ///< empty for implicit VR and for items
    std::uint32_t length = 0;
    std::uint64_t at = 0, valueAt = 0;
    bool is(unsigned g, unsigned e) const { return group == g && elem == e; }
};

/// Walks a data set, checking that every element fits in the bytes, and keeps the fields of
/// a DicomFile.
class Parser
{
public:
    Parser(const ByteSource& src, const std::string& path, DicomFile& out, const std::string& where = "")
        : mSrc(src), mPath(path), mOut(out), mWhere(where)
    {
    }

    std::uint16_t u16(const unsigned char* b, bool big) const
    {
        return big ? std::uint16_t(b[0] << 8 | b[1]) : std::uint16_t(b[1] << 8 | b[0]);
    }
    std::uint32_t u32(const unsigned char* b, bool big) const
    {
        return big ? std::uint32_t(b[0]) << 24 | std::uint32_t(b[1]) << 16 | std::uint32_t(b[2]) << 8 | b[3]
                   : std::uint32_t(b[3]) << 24 | std::uint32_t(b[2]) << 16 | std::uint32_t(b[1]) << 8 | b[0];
    }

    [[noreturn]] void truncated(const std::string& what) const
    {
        throw FormatError(mPath + ": truncated DICOM file" + mWhere + ": " + what + ", the file ends at byte "
            + std::to_string(mSrc.size()));
    }
    [[noreturn]] void corrupt(const std::string& what) const
    {
        throw FormatError(mPath + ": corrupt DICOM file" + mWhere + ": " + what);
    }

    /// Whether the element at @a pos starts with a valid explicit VR.
    bool explicitAt(std::uint64_t pos) const
    {
        unsigned char b[6];
        return mSrc.read(pos, b, 6) && isVr(b + 4);
    }

    Element header(std::uint64_t pos, const Syntax& s) const
    {
        unsigned char b[12];
        if (!mSrc.read(pos, b, 8)) truncated("an element starts at byte " + std::to_string(pos) + " and needs 8 bytes of header");
        Element e;
        e.at = pos;
        e.group = u16(b, s.bigEndian);
        e.elem = u16(b + 2, s.bigEndian);
        if (e.group == 0xFFFE || !s.explicitVr) {  // items and delimiters carry no VR
            e.length = u32(b + 4, s.bigEndian);
            e.valueAt = pos + 8;
            return e;
        }
        if (!isVr(b + 4)) {
            corrupt("element " + tagText(e.group, e.elem) + " at byte " + std::to_string(pos) + " has no valid VR (bytes "
                + std::to_string(b[4]) + " " + std::to_string(b[5]) + ")");
        }
        e.vr[0] = char(b[4]);
        e.vr[1] = char(b[5]);
        if (longVr(e.vr)) {
            if (!mSrc.read(pos, b, 12)) truncated("element " + tagText(e.group, e.elem) + " at byte " + std::to_string(pos) + " needs 12 bytes of header");
            e.length = u32(b + 8, s.bigEndian);
            e.valueAt = pos + 12;
        } else {
            e.length = u16(b + 6, s.bigEndian);
            e.valueAt = pos + 8;
        }
        return e;
    }

    /// The end of @a e's value; @throw when the file ends before it.
    std::uint64_t valueEnd(const Element& e) const
    {
        const std::uint64_t end = e.valueAt + e.length;
        if (end > mSrc.size()) {
            truncated("element " + tagText(e.group, e.elem) + " at byte " + std::to_string(e.at) + " holds " + std::to_string(e.length)
                + " bytes, to byte " + std::to_string(end));
        }
        return end;
    }

    /// The elements from @a pos: to the end of the bytes (@a top: the data set, up to its
    /// pixel data), or to an item delimiter (an item of undefined length). @return the byte after.
    std::uint64_t elements(std::uint64_t pos, const Syntax& s, int depth, bool top)
    {
        if (depth > 16) corrupt("sequences nested more than 16 deep at byte " + std::to_string(pos));
        while (true) {
            if (top && pos == mSrc.size()) {
                mOut.dataSetEnd = pos;
                return pos;
            }
            const Element e = header(pos, s);
            if (e.group == 0xFFFE) {
                if (!top && e.elem == 0xE00D) return e.valueAt;
                corrupt("unexpected item tag " + tagText(e.group, e.elem) + " at byte " + std::to_string(pos));
            }
            if (e.is(0x7FE0, 0x0010)) {
                const std::uint64_t end = pixelData(e, s, top);
                if (top) return pos;  // what follows the pixels is GDCM's to read (padding, signatures)
                pos = end;            // an icon's pixels
                continue;
            }
            if (e.length == kUndefined) {
                const bool sq = !s.explicitVr || (e.vr[0] == 'S' && e.vr[1] == 'Q');
                const bool un = s.explicitVr && e.vr[0] == 'U' && e.vr[1] == 'N';
                if (!sq && !un) {
                    corrupt("element " + tagText(e.group, e.elem) + " at byte " + std::to_string(pos) + " of VR " + e.vr
                        + " has an undefined length");
                }
                // A UN of undefined length is a sequence in implicit little endian.
                pos = sequence(e.valueAt, un ? Syntax{false, false} : s, depth + 1);
                continue;
            }
            const std::uint64_t end = valueEnd(e);
            if (top) keep(e, s);
            pos = end;
        }
    }

    /// The items of a sequence of undefined length from @a pos. @return the byte after its delimiter.
    std::uint64_t sequence(std::uint64_t pos, const Syntax& s, int depth)
    {
        if (depth > 16) corrupt("sequences nested more than 16 deep at byte " + std::to_string(pos));
        while (true) {
            const Element e = header(pos, Syntax{false, s.bigEndian});
            if (e.group != 0xFFFE || (e.elem != 0xE000 && e.elem != 0xE0DD)) {
                corrupt("expected an item (FFFE,E000) or the end of a sequence (FFFE,E0DD) at byte " + std::to_string(pos) + ", got "
                    + tagText(e.group, e.elem));
            }
            if (e.elem == 0xE0DD) return e.valueAt;
            pos = e.length == kUndefined ? elements(e.valueAt, s, depth + 1, false) : valueEnd(e);
        }
    }

    /// The pixel data element @a e (kept in the DicomFile when @a keepIt). @return the byte after it.
    std::uint64_t pixelData(const Element& e, const Syntax& s, bool keepIt)
    {
        if (keepIt) mOut.hasPixels = true;
        if (e.length != kUndefined) {
            const std::uint64_t end = valueEnd(e);
            if (keepIt) mOut.pixelBytes = end - e.valueAt;
            return end;
        }
        // Encapsulated (compressed) pixels: fragments, each of a defined length, then a delimiter.
        if (keepIt) mOut.encapsulated = true;
        std::uint64_t pos = e.valueAt;
        while (true) {
            const Element f = header(pos, Syntax{false, s.bigEndian});
            if (f.group != 0xFFFE || (f.elem != 0xE000 && f.elem != 0xE0DD)) {
                corrupt("expected a pixel data fragment (FFFE,E000) at byte " + std::to_string(pos) + ", got " + tagText(f.group, f.elem));
            }
            if (f.elem == 0xE0DD) return f.valueAt;
            if (f.length == kUndefined) corrupt("a pixel data fragment at byte " + std::to_string(pos) + " has an undefined length");
            pos = valueEnd(f);
        }
    }

    std::string text(const Element& e) const
    {
        std::string v(std::min<std::uint32_t>(e.length, 1024), '\0');
        if (!mSrc.read(e.valueAt, v.data(), v.size())) return "";
        while (!v.empty() && (v.back() == ' ' || v.back() == '\0')) v.pop_back();
        const size_t first = v.find_first_not_of(' ');
        return first == std::string::npos ? "" : v.substr(first);
    }

    int uint16(const Element& e, const Syntax& s) const
    {
        unsigned char b[2];
        if (e.length < 2 || !mSrc.read(e.valueAt, b, 2)) return -1;
        return u16(b, s.bigEndian);
    }

    void keep(const Element& e, const Syntax& s)
    {
        switch ((e.group << 16) | e.elem) {
        case 0x00080016: mOut.sopClassUid = text(e); break;
        case 0x00080018: mOut.sopInstanceUid = text(e); break;
        case 0x0020000E: mOut.seriesUid = text(e); break;
        case 0x00200013: instanceNumber = text(e); break;
        case 0x00200032: position = text(e); break;
        case 0x00200037: orientation = text(e); break;
        case 0x00280030: spacing = text(e); break;
        case 0x00280008: frames = text(e); break;
        case 0x00280010: mOut.rows = uint16(e, s); break;
        case 0x00280011: mOut.columns = uint16(e, s); break;
        case 0x00280100: mOut.bitsAllocated = uint16(e, s); break;
        case 0x00280002: mOut.samplesPerPixel = uint16(e, s); break;
        default: break;
        }
    }

    std::optional<std::string> instanceNumber, position, orientation, spacing, frames;

private:
    const ByteSource& mSrc;
    const std::string& mPath;
    DicomFile& mOut;
    std::string mWhere;
};

/// The numbers of a DICOM multi-valued decimal string ("0.5\0.5"); nothing unless there are @a n.
template<size_t N>
std::optional<std::array<double, N>> numbers(const std::string& text)
{
    std::array<double, N> out{};
    size_t at = 0, i = 0;
    while (true) {
        const size_t bs = text.find('\\', at);
        if (i == N) return std::nullopt;
        const std::optional<double> v = parseNumber(trim(text.substr(at, bs == std::string::npos ? std::string::npos : bs - at)));
        if (!v) return std::nullopt;
        out[i++] = *v;
        if (bs == std::string::npos) break;
        at = bs + 1;
    }
    if (i != N) return std::nullopt;
    return out;
}

/// The DICOM fields of @a f, checked: @throw FormatError naming the field.
void checkFields(DicomFile& f, Parser& p)
{
    if (!f.hasPixels) return;  // not an image (a DICOMDIR, a report): not read
    const std::string& path = f.path;
    auto field = [&](const char* name, const char* tag, const std::string& value, const char* expected) {
        return FormatError(path + ": DICOM " + name + " " + tag + " is '" + value + "': expected " + expected);
    };
    if (p.position) {
        f.position = numbers<3>(*p.position);
        if (!f.position) throw field("ImagePositionPatient", "(0020,0032)", *p.position, "three numbers (x\\y\\z, mm)");
    }
    if (p.orientation) {
        f.orientation = numbers<6>(*p.orientation);
        if (!f.orientation) throw field("ImageOrientationPatient", "(0020,0037)", *p.orientation, "six numbers (two direction cosines)");
        const auto& o = *f.orientation;
        const double lr = std::sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2]), lc = std::sqrt(o[3] * o[3] + o[4] * o[4] + o[5] * o[5]);
        const double dot = o[0] * o[3] + o[1] * o[4] + o[2] * o[5];
        if (std::abs(lr - 1.0) > 1e-2 || std::abs(lc - 1.0) > 1e-2 || std::abs(dot) > 1e-2) {
            throw field("ImageOrientationPatient", "(0020,0037)", *p.orientation, "two orthogonal unit vectors (the row and column directions)");
        }
    }
    if (p.spacing) {
        f.pixelSpacing = numbers<2>(*p.spacing);
        if (!f.pixelSpacing || !((*f.pixelSpacing)[0] > 0.0) || !((*f.pixelSpacing)[1] > 0.0)) {
            throw field("PixelSpacing", "(0028,0030)", *p.spacing, "two positive numbers (row\\column spacing, mm)");
        }
    }
    if (p.instanceNumber) {
        const std::optional<double> n = parseNumber(*p.instanceNumber);
        if (n && *n == std::floor(*n) && std::abs(*n) < 1e15) f.instanceNumber = (long long)(*n);
    }
    if (p.frames) {
        const std::optional<double> n = parseNumber(*p.frames);
        if (!n || *n < 1 || *n != std::floor(*n) || *n > double(1u << 20)) {
            throw field("NumberOfFrames", "(0028,0008)", *p.frames, "a whole number >= 1");
        }
        f.frames = std::uint64_t(*n);
    }
    if (f.rows <= 0 || f.columns <= 0) {
        throw FormatError(path + ": DICOM image of " + std::to_string(std::max(f.rows, 0)) + " rows and "
            + std::to_string(std::max(f.columns, 0)) + " columns (0028,0010/0011): expected at least 1 of each");
    }
    const int bits = f.bitsAllocated;
    if (bits != 1 && bits != 8 && bits != 16 && bits != 32 && bits != 64) {
        throw FormatError(path + ": DICOM BitsAllocated (0028,0100) is " + std::to_string(bits) + ": expected 1, 8, 16, 32 or 64");
    }
    if (f.samplesPerPixel != 1 && f.samplesPerPixel != 3) {
        throw FormatError(path + ": DICOM SamplesPerPixel (0028,0002) is " + std::to_string(f.samplesPerPixel) + ": expected 1 or 3");
    }
    if (f.encapsulated) return;
    const std::uint64_t values = saturatingMul(saturatingMul(std::uint64_t(f.rows) * std::uint64_t(f.columns), std::uint64_t(f.samplesPerPixel)), f.frames);
    const std::uint64_t need = bits == 1 ? (values + 7) / 8 : saturatingMul(values, std::uint64_t(bits / 8));
    if (f.pixelBytes < need) {
        throw FormatError(path + ": truncated DICOM pixel data: " + std::to_string(f.columns) + "x" + std::to_string(f.rows)
            + (f.frames > 1 ? "x" + std::to_string(f.frames) + " frames" : std::string(" pixels")) + " of " + std::to_string(bits)
            + " bits" + (f.samplesPerPixel > 1 ? " x 3 samples" : "") + " need " + std::to_string(need)
            + " bytes, the pixel data element (7FE0,0010) holds " + std::to_string(f.pixelBytes));
    }
}

/// Inflate the raw deflate stream of @a src from @a at (a deflated data set), within the budget.
std::vector<unsigned char> inflateDataSet(const ByteSource& src, std::uint64_t at, const std::string& path)
{
    z_stream z{};
    if (inflateInit2(&z, -15) != Z_OK) throw FormatError(path + ": cannot inflate the deflated DICOM data set");
    std::vector<unsigned char> out, in(1 << 16);
    int rc = Z_OK;
    while (rc != Z_STREAM_END) {
        const size_t n = size_t(std::min<std::uint64_t>(in.size(), src.size() - std::min(at, src.size())));
        if (n == 0) break;
        src.read(at, in.data(), n);
        at += n;
        z.next_in = in.data();
        z.avail_in = uInt(n);
        while (z.avail_in > 0 && rc != Z_STREAM_END) {
            const size_t before = out.size();
            out.resize(before + (1 << 16));
            checkMemory(path + ": the deflated DICOM data set", out.size());
            z.next_out = out.data() + before;
            z.avail_out = 1 << 16;
            rc = inflate(&z, Z_NO_FLUSH);
            out.resize(before + (1 << 16) - z.avail_out);
            if (rc != Z_OK && rc != Z_STREAM_END && rc != Z_BUF_ERROR) {
                inflateEnd(&z);
                throw FormatError(path + ": corrupt DICOM file: the deflated data set cannot be inflated ("
                    + std::string(z.msg ? z.msg : "zlib error") + ")");
            }
        }
    }
    inflateEnd(&z);
    if (rc != Z_STREAM_END) throw FormatError(path + ": truncated DICOM file: the deflated data set ends early");
    return out;
}

/// Closes a file descriptor.
struct Fd
{
    int fd = -1;
    ~Fd()
    {
        if (fd >= 0) ::close(fd);
    }
};

} // namespace

std::optional<DicomFile> readDicomFile(const std::string& path)
{
    Fd fd;
    fd.fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd.fd < 0) throw IoError(path + ": cannot open: " + std::strerror(errno));
    struct stat st;
    if (::fstat(fd.fd, &st) != 0 || !S_ISREG(st.st_mode)) throw IoError(path + ": not a regular file");
    const ByteSource src(fd.fd, std::uint64_t(st.st_size));

    DicomFile f;
    f.path = path;
    // Part 10: a 128-byte preamble, "DICM", the meta header (group 0002, explicit little
    // endian). GDCM also reads a bare data set (no preamble) that starts with group 0002 or 0008.
    std::uint64_t pos = 0;
    unsigned char b[8] = {};
    if (src.read(128, b, 4) && std::memcmp(b, "DICM", 4) == 0) {
        pos = 132;
    } else {
        const bool group = src.read(0, b, 8) && (b[0] == 2 || b[0] == 8) && b[1] == 0;
        const std::uint32_t implicitLength = std::uint32_t(b[7]) << 24 | std::uint32_t(b[6]) << 16 | std::uint32_t(b[5]) << 8 | b[4];
        if (!group || !(isVr(b + 4) || implicitLength <= src.size())) return std::nullopt;
    }
    DicomFile meta;
    Parser metaParser(src, path, meta, " (meta header)");
    if (src.read(pos, b, 2) && b[0] == 2 && b[1] == 0) {
        const Syntax ms{metaParser.explicitAt(pos), false};
        while (true) {
            unsigned char g[2];
            if (!src.read(pos, g, 2) || g[0] != 2 || g[1] != 0) break;
            const Element e = metaParser.header(pos, ms);
            if (e.length == kUndefined) metaParser.corrupt("element " + tagText(e.group, e.elem) + " has an undefined length");
            const std::uint64_t end = metaParser.valueEnd(e);
            if (e.is(0x0002, 0x0010)) f.transferSyntax = metaParser.text(e);
            if (e.is(0x0002, 0x0002)) meta.sopClassUid = metaParser.text(e);
            pos = end;
        }
    }
    Syntax s;
    const std::string& ts = f.transferSyntax;
    if (ts == "1.2.840.10008.1.2") s.explicitVr = false;
    if (ts == "1.2.840.10008.1.2.2") s.bigEndian = true;
    if (ts == "1.2.840.10008.1.2.1.99") {
        const ByteSource inflated(inflateDataSet(src, pos, path));
        Parser p(inflated, path, f, " (inflated data set)");
        p.elements(0, s, 0, true);
        if (f.sopClassUid.empty()) f.sopClassUid = meta.sopClassUid;
        checkFields(f, p);
        return f;
    }
    Parser p(src, path, f);
    // A data set that is not in the syntax the header says (GDCM reads such files too).
    if (pos < src.size()) {
        const bool looksExplicit = p.explicitAt(pos);
        if (ts.empty() || (s.explicitVr && !looksExplicit)) s.explicitVr = looksExplicit;
    }
    if (pos < src.size()) p.elements(pos, s, 0, true);
    else f.dataSetEnd = pos;
    if (f.sopClassUid.empty()) f.sopClassUid = meta.sopClassUid;
    checkFields(f, p);
    return f;
}

// --- the folder ---------------------------------------------------------------------------

namespace {

std::string names(const std::vector<std::string>& list, size_t most = 3)
{
    std::string out;
    for (size_t i = 0; i < list.size() && i < most; ++i) out += (i ? ", " : "") + list[i];
    if (list.size() > most) out += ", ...";
    return out;
}

std::string extensionOf(const std::string& name)
{
    const std::string ext = fs::path(name).extension().string();
    return lower(ext);
}

} // namespace

std::string DicomFolder::whyNoSeries() const
{
    if (!series.empty()) return "";
    std::string why;
    if (!scanFiles.empty()) {
        why = "it holds " + std::to_string(scanFiles.size()) + " scan file" + (scanFiles.size() > 1 ? "s" : "") + " (" + names(scanFiles)
            + "), not DICOM: give the file, not its folder";
    } else if (!nonImages.empty()) {
        why = "its " + std::to_string(nonImages.size()) + " DICOM file" + (nonImages.size() > 1 ? "s hold" : " holds")
            + " no image (no pixel data: " + names(nonImages) + ")";
    } else if (!otherFiles.empty()) {
        why = "none of its " + std::to_string(otherFiles.size()) + " file" + (otherFiles.size() > 1 ? "s is" : " is") + " DICOM ("
            + names(otherFiles) + ")";
    } else if (!folders.empty()) {
        why = "it holds only folders (" + names(folders) + "): give the folder of one series";
    } else {
        why = "it is empty";
    }
    if (!folders.empty() && why.find("folders") == std::string::npos) why += "; its subfolders (" + names(folders) + ") are not read";
    return why;
}

std::string DicomFolder::seriesList() const
{
    std::string out;
    for (const auto& s : series) {
        out += (out.empty() ? "" : ", ") + (s.uid.empty() ? std::string("(no SeriesInstanceUID)") : s.uid) + " ("
            + std::to_string(s.files.size()) + (s.files.size() == 1 ? " file)" : " files)");
    }
    return out;
}

DicomFolder scanDicomFolder(const std::string& dir)
{
    std::vector<fs::directory_entry> entries;
    std::error_code ec;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) entries.push_back(*it);
    if (ec) throw IoError(dir + ": cannot list the folder: " + ec.message());
    std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) { return a.path().filename() < b.path().filename(); });

    DicomFolder out;
    std::map<std::string, size_t> seriesIndex;
    struct Unread
    {
        std::string path, name, why;
    };
    std::vector<Unread> unread;  // files that are not DICOM or cannot be read: judged by their names below
    std::set<std::string> imageExtensions, imageClasses;
    std::vector<DicomFile> withoutPixels;
    for (const auto& e : entries) {
        const std::string name = e.path().filename().string(), path = e.path().string();
        if (name.empty() || name[0] == '.') continue;  // hidden (.DS_Store)
        std::error_code sec;
        const fs::file_status st = fs::status(e.path(), sec);
        if (fs::is_directory(st)) {
            out.folders.push_back(name);
            continue;
        }
        if (sec || !fs::is_regular_file(st)) {
            const bool dangling = fs::is_symlink(fs::symlink_status(e.path(), sec));
            unread.push_back({path, name, dangling && !fs::exists(st) ? "a link to a missing file" : "not a regular file"});
            continue;
        }
        std::optional<DicomFile> f;
        try {
            f = readDicomFile(path);
        } catch (const IoError& err) {
            unread.push_back({path, name, std::string("cannot be read (") + err.what() + ")"});
            continue;
        }
        if (!f) {
            unread.push_back({path, name, "not a DICOM file (no 'DICM' at byte 128, nor a data set at byte 0)"});
            continue;
        }
        if (!f->hasPixels) {
            withoutPixels.push_back(std::move(*f));
            continue;
        }
        imageExtensions.insert(extensionOf(name));
        imageClasses.insert(f->sopClassUid);
        const auto [it, fresh] = seriesIndex.emplace(f->seriesUid, out.series.size());
        if (fresh) out.series.push_back({f->seriesUid, {}});
        out.series[it->second].files.push_back(std::move(*f));
    }
    size_t images = 0;
    for (const auto& s : out.series) images += s.files.size();
    // A DICOM file without pixel data that looks like a slice is one cut short at an element's end.
    for (const DicomFile& f : withoutPixels) {
        const std::string name = fs::path(f.path).filename().string();
        const bool slice = f.rows > 0 || f.columns > 0 || f.sopClassUid.empty() || imageClasses.count(f.sopClassUid)
            || (!f.seriesUid.empty() && seriesIndex.count(f.seriesUid));
        if (slice) {
            unread.push_back({f.path, name, "a DICOM file without pixel data (7FE0,0010): its data set ends at byte "
                                                + std::to_string(f.dataSetEnd) + " (truncated?)"});
        } else {
            out.nonImages.push_back(name);
        }
    }
    for (const Unread& u : unread) {
        const std::string ext = extensionOf(u.name);
        const bool dicomName = ext == ".dcm" || ext == ".dicom" || ext == ".ima" || ext == ".dic";
        if (dicomName || imageExtensions.count(ext)) {
            throw FormatError(u.path + ": " + u.why + ", among " + std::to_string(images) + " DICOM image" + (images == 1 ? "" : "s")
                + " named alike in " + dir + ": a damaged or missing slice? (remove it, or read a folder of the series alone)");
        }
        out.otherFiles.push_back(u.name);
        if (scanFormat(u.name) != ScanFormat::Unknown) out.scanFiles.push_back(u.name);
    }
    return out;
}

std::vector<std::string> checkDicomSeries(const std::string& dir, const std::vector<DicomFile>& files)
{
    std::vector<std::string> paths;
    if (files.empty()) throw FormatError(dir + ": the DICOM series holds no image");
    const DicomFile& first = files.front();
    std::uint64_t slices = 0;
    for (const DicomFile& f : files) slices += f.frames;
    // The volume ITK will allocate (its buffer of floats, sparse's copy), before it does.
    checkMemory(dir + ": a " + std::to_string(first.columns) + "x" + std::to_string(first.rows) + "x" + std::to_string(slices)
                    + " DICOM series",
                saturatingMul(saturatingMul(std::uint64_t(first.rows) * std::uint64_t(first.columns), slices),
                              std::uint64_t(8 + std::max(1, first.bitsAllocated / 8)) * std::uint64_t(first.samplesPerPixel)));
    if (files.size() == 1) return {first.path};

    std::map<std::string, const DicomFile*> byUid;
    for (const DicomFile& f : files) {
        if (f.frames > 1) {
            throw FormatError(f.path + ": a DICOM file of " + std::to_string(f.frames) + " frames in a series of " + std::to_string(files.size())
                + " files: expected one volume, in one file or in single-frame slices");
        }
        if (f.rows != first.rows || f.columns != first.columns) {
            throw FormatError(f.path + ": a slice of " + std::to_string(f.columns) + "x" + std::to_string(f.rows) + " pixels, "
                + first.path + " has " + std::to_string(first.columns) + "x" + std::to_string(first.rows)
                + ": one series must hold slices of one size");
        }
        if (!f.sopInstanceUid.empty()) {
            const auto [it, fresh] = byUid.emplace(f.sopInstanceUid, &f);
            if (!fresh) {
                throw FormatError(f.path + ": a copy of " + it->second->path + " (the same SOPInstanceUID " + f.sopInstanceUid
                    + "): one slice twice; remove one");
            }
        }
        if (f.pixelSpacing.has_value() != first.pixelSpacing.has_value()
            || (f.pixelSpacing && (std::abs((*f.pixelSpacing)[0] - (*first.pixelSpacing)[0]) > 1e-3 * (*first.pixelSpacing)[0]
                                   || std::abs((*f.pixelSpacing)[1] - (*first.pixelSpacing)[1]) > 1e-3 * (*first.pixelSpacing)[1]))) {
            auto text = [](const DicomFile& d) {
                return d.pixelSpacing ? formatNumber((*d.pixelSpacing)[0]) + "\\" + formatNumber((*d.pixelSpacing)[1]) : std::string("none");
            };
            throw FormatError(f.path + ": PixelSpacing (0028,0030) " + text(f) + ", " + first.path + " has " + text(first)
                + ": one series must hold slices of one pixel spacing");
        }
    }
    bool anyGeometry = false, allGeometry = true;
    for (const DicomFile& f : files) {
        const bool has = f.position && f.orientation;
        anyGeometry |= has;
        allGeometry &= has;
    }
    if (!anyGeometry) {
        // Nothing says where the slices are: their InstanceNumber orders them, as GDCM does.
        std::vector<const DicomFile*> order;
        for (const DicomFile& f : files) order.push_back(&f);
        std::stable_sort(order.begin(), order.end(), [](const DicomFile* a, const DicomFile* b) {
            return a->instanceNumber.value_or(0) < b->instanceNumber.value_or(0);
        });
        for (const DicomFile* f : order) paths.push_back(f->path);
        return paths;
    }
    if (!allGeometry) {
        for (const DicomFile& f : files) {
            if (!(f.position && f.orientation)) {
                throw FormatError(f.path + ": a slice without " + std::string(f.position ? "ImageOrientationPatient (0020,0037)" : "ImagePositionPatient (0020,0032)")
                    + ", in a series whose other slices have one: its place in the stack is unknown");
            }
        }
    }
    const DicomFile* ref = &first;
    const auto& o = *ref->orientation;
    const double row[3] = {o[0], o[1], o[2]}, col[3] = {o[3], o[4], o[5]};
    double normal[3] = {row[1] * col[2] - row[2] * col[1], row[2] * col[0] - row[0] * col[2], row[0] * col[1] - row[1] * col[0]};
    const double nl = std::sqrt(normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2]);
    for (double& v : normal) v /= nl;
    auto orientationText = [](const std::array<double, 6>& v) {
        std::string s;
        for (double x : v) s += (s.empty() ? "" : "\\") + formatNumber(x);
        return s;
    };
    struct Slice
    {
        const DicomFile* file;
        double along;
    };
    std::vector<Slice> stack;
    for (const DicomFile& f : files) {
        for (int i = 0; i < 6; ++i) {
            if (std::abs((*f.orientation)[size_t(i)] - o[size_t(i)]) > 1e-3) {
                throw FormatError(f.path + ": a tilted slice: its ImageOrientationPatient (0020,0037) is " + orientationText(*f.orientation)
                    + ", " + ref->path + "'s " + orientationText(o) + ": one series must hold parallel slices");
            }
        }
        const auto& p = *f.position;
        stack.push_back({&f, p[0] * normal[0] + p[1] * normal[1] + p[2] * normal[2]});
    }
    std::stable_sort(stack.begin(), stack.end(), [](const Slice& a, const Slice& b) { return a.along < b.along; });
    // Every slice on the line through the first along the normal (a sheared stack, as a
    // gantry tilt gives, would be read as an upright one).
    const auto& p0 = *stack.front().file->position;
    const double pixel = first.pixelSpacing ? std::min((*first.pixelSpacing)[0], (*first.pixelSpacing)[1]) : 1.0;
    for (const Slice& s : stack) {
        const auto& p = *s.file->position;
        double off2 = 0.0;
        for (int a = 0; a < 3; ++a) {
            const double d = p[size_t(a)] - p0[size_t(a)] - (s.along - stack.front().along) * normal[a];
            off2 += d * d;
        }
        if (std::sqrt(off2) > std::max(0.01, 0.05 * pixel)) {
            throw FormatError(s.file->path + ": a slice off the stack: its ImagePositionPatient (0020,0032) is " + formatNumber(std::sqrt(off2))
                + " mm across the slices' normal from " + stack.front().file->path
                + "'s: the slices must lie along their normal (a sheared or gantry-tilted series is not read)");
        }
    }
    std::vector<double> steps;
    for (size_t i = 1; i < stack.size(); ++i) {
        const double step = stack[i].along - stack[i - 1].along;
        if (step < 1e-3) {
            throw FormatError(stack[i].file->path + ": at the same position as " + stack[i - 1].file->path + " (" + formatNumber(stack[i].along)
                + " mm along the slices' normal): two slices of one place (a copy, or a second volume, echo or time point in one series)");
        }
        steps.push_back(step);
    }
    std::vector<double> sorted = steps;
    std::nth_element(sorted.begin(), sorted.begin() + long(sorted.size() / 2), sorted.end());
    const double typical = sorted[sorted.size() / 2];
    for (size_t i = 0; i < steps.size(); ++i) {
        if (std::abs(steps[i] - typical) > std::max(0.01, 0.02 * typical)) {
            throw FormatError(stack[i].file->path + " and " + stack[i + 1].file->path + " are " + formatNumber(steps[i]) + " mm apart, the series' other slices "
                + formatNumber(typical) + " mm: " + (steps[i] > typical ? "a slice is missing between them" : "uneven slice spacing")
                + " (expected evenly spaced slices)");
        }
    }
    for (const Slice& s : stack) paths.push_back(s.file->path);
    return paths;
}

} // namespace sparse::io::detail
