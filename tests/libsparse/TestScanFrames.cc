// Readers beyond one 3-D volume: the frames of 4-D and 5-D scans, NIfTI-2, every NRRD
// encoding, and data that do not match their headers.
#include "NiftiWriter.h"
#include "Compress.h"
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/io/ScanReader.h>

#include <zlib.h>

#include <cmath>
#include <fstream>
#include <limits>

using namespace sparse;
using namespace sparse::io;
using sparse::test::bzip2Bytes;
namespace fs = std::filesystem;

namespace {

/// Voxel (i, j, k) of frame t: never 0, so every voxel is active under the default background.
std::int16_t frameValue(std::int64_t i, std::int64_t j, std::int64_t k, std::int64_t t)
{
    return std::int16_t(1 + i + 10 * j + 100 * k + 1000 * t);
}

/// A NIfTI of 5x4x3 voxels and @a frames volumes (x fastest, then y, z, the frames).
test::NiftiFile series(std::vector<std::int64_t> extraDims, int version = 1)
{
    test::NiftiFile n;
    n.version = version;
    n.dims = {5, 4, 3};
    n.dims.insert(n.dims.end(), extraDims.begin(), extraDims.end());
    const std::int64_t frames = std::int64_t(n.voxels() / 60);
    for (std::int64_t t = 0; t < frames; ++t) {
        for (std::int64_t k = 0; k < 3; ++k) for (std::int64_t j = 0; j < 4; ++j) for (std::int64_t i = 0; i < 5; ++i) {
            n.values.push_back(frameValue(i, j, k, t));
        }
    }
    return n;
}

/// How many voxels of @a m differ from frame @a t of series(); and that all 60 are there.
int frameMismatches(const Modality& m, int t)
{
    auto grid = m.gridAs<openvdb::FloatGrid>();
    EXPECT_EQ(m.indexDims(), openvdb::Coord(5, 4, 3));
    EXPECT_EQ(grid->activeVoxelCount(), 60u);
    int bad = 0;
    auto acc = grid->getConstAccessor();
    for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) {
        bad += acc.getValue(openvdb::Coord(i, j, k)) != float(frameValue(i, j, k, t));
    }
    return bad;
}

void expectSameGeometry(const Modality& a, const Modality& b, double tol = 1e-5)
{
    const openvdb::Mat4d ma = a.indexToWorld(), mb = b.indexToWorld();
    for (int r = 0; r < 4; ++r) for (int c = 0; c < 4; ++c) EXPECT_NEAR(ma(r, c), mb(r, c), tol) << r << "," << c;
}

std::string message(const std::function<void()>& f)
{
    try {
        f();
    } catch (const std::exception& e) {
        return e.what();
    }
    return "(no error)";
}

} // namespace

TEST(ScanFrames, EachFrameOfA4DNiftiIsTheFrameWritten)
{
    test::TempDir dir;
    test::NiftiFile n = series({3});
    n.pixdim[4] = 2500.0;  // TR in ms
    n.xyztUnits = 2 | 16;
    n.toffset = 500.0;
    for (const char* name : {"fmri.nii", "fmri.nii.gz"}) {
        n.write(dir.file(name));
        for (int t = 0; t < 3; ++t) {
            ConversionOptions o;
            o.frame = t;
            const Modality m = readScan(dir.file(name), o);
            EXPECT_EQ(frameMismatches(m, t), 0) << name << " frame " << t;
            // The same volume as a 3-D NIfTI-1: the same grid.
            test::NiftiFile one = n;
            one.dims.resize(3);
            one.values.assign(n.values.begin() + 60 * t, n.values.begin() + 60 * (t + 1));
            one.write(dir.file("one.nii"));
            const Modality ref = readScan(dir.file("one.nii"), ConversionOptions{});
            expectSameGeometry(m, ref);
            EXPECT_FALSE(ref.frame());
            ASSERT_TRUE(m.frame());
            EXPECT_EQ(m.frame()->index, t);
            EXPECT_EQ(m.frame()->count, 3);
            ASSERT_TRUE(m.frame()->time);
            EXPECT_NEAR(*m.frame()->time, 0.5 + 2.5 * t, 1e-9);  // toffset + t x TR, ms -> s
        }
        // Without a frame: refused, saying how to pick one; a frame past the end: refused.
        const std::string all = message([&] { readScan(dir.file(name), ConversionOptions{}); });
        for (const char* needle : {"5x4x3x3", "3 volumes", "--frame N (0 to 2", "--frames A:B", "--list-frames"}) {
            EXPECT_NE(all.find(needle), std::string::npos) << needle << " in: " << all;
        }
        ConversionOptions past;
        past.frame = 3;
        EXPECT_THROW(readScan(dir.file(name), past), ValueError);
        const std::vector<Modality> frames = readScanFrames(dir.file(name), ConversionOptions{}, 1, 2);
        ASSERT_EQ(frames.size(), 2u);
        EXPECT_EQ(frames[0].name(), "fmri_t001");
        EXPECT_EQ(frames[1].name(), "fmri_t002");
        EXPECT_EQ(frameMismatches(frames[1], 2), 0);
    }
    const ScanFrames listed = listFrames(dir.file("fmri.nii.gz"));
    EXPECT_EQ(listed.shape, "5x4x3x3");
    EXPECT_EQ(listed.axis, "time");
    ASSERT_EQ(listed.frames.size(), 3u);
    EXPECT_EQ(listed.frames[2].describe(), "frame 2 of 3: t = 5.5 s (NIfTI header)");
}

