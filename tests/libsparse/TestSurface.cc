// Surface modalities: level sets from meshes (Assimp), labels and isosurfaces, measured
// against closed forms; a level set from another VDB tool is a surface.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Study.h>
#include <sparse/Surface.h>
#include <sparse/io/ScanReader.h>

#include <openvdb/tools/LevelSetSphere.h>

#include <cmath>
#include <fstream>

using namespace sparse;
using namespace sparse::test;

namespace {

/// An OBJ file of the box [lo, hi] (mm), its faces as quads wound outward.
std::string writeBoxObj(const TempDir& dir, const openvdb::Vec3d& lo, const openvdb::Vec3d& hi)
{
    const std::string path = dir.file("box.obj");
    std::ofstream out(path);
    for (int i = 0; i < 8; ++i) {
        out << "v " << ((i & 1) ? hi.x() : lo.x()) << " " << ((i & 2) ? hi.y() : lo.y()) << " " << ((i & 4) ? hi.z() : lo.z()) << "\n";
    }
    // Corners numbered 1 + x + 2y + 4z.
    out << "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
    return path;
}

/// A label ball of radius @a r mm (id 7, and id 3 beside it) on voxels of @a voxel mm,
/// rotated about an oblique axis; the count of its id-7 voxels.
Modality labelBall(double r, const openvdb::Vec3d& voxel, openvdb::Index64& count)
{
    openvdb::initialize();
    auto grid = openvdb::Int32Grid::create(0);
    grid->setName("atlas");
    auto xform = openvdb::math::Transform::createLinearTransform(1.0);
    xform->preScale(voxel);
    xform->postRotate(0.4, openvdb::math::X_AXIS);
    xform->postRotate(0.3, openvdb::math::Z_AXIS);
    grid->setTransform(xform);
    auto acc = grid->getAccessor();
    count = 0;
    const int n = int(std::ceil(r / std::min(voxel.x(), std::min(voxel.y(), voxel.z())))) + 2;
    for (int x = -n; x <= 3 * n; ++x) for (int y = -n; y <= n; ++y) for (int z = -n; z <= n; ++z) {
        const openvdb::Vec3d p(x * voxel.x(), y * voxel.y(), z * voxel.z());
        if (p.length() <= r) {
            acc.setValue(openvdb::Coord(x, y, z), 7);
            ++count;
        } else if ((p - openvdb::Vec3d(2.0 * r, 0, 0)).length() <= 0.5 * r) {
            acc.setValue(openvdb::Coord(x, y, z), 3);
        }
    }
    Modality m(grid);
    m.setKind(ModalityKind::Label);
    return m;
}

SurfaceOptions named(const std::string& name, double voxel = 0.0)
{
    SurfaceOptions o;
    o.name = name;
    o.voxelSize = voxel;
    return o;
}

} // namespace

TEST(Surface, MeshBoxHasTheBoxsAreaAndVolume)
{
    TempDir dir;
    const openvdb::Vec3d lo(-10.0, -6.0, -8.0), hi(12.0, 6.0, 4.0);
    const Mesh mesh = io::readMesh(writeBoxObj(dir, lo, hi));
    EXPECT_EQ(mesh.points.size(), 8u);
    EXPECT_EQ(mesh.triangles.size(), 12u);  // the quads triangulated
    const Modality s = meshToSurface(mesh, named("box", 0.25));
    EXPECT_TRUE(s.isSurface());
    EXPECT_EQ(s.grid()->getGridClass(), openvdb::GRID_LEVEL_SET);
    EXPECT_NEAR(s.voxelSize().x(), 0.25, 1e-12);
    const openvdb::Vec3d e = hi - lo;
    const SurfaceMeasures m = measureSurface(s);
    EXPECT_NEAR(m.volume, e.x() * e.y() * e.z(), 0.01 * e.x() * e.y() * e.z());
    EXPECT_NEAR(m.area, 2.0 * (e.x() * e.y() + e.y() * e.z() + e.z() * e.x()), 0.02 * 2.0 * (e.x() * e.y() + e.y() * e.z() + e.z() * e.x()));
    // Distances in mm: the box's centre lies 6 mm inside (beyond the band: its inside value).
    auto grid = s.gridAs<openvdb::FloatGrid>();
    const openvdb::Coord face = grid->transform().worldToIndexCellCentered(openvdb::Vec3d(1.0, 5.5, -2.0));
    EXPECT_NEAR(grid->tree().getValue(face), -0.5, 0.1);  // 0.5 mm inside the face y = 6
    EXPECT_LT(grid->tree().getValue(grid->transform().worldToIndexCellCentered(openvdb::Vec3d(1.0, 0.0, -2.0))), 0.0f);
}

TEST(Surface, MeshBoxesMovedByARegistrationStayBoxes)
{
    TempDir dir;
    Mesh mesh = io::readMesh(writeBoxObj(dir, openvdb::Vec3d(0.0), openvdb::Vec3d(10.0)));
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    m(0, 3) = 30.0;  // column convention: translation in the last column
    mesh.transform(m);
    const Modality s = meshToSurface(mesh, named("moved", 0.5));
    const openvdb::BBoxd box = s.worldBBox();
    EXPECT_NEAR(box.min().x(), 30.0, 2.0);  // the band reaches past the faces
    EXPECT_GT(box.min().x(), 27.0);
    EXPECT_NEAR(measureSurface(s).volume, 1000.0, 10.0);
}

