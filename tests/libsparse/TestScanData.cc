// ScanData: the byte-level checks every reader shares (streams, trailing data, non-finite values),
// and what the conversion makes of NaN voxels (no data) and of infinite ones (refused).
#include "NiftiWriter.h"
#include "Compress.h"
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/io/ScanReader.h>

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <string>
#include <vector>

using namespace sparse;
using namespace sparse::io;
using sparse::test::bzip2Bytes;

namespace {

const float kNan = std::numeric_limits<float>::quiet_NaN();
const float kInf = std::numeric_limits<float>::infinity();

std::string message(const std::function<void()>& f)
{
    try {
        f();
    } catch (const std::exception& e) {
        return e.what();
    }
    return "(no error)";
}

void writeBytes(const std::string& path, const std::string& bytes)
{
    std::ofstream(path, std::ios::binary) << bytes;
}

template<typename T>
std::string rawBytes(const std::vector<T>& v)
{
    return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

/// A raw float32 scan of @a dims with @a values (x fastest), read with @a options.
Modality readFloats(const test::TempDir& dir, const openvdb::Coord& dims, const std::vector<float>& values,
                    const ConversionOptions& options = {})
{
    writeBytes(dir.file("scan.raw"), rawBytes(values));
    RawLayout layout;
    layout.dims = dims;
    layout.type = VoxelType::Float32;
    return readRaw(dir.file("scan.raw"), layout, options);
}

openvdb::Coord coordOf(const openvdb::Coord& dims, size_t i)
{
    return openvdb::Coord(int(i % size_t(dims.x())), int(i / size_t(dims.x()) % size_t(dims.y())),
                          int(i / (size_t(dims.x()) * size_t(dims.y()))));
}

/// NIfTI-1 bytes of @a values as float32 (datatype 16) or float64 (64), 3-D, no scaling.
template<typename T>
std::string floatNifti(const std::vector<std::int64_t>& dims, const std::vector<T>& values)
{
    test::NiftiFile n;
    n.dims = dims;
    std::vector<unsigned char> h = n.bytes();
    h.resize(352);
    const std::int16_t datatype = sizeof(T) == 4 ? 16 : 64, bitpix = std::int16_t(8 * sizeof(T));
    std::memcpy(h.data() + 70, &datatype, 2);
    std::memcpy(h.data() + 72, &bitpix, 2);
    return std::string(h.begin(), h.end()) + rawBytes(values);
}

/// @a raw deflated as one gzip member, followed by @a zeros zero bytes in the same member.
std::string gzipBytes(const std::string& raw, size_t zeros = 0)
{
    z_stream z{};
    deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);
    std::string out;
    std::vector<char> buf(1 << 16);
    const std::string block(1 << 20, '\0');
    auto feed = [&](const std::string& in, int flush) {
        z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
        z.avail_in = uInt(in.size());
        do {
            z.next_out = reinterpret_cast<Bytef*>(buf.data());
            z.avail_out = uInt(buf.size());
            deflate(&z, flush);
            out.append(buf.data(), buf.size() - z.avail_out);
        } while (z.avail_out == 0 || z.avail_in > 0);
    };
    feed(raw, Z_NO_FLUSH);
    for (size_t left = zeros; left > 0;) {
        const size_t n = std::min(left, block.size());
        feed(block.substr(0, n), Z_NO_FLUSH);
        left -= n;
    }
    feed(std::string(), Z_FINISH);
    deflateEnd(&z);
    return out;
}

std::string nrrdHeader(const std::string& type, const std::string& sizes, const std::string& encoding,
                       const std::string& extra = "")
{
    const size_t dimension = size_t(std::count(sizes.begin(), sizes.end(), ' ')) + 1;
    return "NRRD0004\ntype: " + type + "\ndimension: " + std::to_string(dimension) + "\nsizes: " + sizes + "\nendian: little\nencoding: " + encoding + "\n"
        + extra + "\n";
}

/// 12^3 int16 voxels, a ball of values 100..(on a zero background), as TestScanFrames makes.
std::vector<std::int16_t> ballValues()
{
    std::vector<std::int16_t> v;
    for (int k = 0; k < 12; ++k) for (int j = 0; j < 12; ++j) for (int i = 0; i < 12; ++i) {
        const int r2 = (i - 6) * (i - 6) + (j - 6) * (j - 6) + (k - 6) * (k - 6);
        v.push_back(std::int16_t(r2 <= 16 ? 100 + i + 2 * j + 3 * k : 0));
    }
    return v;
}

/// The number of voxels of @a m (12^3 of them) whose value differs from @a v's.
int mismatches(const Modality& m, const std::vector<std::int16_t>& v)
{
    const auto grid = m.gridAs<openvdb::FloatGrid>();
    int bad = 0;
    for (size_t i = 0; i < v.size(); ++i) bad += grid->tree().getValue(coordOf(openvdb::Coord(12), i)) != float(v[i]);
    return bad;
}

} // namespace