TEST(ScanFrames, AFiveDimensionalNiftiIsReadInFileOrder)
{
    // ITK 5.2 reads this as 5x4x3x2 and drops the fifth axis; sparse reads all 6 volumes.
    test::TempDir dir;
    series({2, 3}).write(dir.file("five.nii"));
    EXPECT_EQ(listFrames(dir.file("five.nii")).frames.size(), 6u);
    const std::vector<Modality> all = readScanFrames(dir.file("five.nii"), ConversionOptions{}, 0, 5);
    ASSERT_EQ(all.size(), 6u);
    for (int t = 0; t < 6; ++t) EXPECT_EQ(frameMismatches(all[size_t(t)], t), 0) << t;
}

TEST(ScanFrames, AHeaderClaimingMillionsOfVolumesIsRefusedBeforeTheyAreListed)
{
    test::TempDir dir;
    test::NiftiFile n;
    n.version = 2;  // 64-bit dims (NIfTI-1 stops at 32767 per axis)
    n.dims = {1, 1, 1, 3000000};
    n.write(dir.file("many.nii"));
    const std::string why = message([&] { listFrames(dir.file("many.nii")); });
    EXPECT_NE(why.find("3000000 volumes: expected at most 1048576"), std::string::npos) << why;
    EXPECT_THROW(readScan(dir.file("many.nii"), ConversionOptions{}), FormatError);
}

TEST(ScanFrames, FslAndBidsSidecarsGiveGradientsAndFrameTimes)
{
    test::TempDir dir;
    series({3}).write(dir.file("dwi.nii.gz"));
    std::ofstream(dir.file("dwi.bval")) << "0 1000 2000\n";
    std::ofstream(dir.file("dwi.bvec")) << "0 1 0\n0 0 0.6\n0 0 0.8\n";
    const ScanFrames dwi = listFrames(dir.file("dwi.nii.gz"));
    EXPECT_EQ(dwi.axis, "gradient");
    ASSERT_EQ(dwi.frames.size(), 3u);
    EXPECT_EQ(*dwi.frames[1].bValue, 1000.0);
    EXPECT_EQ(*dwi.frames[2].direction, openvdb::Vec3d(0, 0.6, 0.8));
    ConversionOptions o;
    o.frame = 2;
    const Modality m = readScan(dir.file("dwi.nii.gz"), o);
    ASSERT_TRUE(m.frame() && m.frame()->bValue);
    EXPECT_EQ(*m.frame()->bValue, 2000.0);
    EXPECT_EQ(frameMismatches(m, 2), 0);

    // A sidecar that does not match the frames is refused with both counts.
    std::ofstream(dir.file("dwi.bval"), std::ios::trunc) << "0 1000\n";
    const std::string bad = message([&] { listFrames(dir.file("dwi.nii.gz")); });
    EXPECT_NE(bad.find("has 2 values, the scan has 3 frames"), std::string::npos) << bad;
}

class Nifti2 : public ::testing::TestWithParam<int> {};

