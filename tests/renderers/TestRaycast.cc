// The raycaster against closed forms and invariants (DESIGN.md section 8).
#include "TestUtil.h"

#include <sparse/Phantom.h>
#include <sparse/raycast/Raycaster.h>

#include <cmath>

using namespace sparse;

namespace {

/// A study of one float grid: value @a v on the index box @a box, 1 mm voxels unless given.
Study boxStudy(const openvdb::CoordBBox& box, float v, openvdb::math::Transform::Ptr xform = nullptr)
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("box");
    grid->setTransform(xform ? xform : openvdb::math::Transform::createLinearTransform(1.0));
    grid->denseFill(box, v, true);
    Modality m(grid);
    m.setValueRange(0.0, v);
    Study s;
    s.add(m);
    return s;
}

/// Scene: volume shading, a step transfer function (alpha @a a per mm above value 0.5),
/// orthographic view along +y, no early termination.
Scene slabScene(float a, double step)
{
    Scene s = defaultScene();
    s.shading = ShadingModel::Volume;
    ControlPoint lo, hi;
    lo.value = 0.49;
    lo.alpha = 0.0f;
    hi.value = 0.51;
    hi.alpha = a;
    s.classification.kind = ClassificationSpec::Kind::Points;
    s.classification.points = {lo, hi};
    s.camera.eye = openvdb::Vec3d(0, -100, 0);
    s.camera.target = openvdb::Vec3d(0, 0, 0);
    s.camera.up = openvdb::Vec3d(0, 0, 1);
    s.camera.orthographic = true;
    s.camera.orthoHeight = 40.0;
    s.width = s.height = 64;
    s.settings.step = step;
    s.settings.earlyTermination = 1.0f;
    return s;
}

Image render(const Study& study, const Scene& scene, RenderStats* stats = nullptr, bool threaded = true)
{
    raycast::Raycaster r;
    r.setThreaded(threaded);
    return r.render(study, scene, stats);
}

} // namespace

TEST(Raycast, HomogeneousSlabFollowsBeerLambert)
{
    // A slab 20 voxels (20 mm) thick along y, wide in x and z: transmittance exp(-sigma L)
    // with sigma = -ln(1 - a) per mm.
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-40, -10, -40), openvdb::Coord(39, 9, 39)), 1.0f);
    const float a = 0.05f;
    const Image img = render(study, slabScene(a, 0.25));
    const double sigma = -std::log(1.0 - a);
    const double expected = 1.0 - std::exp(-sigma * 20.0);
    const openvdb::Vec4s& c = img.rgba(32, 32);
    EXPECT_NEAR(c[3], expected, 0.01) << "alpha";
    // Volume shading with white emission: premultiplied colour equals alpha.
    EXPECT_NEAR(c[0], c[3], 1e-5);
    // The depth is where the accumulated opacity passed 0.5: -ln(0.5)/sigma into the slab.
    const double depth = 100.0 - 10.5 + std::log(2.0) / sigma;
    EXPECT_NEAR(img.depth(32, 32), depth, 0.5);
}

TEST(Raycast, StepRefinementConvergesThanksToOpacityCorrection)
{
    const Study study = makePhantom([] { PhantomOptions o; o.voxelScale = 2.0; return o; }());
    Scene s = defaultScene();
    s.modality = "MR";
    s.width = s.height = 96;
    s.classification.preset = "mr-brain";
    s.settings.step = 0.5;
    const Image coarse = render(study, s);
    s.settings.step = 0.25;
    const Image fine = render(study, s);
    double sum = 0.0, maxDiff = 0.0;
    for (int y = 0; y < 96; ++y) for (int x = 0; x < 96; ++x) {
        const double d = std::abs(coarse.rgba(x, y)[3] - fine.rgba(x, y)[3]);
        sum += d;
        maxDiff = std::max(maxDiff, d);
    }
    // Measured: mean 0.004, max 0.05 (at silhouettes). Without opacity correction the mean
    // alpha difference is about ten times larger.
    EXPECT_LT(sum / (96 * 96), 0.01);
    EXPECT_LT(maxDiff, 0.15);
}

