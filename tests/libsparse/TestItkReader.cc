// Readers through ITK: files written here by ITK itself are read back and compared.
#include "DicomWriter.h"
#include "NiftiWriter.h"
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/io/ScanReader.h>

#include <itkGDCMImageIO.h>
#include <itkImage.h>
#include <itkRGBPixel.h>
#include <itkImageFileReader.h>
#include <itkImageFileWriter.h>
#include <itkMetaImageIO.h>
#include <itkNiftiImageIO.h>
#include <itkNrrdImageIO.h>

#include <fstream>
#include <functional>

#include <unistd.h>

using namespace sparse;
using namespace sparse::io;
using namespace std::string_literals;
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

// --- DICOM folders (issue 34): sparse's own check of every file before GDCM reads any ------

namespace {

std::string dicomError(const std::string& dir, const ConversionOptions& o = ConversionOptions{})
{
    try {
        readScan(dir, o);
    } catch (const std::exception& e) {
        return e.what();
    }
    return "(no error)";
}

std::string listError(const std::string& dir)
{
    try {
        const ScanFrames f = listFrames(dir);
        return "(no error: " + f.shape + ")";
    } catch (const std::exception& e) {
        return e.what();
    }
}

/// Byte offset of the first occurrence of @a needle in the file @a path.
size_t offsetOf(const std::string& path, const std::string& needle)
{
    std::ifstream in(path, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    return bytes.find(needle);
}

} // namespace

TEST(ItkReader, DicomSlicesAreStackedAlongTheirNormal)
{
    test::TempDir dir;
    const std::string d = dir.file("series");
    fs::create_directories(d);
    // Four slices 2 mm apart, named against their order (the highest z first).
    std::vector<test::DicomSlice> slices = test::dicomSeries(4);
    for (size_t k = 0; k < slices.size(); ++k) slices[k].write(d + "/" + test::dicomSliceName(int(4 - k)));
    std::ofstream(d + "/notes.txt") << "not a slice\n";  // set aside: not named like the slices
    // A DICOM file that is no image (a DICOMDIR's SOP class, no Rows, no pixel data): set aside.
    std::ofstream(d + "/index.dcm", std::ios::binary) << std::string(128, '\0') << "DICM"
        << "\x02\x00\x02\x00UI\x14\x00"s << "1.2.840.10008.1.3.10" << "\x04\x00\x30\x11" "CS\x06\x00"s << "SPARSE";
    ConversionOptions o;
    o.background = 0.0;
    const Modality m = readScan(d, o);
    ASSERT_EQ(m.indexDims(), openvdb::Coord(9, 6, 4));
    auto acc = m.gridAs<openvdb::FloatGrid>()->getConstAccessor();
    int bad = 0;
    for (int k = 0; k < 4; ++k) for (int j = 0; j < 6; ++j) for (int i = 0; i < 9; ++i) {
        bad += acc.getValue(openvdb::Coord(i, j, k)) != float(test::DicomSlice::value(i, j, k + 1));
    }
    EXPECT_EQ(bad, 0);
    const openvdb::Mat4d a = m.indexToWorld();
    EXPECT_NEAR(a(0, 0), 0.5, 1e-6);  // columns: PixelSpacing's second value
    EXPECT_NEAR(a(1, 1), 0.8, 1e-6);
    EXPECT_NEAR(a(2, 2), 2.0, 1e-6);
    EXPECT_NEAR(a(0, 3), 10.0, 1e-6);
    EXPECT_NEAR(a(1, 3), -20.0, 1e-6);
    EXPECT_NEAR(a(2, 3), 30.0, 1e-6);
    const ScanFrames listed = listFrames(d);
    EXPECT_EQ(listed.shape, "9x6x4 (DICOM series, 4 files)");
    EXPECT_EQ(listed.frames.size(), 1u);
}

TEST(ItkReader, EveryDamagedDicomSliceIsRefusedByName)
{
    test::TempDir dir;
    int n = 0;
    // A fresh series of 5 slices, the third damaged by @a damage; the error must name @a file and say @a why.
    auto expectRefused = [&](const std::function<void(const std::string&, std::vector<test::DicomSlice>&)>& damage,
                             const std::string& file, const std::string& why) {
        const std::string d = dir.file("case" + std::to_string(n++));
        fs::create_directories(d);
        std::vector<test::DicomSlice> slices = test::dicomSeries(5);
        damage(d, slices);
        const std::string err = dicomError(d);
        EXPECT_NE(err.find(d + "/" + file), std::string::npos) << "'" << file << "' not in: " << err;
        EXPECT_NE(err.find(why), std::string::npos) << "'" << why << "' not in: " << err;
        EXPECT_EQ(err.find('\n'), std::string::npos) << err;
    };
    const std::string third = test::dicomSliceName(3);
    // Cut inside its sequence (where GDCM asserted and aborted), or inside its pixel data.
    expectRefused([&](const std::string& d, auto& s) {
        test::writeDicomSeries(d, s);
        s[2].write(d + "/" + third, offsetOf(d + "/" + third, "1.2.840.10008.5.1.4.1.1.2\0\x08\x00\x55\x11"s) + 4);
    }, third, "truncated DICOM file");
    expectRefused([&](const std::string& d, auto& s) {
        test::writeDicomSeries(d, s);
        s[2].write(d + "/" + third, s[2].bytes().size() - 7);
    }, third, "truncated DICOM file: element (7FE0,0010)");
    // Cut at an element's end, before its pixel data (GDCM aborts on that too): not a non-image.
    expectRefused([&](const std::string& d, auto& s) {
        test::writeDicomSeries(d, s);
        s[2].write(d + "/" + third, offsetOf(d + "/" + third, "\x28\x00\x10\x00US"s));
    }, third, "a DICOM file without pixel data (7FE0,0010): its data set ends at byte");
    // Random bytes, a dangling link, a missing file.
    expectRefused([&](const std::string& d, auto& s) {
        test::writeDicomSeries(d, s);
        std::ofstream f(d + "/" + third, std::ios::binary | std::ios::trunc);
        for (int i = 0; i < 700; ++i) f.put(char((i * 7919 + 13) % 251));
    }, third, "not a DICOM file");
    expectRefused([&](const std::string& d, auto& s) {
        test::writeDicomSeries(d, s);
        fs::remove(d + "/" + third);
        fs::create_symlink(d + "/gone.dcm", d + "/" + third);
    }, third, "a link to a missing file");
    expectRefused([&](const std::string& d, auto& s) {
        s.erase(s.begin() + 2);
        test::writeDicomSeries(d, s);
    }, test::dicomSliceName(2) + " and ", test::dicomSliceName(4) + " are 4 mm apart, the series' other slices 2 mm: a slice is missing");
    // A copy, a second slice at one place, a tilted slice, a pixel spacing of 0.
    expectRefused([&](const std::string& d, auto& s) {
        test::writeDicomSeries(d, s);
        s[2].write(d + "/" + test::dicomSliceName(3) + ".copy.dcm");
    }, third + ".copy.dcm", "/" + third + " (the same SOPInstanceUID");
    expectRefused([&](const std::string& d, auto& s) {
        s[2].position = s[1].position;
        test::writeDicomSeries(d, s);
    }, third, "/" + test::dicomSliceName(2) + " (32 mm along the slices' normal)");
    expectRefused([&](const std::string& d, auto& s) {
        s[2].orientation = "1\\0\\0\\0\\0.9962\\0.0872";
        test::writeDicomSeries(d, s);
    }, third, "a tilted slice: its ImageOrientationPatient (0020,0037) is 1\\0\\0\\0\\0.9962\\0.0872");
    expectRefused([&](const std::string& d, auto& s) {
        s[2].pixelSpacing = "0\\0";
        test::writeDicomSeries(d, s);
    }, third, "PixelSpacing (0028,0030) is '0\\0': expected two positive numbers");
    expectRefused([&](const std::string& d, auto& s) {
        s[2].position = "13\\-20\\34";
        test::writeDicomSeries(d, s);
    }, third, "a slice off the stack");
    if (::geteuid() != 0) {  // root reads every file
        expectRefused([&](const std::string& d, auto& s) {
            test::writeDicomSeries(d, s);
            fs::permissions(d + "/" + third, fs::perms::none);
        }, third, "cannot be read");
    }
}

TEST(ItkReader, ADicomSeriesIsChosenByItsSeriesInstanceUidOrItksId)
{
    test::TempDir dir;
    const std::string d = dir.file("two");
    fs::create_directories(d);
    std::vector<test::DicomSlice> a = test::dicomSeries(3), b = test::dicomSeries(2);
    for (auto& s : b) {
        s.seriesUid = "1.2.826.0.1.3680043.2.1125.7.2";
        s.seriesNumber = "2";
        s.instanceNumber += 10;
    }
    test::writeDicomSeries(d, a);
    test::writeDicomSeries(d, b);
    // Several series, none chosen: each listed by its UID and by ITK's id.
    std::string err = dicomError(d);
    for (const char* needle : {"holds 2 DICOM series", "1.2.826.0.1.3680043.2.1125.7.1 (3 files; ITK's id 1.2.826.0.1.3680043.2.1125.7.1.12",
                               "1.2.826.0.1.3680043.2.1125.7.2 (2 files; ITK's id 1.2.826.0.1.3680043.2.1125.7.2.2", "--dicom-series"}) {
        EXPECT_NE(err.find(needle), std::string::npos) << "'" << needle << "' not in: " << err;
    }
    ConversionOptions o;
    o.dicomSeries = "1.2.826.0.1.3680043.2.1125.7.2";  // the SeriesInstanceUID (0020,000E)
    EXPECT_EQ(readScan(d, o).indexDims(), openvdb::Coord(9, 6, 2));
    o.dicomSeries = "1.2.826.0.1.3680043.2.1125.7.1.1269";  // ITK's id: UID + series number, thickness, rows, columns
    EXPECT_EQ(readScan(d, o).indexDims(), openvdb::Coord(9, 6, 3));
    o.dicomSeries = "1.2.3";
    err = dicomError(d, o);
    for (const char* needle : {"no DICOM series '1.2.3'", "1.2.826.0.1.3680043.2.1125.7.1 (3 files; ITK's id 1.2.826.0.1.3680043.2.1125.7.1.1269)"}) {
        EXPECT_NE(err.find(needle), std::string::npos) << "'" << needle << "' not in: " << err;
    }
    EXPECT_NE(listError(d).find("holds 2 DICOM series"), std::string::npos) << listError(d);
}

TEST(ItkReader, FoldersWithoutADicomSeriesSayWhatTheyHold)
{
    test::TempDir dir;
    fs::create_directories(dir.file("empty"));
    fs::create_directories(dir.file("text"));
    std::ofstream(dir.file("text/a.txt")) << "a\n";
    std::ofstream(dir.file("text/b.txt")) << "b\n";
    fs::create_directories(dir.file("niftis"));
    write(makeImage(), dir.file("niftis/one.nii.gz"));
    write(makeImage(), dir.file("niftis/two.nii"));
    const std::pair<const char*, const char*> cases[] = {
        {"empty", "no DICOM series found in this directory: it is empty"},
        {"text", "none of its 2 files is DICOM (a.txt, b.txt)"},
        {"niftis", "it holds 2 scan files (one.nii.gz, two.nii), not DICOM: give the file, not its folder"}};
    for (const auto& [name, why] : cases) {
        for (const std::string& err : {listError(dir.file(name)), dicomError(dir.file(name))}) {
            EXPECT_NE(err.find(dir.file(name)), std::string::npos) << err;
            EXPECT_NE(err.find(why), std::string::npos) << "'" << why << "' not in: " << err;
        }
    }
}

TEST(ItkReader, SparsesNiftiReaderPlacesAndScalesVoxelsAsItkDoes)
{
    // Every NIfTI is read by sparse's own reader (ITK's niftilib zeroes NaN voxels and reads
    // scl_slope 0 as the intercept alone); where ITK follows the standard, the two agree.
    using Image = itk::Image<float, 3>;
    test::TempDir dir;
    for (int transform = 0; transform < 3; ++transform) {
        test::NiftiFile n;
        n.dims = {5, 4, 3};
        for (int v = 0; v < 60; ++v) n.values.push_back(std::int16_t(3 * v - 50));
        n.slope = 0.5;
        n.inter = -3.0;
        if (transform == 0) {  // an oblique sform
            const double c = std::cos(0.3), s = std::sin(0.3);
            const double srow[12] = {0.5 * c, -0.8 * s, 0, 10, 0.5 * s, 0.8 * c, 0, -20, 0, 0, 2, 30};
            std::copy(srow, srow + 12, n.srow);
        } else if (transform == 1) {  // a qform only: 40 degrees about (1, 2, 2)/3, qfac -1
            n.sformCode = 0;
            n.qformCode = 1;
            const double half = 0.5 * 40.0 * M_PI / 180.0;
            n.quatern[0] = std::sin(half) / 3.0;
            n.quatern[1] = 2.0 * std::sin(half) / 3.0;
            n.quatern[2] = 2.0 * std::sin(half) / 3.0;
            n.quatern[3] = -7.0; n.quatern[4] = 3.0; n.quatern[5] = 11.0;
            n.pixdim[0] = -1.0;
        } else {  // neither
            n.sformCode = 0;
        }
        n.write(dir.file("scan.nii"));
        auto reader = itk::ImageFileReader<Image>::New();
        reader->SetImageIO(itk::NiftiImageIO::New());
        reader->SetFileName(dir.file("scan.nii"));
        reader->Update();
        const Image::Pointer image = reader->GetOutput();
        ConversionOptions o;
        o.background = -1000.0;
        const Modality m = readScan(dir.file("scan.nii"), o);
        auto grid = m.gridAs<openvdb::FloatGrid>();
        int bad = 0;
        for (int k = 0; k < 3; ++k) for (int j = 0; j < 4; ++j) for (int i = 0; i < 5; ++i) {
            bad += grid->tree().getValue(openvdb::Coord(i, j, k)) != image->GetPixel({{i, j, k}});
            Image::PointType p;
            image->TransformIndexToPhysicalPoint({{i, j, k}}, p);
            const openvdb::Vec3d w = grid->transform().indexToWorld(openvdb::Vec3d(i, j, k));
            for (int a = 0; a < 3; ++a) EXPECT_NEAR(w[a], p[a], 1e-4) << "transform " << transform;
        }
        EXPECT_EQ(bad, 0) << "transform " << transform;
        EXPECT_EQ(grid->tree().getValue(openvdb::Coord(1, 0, 0)), -26.5f);  // (3 x 1 - 50) x 0.5 - 3
    }
}