TEST_P(Nifti2, GeometryAndValuesMatchTheNifti1WithTheSameFields)
{
    test::TempDir dir;
    test::NiftiFile n = series({});
    n.slope = 0.5;
    n.inter = -3.0;
    switch (GetParam()) {
    case 0: {  // an oblique sform
        const double c = std::cos(0.3), s = std::sin(0.3);
        const double srow[12] = {0.5 * c, -0.8 * s, 0, 10, 0.5 * s, 0.8 * c, 0, -20, 0, 0, 2, 30};
        std::copy(srow, srow + 12, n.srow);
        break;
    }
    case 1: {  // a qform only: 40 degrees about (1, 2, 2)/3, qfac -1
        n.sformCode = 0;
        n.qformCode = 1;
        const double half = 0.5 * 40.0 * M_PI / 180.0;
        n.quatern[0] = std::sin(half) / 3.0;
        n.quatern[1] = 2.0 * std::sin(half) / 3.0;
        n.quatern[2] = 2.0 * std::sin(half) / 3.0;
        n.quatern[3] = -7.0; n.quatern[4] = 3.0; n.quatern[5] = 11.0;
        n.pixdim[0] = -1.0;
        break;
    }
    default:  // neither: the voxel sizes
        n.sformCode = 0;
        n.qformCode = 0;
        break;
    }
    n.write(dir.file("v1.nii"));
    const Modality one = readScan(dir.file("v1.nii"), ConversionOptions{});
    for (bool big : {false, true}) {
        test::NiftiFile two = n;
        two.version = 2;
        two.bigEndian = big;
        for (const char* name : {"v2.nii", "v2.nii.gz"}) {
            two.write(dir.file(name));
            const Modality m = readScan(dir.file(name), ConversionOptions{});
            expectSameGeometry(m, one);
            auto a = m.gridAs<openvdb::FloatGrid>()->getConstAccessor();
            auto b = one.gridAs<openvdb::FloatGrid>()->getConstAccessor();
            int bad = 0;
            for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) {
                const openvdb::Coord ijk(i, j, k);
                bad += a.getValue(ijk) != b.getValue(ijk) || a.getValue(ijk) != float(0.5 * frameValue(i, j, k, 0) - 3.0);
            }
            EXPECT_EQ(bad, 0) << name << (big ? " big-endian" : "");
            EXPECT_EQ(m.valueRange(), one.valueRange());
        }
    }
}

INSTANTIATE_TEST_SUITE_P(Transforms, Nifti2, ::testing::Values(0, 1, 2),
    [](const auto& info) { return std::string(info.param == 0 ? "Sform" : info.param == 1 ? "QformOnly" : "Neither"); });

namespace {

/// A ball of radius 5 voxels in a 12^3 short volume: 100 inside, 0 outside, and its bytes.
std::vector<std::int16_t> ballValues()
{
    std::vector<std::int16_t> v;
    for (int k = 0; k < 12; ++k) for (int j = 0; j < 12; ++j) for (int i = 0; i < 12; ++i) {
        const double r = std::sqrt((i - 5.5) * (i - 5.5) + (j - 5.5) * (j - 5.5) + (k - 5.5) * (k - 5.5));
        v.push_back(std::int16_t(r < 5.0 ? 100 + i : 0));
    }
    return v;
}

std::string nrrdHeader(const std::string& encoding, const std::string& extra = "")
{
    return "NRRD0004\ntype: short\ndimension: 3\nsizes: 12 12 12\nspace: left-posterior-superior\n"
           "space directions: (0.5,0,0) (0,0.56,0.42) (0,-0.9,1.2)\nspace origin: (-3,4,5)\nendian: little\nencoding: "
        + encoding + "\n" + extra;
}

std::string rawBytes(const std::vector<std::int16_t>& v)
{
    return std::string(reinterpret_cast<const char*>(v.data()), v.size() * 2);
}

std::string gzipBytes(const std::string& raw)
{
    z_stream z{};
    deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY);
    std::string out(compressBound(uLong(raw.size())) + 64, '\0');
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(raw.data()));
    z.avail_in = uInt(raw.size());
    z.next_out = reinterpret_cast<Bytef*>(out.data());
    z.avail_out = uInt(out.size());
    deflate(&z, Z_FINISH);
    out.resize(z.total_out);
    deflateEnd(&z);
    return out;
}

std::string hexBytes(const std::string& raw)
{
    static const char* digits = "0123456789abcdef";
    std::string out;
    for (size_t i = 0; i < raw.size(); ++i) {
        out += digits[(unsigned char)raw[i] >> 4];
        out += digits[(unsigned char)raw[i] & 15];
        if (i % 32 == 31) out += '\n';
    }
    return out + "\n";
}