// Resampled scans from SPM, FSL and nibabel carry NaN outside their field or mask: no data.
TEST(NanVoxels, AreInactiveAndLeftOutOfTheValueRange)
{
    test::TempDir dir;
    const openvdb::Coord dims(9, 7, 5);
    std::vector<float> v(size_t(dims.x() * dims.y() * dims.z()));
    size_t nan = 0;
    for (size_t i = 0; i < v.size(); ++i) {
        v[i] = i % 11 == 0 ? kNan : float(10 + i % 50);
        nan += std::isnan(v[i]);
    }
    v[3] = -5.0f;  // the smallest finite value
    v[0] = kNan;   // at the corner, where the scan's minimum would otherwise be looked for
    const Modality m = readFloats(dir, dims, v);
    const auto grid = m.gridAs<openvdb::FloatGrid>();
    ASSERT_TRUE(grid);
    EXPECT_EQ(m.nanVoxelCount(), nan);
    EXPECT_EQ(grid->activeVoxelCount(), v.size() - nan);
    size_t wrong = 0;
    for (size_t i = 0; i < v.size(); ++i) {
        const openvdb::Coord c = coordOf(dims, i);
        if (std::isnan(v[i])) wrong += grid->tree().isValueOn(c) || grid->tree().getValue(c) != grid->background();
        else wrong += !grid->tree().isValueOn(c) || grid->tree().getValue(c) != v[i];
    }
    EXPECT_EQ(wrong, 0u);
    EXPECT_EQ(m.valueRange(), std::make_pair(-5.0, 59.0));
    const auto robust = m.robustRange();
    EXPECT_TRUE(std::isfinite(robust.first) && std::isfinite(robust.second));
    EXPECT_NO_THROW(m.validateContents());
}

TEST(NanVoxels, TheBackgroundRulesAndTheWindowSkipThem)
{
    test::TempDir dir;
    const openvdb::Coord dims(16, 16, 16);
    const size_t n = 16 * 16 * 16;
    // An MR scan: a noise floor (1..4) on the faces, a bright cube inside, and NaN over half
    // of every face (a field of view cut by resampling).
    std::vector<float> v(n);
    for (size_t i = 0; i < n; ++i) {
        const openvdb::Coord c = coordOf(dims, i);
        const bool inside = c.x() >= 4 && c.x() < 12 && c.y() >= 4 && c.y() < 12 && c.z() >= 4 && c.z() < 12;
        v[i] = inside ? float(200 + i % 50) : float(1 + i % 4);
        if (!inside && c.x() < 8) v[i] = kNan;
    }
    ConversionOptions mr;
    mr.kind = ModalityKind::MR;
    const Modality m = readFloats(dir, dims, v, mr);
    EXPECT_NE(m.backgroundNote().find("noise floor"), std::string::npos) << m.backgroundNote();
    EXPECT_EQ(m.gridAs<openvdb::FloatGrid>()->activeVoxelCount(), 8u * 8u * 8u) << m.backgroundNote();
    EXPECT_EQ(m.valueRange().first, 1.0);

    // A masked scan: every face voxel NaN says nothing of the noise: nothing else is made inactive.
    for (size_t i = 0; i < n; ++i) {
        const openvdb::Coord c = coordOf(dims, i);
        if (c.x() < 2 || c.x() >= 14 || c.y() < 2 || c.y() >= 14 || c.z() < 2 || c.z() >= 14) v[i] = kNan;
    }
    size_t finite = 0;
    for (float x : v) finite += !std::isnan(x);
    const Modality masked = readFloats(dir, dims, v, mr);
    EXPECT_NE(masked.backgroundNote().find("all NaN"), std::string::npos) << masked.backgroundNote();
    EXPECT_EQ(masked.gridAs<openvdb::FloatGrid>()->activeVoxelCount(), finite) << masked.backgroundNote();
    EXPECT_EQ(masked.nanVoxelCount(), n - finite);

    // A window clamps values, not NaN: std::max(lo, NaN) is lo, which would make them data.
    ConversionOptions windowed;
    windowed.window = std::make_pair(2.0, 220.0);
    const Modality w = readFloats(dir, dims, v, windowed);
    EXPECT_EQ(w.gridAs<openvdb::FloatGrid>()->activeVoxelCount(), finite);
    EXPECT_EQ(w.nanVoxelCount(), n - finite);
    EXPECT_EQ(w.gridAs<openvdb::FloatGrid>()->tree().getValue(openvdb::Coord(8, 2, 2)), 2.0f);
}

