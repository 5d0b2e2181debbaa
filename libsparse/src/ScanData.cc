#include "ScanData.h"

#include <bzlib.h>
#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

namespace fs = std::filesystem;

namespace sparse::io::detail {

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


std::string bytesText(std::uint64_t n)
{
    return n == std::numeric_limits<std::uint64_t>::max() ? std::string("more than 2^64") : std::to_string(n);
}

FormatError longerData(const std::string& where, const std::string& needs, const std::string& holder, std::uint64_t holds,
                       std::uint64_t need, const char* skipHint, bool atLeast)
{
    const std::string least = atLeast ? "at least " : "";
    return FormatError(where + ": the size of the data does not equal the product of the dimensions: the header " + needs
        + ", " + holder + " " + least + std::to_string(holds) + " (" + least + std::to_string(holds - need) + " more"
        + (skipHint ? std::string("; ") + skipHint + " says where the voxels start" : std::string()) + ")");
}

std::string needsText(const Claim& claim, std::uint64_t offset)
{
    return "(" + claim.shape() + ", " + std::to_string(claim.bytesPerValue) + " bytes per value) needs " + bytesText(claim.bytes())
        + " bytes of voxel data from byte " + std::to_string(offset);
}

namespace {

/// What the float values of a stream hold beside finite numbers of float range.
struct FloatScan
{
    std::uint64_t nan = 0, infinite = 0, beyond = 0;
    std::uint64_t firstInfinite = 0, firstBeyond = 0;  ///< voxels, in file order
    double beyondValue = 0.0;

    void add(const unsigned char* bytes, size_t n, const Claim& claim, std::uint64_t firstValue)
    {
        const size_t fb = size_t(claim.floatBytes);
        for (size_t i = 0; i + fb <= n; i += fb) {
            unsigned char v[8];
            std::memcpy(v, bytes + i, fb);
            if (claim.swap) std::reverse(v, v + fb);
            double x;
            if (fb == 4) {
                float y;
                std::memcpy(&y, v, 4);
                x = y;
            } else {
                std::memcpy(&x, v, 8);
            }
            if (std::isnan(x)) {
                ++nan;
            } else if (std::isinf(x)) {
                if (infinite++ == 0) firstInfinite = (firstValue + i / fb) / claim.components;
            } else if (std::abs(x) > double(std::numeric_limits<float>::max())) {
                if (beyond++ == 0) {
                    firstBeyond = (firstValue + i / fb) / claim.components;
                    beyondValue = x;
                }
            }
        }
    }
};

} // namespace

std::uint64_t checkData(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
                        bool exact)
{
    const std::uint64_t need = claim.bytes();
    gzFile f = gzopen(path.c_str(), "rb");
    if (!f) throw FormatError(where + ": cannot open its data file " + path);
    gzbuffer(f, 1 << 17);
    std::vector<unsigned char> buf(1 << 20);
    std::uint64_t skipped = 0, got = 0;
    FloatScan floats;
    auto fail = [&](const std::string& what) {
        gzclose(f);
        throw FormatError(what);
    };
    while (skipped < offset) {
        const int n = gzread(f, buf.data(), unsigned(std::min<std::uint64_t>(buf.size(), offset - skipped)));
        if (n <= 0) break;
        skipped += std::uint64_t(n);
    }
    while (skipped == offset && got < need) {
        const int n = gzread(f, buf.data(), unsigned(std::min<std::uint64_t>(buf.size(), need - got)));
        if (n <= 0) break;
        // gzread returns less than asked only at the end of the data, so reads of a whole
        // number of values stay aligned to values.
        if (claim.floatBytes) floats.add(buf.data(), size_t(n), claim, got / std::uint64_t(claim.floatBytes));
        got += std::uint64_t(n);
    }
    // What follows the data: a plain file's size says it; a compressed stream is inflated a
    // little way (kTailProbeBytes), never to its end, which can be gigabytes of zeros away.
    std::uint64_t extra = 0;
    bool atLeast = false;
    if (exact && got == need) {
        if (gzdirect(f)) {
            std::error_code ec;
            const std::uint64_t size = fs::file_size(path, ec);
            if (!ec && size > offset + need) extra = size - offset - need;
        } else {
            const int n = gzread(f, buf.data(), unsigned(std::min<std::uint64_t>(buf.size(), kTailProbeBytes)));
            if (n > 0) extra = std::uint64_t(n);
            atLeast = extra == std::min<std::uint64_t>(buf.size(), kTailProbeBytes);
        }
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
        throw longerData(where, needsText(claim, offset), path + " holds", need + extra, need, nullptr, atLeast);
    }
    if (floats.infinite > 0) {
        throw FormatError(where + ": " + std::to_string(floats.infinite) + " voxel values are infinite (the first at voxel "
            + std::to_string(floats.firstInfinite) + " in file order): expected finite values (NaN reads as no data)");
    }
    if (floats.beyond > 0) {
        throw FormatError(where + ": " + std::to_string(floats.beyond) + " float64 voxel values are beyond float range (the first, "
            + formatNumber(floats.beyondValue) + ", at voxel " + std::to_string(floats.firstBeyond)
            + " in file order): expected magnitudes up to " + formatNumber(std::numeric_limits<float>::max())
            + " (sparse stores voxels as float32)");
    }
    return floats.nan;
}

void checkSize(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
               const char* skipHint)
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

namespace {

/// The bytes of a compressed stream in a file, read in blocks, with room to look ahead at the
/// start of a next member (gzip) or stream (bzip2) after one ends.
template<typename Char>
struct StreamInput
{
    std::ifstream in;
    std::vector<Char> buf = std::vector<Char>(1 << 16);