std::string asciiValues(const std::vector<std::int16_t>& v, const std::string& more = "")
{
    std::string out;
    for (size_t i = 0; i < v.size(); ++i) out += std::to_string(v[i]) + (i % 12 == 11 ? "\n" : " ");
    return out + more;
}

void writeText(const std::string& path, const std::string& bytes)
{
    std::ofstream(path, std::ios::binary) << bytes;
}

} // namespace

TEST(NrrdEncodings, EveryEncodingOfTheSameBallGivesIdenticalGrids)
{
    test::TempDir dir;
    const std::vector<std::int16_t> ball = ballValues();
    const std::string raw = rawBytes(ball);
    writeText(dir.file("raw.nrrd"), nrrdHeader("raw") + "\n" + raw);
    writeText(dir.file("ascii.nrrd"), nrrdHeader("ascii") + "\n" + asciiValues(ball));
    writeText(dir.file("hex.nrrd"), nrrdHeader("hex") + "\n" + hexBytes(raw));
    writeText(dir.file("gzip.nrrd"), nrrdHeader("gzip") + "\n" + gzipBytes(raw));
    writeText(dir.file("bzip2.nrrd"), nrrdHeader("bzip2") + "\n" + bzip2Bytes(raw));
    writeText(dir.file("bzip2.nhdr"), nrrdHeader("bzip2", "data file: bzip2.raw.bz2\n") + "\n");
    writeText(dir.file("bzip2.raw.bz2"), bzip2Bytes(raw));

    const Modality ref = readScan(dir.file("raw.nrrd"), ConversionOptions{});
    auto refGrid = ref.gridAs<openvdb::FloatGrid>();
    size_t inside = 0;
    for (auto v : ball) inside += v != 0;
    ASSERT_EQ(refGrid->activeVoxelCount(), inside);
    EXPECT_EQ(refGrid->tree().getValue(openvdb::Coord(5, 5, 5)), 105.0f);
    for (const char* name : {"ascii.nrrd", "hex.nrrd", "gzip.nrrd", "bzip2.nrrd", "bzip2.nhdr"}) {
        const Modality m = readScan(dir.file(name), ConversionOptions{});
        auto grid = m.gridAs<openvdb::FloatGrid>();
        expectSameGeometry(m, ref, 0.0);
        EXPECT_EQ(grid->activeVoxelCount(), refGrid->activeVoxelCount()) << name;
        int bad = 0;
        for (auto it = refGrid->cbeginValueOn(); it; ++it) bad += grid->tree().getValue(it.getCoord()) != *it;
        EXPECT_EQ(bad, 0) << name;
    }
    // More values than the sizes need, with nothing saying where they start: refused with both counts.
    writeText(dir.file("long.nrrd"), nrrdHeader("ascii") + "\n" + asciiValues(ball, "1 2 3\n"));
    std::string why = message([&] { readScan(dir.file("long.nrrd"), ConversionOptions{}); });
    EXPECT_NE(why.find("needs 1728 values"), std::string::npos) << why;
    EXPECT_NE(why.find("holds 1731"), std::string::npos) << why;
    writeText(dir.file("long.nrrd"), nrrdHeader("bzip2") + "\n" + bzip2Bytes(raw + std::string(352, '\0')));
    why = message([&] { readScan(dir.file("long.nrrd"), ConversionOptions{}); });
    EXPECT_NE(why.find("needs 3456 bytes"), std::string::npos) << why;
    EXPECT_NE(why.find("hold 3808 (352 more"), std::string::npos) << why;
    writeText(dir.file("bad.nrrd"), nrrdHeader("hex") + "\n" + hexBytes(raw) + "zz\n");
    EXPECT_THROW(readScan(dir.file("bad.nrrd"), ConversionOptions{}), FormatError);
    writeText(dir.file("cut.nrrd"), nrrdHeader("bzip2") + "\n" + bzip2Bytes(raw.substr(0, 1000)));
    why = message([&] { readScan(dir.file("cut.nrrd"), ConversionOptions{}); });
    EXPECT_NE(why.find("truncated"), std::string::npos) << why;
}