TEST(Raycast, MaximumIntensityProjectionOfAConstantIsTheConstant)
{
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-10), openvdb::Coord(10)), 7.5f);
    Scene s = slabScene(0.1f, 0.5);
    s.settings.blend = BlendMode::Maximum;
    const Image img = render(study, s);
    int checked = 0;
    for (int y = 20; y < 44; ++y) for (int x = 20; x < 44; ++x) {
        EXPECT_EQ(img.value(x, y), 7.5f) << x << "," << y;
        ++checked;
    }
    EXPECT_EQ(checked, 24 * 24);
    EXPECT_TRUE(std::isnan(img.value(0, 0)));  // the ray missed
    s.settings.blend = BlendMode::Minimum;
    EXPECT_EQ(render(study, s).value(32, 32), 7.5f);
    // Average over the field of view (the box, [-10.5, 10.5] mm along the ray), sampled
    // every 0.5 mm from the eye at y = -100: 43 samples, 7.5 except the two on the faces,
    // where trilinear interpolation with the background gives 3.75.
    s.settings.blend = BlendMode::Average;
    EXPECT_NEAR(render(study, s).value(32, 32), (41 * 7.5 + 2 * 3.75) / 43.0, 1e-5);
}

TEST(Raycast, OneBrightVoxelLandsWhereTheCameraProjectsIt)
{
    openvdb::initialize();
    auto xform = openvdb::math::Transform::createLinearTransform(2.0);
    xform->postRotate(0.3, openvdb::math::Z_AXIS);
    xform->postTranslate(openvdb::Vec3d(5, -3, 7));
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("dot");
    grid->setTransform(xform);
    const openvdb::Coord ijk(6, -4, 3);
    grid->tree().setValue(ijk, 100.0f);
    grid->tree().setValue(openvdb::Coord(-8, 8, -8), 1.0f);  // a second, dim voxel widens the box
    Modality m(grid);
    m.setValueRange(0, 100);
    Study study;
    study.add(m);
    Scene s = defaultScene();
    s.settings.blend = BlendMode::Maximum;
    s.width = 128;
    s.height = 96;
    s.camera.azimuth = 40;
    s.camera.elevation = 25;
    s.camera.distance = 120;
    const Image img = render(study, s);
    int bx = -1, by = -1;
    float best = -1.0f;
    for (int y = 0; y < img.height(); ++y) for (int x = 0; x < img.width(); ++x) {
        const float v = img.value(x, y);
        if (!std::isnan(v) && v > best) { best = v; bx = x; by = y; }
    }
    double px, py;
    ASSERT_TRUE(resolveCamera(s, study).project(xform->indexToWorld(ijk), px, py));
    EXPECT_GT(best, 50.0f);
    EXPECT_LE(std::abs(bx + 0.5 - px), 1.0) << "x " << bx << " vs " << px;
    EXPECT_LE(std::abs(by + 0.5 - py), 1.0) << "y " << by << " vs " << py;
}

TEST(Raycast, RotatingGridAndCameraTogetherChangesNothing)
{
    const Study base = makePhantom([] { PhantomOptions o; o.voxelScale = 2.0; return o; }());
    Scene s = defaultScene();
    s.modality = "CT";
    s.width = s.height = 80;
    const Camera cam = resolveCamera(s, base);
    const Image before = render(base, s);

    // Rotate the CT 35 degrees about an oblique axis, and the camera with it.
    openvdb::Mat4d r = openvdb::Mat4d::identity();
    r.setToRotation(openvdb::Vec3d(1, 2, 3).unit(), 35.0 * M_PI / 180.0);
    r = r.transpose();  // OpenVDB builds row-vector matrices; ours are column vectors
    Study rotated;
    Modality ct(base.at("CT").grid()->deepCopyGrid());
    ct.applyRegistration(r);
    rotated.add(ct);
    auto apply = [&](const openvdb::Vec3d& p, double w) {
        const openvdb::Vec4d q = r * openvdb::Vec4d(p.x(), p.y(), p.z(), w);
        return openvdb::Vec3d(q.x(), q.y(), q.z());
    };
    s.camera.eye = apply(cam.eye(), 1.0);
    s.camera.target = apply(cam.eye() + cam.forward(), 1.0);
    s.camera.up = apply(cam.up(), 0.0);
    s.camera.fov = cam.fovDeg();
    const Image after = render(rotated, s);
    double worst = 0.0, sum = 0.0;
    for (int y = 0; y < 80; ++y) for (int x = 0; x < 80; ++x) {
        for (int c = 0; c < 4; ++c) {
            const double d = std::abs(before.rgba(x, y)[c] - after.rgba(x, y)[c]);
            worst = std::max(worst, d);
            sum += d;
        }
    }
    EXPECT_LT(sum / (80 * 80 * 4), 1e-3);
    EXPECT_LT(worst, 0.05);
}

