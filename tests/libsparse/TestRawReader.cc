#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/io/ScanReader.h>

#include <openvdb/tools/Dense.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <vector>

using namespace sparse;
using namespace sparse::io;

namespace {

const openvdb::Coord kDims(13, 7, 5);  // not multiples of the leaf size on purpose

/// Voxel value at linear index i: zero on a third of the voxels (empty space), else a
/// value exactly representable in every voxel type.
double pattern(size_t i, VoxelType type)
{
    if (i % 3 == 0) return 0.0;
    const bool isSigned = type == VoxelType::Int8 || type == VoxelType::Int16
        || type == VoxelType::Int32 || type == VoxelType::Int64 || type == VoxelType::Float32 || type == VoxelType::Float64;
    const double v = double((i * 37) % 120 + 1);
    return (isSigned && i % 2) ? -v : v;
}

template<typename T>
void appendValue(std::vector<unsigned char>& bytes, double v, bool bigEndian)
{
    const T t = static_cast<T>(v);
    unsigned char b[sizeof(T)];
    std::memcpy(b, &t, sizeof(T));
    if (bigEndian) std::reverse(b, b + sizeof(T));
    bytes.insert(bytes.end(), b, b + sizeof(T));
}

std::string writeRaw(const test::TempDir& dir, VoxelType type, Endian endian, size_t header,
                     size_t dropBytes = 0, size_t extraBytes = 0)
{
    std::vector<unsigned char> bytes(header, 0xAB);
    const bool big = endian == Endian::Big;
    const size_t n = size_t(kDims.x()) * kDims.y() * kDims.z();
    for (size_t i = 0; i < n; ++i) {
        const double v = pattern(i, type);
        switch (type) {
        case VoxelType::UInt8: appendValue<std::uint8_t>(bytes, v, big); break;
        case VoxelType::Int8: appendValue<std::int8_t>(bytes, v, big); break;
        case VoxelType::UInt16: appendValue<std::uint16_t>(bytes, v, big); break;
        case VoxelType::Int16: appendValue<std::int16_t>(bytes, v, big); break;
        case VoxelType::UInt32: appendValue<std::uint32_t>(bytes, v, big); break;
        case VoxelType::Int32: appendValue<std::int32_t>(bytes, v, big); break;
        case VoxelType::UInt64: appendValue<std::uint64_t>(bytes, v, big); break;
        case VoxelType::Int64: appendValue<std::int64_t>(bytes, v, big); break;
        case VoxelType::Float32: appendValue<float>(bytes, v, big); break;
        case VoxelType::Float64: appendValue<double>(bytes, v, big); break;
        }
    }
    bytes.resize(bytes.size() - dropBytes);
    bytes.insert(bytes.end(), extraBytes, 0);
    const std::string path = dir.file("scan.raw");
    std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()),
                                                std::streamsize(bytes.size()));
    return path;
}

RawLayout layoutFor(VoxelType type, Endian endian, size_t header)
{
    RawLayout l;
    l.dims = kDims;
    l.type = type;
    l.endian = endian;
    l.spacing = openvdb::Vec3d(0.5, 0.75, 2.0);
    l.origin = openvdb::Vec3d(-10.0, 20.0, 5.0);
    l.headerOffset = header;
    return l;
}

} // namespace

class RawRoundTrip : public ::testing::TestWithParam<std::tuple<VoxelType, Endian>> {};

TEST_P(RawRoundTrip, RawToVdbToDenseIsExact)
{
    const auto [type, endian] = GetParam();
    test::TempDir dir;
    const std::string path = writeRaw(dir, type, endian, 62);
    const Modality m = readRaw(path, layoutFor(type, endian, 62), ConversionOptions{});
    auto grid = m.gridAs<openvdb::FloatGrid>();
    ASSERT_TRUE(grid);
    EXPECT_EQ(m.indexDims(), kDims);

    openvdb::tools::Dense<float, openvdb::tools::LayoutXYZ> dense(
        openvdb::CoordBBox(openvdb::Coord(0), kDims - openvdb::Coord(1)));
    openvdb::tools::copyToDense(*grid, dense);
    const size_t n = dense.valueCount();
    size_t zeros = 0, mismatches = 0;
    for (size_t i = 0; i < n; ++i) {
        if (double(dense.data()[i]) != pattern(i, type)) ++mismatches;
        if (pattern(i, type) == 0.0) ++zeros;
    }
    EXPECT_EQ(mismatches, 0u);
    // Background voxels are inactive: empty space is really empty.
    EXPECT_EQ(grid->activeVoxelCount(), n - zeros);
    // Geometry: spacing on the diagonal, origin at voxel 0.
    const openvdb::Vec3d w = grid->transform().indexToWorld(openvdb::Vec3d(2, 3, 4));
    EXPECT_NEAR(w.x(), -10.0 + 1.0, 1e-12);
    EXPECT_NEAR(w.y(), 20.0 + 2.25, 1e-12);
    EXPECT_NEAR(w.z(), 5.0 + 8.0, 1e-12);
}

INSTANTIATE_TEST_SUITE_P(AllTypes, RawRoundTrip,
    ::testing::Combine(::testing::Values(VoxelType::UInt8, VoxelType::Int8, VoxelType::UInt16,
                                         VoxelType::Int16, VoxelType::UInt32, VoxelType::Int32,
                                         VoxelType::UInt64, VoxelType::Int64, VoxelType::Float32, VoxelType::Float64),
                       ::testing::Values(Endian::Little, Endian::Big)));