TEST(NrrdEncodings, ADiffusionNrrdsGradientListIsItsFrames)
{
    // Slicer's layout: the gradient list is the first (fastest) axis, with DWMRI keys.
    test::TempDir dir;
    std::string header = "NRRD0004\ntype: short\ndimension: 4\nsizes: 4 5 4 3\nkinds: list space space space\n"
        "space: left-posterior-superior\nspace directions: none (1,0,0) (0,1,0) (0,0,1)\nspace origin: (0,0,0)\n"
        "endian: little\nencoding: gzip\nDWMRI_b-value:=1000\nDWMRI_gradient_0000:=0 0 0\n"
        "DWMRI_gradient_0001:=1 0 0\nDWMRI_gradient_0002:=0 0.6 0.8\nDWMRI_gradient_0003:=0 0 0.5\n\n";
    std::vector<std::int16_t> v;
    for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) {
        for (int g = 0; g < 4; ++g) v.push_back(frameValue(i, j, k, g));
    }
    writeText(dir.file("dwi.nrrd"), header + gzipBytes(rawBytes(v)));
    const ScanFrames listed = listFrames(dir.file("dwi.nrrd"));
    EXPECT_EQ(listed.axis, "gradient");
    ASSERT_EQ(listed.frames.size(), 4u);
    EXPECT_DOUBLE_EQ(*listed.frames[3].bValue, 250.0);  // b x |g|^2
    EXPECT_EQ(*listed.frames[3].direction, openvdb::Vec3d(0, 0, 1));
    EXPECT_THROW(readScan(dir.file("dwi.nrrd"), ConversionOptions{}), FormatError);
    const std::vector<Modality> frames = readScanFrames(dir.file("dwi.nrrd"), ConversionOptions{}, 0, 3);
    for (int g = 0; g < 4; ++g) {
        EXPECT_EQ(frameMismatches(frames[size_t(g)], g), 0) << g;
        EXPECT_EQ(frames[size_t(g)].frame()->bValue, listed.frames[size_t(g)].bValue);
    }
}

TEST(LongerData, EveryFormatRefusesDataLongerThanItsHeaderWithBothCounts)
{
    test::TempDir dir;
    const test::NiftiFile n = series({});
    for (const char* name : {"long.nii", "long.nii.gz"}) {
        n.write(dir.file(name), 352);
        const std::string why = message([&] { readScan(dir.file(name), ConversionOptions{}); });
        EXPECT_NE(why.find("needs 120 bytes of voxel data from byte 352"), std::string::npos) << why;
        EXPECT_NE(why.find("holds 472 (352 more)"), std::string::npos) << why;
    }
    const std::string raw(2 * 60, '\1');
    const std::string mhd = "ObjectType = Image\nNDims = 3\nDimSize = 5 4 3\nElementType = MET_SHORT\n"
                            "ElementDataFile = long.raw\n";
    writeText(dir.file("long.mhd"), mhd);
    writeText(dir.file("long.raw"), raw + std::string(352, '\0'));
    std::string why = message([&] { readScan(dir.file("long.mhd"), ConversionOptions{}); });
    EXPECT_NE(why.find("needs 120 bytes"), std::string::npos) << why;
    EXPECT_NE(why.find("holds 472 (352 more; a HeaderSize says where the voxels start)"), std::string::npos) << why;
    // With a HeaderSize the extra bytes are a header, and the voxels are read after them.
    writeText(dir.file("skip.mhd"), "ObjectType = Image\nNDims = 3\nDimSize = 5 4 3\nElementType = MET_SHORT\n"
                                    "HeaderSize = 352\nElementDataFile = skip.raw\n");
    writeText(dir.file("skip.raw"), std::string(352, '\0') + raw);
    EXPECT_EQ(readScan(dir.file("skip.mhd"), ConversionOptions{}).gridAs<openvdb::FloatGrid>()->activeVoxelCount(), 60u);
}

TEST(NrrdEncodings, AFiveDimensionalNrrdsVolumesAreItsFramesInFileOrder)
{
    test::TempDir dir;
    std::vector<std::int16_t> v;
    for (int t = 0; t < 6; ++t) {
        for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) v.push_back(frameValue(i, j, k, t));
    }
    writeText(dir.file("five.nrrd"), "NRRD0004\ntype: short\ndimension: 5\nsizes: 5 4 3 2 3\nendian: little\nencoding: bzip2\n\n"
                                         + bzip2Bytes(rawBytes(v)));
    const ScanFrames listed = listFrames(dir.file("five.nrrd"));
    EXPECT_EQ(listed.shape, "5x4x3x2x3");
    ASSERT_EQ(listed.frames.size(), 6u);
    const std::vector<Modality> frames = readScanFrames(dir.file("five.nrrd"), ConversionOptions{}, 0, 5);
    ASSERT_EQ(frames.size(), 6u);
    for (int t = 0; t < 6; ++t) EXPECT_EQ(frameMismatches(frames[size_t(t)], t), 0) << t;
}

