// Readers through ITK: files written here by ITK itself are read back and compared.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/io/ScanReader.h>

#include <itkGDCMImageIO.h>
#include <itkImage.h>
#include <itkRGBPixel.h>
#include <itkImageFileWriter.h>
#include <itkMetaImageIO.h>
#include <itkNiftiImageIO.h>
#include <itkNrrdImageIO.h>

#include <fstream>

using namespace sparse;
using namespace sparse::io;
namespace fs = std::filesystem;

namespace {

float valueAt(int i, int j, int k) { return ((i + 2 * j + 3 * k) % 5 == 0) ? 0.0f : float(i - 2 * j + 7 * k); }

/// A 9x6x4 image, 0.5x0.8x2 mm, rotated 30 degrees about z, origin (10, -20, 30) (LPS),
/// holding valueAt() + offset.
template<typename PixelT = short>
typename itk::Image<PixelT, 3>::Pointer makeImage(float offset = 0.0f)
{
    using Image = itk::Image<PixelT, 3>;
    auto image = Image::New();
    typename Image::SizeType size = {{9, 6, 4}};
    image->SetRegions(typename Image::RegionType(size));
    image->Allocate();
    typename Image::SpacingType spacing;
    spacing[0] = 0.5; spacing[1] = 0.8; spacing[2] = 2.0;
    image->SetSpacing(spacing);
    typename Image::PointType origin;
    origin[0] = 10; origin[1] = -20; origin[2] = 30;
    image->SetOrigin(origin);
    typename Image::DirectionType dir;
    dir.SetIdentity();
    const double c = std::cos(M_PI / 6), s = std::sin(M_PI / 6);
    dir[0][0] = c; dir[0][1] = -s; dir[1][0] = s; dir[1][1] = c;
    image->SetDirection(dir);
    for (int k = 0; k < 4; ++k) for (int j = 0; j < 6; ++j) for (int i = 0; i < 9; ++i) {
        image->SetPixel({{i, j, k}}, static_cast<PixelT>(valueAt(i, j, k) + offset));
    }
    return image;
}

/// The ITK image IO for a file name (the library registers no IO factories).
itk::ImageIOBase::Pointer ioFor(const std::string& path)
{
    auto endsWith = [&](const std::string& e) {
        return path.size() >= e.size() && path.compare(path.size() - e.size(), e.size(), e) == 0;
    };
    if (endsWith(".nrrd")) return itk::NrrdImageIO::New().GetPointer();
    if (endsWith(".mha")) return itk::MetaImageIO::New().GetPointer();
    if (endsWith(".dcm")) return itk::GDCMImageIO::New().GetPointer();
    return itk::NiftiImageIO::New().GetPointer();
}

template<typename ImagePtr>
void write(const ImagePtr& image, const std::string& path)
{
    auto writer = itk::ImageFileWriter<typename ImagePtr::ObjectType>::New();
    writer->SetInput(image);
    writer->SetFileName(path);
    writer->SetImageIO(ioFor(path));
    writer->Update();
}

template<typename ImagePtr>
void expectMatchesImage(const Modality& m, const ImagePtr& image, float offset = 0.0f, double tol = 1e-5)
{
    auto grid = m.gridAs<openvdb::FloatGrid>();
    ASSERT_TRUE(grid);
    EXPECT_EQ(m.indexDims(), openvdb::Coord(9, 6, 4));
    auto acc = grid->getConstAccessor();
    int mismatches = 0;
    for (int k = 0; k < 4; ++k) for (int j = 0; j < 6; ++j) for (int i = 0; i < 9; ++i) {
        if (acc.getValue(openvdb::Coord(i, j, k)) != valueAt(i, j, k) + offset) ++mismatches;
        typename ImagePtr::ObjectType::PointType p;
        image->TransformIndexToPhysicalPoint({{i, j, k}}, p);
        const openvdb::Vec3d w = grid->transform().indexToWorld(openvdb::Vec3d(i, j, k));
        for (int a = 0; a < 3; ++a) EXPECT_NEAR(w[a], p[a], tol);
    }
    EXPECT_EQ(mismatches, 0);
}

} // namespace

