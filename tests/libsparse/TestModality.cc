#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Modality.h>
#include <sparse/Registration.h>

#include <fstream>

using namespace sparse;

namespace {

openvdb::FloatGrid::Ptr boxGrid(const std::string& name, double voxel = 1.0)
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName(name);
    grid->setTransform(openvdb::math::Transform::createLinearTransform(voxel));
    auto acc = grid->getAccessor();
    for (int i = 0; i < 4; ++i) for (int j = 0; j < 3; ++j) for (int k = 0; k < 2; ++k) {
        acc.setValue(openvdb::Coord(i, j, k), float(1 + i + 10 * j + 100 * k));
    }
    return grid;
}

} // namespace

TEST(Modality, RejectsUnsupportedGrids)
{
    openvdb::initialize();
    EXPECT_THROW(Modality(nullptr), ValueError);
    auto unnamed = openvdb::FloatGrid::create();
    EXPECT_THROW(Modality{unnamed}, ValueError);
    auto dbl = openvdb::DoubleGrid::create();
    dbl->setName("d");
    EXPECT_THROW(Modality{dbl}, ValueError);
}

TEST(Modality, MetadataRoundTripsThroughTheGrid)
{
    Modality m(boxGrid("T1"));
    EXPECT_EQ(m.name(), "T1");
    EXPECT_EQ(m.voxelClass(), VoxelClass::Scalar);
    EXPECT_EQ(m.kind(), ModalityKind::Other);
    m.setKind(ModalityKind::SPECT);
    m.setUnits("counts");
    m.setSourceFile("/x/y.nii");
    m.setValueRange(-1.5, 7.25);
    m.setIndexDims(openvdb::Coord(10, 20, 30));
    // A second handle on the same grid sees the same metadata.
    Modality n(m.grid());
    EXPECT_EQ(n.kind(), ModalityKind::SPECT);
    EXPECT_EQ(n.units(), "counts");
    EXPECT_EQ(n.sourceFile(), "/x/y.nii");
    EXPECT_EQ(n.valueRange(), std::make_pair(-1.5, 7.25));
    EXPECT_EQ(n.indexDims(), openvdb::Coord(10, 20, 30));
    EXPECT_EQ(n.activeVoxelCount(), 24u);
    EXPECT_GT(n.memoryBytes(), 0u);
}

TEST(Modality, KindNamesParse)
{
    for (auto k : {ModalityKind::MR, ModalityKind::CT, ModalityKind::PET, ModalityKind::SPECT,
                   ModalityKind::MRA, ModalityKind::fMRI, ModalityKind::Label, ModalityKind::Colour,
                   ModalityKind::Other}) {
        EXPECT_EQ(parseModalityKind(kindName(k)), k);
    }
    EXPECT_EQ(parseModalityKind("ct"), ModalityKind::CT);
    EXPECT_EQ(parseModalityKind("Label"), ModalityKind::Label);
    try {
        parseModalityKind("xray");
        FAIL();
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("xray"), std::string::npos);
        EXPECT_NE(std::string(e.what()).find("SPECT"), std::string::npos);
    }
}

TEST(Modality, IndexBBoxFallsBackToActiveVoxels)
{
    Modality m(boxGrid("a"));
    EXPECT_EQ(m.indexBBox(), openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(3, 2, 1)));
    m.setIndexDims(openvdb::Coord(8, 8, 8));
    EXPECT_EQ(m.indexBBox(), openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(7)));
}

TEST(Modality, WorldBBoxUsesAllEightCornersOfRotatedGrids)
{
    Modality m(boxGrid("a", 2.0));
    m.setIndexDims(openvdb::Coord(11, 11, 11));  // centres 0..20 mm on each axis
    openvdb::BBoxd b = m.worldBBox();
    EXPECT_NEAR(b.min().x(), 0.0, 1e-9);
    EXPECT_NEAR(b.max().z(), 20.0, 1e-9);
    // Rotate 45 degrees about z: the x/y extent becomes the diagonal.
    openvdb::Mat4d r = openvdb::Mat4d::identity();
    const double c = std::sqrt(0.5);
    r(0, 0) = c; r(0, 1) = -c; r(1, 0) = c; r(1, 1) = c;
    m.applyRegistration(r);
    b = m.worldBBox();
    EXPECT_NEAR(b.min().x(), -20.0 * c, 1e-9);
    EXPECT_NEAR(b.max().x(), 20.0 * c, 1e-9);
    EXPECT_NEAR(b.min().y(), 0.0, 1e-9);
    EXPECT_NEAR(b.max().y(), 40.0 * c, 1e-9);
    EXPECT_NEAR(b.max().z(), 20.0, 1e-9);
}

