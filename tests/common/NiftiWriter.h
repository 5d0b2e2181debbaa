// Tests: NIfTI-1 and NIfTI-2 files written field by field, so that both versions of one
// header (and 4-D, 5-D and big-endian files) can be made from the same values.
#pragma once

#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

namespace sparse::test {

struct NiftiFile
{
    int version = 1;
    std::vector<std::int64_t> dims{4, 3, 2};  ///< dim[1..]
    double pixdim[8] = {1, 0.5, 0.8, 2.0, 2.5, 1, 1, 1};  ///< pixdim[0] is qfac
    int qformCode = 0, sformCode = 1;
    double quatern[6] = {0, 0, 0, 0, 0, 0};
    double srow[12] = {0.5, 0, 0, 10, 0, 0.8, 0, -20, 0, 0, 2, 30};
    double slope = 1.0, inter = 0.0, toffset = 0.0;
    int xyztUnits = 2 | 8;  ///< mm, s
    bool bigEndian = false;
    /// Voxel values in file order, written as int16 (datatype 4).
    std::vector<std::int16_t> values;

    std::size_t voxels() const
    {
        std::size_t n = 1;
        for (auto d : dims) n *= std::size_t(d);
        return n;
    }

    std::vector<unsigned char> bytes() const
    {
        const bool v1 = version == 1;
        const std::size_t headerSize = v1 ? 348 : 540, offset = headerSize + 4;
        std::vector<unsigned char> h(offset, 0);
        auto put = [&](std::size_t at, const void* v, std::size_t n) {
            std::memcpy(h.data() + at, v, n);
            if (bigEndian) std::reverse(h.begin() + long(at), h.begin() + long(at + n));
        };
        auto i16 = [&](std::size_t at, std::int64_t v) { const std::int16_t x = std::int16_t(v); put(at, &x, 2); };
        auto i32 = [&](std::size_t at, std::int64_t v) { const std::int32_t x = std::int32_t(v); put(at, &x, 4); };
        auto i64 = [&](std::size_t at, std::int64_t v) { put(at, &v, 8); };
        auto f32 = [&](std::size_t at, double v) { const float x = float(v); put(at, &x, 4); };
        auto f64 = [&](std::size_t at, double v) { put(at, &v, 8); };
        i32(0, std::int64_t(headerSize));
        std::int64_t dim[8] = {std::int64_t(dims.size()), 1, 1, 1, 1, 1, 1, 1};
        for (std::size_t i = 0; i < dims.size(); ++i) dim[i + 1] = dims[i];
        for (int i = 0; i < 8; ++i) {
            if (v1) i16(40 + 2 * std::size_t(i), dim[i]);
            else i64(16 + 8 * std::size_t(i), dim[i]);
            if (v1) f32(76 + 4 * std::size_t(i), pixdim[i]);
            else f64(104 + 8 * std::size_t(i), pixdim[i]);
        }
        if (v1) {
            i16(70, 4); i16(72, 16);
            f32(108, double(offset)); f32(112, slope); f32(116, inter); f32(132, toffset);
            h[123] = static_cast<unsigned char>(xyztUnits);
            i16(252, qformCode); i16(254, sformCode);
            for (int i = 0; i < 6; ++i) f32(256 + 4 * std::size_t(i), quatern[i]);
            for (int i = 0; i < 12; ++i) f32(280 + 4 * std::size_t(i), srow[i]);
            std::memcpy(h.data() + 344, "n+1", 4);
        } else {
            std::memcpy(h.data() + 4, "n+2\0\r\n\032\n", 8);
            i16(12, 4); i16(14, 16);
            i64(168, std::int64_t(offset)); f64(176, slope); f64(184, inter); f64(216, toffset);
            i32(344, qformCode); i32(348, sformCode);
            for (int i = 0; i < 6; ++i) f64(352 + 8 * std::size_t(i), quatern[i]);
            for (int i = 0; i < 12; ++i) f64(400 + 8 * std::size_t(i), srow[i]);
            i32(500, xyztUnits);
        }
        std::vector<std::int16_t> v = values;
        v.resize(voxels(), 0);
        for (std::int16_t x : v) {
            unsigned char b[2];
            std::memcpy(b, &x, 2);
            if (bigEndian) std::swap(b[0], b[1]);
            h.insert(h.end(), b, b + 2);
        }
        return h;
    }

    /// Write to @a path (gzip-compressed when it ends in .gz), with @a extra zero bytes after the voxels.
    void write(const std::string& path, std::size_t extra = 0) const
    {
        std::vector<unsigned char> b = bytes();
        b.insert(b.end(), extra, 0);
        if (path.size() > 3 && path.compare(path.size() - 3, 3, ".gz") == 0) {
            gzFile f = gzopen(path.c_str(), "wb");
            gzwrite(f, b.data(), unsigned(b.size()));
            gzclose(f);
        } else {
            std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
        }
    }
};

} // namespace sparse::test
