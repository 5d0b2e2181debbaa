// Issue 34: bad input, round 3 (this file's part of it): NaN voxels read as no data, infinite
// ones refused; compressed tails not inflated to their end; concatenated compressed streams.
#include "NiftiWriter.h"
#include "Compress.h"
#include "ToolRun.h"

#include <sparse/Image.h>

#include <nlohmann/json.hpp>

#include <zlib.h>

#include <cmath>
#include <cstring>
#include <limits>

using namespace sparse;
using namespace sparse::test;
using nlohmann::json;

namespace {

/// A float32 NIfTI-1 (.nii, or gzip-compressed for .nii.gz) of @a dims holding @a values.
void writeFloatNifti(const std::string& path, const std::vector<std::int64_t>& dims, const std::vector<float>& values)
{
    NiftiFile n;
    n.dims = dims;
    std::vector<unsigned char> b = n.bytes();
    b.resize(352);
    const std::int16_t datatype = 16, bitpix = 32;
    std::memcpy(b.data() + 70, &datatype, 2);
    std::memcpy(b.data() + 72, &bitpix, 2);
    const auto* v = reinterpret_cast<const unsigned char*>(values.data());
    b.insert(b.end(), v, v + values.size() * 4);
    if (path.size() > 3 && path.compare(path.size() - 3, 3, ".gz") == 0) {
        gzFile f = gzopen(path.c_str(), "wb");
        gzwrite(f, b.data(), unsigned(b.size()));
        gzclose(f);
    } else {
        std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
    }
}

/// A 24^3 scan as resampling leaves it: a ball of values 100..199 with NaN outside it, in a
/// box (one face of the ball's box is data at 0).
std::vector<float> maskedBall(size_t& nan)
{
    std::vector<float> v;
    nan = 0;
    for (int k = 0; k < 24; ++k) for (int j = 0; j < 24; ++j) for (int i = 0; i < 24; ++i) {
        const int r2 = (i - 12) * (i - 12) + (j - 12) * (j - 12) + (k - 12) * (k - 12);
        const bool in = r2 <= 81;
        v.push_back(in ? float(100 + (i + j + k) % 100) : std::numeric_limits<float>::quiet_NaN());
        nan += !in;
    }
    return v;
}

} // namespace

// Resampled scans from SPM, FSL and nibabel carry NaN outside their field or mask.
TEST(BadInputNan, NanVoxelsConvertAsNoDataCountedByConvertAndInfo)
{
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    size_t nan = 0;
    const std::vector<float> v = maskedBall(nan);
    writeFloatNifti(d + "masked.nii.gz", {24, 24, 24}, v);
    const Result r = convert(dir, "-v -o " + d + "s.vdb -i " + d + "masked.nii.gz --kind MR");
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_NE(r.err.find("NaN voxels of masked: " + std::to_string(nan) + " (no data"), std::string::npos) << r.err;

    const Result text = info(dir, d + "s.vdb");
    ASSERT_EQ(text.rc, 0) << text.err;
    EXPECT_NE(text.out.find("NaN voxels     " + std::to_string(nan)), std::string::npos) << text.out;
    const Result js = info(dir, "--json " + d + "s.vdb");
    ASSERT_EQ(js.rc, 0) << js.err;
    const json m = json::parse(js.out)["modalities"][0];
    EXPECT_EQ(m["nan_voxels"].get<std::uint64_t>(), nan);
    EXPECT_EQ(m["active_voxels"].get<std::uint64_t>(), v.size() - nan);
    float lo = 1e9f, hi = -1e9f;
    for (float x : v) {
        if (!std::isnan(x)) lo = std::min(lo, x), hi = std::max(hi, x);
    }
    EXPECT_EQ(m["value_range"][0].get<double>(), double(lo));
    EXPECT_EQ(m["value_range"][1].get<double>(), double(hi));

    // It renders: the ball, on a transparent background, no NaN anywhere.
    const Result png = render(dir, "-q " + d + "s.vdb --size 32x32 --model-store off -o " + d + "s.exr");
    ASSERT_EQ(png.rc, 0) << png.err;
    int w = 0, h = 0;
    const std::vector<openvdb::Vec4s> px = readRgbaImage(d + "s.exr", w, h);
    ASSERT_EQ(size_t(w) * size_t(h), px.size());
    float centre = 0.0f, corner = px.front()[3];
    size_t finite = 0;
    for (const auto& p : px) finite += std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]) && std::isfinite(p[3]);
    centre = px[size_t(h / 2) * size_t(w) + size_t(w / 2)][3];
    EXPECT_EQ(finite, px.size());
    EXPECT_GT(centre, 0.1f);
    EXPECT_EQ(corner, 0.0f);
}

TEST(BadInputNan, NanErrorRefusesAndInfinityIsRefusedEitherWay)
{
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    size_t nan = 0;
    std::vector<float> v = maskedBall(nan);
    writeFloatNifti(d + "masked.nii", {24, 24, 24}, v);
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "masked.nii --nan error", 1, {"masked.nii", std::to_string(nan) + " voxels are NaN"});
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "masked.nii --nan zero", 2, {"--nan", "expected no-data"});
    v[12 + 24 * 12 + 24 * 24 * 12] = std::numeric_limits<float>::infinity();
    writeFloatNifti(d + "inf.nii", {24, 24, 24}, v);
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "inf.nii", 1, {"inf.nii", "1 voxel values are infinite"});
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "inf.nii --nan error", 1, {"inf.nii", "infinite"});
    writeFloatNifti(d + "none.nii", {4, 4, 4}, std::vector<float>(64, std::numeric_limits<float>::quiet_NaN()));
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "none.nii", 1, {"none.nii", "every voxel (64) is NaN"});
    // The help says what --nan does.
    const Result help = convert(dir, "--help");
    EXPECT_NE(help.out.find("--nan POLICY"), std::string::npos) << help.out;
    EXPECT_NE(help.out.find("no-data"), std::string::npos) << help.out;
}

// Item 7: a .nii.gz of 16^3 voxels and 200 MB of zeros after them (200 KB compressed) is refused
// after a little inflating, "at least" so much more.
TEST(BadInputNan, ACompressedTailIsRefusedWithoutInflatingItAll)
{
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    NiftiFile n;
    n.dims = {16, 16, 16};
    n.write(d + "tail.nii.gz", size_t(200) << 20);
    ASSERT_LT(fs::file_size(d + "tail.nii.gz"), size_t(1) << 20);
    expectFailure(dir, "-o " + d + "s.vdb -i " + d + "tail.nii.gz", 1, {"tail.nii.gz", "needs 8192 bytes", "at least"});
}

// Item 10: pbzip2 and lbzip2 write several bzip2 streams; each is data.
TEST(BadInputNan, MultiStreamBzip2Converts)
{
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    std::string raw;
    for (int i = 0; i < 16 * 16 * 16; ++i) {
        const std::int16_t x = std::int16_t(i % 13 == 0 ? 0 : 10 + i % 90);
        raw.append(reinterpret_cast<const char*>(&x), 2);
    }
    std::ofstream(d + "multi.nrrd", std::ios::binary)
        << "NRRD0004\ntype: short\ndimension: 3\nsizes: 16 16 16\nendian: little\nencoding: bzip2\n\n"
        << bzip2Bytes(raw.substr(0, 3000)) << bzip2Bytes(raw.substr(3000));
    const Result r = convert(dir, "-o " + d + "s.vdb -i " + d + "multi.nrrd");
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_NE(r.out.find("multi: other, 16x16x16"), std::string::npos) << r.out;
}