TEST(Modality, RegistrationComposesOntoTheTransform)
{
    Modality m(boxGrid("a", 0.5));
    openvdb::Mat4d t = openvdb::Mat4d::identity();
    t(0, 3) = 10.0; t(1, 3) = -5.0; t(2, 3) = 2.0;
    openvdb::Mat4d s = openvdb::Mat4d::identity();
    s(0, 0) = 0.0; s(0, 1) = -1.0; s(1, 0) = 1.0; s(1, 1) = 0.0;  // 90 deg about z
    m.applyRegistration(t);
    m.applyRegistration(s);
    // Index (2, 0, 0) -> world 0.5*(2,0,0) = (1,0,0) -> +t = (11,-5,2) -> rotated = (5,11,2).
    const openvdb::Vec3d w = m.grid()->transform().indexToWorld(openvdb::Vec3d(2, 0, 0));
    EXPECT_NEAR(w.x(), 5.0, 1e-12);
    EXPECT_NEAR(w.y(), 11.0, 1e-12);
    EXPECT_NEAR(w.z(), 2.0, 1e-12);
    // The accumulated registration is s * t, and indexToWorld() agrees with the grid transform.
    EXPECT_TRUE(m.registration().eq(s * t, 1e-12));
    const openvdb::Mat4d a = m.indexToWorld();
    const openvdb::Vec4d p = a * openvdb::Vec4d(2, 0, 0, 1);
    EXPECT_NEAR(p.x(), 5.0, 1e-12);
    EXPECT_NEAR(p.y(), 11.0, 1e-12);
}

TEST(Registration, RejectsSingularAndNonAffineMatrices)
{
    Modality m(boxGrid("a"));
    openvdb::Mat4d singular = openvdb::Mat4d::identity();
    singular(2, 2) = 0.0;
    try {
        m.applyRegistration(singular);
        FAIL();
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("singular"), std::string::npos) << e.what();
    }
    openvdb::Mat4d projective = openvdb::Mat4d::identity();
    projective(3, 0) = 0.1;
    EXPECT_THROW(m.applyRegistration(projective), ValueError);
    // Tiny but valid voxels are not "singular".
    openvdb::Mat4d tiny = openvdb::Mat4d::identity();
    tiny(0, 0) = tiny(1, 1) = tiny(2, 2) = 1e-3;
    EXPECT_NO_THROW(validateRegistration(tiny, "tiny"));
}

TEST(Registration, ReadsMatrixFilesStrictly)
{
    test::TempDir dir;
    const std::string good = dir.file("good.txt");
    {
        std::ofstream(good) << "# MR to CT\n1 0 0 10\n0 1 0 -2.5\n0,0,1,3e1\n0 0 0 1\n";
    }
    const openvdb::Mat4d m = readMatrixFile(good);
    EXPECT_EQ(m(0, 3), 10.0);
    EXPECT_EQ(m(1, 3), -2.5);
    EXPECT_EQ(m(2, 3), 30.0);
    const std::string bad = dir.file("bad.txt");
    {
        std::ofstream(bad) << "1 0 0 10\n0 1 0 x\n";
    }
    try {
        readMatrixFile(bad);
        FAIL();
    } catch (const FormatError& e) {
        EXPECT_NE(std::string(e.what()).find("bad.txt:2"), std::string::npos) << e.what();
    }
    const std::string shortFile = dir.file("short.txt");
    {
        std::ofstream(shortFile) << "1 0 0\n";
    }
    EXPECT_THROW(readMatrixFile(shortFile), FormatError);
    EXPECT_THROW(readMatrixFile(dir.file("missing.txt")), IoError);
}

TEST(Registration, RasToLpsConjugatesByTheAxisFlip)
{
    // A pure translation of +10 mm along R (RAS x) is -10 mm along L (LPS x).
    openvdb::Mat4d t = openvdb::Mat4d::identity();
    t(0, 3) = 10.0; t(1, 3) = 4.0; t(2, 3) = 3.0;
    const openvdb::Mat4d l = toLps(t, WorldFrame::RAS);
    EXPECT_EQ(l(0, 3), -10.0);
    EXPECT_EQ(l(1, 3), -4.0);
    EXPECT_EQ(l(2, 3), 3.0);
    EXPECT_TRUE(toLps(t, WorldFrame::LPS).eq(t));
    EXPECT_EQ(parseWorldFrame("RAS"), WorldFrame::RAS);
    EXPECT_THROW(parseWorldFrame("xyz"), ValueError);
}

// The NaN voxels of a converted scan: grid metadata "sparse_nan_voxels", which a study read
// from a file may get wrong.
TEST(Modality, TheNanVoxelCountIsStoredOnTheGridAndChecked)
{
    Modality m(boxGrid("nan"));
    m.setIndexDims(openvdb::Coord(4, 3, 2));
    EXPECT_EQ(m.nanVoxelCount(), 0u);
    m.setNanVoxelCount(5);
    EXPECT_EQ(m.nanVoxelCount(), 5u);
    EXPECT_EQ(m.grid()->metaValue<std::int64_t>("sparse_nan_voxels"), 5);
    EXPECT_NO_THROW(m.validateContents());
    m.setNanVoxelCount(0);
    EXPECT_FALSE(m.grid()->getMetadata<openvdb::Int64Metadata>("sparse_nan_voxels"));
    for (std::int64_t bad : {std::int64_t(-1), std::int64_t(24)}) {  // 24: every voxel of 4x3x2
        m.grid()->insertMeta("sparse_nan_voxels", openvdb::Int64Metadata(bad));
        try {
            m.validateContents();
            ADD_FAILURE() << bad << " accepted";
        } catch (const ValueError& e) {
            EXPECT_NE(std::string(e.what()).find("NaN voxel count"), std::string::npos) << e.what();
        }
    }
}