class ItkFormats : public ::testing::TestWithParam<std::string> {};

TEST_P(ItkFormats, ReadsBackWhatItkWrote)
{
    test::TempDir dir;
    auto image = makeImage();
    const std::string path = dir.file("scan" + GetParam());
    write(image, path);
    ConversionOptions o;
    o.kind = ModalityKind::CT;
    o.background = 0.0;  // the reader's values exactly (a CT's default would make its air inactive)
    const Modality m = readScan(path, o);
    EXPECT_EQ(m.name(), "scan");
    EXPECT_EQ(m.kind(), ModalityKind::CT);
    expectMatchesImage(m, image);
}

INSTANTIATE_TEST_SUITE_P(Formats, ItkFormats, ::testing::Values(".nrrd", ".mha", ".nii.gz", ".nii"),
    [](const auto& info) { std::string s = info.param.substr(1); for (char& c : s) if (c == '.') c = '_'; return s; });

TEST(ItkReader, DicomDirectory)
{
    // ITK 5.2's GDCM writer refuses signed short here; shift the pattern to be positive.
    auto image = makeImage<unsigned short>(100.0f);
    test::TempDir dir;
    fs::create_directories(dir.path() / "series");
    write(image, dir.file("series/vol.dcm"));
    ConversionOptions o;
    o.background = 100.0;
    const Modality m = readScan(dir.file("series"), o);
    EXPECT_EQ(m.name(), "series");
    expectMatchesImage(m, image, 100.0f, 1e-3);
}

TEST(ItkReader, ColourScansBecomeVec3Grids)
{
    using Rgb = itk::RGBPixel<unsigned char>;
    using RgbImage = itk::Image<Rgb, 3>;
    auto image = RgbImage::New();
    image->SetRegions(RgbImage::RegionType(RgbImage::SizeType{{5, 4, 3}}));
    image->Allocate();
    for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) {
        Rgb p;
        p.Set(static_cast<unsigned char>(10 * i), static_cast<unsigned char>(20 * j), static_cast<unsigned char>(30 * k));
        image->SetPixel({{i, j, k}}, p);
    }
    test::TempDir dir;
    write(image, dir.file("rgb.mha"));
    write(image, dir.file("rgb.nrrd"));  // its kinds say RGB-color: a colour, not three frames
    EXPECT_EQ(readScan(dir.file("rgb.nrrd"), ConversionOptions{}).voxelClass(), VoxelClass::Colour);
    const Modality m = readScan(dir.file("rgb.mha"), ConversionOptions{});
    ASSERT_EQ(m.voxelClass(), VoxelClass::Colour);
    EXPECT_EQ(m.kind(), ModalityKind::Colour);
    auto grid = m.gridAs<openvdb::Vec3SGrid>();
    EXPECT_EQ(grid->tree().getValue(openvdb::Coord(2, 3, 1)), openvdb::Vec3s(20, 60, 30));
    EXPECT_FALSE(grid->tree().isValueOn(openvdb::Coord(0, 0, 0)));  // black is background
    EXPECT_EQ(grid->activeVoxelCount(), 5u * 4u * 3u - 1u);
    EXPECT_EQ(m.valueRange(), std::make_pair(0.0, 60.0));
    ConversionOptions asLabel;
    asLabel.kind = ModalityKind::Label;
    EXPECT_THROW(readScan(dir.file("rgb.mha"), asLabel), ValueError);
}

TEST(ItkReader, DicomDirectoryWithoutSeries)
{
    test::TempDir dir;
    std::ofstream(dir.file("notes.txt")) << "no images here\n";
    try {
        readScan(dir.path().string(), ConversionOptions{});
        FAIL();
    } catch (const FormatError& e) {
        EXPECT_NE(std::string(e.what()).find("no DICOM series"), std::string::npos) << e.what();
    }
}

