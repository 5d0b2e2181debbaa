// Internal: the byte-level checks every scan format's header check shares: what a header
// claims the voxel data are, and whether a file (plain, gzip, bzip2, ascii or hex) holds them:
// no fewer bytes, no more where nothing says where the voxels start, finite floats. No ITK.
#pragma once

#include <sparse/Exceptions.h>
#include <sparse/Resources.h>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace sparse::io::detail {

std::string lower(std::string s);
/// Whether @a s ends with @a tail, case-insensitively (@a tail in lower case).
bool endsWith(const std::string& s, const std::string& tail);
std::string trim(const std::string& s);
/// The size of @a path. @throw FormatError naming @a what when it cannot be read.
std::uint64_t fileSize(const std::string& path, const std::string& what);
/// The numbers of @a text, each a whole number >= 1. @throw FormatError naming @a what otherwise.
std::vector<std::uint64_t> positiveIntegers(const std::string& text, const std::string& what);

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

/// A byte count, or "more than 2^64" for a saturated one.
std::string bytesText(std::uint64_t n);
/// What a claim needs, in words: "(5x4x3, 2 bytes per value) needs 120 bytes of voxel data from byte 352".
std::string needsText(const Claim& claim, std::uint64_t offset);
/// @brief The error for data longer than their header says: "the header NEEDS, HOLDER HOLDS
/// (N more[; SKIPHINT says where the voxels start])".
FormatError longerData(const std::string& where, const std::string& needs, const std::string& holder, std::uint64_t holds,
                       std::uint64_t need, const char* skipHint);

/// @brief Stream @a claim.bytes() bytes of @a path from @a offset (through zlib, which reads
/// plain and gzip files alike), checking that they are all there, the stream is not
/// corrupt and, for float data, that every value is finite; with @a exact, that nothing
/// follows them.
void checkData(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
               bool exact = false);
/// Check that @a path holds @a claim's bytes from @a offset, by its size (uncompressed data);
/// with a @a skipHint (no skip says where the voxels start: the hint names the field that
/// would), no more than them either.
void checkSize(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
               const char* skipHint = nullptr);
/// Inflate a zlib or gzip stream of @a path from @a offset, checking it yields @a need bytes
/// (with a @a skipHint, as checkSize(), no more either: the whole stream is inflated).
void checkInflate(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                  const char* skipHint = nullptr);
/// @brief Count the values of an ascii (whitespace- or comma-separated numbers) or hex (two
/// digits per byte) encoding in @a path from @a offset, against @a claim (with a @a skipHint,
/// as checkSize()).
void checkTextData(const std::string& path, std::uint64_t offset, const Claim& claim, bool hex, const std::string& where,
                   const char* skipHint);
/// @brief Decompress the bzip2 stream of @a path from @a offset, giving each block of bytes
/// to @a sink (none: only count them); checks that it yields @a need bytes (with a
/// @a skipHint, no more either). @return the bytes it yields.
std::uint64_t inflateBzip2(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                           const char* skipHint, const std::function<void(const char*, size_t)>& sink);

} // namespace sparse::io::detail