TEST(NanVoxels, InLabelScansToo)
{
    test::TempDir dir;
    const openvdb::Coord dims(4, 4, 4);
    std::vector<float> v(64, 3.0f);
    v[5] = kNan;
    v[6] = 0.0f;
    ConversionOptions labels;
    labels.kind = ModalityKind::Label;
    const Modality m = readFloats(dir, dims, v, labels);
    const auto grid = m.gridAs<openvdb::Int32Grid>();
    ASSERT_TRUE(grid);
    EXPECT_EQ(grid->activeVoxelCount(), 62u);
    EXPECT_FALSE(grid->tree().isValueOn(coordOf(dims, 5)));
    EXPECT_EQ(m.nanVoxelCount(), 1u);
}

TEST(NanVoxels, InColourScansAVoxelWithANanChannelIsNoData)
{
    test::TempDir dir;
    std::vector<float> v(3 * 4 * 4 * 4, 0.5f);
    v[3 * 9 + 1] = kNan;  // voxel 9's green
    v[3 * 9 + 2] = 9.0f;  // its blue is no data either
    writeBytes(dir.file("rgb.nrrd"), nrrdHeader("float", "3 4 4 4", "raw", "kinds: RGB-color domain domain domain\n")
                                         + rawBytes(v));
    const Modality m = readScan(dir.file("rgb.nrrd"), ConversionOptions{});
    const auto grid = m.gridAs<openvdb::Vec3SGrid>();
    ASSERT_TRUE(grid);
    EXPECT_EQ(grid->activeVoxelCount(), 63u);
    EXPECT_FALSE(grid->tree().isValueOn(openvdb::Coord(1, 2, 0)));
    EXPECT_EQ(m.nanVoxelCount(), 1u);
    EXPECT_EQ(m.valueRange(), std::make_pair(0.5, 0.5));
}

TEST(NanVoxels, InfinityIsRefusedAndSoIsNanWithThePolicyError)
{
    test::TempDir dir;
    const openvdb::Coord dims(4, 3, 2);
    std::vector<float> v(24, 7.0f);
    v[13] = kNan;
    ConversionOptions strict;
    strict.nan = NanPolicy::Error;
    std::string why = message([&] { readFloats(dir, dims, v, strict); });
    EXPECT_NE(why.find("1 voxels are NaN"), std::string::npos) << why;
    EXPECT_NE(why.find("(1, 0, 1)"), std::string::npos) << why;
    EXPECT_EQ(message([&] { readFloats(dir, dims, v); }), "(no error)");

    v[17] = -kInf;
    why = message([&] { readFloats(dir, dims, v); });
    EXPECT_NE(why.find("1 voxel values are infinite"), std::string::npos) << why;
    EXPECT_NE(why.find("(1, 1, 1)"), std::string::npos) << why;
    EXPECT_THROW(readFloats(dir, dims, v), FormatError);

    std::vector<float> none(24, kNan);
    why = message([&] { readFloats(dir, dims, none); });
    EXPECT_NE(why.find("every voxel (24) is NaN"), std::string::npos) << why;

    EXPECT_EQ(parseNanPolicy("no-data"), NanPolicy::NoData);
    EXPECT_EQ(parseNanPolicy("Error"), NanPolicy::Error);
    why = message([] { parseNanPolicy("zero"); });
    EXPECT_NE(why.find("expected no-data"), std::string::npos) << why;
}