TEST(NrrdEncodings, AListAxisOfThreeIsThreeFramesNotAColour)
{
    // ITK reads a "list" axis as the voxels' components, even of three; sparse reads the kind.
    test::TempDir dir;
    std::vector<std::int16_t> v;
    for (int t = 0; t < 3; ++t) {
        for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) v.push_back(frameValue(i, j, k, t));
    }
    writeText(dir.file("three.nrrd"), "NRRD0004\ntype: short\ndimension: 4\nsizes: 5 4 3 3\nkinds: space space space list\n"
                                          "endian: little\nencoding: raw\n\n" + rawBytes(v));
    EXPECT_THROW(readScan(dir.file("three.nrrd"), ConversionOptions{}), FormatError);
    const std::vector<Modality> frames = readScanFrames(dir.file("three.nrrd"), ConversionOptions{}, 0, 2);
    ASSERT_EQ(frames.size(), 3u);
    for (int t = 0; t < 3; ++t) EXPECT_EQ(frameMismatches(frames[size_t(t)], t), 0) << t;
}

// --- NIfTI fields and frame metadata (issue 34) ---------------------------------------------

namespace {

/// The value of voxel (i, j, k) of @a m (frame @a t of series(), as read).
float voxel(const Modality& m, int i, int j, int k)
{
    return m.gridAs<openvdb::FloatGrid>()->tree().getValue(openvdb::Coord(i, j, k));
}

/// @a n as a 3-D NIfTI-1, a 3-D NIfTI-2 and frame 1 of a 4-D NIfTI-1, each read: every way
/// into sparse's NIfTI reader.
std::vector<std::pair<std::string, Modality>> everyNiftiPath(const test::TempDir& dir, test::NiftiFile n)
{
    std::vector<std::pair<std::string, Modality>> out;
    n.write(dir.file("v1.nii"));
    out.emplace_back("NIfTI-1", readScan(dir.file("v1.nii"), ConversionOptions{}));
    n.write(dir.file("v1.nii.gz"));
    out.emplace_back("NIfTI-1 gz", readScan(dir.file("v1.nii.gz"), ConversionOptions{}));
    test::NiftiFile two = n;
    two.version = 2;
    two.write(dir.file("v2.nii"));
    out.emplace_back("NIfTI-2", readScan(dir.file("v2.nii"), ConversionOptions{}));
    test::NiftiFile four = n;
    four.dims.push_back(2);
    four.values.insert(four.values.begin(), n.values.begin(), n.values.end());  // frame 1 is n's volume
    four.write(dir.file("four.nii"));
    ConversionOptions o;
    o.frame = 1;
    out.emplace_back("4-D frame", readScan(dir.file("four.nii"), o));
    return out;
}

} // namespace

TEST(NiftiFields, ASlopeOfZeroOrNaNMeansNoScalingWhateverTheIntercept)
{
    // The NIfTI standard and nibabel: scl_slope 0 means no scaling. ITK's niftilib read it as
    // "the intercept alone" for a 3-D NIfTI-1, while sparse's reader did not scale.
    test::TempDir dir;
    for (double slope : {0.0, std::nan("")}) {
        test::NiftiFile n = series({});
        n.slope = slope;
        n.inter = 5.0;
        for (const auto& [path, m] : everyNiftiPath(dir, n)) {
            EXPECT_EQ(frameMismatches(m, 0), 0) << path << ", slope " << slope;
        }
    }
    // A slope with an intercept: v x slope + inter, the same in every way in.
    test::NiftiFile n = series({});
    n.slope = 2.0;
    n.inter = 5.0;
    for (const auto& [path, m] : everyNiftiPath(dir, n)) {
        EXPECT_EQ(voxel(m, 4, 3, 2), float(2 * frameValue(4, 3, 2, 0) + 5)) << path;
        EXPECT_EQ(voxel(m, 0, 0, 0), 7.0f) << path;
    }
    // A slope with a non-finite intercept: refused, as nibabel does.
    n.inter = std::nan("");
    n.write(dir.file("badinter.nii"));
    const std::string why = message([&] { readScan(dir.file("badinter.nii"), ConversionOptions{}); });
    EXPECT_NE(why.find("badinter.nii: NIfTI scl_inter (the intercept) is nan with scl_slope 2: expected a finite intercept"),
              std::string::npos) << why;
}