TEST(RawReader, BackgroundToleranceAndWindow)
{
    test::TempDir dir;
    const std::string path = writeRaw(dir, VoxelType::Int16, Endian::Little, 0);
    ConversionOptions o;
    o.window = std::make_pair(-50.0, 50.0);
    o.background = -50.0;
    o.tolerance = 0.0;
    const Modality m = readRaw(path, layoutFor(VoxelType::Int16, Endian::Little, 0), o);
    auto grid = m.gridAs<openvdb::FloatGrid>();
    EXPECT_EQ(grid->background(), -50.0f);
    // The value range is that of the original data, before the window.
    double rlo = 0, rhi = 0;
    for (size_t i = 0; i < size_t(kDims.x()) * kDims.y() * kDims.z(); ++i) {
        rlo = std::min(rlo, pattern(i, VoxelType::Int16));
        rhi = std::max(rhi, pattern(i, VoxelType::Int16));
    }
    ASSERT_LT(rlo, -50.0);
    ASSERT_GT(rhi, 50.0);
    EXPECT_EQ(m.valueRange().first, rlo);
    EXPECT_EQ(m.valueRange().second, rhi);
    float lo = 1e9f, hi = -1e9f;
    for (auto it = grid->cbeginValueOn(); it; ++it) {
        lo = std::min(lo, *it);
        hi = std::max(hi, *it);
    }
    EXPECT_GT(lo, -50.0f);  // everything clamped to -50 became inactive background
    EXPECT_EQ(hi, 50.0f);
}

TEST(RawReader, ToleranceOnlyDeactivatesVoxelsNearTheBackground)
{
    // Regression: values within the tolerance of each other, but far from the background,
    // must keep their exact values (no leaf-sized block collapses into one tile).
    test::TempDir dir;
    const openvdb::Coord dims(16, 16, 16);
    std::vector<float> values(size_t(dims.x()) * dims.y() * dims.z());
    for (size_t i = 0; i < values.size(); ++i) {
        values[i] = (i % 16 < 4) ? float(i % 3) : 100.0f + float(i % 7);  // 0..2 near bg, 100..106
    }
    const std::string path = dir.file("noise.raw");
    std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(values.data()),
                                                std::streamsize(values.size() * sizeof(float)));
    RawLayout l;
    l.dims = dims;
    l.type = VoxelType::Float32;
    ConversionOptions o;
    o.tolerance = 50.0;
    auto grid = readRaw(path, l, o).gridAs<openvdb::FloatGrid>();
    auto acc = grid->getConstAccessor();
    size_t wrong = 0, active = 0;
    for (size_t i = 0; i < values.size(); ++i) {
        const openvdb::Coord ijk(int(i % 16), int(i / 16 % 16), int(i / 256));
        const bool near = values[i] < 50.0f;
        if (acc.isValueOn(ijk) == near) ++wrong;
        if (acc.getValue(ijk) != (near ? 0.0f : values[i])) ++wrong;
        active += !near;
    }
    EXPECT_EQ(wrong, 0u);
    EXPECT_EQ(grid->activeVoxelCount(), active);
}

TEST(RawReader, LabelsBecomeInt32Grids)
{
    test::TempDir dir;
    const std::string path = writeRaw(dir, VoxelType::UInt8, Endian::Little, 0);
    ConversionOptions o;
    o.kind = ModalityKind::Label;
    const Modality m = readRaw(path, layoutFor(VoxelType::UInt8, Endian::Little, 0), o);
    ASSERT_EQ(m.voxelClass(), VoxelClass::Label);
    auto grid = m.gridAs<openvdb::Int32Grid>();
    EXPECT_EQ(grid->tree().getValue(openvdb::Coord(1, 0, 0)), int(pattern(1, VoxelType::UInt8)));

    const std::string fpath = writeRaw(dir, VoxelType::Float32, Endian::Little, 0);
    std::fstream f(fpath, std::ios::in | std::ios::out | std::ios::binary);
    const float half = 2.5f;
    f.seekp(4 * 4);
    f.write(reinterpret_cast<const char*>(&half), 4);
    f.close();
    try {
        readRaw(fpath, layoutFor(VoxelType::Float32, Endian::Little, 0), o);
        FAIL();
    } catch (const FormatError& e) {
        EXPECT_NE(std::string(e.what()).find("(4, 0, 0)"), std::string::npos) << e.what();
    }
}

TEST(RawReader, ErrorsNameTheFileAndTheProblem)
{
    test::TempDir dir;
    const RawLayout l = layoutFor(VoxelType::UInt16, Endian::Little, 0);
    auto expectError = [&](const std::string& path, const RawLayout& layout, const char* needle) {
        try {
            readRaw(path, layout, ConversionOptions{});
            ADD_FAILURE() << "no error for " << needle;
        } catch (const Exception& e) {
            const std::string what = e.what();
            EXPECT_NE(what.find(needle), std::string::npos) << what;
        }
    };
    expectError(dir.file("missing.raw"), l, "no such file");
    std::string p = writeRaw(dir, VoxelType::UInt16, Endian::Little, 0, /*drop=*/7);
    expectError(p, l, "truncated");
    p = writeRaw(dir, VoxelType::UInt16, Endian::Little, 0, 0, /*extra=*/5);
    expectError(p, l, "do not match the file size");
    RawLayout zero = l;
    zero.dims = openvdb::Coord(0, 7, 5);
    EXPECT_THROW(readRaw(p, zero, ConversionOptions{}), ValueError);
    EXPECT_THROW(parseVoxelType("f16"), ValueError);
    EXPECT_THROW(parseEndian("middle"), ValueError);
    ConversionOptions badTol;
    badTol.tolerance = -1.0;
    EXPECT_THROW(readRaw(p, l, badTol), ValueError);
}
