// Helpers shared by the test suites.
#pragma once

#include <sparse/Image.h>
#include <sparse/Modality.h>
#include <sparse/Phantom.h>

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <unistd.h>

namespace sparse::test {

/// A fresh, empty directory removed at the end of the test.
class TempDir
{
public:
    TempDir()
    {
        const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
        std::string tag = info ? std::string(info->test_suite_name()) + "_" + info->name() : "t";
        for (char& c : tag) if (c == '/') c = '_';
        mPath = std::filesystem::temp_directory_path()
            / ("sparse_" + tag + "_" + std::to_string(::getpid()));
        std::filesystem::remove_all(mPath);
        std::filesystem::create_directories(mPath);
    }
    ~TempDir() { std::error_code ec; std::filesystem::remove_all(mPath, ec); }
    std::string file(const std::string& name) const { return (mPath / name).string(); }
    const std::filesystem::path& path() const { return mPath; }

private:
    std::filesystem::path mPath;
};

/// The default analytic phantom, built once per test binary.
inline const Study& phantomStudy()
{
    static const Study s = [] {
        openvdb::initialize();
        return makePhantom();
    }();
    return s;
}

/// The folder of shared real scans, or empty when it is absent (tests then skip).
inline std::string sharedDataDir()
{
    if (const char* env = std::getenv("SPARSE_SHARED_DATA")) return env;
    std::error_code ec;
    return std::filesystem::is_directory(SPARSE_SHARED_DATA_DIR, ec) ? SPARSE_SHARED_DATA_DIR : "";
}

/// Expect two grids of the same type to have the same active topology, values, background
/// and transform.
template<typename GridT>
void expectGridsEqual(const GridT& a, const GridT& b)
{
    EXPECT_EQ(a.activeVoxelCount(), b.activeVoxelCount());
    EXPECT_EQ(a.background(), b.background());
    EXPECT_TRUE(a.transform() == b.transform());
    auto acc = b.getConstAccessor();
    size_t mismatches = 0;
    for (auto it = a.cbeginValueOn(); it; ++it) {
        if (!acc.isValueOn(it.getCoord()) || !(acc.getValue(it.getCoord()) == *it)) ++mismatches;
    }
    EXPECT_EQ(mismatches, 0u);
}

/// Sum of all voxels of the scanned field of view (active and inactive).
template<typename GridT>
double voxelSum(const GridT& grid, const openvdb::CoordBBox& field)
{
    double sum = 0.0;
    for (auto it = grid.cbeginValueOn(); it; ++it) {
        if (it.isVoxelValue()) sum += double(*it);
        else sum += double(*it) * double(it.getBoundingBox().volume());
    }
    const double inactive = double(field.volume()) - double(grid.activeVoxelCount());
    return sum + inactive * double(grid.background());
}

/// Mean absolute difference over the RGBA channels of two images of one size.
inline double meanAbsDiff(const Image& a, const Image& b)
{
    double sum = 0.0;
    for (int y = 0; y < a.height(); ++y) for (int x = 0; x < a.width(); ++x) {
        for (int c = 0; c < 4; ++c) sum += std::abs(double(a.rgba(x, y)[c]) - double(b.rgba(x, y)[c]));
    }
    return sum / (4.0 * a.width() * a.height());
}

/// Mean opacity of an image.
inline double meanAlpha(const Image& a)
{
    double sum = 0.0;
    for (int y = 0; y < a.height(); ++y) for (int x = 0; x < a.width(); ++x) sum += a.rgba(x, y)[3];
    return sum / (a.width() * a.height());
}

} // namespace sparse::test