TEST(NiftiFields, AnAllZeroSformFallsBackToTheQformOrIsRefused)
{
    test::TempDir dir;
    test::NiftiFile n = series({});
    std::fill(n.srow, n.srow + 12, 0.0);  // sform_code 1, every srow 0
    n.qformCode = 1;
    n.quatern[3] = 7.0; n.quatern[4] = -3.0; n.quatern[5] = 11.0;  // the origin, RAS
    for (const auto& [path, m] : everyNiftiPath(dir, n)) {
        const openvdb::Mat4d a = m.indexToWorld();
        EXPECT_DOUBLE_EQ(a(0, 3), -7.0) << path;  // LPS
        EXPECT_DOUBLE_EQ(a(1, 3), 3.0) << path;
        EXPECT_DOUBLE_EQ(a(2, 3), 11.0) << path;
        EXPECT_DOUBLE_EQ(a(0, 0), -0.5) << path;
        EXPECT_DOUBLE_EQ(a(2, 2), 2.0) << path;
    }
    // No qform to fall back to: nothing says where the voxels are. Refused, not placed at 0.
    n.qformCode = 0;
    for (int version : {1, 2}) {
        n.version = version;
        n.write(dir.file("zero.nii"));
        for (const std::string& why : {message([&] { readScan(dir.file("zero.nii"), ConversionOptions{}); }),
                                       message([&] { listFrames(dir.file("zero.nii")); })}) {
            EXPECT_NE(why.find("zero.nii: NIfTI sform (sform_code 1) is singular"), std::string::npos) << why;
            EXPECT_NE(why.find("and qform_code is 0: no transform says where the voxels are"), std::string::npos) << why;
        }
    }
}

TEST(NiftiFields, AQuaternionThatIsNotARotationIsRefused)
{
    test::TempDir dir;
    test::NiftiFile n = series({});
    n.sformCode = 0;
    n.qformCode = 1;
    n.quatern[0] = n.quatern[1] = n.quatern[2] = 5.0;
    n.write(dir.file("quat.nii"));
    const std::string why = message([&] { readScan(dir.file("quat.nii"), ConversionOptions{}); });
    EXPECT_NE(why.find("quat.nii: NIfTI qform quaternion (quatern_b, _c, _d) = (5, 5, 5) has b^2 + c^2 + d^2 = 75: expected at most 1"),
              std::string::npos) << why;
    // A unit quaternion as float32 stores it (a 180 degree turn about (1, 1, 0)/sqrt(2)): read.
    n.quatern[0] = n.quatern[1] = std::sqrt(0.5);
    n.quatern[2] = 0.0;
    n.write(dir.file("quat.nii"));
    const openvdb::Mat4d a = readScan(dir.file("quat.nii"), ConversionOptions{}).indexToWorld();
    EXPECT_NEAR(a(0, 1), -0.8, 1e-5);  // x' = y, RAS -> LPS
    EXPECT_NEAR(a(1, 0), -0.5, 1e-5);
    EXPECT_NEAR(a(2, 2), -2.0, 1e-5);
}

TEST(NiftiFields, FrameTimesAndDurationsMustBeFiniteAndNotNegative)
{
    test::TempDir dir;
    test::NiftiFile n = series({3});
    n.xyztUnits = 2 | 8;
    n.pixdim[4] = std::numeric_limits<double>::infinity();
    n.write(dir.file("inf.nii"));
    std::string why = message([&] { listFrames(dir.file("inf.nii")); });
    EXPECT_NE(why.find("inf.nii: NIfTI pixdim[4] (the step along axis 4, the time between volumes) is inf: expected a finite number"),
              std::string::npos) << why;
    n.pixdim[4] = -2.0;
    n.write(dir.file("negative.nii"));
    ConversionOptions o;
    o.frame = 0;
    why = message([&] { readScan(dir.file("negative.nii"), o); });
    EXPECT_NE(why.find("negative.nii: NIfTI pixdim[4] (the time between volumes) is -2: expected a duration >= 0"), std::string::npos)
        << why;
    n.pixdim[4] = 2.0;
    n.toffset = std::nan("");
    n.write(dir.file("toffset.nii"));
    why = message([&] { listFrames(dir.file("toffset.nii")); });
    EXPECT_NE(why.find("toffset.nii: NIfTI toffset (the time of the first volume) is nan"), std::string::npos) << why;

    // A BIDS sidecar's negative duration, negative echo time, or a repetition time of 0.
    n.toffset = 0.0;
    n.write(dir.file("pet.nii"));
    const std::pair<const char*, const char*> sidecars[] = {
        {R"({"FrameTimesStart": [0, 10, 20], "FrameDuration": [10, -5, 10]})", "pet.json: FrameDuration of frame 1 is -5: expected a duration >= 0 (s)"},
        {R"({"FrameDuration": -10})", "pet.json: FrameDuration is -10: expected a duration >= 0 (s)"},
        {R"({"EchoTime": -0.03})", "pet.json: EchoTime is -0.03: expected a duration >= 0 (s)"},
        {R"({"RepetitionTime": 0})", "pet.json: RepetitionTime is 0: expected a time > 0 (s)"},
        {R"({"RepetitionTime": "2"})", "pet.json: RepetitionTime is \"2\": expected a time > 0 (s)"}};
    for (const auto& [json, expected] : sidecars) {
        std::ofstream(dir.file("pet.json"), std::ios::trunc) << json;
        why = message([&] { listFrames(dir.file("pet.nii")); });
        EXPECT_NE(why.find(expected), std::string::npos) << json << ": " << why;
        why = message([&] { readScan(dir.file("pet.nii"), o); });
        EXPECT_NE(why.find(expected), std::string::npos) << json << ": " << why;
    }
}