TEST(ItkReader, CorruptAndUnsupportedFiles)
{
    test::TempDir dir;
    auto image = makeImage();
    const std::string good = dir.file("good.nii.gz");
    write(image, good);
    // Truncate the gzip stream in the middle of the voxel data.
    const std::string corrupt = dir.file("corrupt.nii.gz");
    {
        std::ifstream in(good, std::ios::binary);
        std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        std::ofstream(corrupt, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
    }
    EXPECT_THROW(readScan(corrupt, ConversionOptions{}), FormatError);
    const std::string text = dir.file("text.nii");
    std::ofstream(text) << "hello";
    EXPECT_THROW(readScan(text, ConversionOptions{}), FormatError);
    EXPECT_THROW(readScan(dir.file("missing.nii.gz"), ConversionOptions{}), IoError);

    // A 4-D series is refused rather than silently cut to its first volume.
    using Image4 = itk::Image<short, 4>;
    auto four = Image4::New();
    four->SetRegions(Image4::RegionType(Image4::SizeType{{3, 3, 3, 2}}));
    four->Allocate(true);
    write(four, dir.file("four.nii.gz"));
    try {
        readScan(dir.file("four.nii.gz"), ConversionOptions{});
        FAIL();
    } catch (const FormatError& e) {
        EXPECT_NE(std::string(e.what()).find("3x3x3x2"), std::string::npos) << e.what();
    }
}

TEST(ItkReader, TheFramesOf4DFilesItkWroteAreTheirVolumes)
{
    // 4-D MetaImage and NRRD as ITK writes them (read through ITK) and NIfTI (sparse's reader):
    // frame t of each is volume t, with the 3-D geometry of the first three axes.
    using Image4 = itk::Image<short, 4>;
    auto four = Image4::New();
    four->SetRegions(Image4::RegionType(Image4::SizeType{{9, 6, 4, 3}}));
    four->Allocate();
    Image4::SpacingType spacing;
    spacing[0] = 0.5; spacing[1] = 0.8; spacing[2] = 2.0; spacing[3] = 1.5;
    four->SetSpacing(spacing);
    Image4::PointType origin;
    origin[0] = 10; origin[1] = -20; origin[2] = 30; origin[3] = 0;
    four->SetOrigin(origin);
    for (int t = 0; t < 3; ++t) for (int k = 0; k < 4; ++k) for (int j = 0; j < 6; ++j) for (int i = 0; i < 9; ++i) {
        four->SetPixel({{i, j, k, t}}, static_cast<short>(valueAt(i, j, k) + 100 * t));
    }
    auto three = makeImage();  // the same voxels and geometry, as 3-D, axis-aligned as the 4-D is
    itk::Image<short, 3>::DirectionType axes;
    axes.SetIdentity();
    three->SetDirection(axes);
    test::TempDir dir;
    for (const char* name : {"four.mha", "four.nrrd", "four.nii"}) {
        write(four, dir.file(name));
        EXPECT_EQ(listFrames(dir.file(name)).frames.size(), 3u) << name;
        ConversionOptions o;
        o.kind = ModalityKind::CT;
        o.background = -1000.0;
        const std::vector<Modality> frames = readScanFrames(dir.file(name), o, 0, 2);
        ASSERT_EQ(frames.size(), 3u) << name;
        for (int t = 0; t < 3; ++t) {
            SCOPED_TRACE(std::string(name) + " frame " + std::to_string(t));
            expectMatchesImage(frames[size_t(t)], three, 100.0f * float(t));
        }
        // One volume alone (a MetaImage streams just it): the same.
        o.frame = 2;
        expectMatchesImage(readScan(dir.file(name), o), three, 200.0f);
        expectMatchesImage(readScanFrames(dir.file(name), o, 1, 1).front(), three, 100.0f);
    }
}

TEST(ItkReader, DefaultNames)
{
    EXPECT_EQ(defaultModalityName("/a/b/ch2.nii.gz"), "ch2");
    EXPECT_EQ(defaultModalityName("x.mha"), "x");
    EXPECT_EQ(defaultModalityName("/data/dicom/"), "dicom");
}