    StreamInput(const std::string& path, std::uint64_t offset)
        : in(path, std::ios::binary)
    {
        in.seekg(std::streamoff(offset));
    }
    /// Make at least @a k bytes available at @a next (@a avail of them are), as far as the file has them.
    template<typename Next, typename Avail>
    void fill(Next& next, Avail& avail, size_t k)
    {
        if (avail >= k || !in) return;
        if (avail > 0) std::memmove(buf.data(), next, avail);
        in.read(reinterpret_cast<char*>(buf.data()) + avail, std::streamsize(buf.size() - avail));
        next = buf.data();
        avail = Avail(avail + size_t(in.gcount()));
    }
};

} // namespace

void checkInflate(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                  const char* skipHint)
{
    StreamInput<unsigned char> src(path, offset);
    z_stream z{};
    if (inflateInit2(&z, 15 + 32) != Z_OK) throw FormatError(where + ": cannot start zlib");
    std::vector<unsigned char> dst(1 << 18);
    std::uint64_t out = 0;
    int rc = Z_OK;
    const bool exact = skipHint != nullptr;
    bool ended = false;  // the last member ended, and nothing but non-gzip bytes follows
    while (out < need || (exact && out - need < kTailProbeBytes)) {
        if (rc == Z_STREAM_END) {
            // Another gzip member may follow (gzip -c a b > c): read it as more of the stream.
            src.fill(z.next_in, z.avail_in, 2);
            if (z.avail_in < 2 || z.next_in[0] != 0x1f || z.next_in[1] != 0x8b) {
                ended = true;
                break;
            }
            inflateReset(&z);
            rc = Z_OK;
        }
        src.fill(z.next_in, z.avail_in, 1);
        if (z.avail_in == 0) break;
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
        throw longerData(where, "needs " + bytesText(need) + " bytes of voxel data", "the compressed data hold", out, need, skipHint, !ended);
    }
}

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

std::uint64_t inflateBzip2(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                           const char* skipHint, const std::function<void(const char*, size_t)>& sink)
{
    StreamInput<char> src(path, offset);
    bz_stream z{};
    if (BZ2_bzDecompressInit(&z, 0, 0) != BZ_OK) throw FormatError(where + ": cannot start bzip2");
    std::vector<char> dst(1 << 18);
    std::uint64_t out = 0;
    int rc = BZ_OK;
    bool ended = false;  // the last stream ended, and nothing but non-bzip2 bytes follows
    while (out < need || (skipHint && out - need < kTailProbeBytes)) {
        if (rc == BZ_STREAM_END) {
            // pbzip2 and lbzip2 write several streams one after another: each is more of the data.
            src.fill(z.next_in, z.avail_in, 3);
            if (z.avail_in < 3 || std::memcmp(z.next_in, "BZh", 3) != 0) {
                ended = true;
                break;
            }
            char* next = z.next_in;
            const unsigned avail = z.avail_in;
            BZ2_bzDecompressEnd(&z);
            z = bz_stream{};
            if (BZ2_bzDecompressInit(&z, 0, 0) != BZ_OK) throw FormatError(where + ": cannot start bzip2");
            z.next_in = next;
            z.avail_in = avail;
            rc = BZ_OK;
        }
        src.fill(z.next_in, z.avail_in, 1);
        if (z.avail_in == 0) break;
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
        throw longerData(where, "needs " + bytesText(need) + " bytes of voxel data", "the bzip2 data hold", out, need, skipHint, !ended);
    }
    return out;
}

} // namespace sparse::io::detail