// A float32 NIfTI-1 with NaN, as nibabel writes a resampled scan: through every NIfTI path
// (a 3-D NIfTI-1 file is read through ITK, whose NIfTI library turns NaN into 0).
TEST(NanVoxels, ANiftiWithNanConvertsWithThemInactive)
{
    test::TempDir dir;
    std::vector<float> v(6 * 5 * 4, 50.0f);
    for (size_t i = 0; i < v.size(); i += 7) v[i] = kNan;
    for (const char* name : {"nan.nii", "nan.nii.gz"}) {
        const std::string bytes = floatNifti<float>({6, 5, 4}, v);
        if (std::string(name).size() > 7) {
            writeBytes(dir.file(name), gzipBytes(bytes));
        } else {
            writeBytes(dir.file(name), bytes);
        }
        ConversionOptions kept;
        kept.background = -1.0;  // so that a NaN read as 0 would be an active 0
        const Modality m = readScan(dir.file(name), kept);
        const auto grid = m.gridAs<openvdb::FloatGrid>();
        EXPECT_EQ(m.nanVoxelCount(), 18u) << name;
        EXPECT_EQ(grid->activeVoxelCount(), v.size() - 18u) << name;
        EXPECT_FALSE(grid->tree().isValueOn(openvdb::Coord(0, 0, 0))) << name;
        EXPECT_EQ(m.valueRange(), std::make_pair(50.0, 50.0)) << name;
        ConversionOptions strict;
        strict.nan = NanPolicy::Error;
        const std::string why = message([&] { readScan(dir.file(name), strict); });
        EXPECT_NE(why.find("18 voxels are NaN"), std::string::npos) << why;
    }
    v[9] = kInf;
    writeBytes(dir.file("inf.nii"), floatNifti<float>({6, 5, 4}, v));
    const std::string why = message([&] { readScan(dir.file("inf.nii"), ConversionOptions{}); });
    EXPECT_NE(why.find("1 voxel values are infinite (the first at voxel 9"), std::string::npos) << why;
}

// "A float64 of 1e300 is called NaN or infinity": it is a number beyond float range.
TEST(FloatRange, AFloat64BeyondFloatRangeIsNamedWithItsValue)
{
    test::TempDir dir;
    std::vector<double> v(4 * 3 * 2, 1.0);
    v[10] = -1e300;
    writeBytes(dir.file("big.nii"), floatNifti<double>({4, 3, 2}, v));
    std::string why = message([&] { readScan(dir.file("big.nii"), ConversionOptions{}); });
    EXPECT_NE(why.find("beyond float range (the first, -1e+300, at voxel 10"), std::string::npos) << why;
    EXPECT_EQ(why.find("NaN or infin"), std::string::npos) << why;

    writeBytes(dir.file("big.raw"), rawBytes(v));
    RawLayout layout;
    layout.dims = openvdb::Coord(4, 3, 2);
    layout.type = VoxelType::Float64;
    why = message([&] { readRaw(dir.file("big.raw"), layout, ConversionOptions{}); });
    EXPECT_NE(why.find("beyond float range (the first, -1e+300, at voxel (2, 2, 0))"), std::string::npos) << why;
    // A background beyond float range would be an infinite background.
    ConversionOptions huge;
    huge.background = 1e39;
    why = message([&] { huge.validate(); });
    EXPECT_NE(why.find("got 1e+39"), std::string::npos) << why;
}

// Item 7 of issue 34: a tail of zeros after the voxels is inflated a little way, not to its end
// (20 GiB of them took 67 s before the refusal).
TEST(CompressedTail, IsNotInflatedToItsEndToBeCounted)
{
    test::TempDir dir;
    test::NiftiFile n;
    n.dims = {16, 16, 16};
    const std::vector<unsigned char> nifti = n.bytes();
    const std::string bytes(nifti.begin(), nifti.end());
    writeBytes(dir.file("tail.nii.gz"), gzipBytes(bytes, size_t(200) << 20));
    ASSERT_LT(std::ifstream(dir.file("tail.nii.gz"), std::ios::ate | std::ios::binary).tellg(), 1 << 20);
    std::string why = message([&] { readScan(dir.file("tail.nii.gz"), ConversionOptions{}); });
    EXPECT_NE(why.find("needs 8192 bytes of voxel data from byte 352"), std::string::npos) << why;
    EXPECT_NE(why.find("holds at least"), std::string::npos) << why;
    EXPECT_NE(why.find("(at least 1048576 more)"), std::string::npos) << why;

    // NRRD's gzip and bzip2 encodings: the same, where nothing says where the voxels start.
    const std::vector<std::int16_t> ball = ballValues();
    const std::string raw = rawBytes(ball);
    writeBytes(dir.file("tail.nrrd"), nrrdHeader("short", "12 12 12", "gzip") + gzipBytes(raw, size_t(8) << 20));
    why = message([&] { readScan(dir.file("tail.nrrd"), ConversionOptions{}); });
    EXPECT_NE(why.find("needs 3456 bytes"), std::string::npos) << why;
    EXPECT_NE(why.find("hold at least"), std::string::npos) << why;
    writeBytes(dir.file("tail.nrrd"), nrrdHeader("short", "12 12 12", "bzip2") + bzip2Bytes(raw + std::string(size_t(8) << 20, '\0')));
    why = message([&] { readScan(dir.file("tail.nrrd"), ConversionOptions{}); });
    EXPECT_NE(why.find("needs 3456 bytes"), std::string::npos) << why;
    EXPECT_NE(why.find("hold at least"), std::string::npos) << why;
    // A short tail is still counted exactly.
    writeBytes(dir.file("short.nrrd"), nrrdHeader("short", "12 12 12", "gzip") + gzipBytes(raw + std::string(352, '\0')));
    why = message([&] { readScan(dir.file("short.nrrd"), ConversionOptions{}); });
    EXPECT_NE(why.find("hold 3808 (352 more"), std::string::npos) << why;
}