TEST(Raycast, ThreadedEqualsSerialBitForBit)
{
    const Study study = makePhantom([] { PhantomOptions o; o.voxelScale = 2.0; return o; }());
    for (const char* name : {"MR", "labels"}) {
        Scene s = defaultScene();
        s.modality = name;
        s.width = 70;  // not a multiple of the tile size
        s.height = 50;
        const Image threaded = render(study, s, nullptr, true);
        const Image serial = render(study, s, nullptr, false);
        EXPECT_TRUE(threaded.identical(serial)) << name;
        float alpha = 0.0f;
        for (const auto& p : threaded.pixels()) alpha += p[3];
        EXPECT_GT(alpha, 100.0f) << name << " rendered nothing";
    }
}

TEST(Raycast, OrthographicBoxHasTheExpectedSilhouette)
{
    // Box of 20 x 10 x 30 voxel centres (1 mm), seen from anterior (along +y): 20 mm wide
    // (x) and 30 mm high (z) plus half a voxel on each side.
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-10, -5, -15), openvdb::Coord(9, 4, 14)), 1.0f);
    Scene s = slabScene(0.5f, 0.25);
    s.camera.orthoHeight = 64.0;  // 1 mm per pixel at 64 px
    // Aim a quarter pixel off the axes so no pixel centre lies exactly on a face.
    s.camera.eye = openvdb::Vec3d(0.25, -100, 0.25);
    s.camera.target = openvdb::Vec3d(0.25, 0, 0.25);
    const Image img = render(study, s);
    int minX = 1000, maxX = -1, minY = 1000, maxY = -1, inside = 0;
    for (int y = 0; y < 64; ++y) for (int x = 0; x < 64; ++x) {
        if (img.rgba(x, y)[3] > 0.5f) {
            minX = std::min(minX, x); maxX = std::max(maxX, x);
            minY = std::min(minY, y); maxY = std::max(maxY, y);
            ++inside;
        }
    }
    // Pixel centres sit at x = px - 31.25 and z = 31.75 - py (mm). The faces are at
    // x = -10.5, 9.5 and z = -15.5, 14.5: columns 21..40, rows 18..47 (+z is up).
    EXPECT_EQ(minX, 21);
    EXPECT_EQ(maxX, 40);
    EXPECT_EQ(minY, 18);
    EXPECT_EQ(maxY, 47);
    EXPECT_EQ(inside, 20 * 30);
}

TEST(Raycast, EmptySpaceSkippingIsReal)
{
    // Two small blobs at opposite corners of a 128^3 box cost far fewer samples than the
    // same box filled.
    openvdb::initialize();
    auto sparseGrid = openvdb::FloatGrid::create(0.0f);
    sparseGrid->setName("sparse");
    sparseGrid->denseFill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(7)), 1.0f, true);
    sparseGrid->denseFill(openvdb::CoordBBox(openvdb::Coord(120), openvdb::Coord(127)), 1.0f, true);
    Modality sm(sparseGrid);
    sm.setValueRange(0, 1);
    Study sparseStudy;
    sparseStudy.add(sm);
    const Study denseStudy = boxStudy(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(127)), 1.0f);
    Scene s = slabScene(0.0001f, 0.5);
    s.camera.eye.reset();
    s.camera.target.reset();
    s.camera.orthographic = false;
    s.camera.azimuth = 30;
    s.camera.elevation = 20;
    s.camera.distance = 400;
    RenderStats sparseStats, denseStats;
    render(sparseStudy, s, &sparseStats);
    render(denseStudy, s, &denseStats);
    EXPECT_GT(sparseStats.samples, 0u);
    EXPECT_LT(double(sparseStats.samples), 0.05 * double(denseStats.samples))
        << sparseStats.samples << " vs " << denseStats.samples;
}