TEST(Surface, LabelVolumeIsItsVoxelCountTimesTheVoxelVolume)
{
    // An anisotropic, oblique label grid: the surface is made on cubic world voxels.
    openvdb::Index64 count = 0;
    const openvdb::Vec3d voxel(0.9, 1.1, 1.6);
    const Modality labels = labelBall(12.0, voxel, count);
    const Modality s = labelToSurface(labels, {7}, named("ball"));
    EXPECT_NEAR(s.voxelSize().x(), 0.9, 1e-12);
    EXPECT_NEAR(s.voxelSize().z(), 0.9, 1e-12);
    const double expected = double(count) * voxel.x() * voxel.y() * voxel.z();
    const SurfaceMeasures m = measureSurface(s);
    EXPECT_NEAR(m.volume, expected, 0.02 * expected) << count << " voxels";
    // Both ids: the two balls' volumes add.
    const SurfaceMeasures both = measureSurface(labelToSurface(labels, {3, 7}, named("balls")));
    EXPECT_GT(both.volume, m.volume * 1.08);
}

TEST(Surface, ColinHippocampusVolumeMatchesItsVoxels)
{
    const std::string aal = "/usr/share/mricron/templates/aal.nii.gz";
    if (!std::filesystem::exists(aal)) GTEST_SKIP() << "needs " << aal << " (Debian's mricron-data)";
    io::ConversionOptions o;
    o.kind = ModalityKind::Label;
    const Modality labels = io::readScan(aal, o);
    // AAL's left and right hippocampus are ids 37 and 38.
    for (int id : {37, 38}) {
        openvdb::Index64 count = 0;
        for (auto it = labels.gridAs<openvdb::Int32Grid>()->cbeginValueOn(); it; ++it) count += *it == id ? it.getVoxelCount() : 0;
        const openvdb::Vec3d v = labels.voxelSize();
        const double expected = double(count) * v.x() * v.y() * v.z();
        const SurfaceMeasures m = measureSurface(labelToSurface(labels, {id}, named("hippocampus")));
        EXPECT_NEAR(m.volume, expected, 0.02 * expected) << "id " << id << ": " << count << " voxels";
    }
}

TEST(Surface, IsosurfaceOfABallIsTheBall)
{
    // A smooth radial field on 1 mm voxels: 100 at the centre, falling 5 per mm.
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("ct");
    auto acc = grid->getAccessor();
    for (int x = -24; x <= 24; ++x) for (int y = -24; y <= 24; ++y) for (int z = -24; z <= 24; ++z) {
        const float v = 100.0f - 5.0f * float(openvdb::Vec3d(x, y, z).length());
        if (v > 0.0f) acc.setValue(openvdb::Coord(x, y, z), v);
    }
    Modality ct(grid);
    ct.setKind(ModalityKind::CT);
    ct.setValueRange(0.0, 100.0);
    const Modality s = isoToSurface(ct, 50.0, named("ball", 0.5));  // the sphere of radius 10 mm
    const SurfaceMeasures m = measureSurface(s);
    EXPECT_NEAR(m.volume, 4.0 / 3.0 * M_PI * 1000.0, 0.01 * 4.0 / 3.0 * M_PI * 1000.0);
    EXPECT_NEAR(m.area, 4.0 * M_PI * 100.0, 0.02 * 4.0 * M_PI * 100.0);
    EXPECT_THROW(isoToSurface(ct, 150.0, named("none")), ValueError);
}

TEST(Surface, ALevelSetFromAnotherToolIsASurface)
{
    openvdb::initialize();
    auto grid = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(20.0f, openvdb::Vec3f(0.0f), 0.5f);
    grid->setName("sphere");
    TempDir dir;
    {
        openvdb::io::File file(dir.file("sphere.vdb"));
        file.write({grid});
    }
    const Study study = Study::load(dir.file("sphere.vdb"));
    const Modality& m = study.at("sphere");
    EXPECT_EQ(m.kind(), ModalityKind::Surface);
    EXPECT_TRUE(m.isSurface());
    const SurfaceMeasures s = measureSurface(m);
    EXPECT_NEAR(s.volume, 4.0 / 3.0 * M_PI * 8000.0, 0.01 * 4.0 / 3.0 * M_PI * 8000.0);
}

TEST(Surface, BadInputsSayWhatIsWrong)
{
    TempDir dir;
    EXPECT_THROW(io::readMesh(dir.file("missing.stl")), IoError);
    {
        std::ofstream(dir.file("junk.obj")) << "this is not a mesh\n";
    }
    EXPECT_THROW(io::readMesh(dir.file("junk.obj")), Exception);
    openvdb::Index64 count = 0;
    const Modality labels = labelBall(5.0, openvdb::Vec3d(1.0), count);
    try {
        labelToSurface(labels, {99}, named("none"));
        FAIL() << "expected a ValueError";
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("no voxel with id 99"), std::string::npos) << e.what();
    }
    EXPECT_THROW(labelToSurface(labels, {7}, named("")), ValueError);
    EXPECT_THROW(labelToSurface(labels, {7}, named("x", -1.0)), ValueError);
    EXPECT_THROW(measureSurface(labels), ValueError);
    SurfaceOptions wide = named("x");
    wide.halfWidth = 0.5;
    EXPECT_THROW(wide.validate(), ValueError);
}