// Item 10 of issue 34: pbzip2 and lbzip2 write several bzip2 streams one after another, and
// `gzip -c a b > c` several gzip members: each is read to its end, as Python's bz2 and gzip do.
TEST(CompressedStreams, ConcatenatedStreamsAreReadWhole)
{
    test::TempDir dir;
    const std::vector<std::int16_t> ball = ballValues();
    const std::string raw = rawBytes(ball);
    const std::string a = raw.substr(0, 1000), b = raw.substr(1000);
    writeBytes(dir.file("two.nrrd"), nrrdHeader("short", "12 12 12", "bzip2") + bzip2Bytes(a) + bzip2Bytes(b));
    writeBytes(dir.file("two.nhdr"), nrrdHeader("short", "12 12 12", "bzip2", "data file: two.raw.bz2\n"));
    writeBytes(dir.file("two.raw.bz2"), bzip2Bytes(a) + bzip2Bytes(b.substr(0, 500)) + bzip2Bytes(b.substr(500)));
    writeBytes(dir.file("twogz.nrrd"), nrrdHeader("short", "12 12 12", "gzip") + gzipBytes(a) + gzipBytes(b));
    test::NiftiFile n;
    n.dims = {12, 12, 12};
    n.values = ball;
    const std::vector<unsigned char> nifti = n.bytes();
    const std::string niftiBytes(nifti.begin(), nifti.end());
    writeBytes(dir.file("two.nii.gz"), gzipBytes(niftiBytes.substr(0, 2000)) + gzipBytes(niftiBytes.substr(2000)));
    for (const char* name : {"two.nrrd", "two.nhdr", "twogz.nrrd", "two.nii.gz"}) {
        Modality m;
        const std::string why = message([&] { m = readScan(dir.file(name), ConversionOptions{}); });
        ASSERT_EQ(why, "(no error)") << name;
        EXPECT_EQ(mismatches(m, ball), 0) << name;
    }
    // Bytes after the last stream that start no other are not data (as gzip and bz2 say).
    writeBytes(dir.file("junk.nrrd"), nrrdHeader("short", "12 12 12", "bzip2") + bzip2Bytes(raw) + "junk");
    EXPECT_EQ(mismatches(readScan(dir.file("junk.nrrd"), ConversionOptions{}), ball), 0);
    // The second of two streams cut short is truncated data still.
    const std::string second = bzip2Bytes(b);
    writeBytes(dir.file("cut.nrrd"), nrrdHeader("short", "12 12 12", "bzip2") + bzip2Bytes(a) + second.substr(0, second.size() / 2));
    EXPECT_THROW(readScan(dir.file("cut.nrrd"), ConversionOptions{}), FormatError);
}

// The CT air rule: inactive at or below air + min(200 HU, 5 % of the range). Lung (about
// -850 HU) lies just above that on a scan of a narrow range, and is data.
TEST(CtBackground, LungJustAboveTheAirToleranceStaysActive)
{
    test::TempDir dir;
    const openvdb::Coord dims(8, 8, 8);
    std::vector<float> v(512);
    size_t lung = 0, air = 0;
    for (size_t i = 0; i < v.size(); ++i) {
        const int z = int(i / 64);
        v[i] = z < 3 ? -1024.0f : z < 5 ? -874.0f : z < 7 ? 40.0f : 1000.0f;
        lung += v[i] == -874.0f;
        air += v[i] == -1024.0f;
    }
    ConversionOptions ct;
    ct.kind = ModalityKind::CT;
    const Modality m = readFloats(dir, dims, v, ct);
    // The range is 2024 HU: the tolerance is 101.2 HU, and air + it is -922.8 HU.
    EXPECT_NE(m.backgroundNote().find("inactive at or below -922.8"), std::string::npos) << m.backgroundNote();
    const auto grid = m.gridAs<openvdb::FloatGrid>();
    EXPECT_EQ(grid->activeVoxelCount(), v.size() - air);
    EXPECT_TRUE(grid->tree().isValueOn(openvdb::Coord(0, 0, 3)));
    EXPECT_EQ(grid->tree().getValue(openvdb::Coord(0, 0, 3)), -874.0f);
    EXPECT_EQ(lung, 128u);
}