TEST(NiftiFields, ARepetitionTimeAloneTimesTheFramesFromZero)
{
    // A BIDS fMRI sidecar: no FrameTimesStart, frame t starts at t x RepetitionTime.
    test::TempDir dir;
    test::NiftiFile n = series({4});
    n.xyztUnits = 2;  // no time unit: the header gives no times
    n.write(dir.file("bold.nii.gz"));
    std::ofstream(dir.file("bold.json")) << R"({"RepetitionTime": 2.5, "EchoTime": 0.03})";
    const ScanFrames listed = listFrames(dir.file("bold.nii.gz"));
    EXPECT_EQ(listed.axis, "time");
    ASSERT_EQ(listed.frames.size(), 4u);
    for (int t = 0; t < 4; ++t) {
        ASSERT_TRUE(listed.frames[size_t(t)].time) << t;
        EXPECT_EQ(*listed.frames[size_t(t)].time, 2.5 * t) << t;
        EXPECT_EQ(*listed.frames[size_t(t)].echoTime, 0.03) << t;
        EXPECT_EQ(listed.frames[size_t(t)].origin, "bold.json");
    }
    const std::vector<Modality> frames = readScanFrames(dir.file("bold.nii.gz"), ConversionOptions{}, 0, 1);
    ASSERT_EQ(frames.size(), 2u);
    EXPECT_EQ(*frames[0].frame()->time, 0.0);
    EXPECT_EQ(*frames[1].frame()->time, 2.5);
}

TEST(NrrdEncodings, ATimeAxisTimesTheFramesFromItsAxisMin)
{
    // A time axis: frame t at "axis mins" + t x "spacings" (1.5 s, then every 0.25 s).
    test::TempDir dir;
    std::vector<std::int16_t> v;
    for (int t = 0; t < 3; ++t) {
        for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) v.push_back(frameValue(i, j, k, t));
    }
    writeText(dir.file("dyn.nrrd"), "NRRD0004\ntype: short\ndimension: 4\nsizes: 5 4 3 3\nkinds: domain domain domain time\n"
                                        "spacings: 1 1 1 0.25\naxis mins: 0 0 0 1.5\nendian: little\nencoding: raw\n\n" + rawBytes(v));
    const ScanFrames listed = listFrames(dir.file("dyn.nrrd"));
    EXPECT_EQ(listed.axis, "time");
    ASSERT_EQ(listed.frames.size(), 3u);
    for (int t = 0; t < 3; ++t) {
        ASSERT_TRUE(listed.frames[size_t(t)].time) << t;
        EXPECT_EQ(*listed.frames[size_t(t)].time, 1.5 + 0.25 * t) << t;
        EXPECT_EQ(listed.frames[size_t(t)].origin, "NRRD time axis");
    }
    const std::vector<Modality> frames = readScanFrames(dir.file("dyn.nrrd"), ConversionOptions{}, 1, 2);
    ASSERT_EQ(frames.size(), 2u);
    EXPECT_EQ(frameMismatches(frames[1], 2), 0);
    EXPECT_EQ(*frames[0].frame()->time, 1.75);
    EXPECT_EQ(*frames[1].frame()->time, 2.0);
}
