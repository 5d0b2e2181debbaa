// Internal: the byte-level checks every scan format's header check shares: what a header
// claims the voxel data are, and whether a file (plain, gzip, bzip2, ascii or hex) holds them:
// no fewer bytes, no more where nothing says where the voxels start, no infinite floats (NaN is
// no data: the conversion decides what it means, ConversionOptions::nan). No ITK.
#pragma once

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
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
    int floatBytes = 0;  ///< 4 or 8 when the values are IEEE floats (checked for inf, and float64 for float range)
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
/// (N more[; SKIPHINT says where the voxels start])"; with @a atLeast (a compressed stream is
/// not inflated to its end), "HOLDER at least HOLDS (at least N more...)".
FormatError longerData(const std::string& where, const std::string& needs, const std::string& holder, std::uint64_t holds,
                       std::uint64_t need, const char* skipHint, bool atLeast = false);

/// @brief How far past the data a compressed stream is inflated to count what follows them: a
/// tail longer than this is reported as "at least" this much (a 20 GiB tail of zeros inflated to
/// its end took 67 s before the refusal).
constexpr std::uint64_t kTailProbeBytes = std::uint64_t(1) << 20;

/// @brief Stream @a claim.bytes() bytes of @a path from @a offset (through zlib, which reads
/// plain and gzip files alike, concatenated gzip members too), checking that they are all
/// there, the stream is not corrupt and, for float data, that no value is infinite and no
/// float64 is beyond float range (sparse stores float32); with @a exact, that nothing follows
/// them (a compressed tail is inflated kTailProbeBytes far, no further).
/// NaN values are counted, not refused: NaN is no data, and what it means is the conversion's
/// to say (ConversionOptions::nan, applied to the values read).
/// @return the number of NaN values.
std::uint64_t checkData(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
                        bool exact = false);
/// Check that @a path holds @a claim's bytes from @a offset, by its size (uncompressed data);
/// with a @a skipHint (no skip says where the voxels start: the hint names the field that
/// would), no more than them either.
void checkSize(const std::string& path, std::uint64_t offset, const Claim& claim, const std::string& where,
               const char* skipHint = nullptr);
/// @brief Inflate a zlib or gzip stream of @a path from @a offset (gzip members one after another,
/// as `gzip -c a b` writes them, are one stream), checking it yields @a need bytes (with a
/// @a skipHint, as checkSize(), no more either: up to kTailProbeBytes past them are inflated).
void checkInflate(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                  const char* skipHint = nullptr);
/// @brief Count the values of an ascii (whitespace- or comma-separated numbers) or hex (two
/// digits per byte) encoding in @a path from @a offset, against @a claim (with a @a skipHint,
/// as checkSize()).
void checkTextData(const std::string& path, std::uint64_t offset, const Claim& claim, bool hex, const std::string& where,
                   const char* skipHint);
/// @brief Decompress the bzip2 data of @a path from @a offset: every stream of it, one after
/// another (pbzip2 and lbzip2 write several, as Python's bz2 reads them), giving each block of
/// the first @a need bytes to @a sink (none: only count them); checks that it yields @a need
/// bytes (with a @a skipHint, no more either: up to kTailProbeBytes past them are decompressed).
/// @return the bytes it yields (with a @a skipHint, those it decompressed).
std::uint64_t inflateBzip2(const std::string& path, std::uint64_t offset, std::uint64_t need, const std::string& where,
                           const char* skipHint, const std::function<void(const char*, size_t)>& sink);

} // namespace sparse::io::detail
