#include "DenseScan.h"
#include "ScanData.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Resources.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cctype>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

namespace fs = std::filesystem;

namespace sparse::io {

namespace {

template<typename T>
void decode(const unsigned char* bytes, size_t n, bool swap, float* out)
{
    unsigned char tmp[sizeof(T)];
    for (size_t i = 0; i < n; ++i) {
        const unsigned char* b = bytes + i * sizeof(T);
        if (swap) {
            std::reverse_copy(b, b + sizeof(T), tmp);
            b = tmp;
        }
        T v;
        std::memcpy(&v, b, sizeof(T));
        out[i] = static_cast<float>(v);
    }
}

/// @brief Refuse a finite float64 beyond float range, which would become infinity as sparse
/// stores it (float32), with its value and voxel. NaN and infinity pass: buildModality says
/// what they mean.
void checkFloatRange(const std::string& path, const unsigned char* bytes, size_t n, bool swap, const openvdb::Coord& dims)
{
    size_t count = 0, first = 0;
    double firstValue = 0.0;
    for (size_t i = 0; i < n; ++i) {
        unsigned char b[8];
        std::memcpy(b, bytes + 8 * i, 8);
        if (swap) std::reverse(b, b + 8);
        double v;
        std::memcpy(&v, b, 8);
        if (std::isfinite(v) && std::abs(v) > double(std::numeric_limits<float>::max()) && count++ == 0) {
            first = i;
            firstValue = v;
        }
    }
    if (count == 0) return;
    const size_t nx = size_t(dims.x()), ny = size_t(dims.y());
    throw FormatError(path + ": " + std::to_string(count) + " float64 voxel values are beyond float range (the first, "
        + formatNumber(firstValue) + ", at voxel (" + std::to_string(first % nx) + ", " + std::to_string(first / nx % ny) + ", "
        + std::to_string(first / (nx * ny)) + ")): expected magnitudes up to " + formatNumber(std::numeric_limits<float>::max())
        + " (sparse stores voxels as float32)");
}

bool hostIsLittleEndian()
{
    const std::uint16_t one = 1;
    unsigned char b;
    std::memcpy(&b, &one, 1);
    return b == 1;
}

} // namespace

VoxelType parseVoxelType(const std::string& text)
{
    const std::string t = detail::lower(text);
    if (t == "u8" || t == "uint8" || t == "uchar") return VoxelType::UInt8;
    if (t == "i8" || t == "int8" || t == "char") return VoxelType::Int8;
    if (t == "u16" || t == "uint16" || t == "ushort") return VoxelType::UInt16;
    if (t == "i16" || t == "int16" || t == "short") return VoxelType::Int16;
    if (t == "u32" || t == "uint32" || t == "uint") return VoxelType::UInt32;
    if (t == "i32" || t == "int32" || t == "int") return VoxelType::Int32;
    if (t == "u64" || t == "uint64") return VoxelType::UInt64;
    if (t == "i64" || t == "int64") return VoxelType::Int64;
    if (t == "f32" || t == "float32" || t == "float") return VoxelType::Float32;
    if (t == "f64" || t == "float64" || t == "double") return VoxelType::Float64;
    throw ValueError("unsupported voxel type '" + text
        + "': expected one of u8, i8, u16, i16, u32, i32, u64, i64, f32, f64");
}

size_t voxelTypeSize(VoxelType type)
{
    switch (type) {
    case VoxelType::UInt8: case VoxelType::Int8: return 1;
    case VoxelType::UInt16: case VoxelType::Int16: return 2;
    case VoxelType::UInt32: case VoxelType::Int32: case VoxelType::Float32: return 4;
    case VoxelType::UInt64: case VoxelType::Int64: case VoxelType::Float64: return 8;
    }
    return 0;
}

namespace detail {

void decodeValues(const unsigned char* bytes, size_t n, VoxelType type, bool swap, float* out)
{
    switch (type) {
    case VoxelType::UInt8: decode<std::uint8_t>(bytes, n, swap, out); break;
    case VoxelType::Int8: decode<std::int8_t>(bytes, n, swap, out); break;
    case VoxelType::UInt16: decode<std::uint16_t>(bytes, n, swap, out); break;
    case VoxelType::Int16: decode<std::int16_t>(bytes, n, swap, out); break;
    case VoxelType::UInt32: decode<std::uint32_t>(bytes, n, swap, out); break;
    case VoxelType::Int32: decode<std::int32_t>(bytes, n, swap, out); break;
    case VoxelType::UInt64: decode<std::uint64_t>(bytes, n, swap, out); break;
    case VoxelType::Int64: decode<std::int64_t>(bytes, n, swap, out); break;
    case VoxelType::Float32: decode<float>(bytes, n, swap, out); break;
    case VoxelType::Float64: decode<double>(bytes, n, swap, out); break;
    }
}

} // namespace detail

Endian parseEndian(const std::string& text)
{
    const std::string t = detail::lower(text);
    if (t == "little" || t == "le") return Endian::Little;
    if (t == "big" || t == "be") return Endian::Big;
    throw ValueError("unknown endianness '" + text + "': expected little or big");
}

void RawLayout::validate() const
{
    if (dims.x() <= 0 || dims.y() <= 0 || dims.z() <= 0) {
        throw ValueError("raw dims must be positive, got " + std::to_string(dims.x()) + "x"
            + std::to_string(dims.y()) + "x" + std::to_string(dims.z()));
    }
    for (int i = 0; i < 3; ++i) {
        if (!(spacing[i] > 0.0) || !std::isfinite(spacing[i])) {
            throw ValueError("raw spacing must be positive, got " + formatNumber(spacing[i])
                + " on axis " + std::to_string(i));
        }
        if (!std::isfinite(origin[i])) throw ValueError("raw origin must be finite");
    }
}

Modality readRaw(const std::string& path, const RawLayout& layout, const ConversionOptions& options)
{
    layout.validate();
    options.validate();
    if (options.frame && *options.frame != 0) {
        throw ValueError(path + ": frame " + std::to_string(*options.frame) + " is out of range: a raw file holds one volume (frame 0)");
    }
    std::error_code ec;
    if (!fs::exists(path, ec)) throw IoError(path + ": no such file");
    if (fs::is_directory(path, ec)) throw IoError(path + ": is a directory, expected a raw file");
    const std::uint64_t fileSize = fs::file_size(path, ec);
    if (ec) throw IoError(path + ": cannot stat: " + ec.message());

    detail::DenseScan scan;
    scan.dims = layout.dims;
    scan.source = path;
    const std::string dimText = std::to_string(layout.dims.x()) + "x" + std::to_string(layout.dims.y())
        + "x" + std::to_string(layout.dims.z());
    // Sizes in 64 bits that saturate: dims whose product overflows cannot match any file.
    const std::uint64_t voxels = saturatingMul(saturatingMul(std::uint64_t(layout.dims.x()), std::uint64_t(layout.dims.y())),
                                               std::uint64_t(layout.dims.z()));
    const std::uint64_t dataBytes = saturatingMul(voxels, voxelTypeSize(layout.type));
    const std::uint64_t expected = saturatingAdd(layout.headerOffset, dataBytes);
    if (fileSize < expected) {
        throw FormatError(path + ": truncated raw file: " + dimText + " voxels of "
            + std::to_string(voxelTypeSize(layout.type)) + " bytes after a "
            + std::to_string(layout.headerOffset) + "-byte header need "
            + (expected == UINT64_MAX ? std::string("more than 2^64") : std::to_string(expected))
            + " bytes, the file has " + std::to_string(fileSize));
    }
    if (fileSize > expected) {
        throw FormatError(path + ": raw dims do not match the file size: " + dimText + " voxels of "
            + std::to_string(voxelTypeSize(layout.type)) + " bytes after a "
            + std::to_string(layout.headerOffset) + "-byte header need " + std::to_string(expected)
            + " bytes, the file has " + std::to_string(fileSize));
    }

    checkMemory(path + ": " + dimText + " raw voxels", saturatingMul(voxels, 4 + voxelTypeSize(layout.type)));
    const size_t n = scan.voxelCount();
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError(path + ": cannot open for reading");
    in.seekg(std::streamoff(layout.headerOffset));
    std::vector<unsigned char> bytes(expected - layout.headerOffset);
    in.read(reinterpret_cast<char*>(bytes.data()), std::streamsize(bytes.size()));
    if (in.gcount() != std::streamsize(bytes.size())) throw IoError(path + ": read error");

    scan.values.resize(n);
    const bool swap = (layout.endian == Endian::Little) != hostIsLittleEndian();
    if (layout.type == VoxelType::Float64) checkFloatRange(path, bytes.data(), n, swap, layout.dims);
    detail::decodeValues(bytes.data(), n, layout.type, swap, scan.values.data());
    bytes = std::vector<unsigned char>();

    scan.indexToWorld = openvdb::Mat4d::identity();
    for (int i = 0; i < 3; ++i) {
        scan.indexToWorld(i, i) = layout.spacing[i];
        scan.indexToWorld(i, 3) = layout.origin[i];
    }
    return detail::buildModality(scan, options);
}

} // namespace sparse::io
