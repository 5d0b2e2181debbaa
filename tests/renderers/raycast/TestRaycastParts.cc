// The raycaster's private acceleration structures against brute force: padded quantised
// bricks against OpenVDB's trilinear sampler, proximity-cloud leaping against stepping.
#include "TestUtil.h"

#include "Bricks.h"
#include "Proximity.h"
#include "Spans.h"

#include <sparse/Gradient.h>

#include <openvdb/tools/Interpolation.h>

#include <cstring>
#include <random>
#include <set>

using namespace sparse;
using sparse::raycast::Bricks;
using sparse::raycast::LeafProximity;

namespace {

/// A smooth field over a ball, with a few active tiles, so bricks meet leaf seams, tiles and
/// the background.
openvdb::FloatGrid::Ptr ballGrid()
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(-5.0f);
    auto acc = grid->getAccessor();
    for (int x = -20; x <= 20; ++x) for (int y = -20; y <= 20; ++y) for (int z = -20; z <= 20; ++z) {
        const double r = std::sqrt(double(x * x + y * y + z * z));
        if (r < 18.0) acc.setValue(openvdb::Coord(x, y, z), float(100.0 * std::cos(0.1 * x) * std::sin(0.13 * y + 0.2) + z));
    }
    grid->tree().addTile(1, openvdb::Coord(40, 0, 0), 42.0f, true);  // one active 8^3 tile
    return grid;
}

} // namespace

TEST(RaycastBricks, TrilinearMatchesOpenVdbWithinQuantisation)
{
    auto grid = ballGrid();
    auto gradient = worldGradient(*grid);
    const Bricks bricks(*grid);
    ASSERT_GT(bricks.size(), 0u);
    openvdb::FloatGrid::ConstAccessor va = grid->getConstAccessor();
    openvdb::Vec3SGrid::ConstAccessor ga = gradient->getConstAccessor();
    // Quantisation: half a step of range / 65534, a few thousandths here.
    const float valueTol = 0.01f, gradTol = 0.01f;
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-22.0, 49.0);
    int sampled = 0, seams = 0;
    for (int i = 0; i < 20000; ++i) {
        const openvdb::Vec3d p(u(rng), u(rng) * 0.5, u(rng) * 0.5);
        const openvdb::Coord c(int(std::floor(p.x())), int(std::floor(p.y())), int(std::floor(p.z())));
        const Bricks::Brick* b = bricks.find(c);
        if (!b) {
            // No brick: every corner of the cell is background.
            for (int k = 0; k < 8; ++k) {
                ASSERT_FALSE(va.isValueOn(c.offsetBy(k >> 2, (k >> 1) & 1, k & 1))) << c;
            }
            continue;
        }
        ++sampled;
        seams += (c.x() & 7) == 7 || (c.y() & 7) == 7 || (c.z() & 7) == 7;
        const openvdb::Vec4s got = bricks.trilinear(*b, c.x() & 7, c.y() & 7, c.z() & 7, float(p.x() - c.x()),
                                                    float(p.y() - c.y()), float(p.z() - c.z()));
        const float v = openvdb::tools::BoxSampler::sample(va, p);
        const openvdb::Vec3s g = openvdb::tools::BoxSampler::sample(ga, p);
        ASSERT_NEAR(got[3], v, valueTol) << p;
        for (int a = 0; a < 3; ++a) ASSERT_NEAR(got[a], g[a], gradTol) << p;
    }
    EXPECT_GT(sampled, 2000);
    EXPECT_GT(seams, 500);  // cells whose corners lie in the next leaf were exercised
}

TEST(RaycastBricks, NearestLabelMatchesOpenVdbsPointSampler)
{
    // Ids that change from voxel to voxel, across leaf seams, against OpenVDB's nearest-voxel
    // sampler at random fractional positions (no position sits on a half).
    openvdb::initialize();
    auto grid = openvdb::Int32Grid::create(0);
    auto acc = grid->getAccessor();
    std::mt19937 rng(11);
    std::uniform_int_distribution<int> id(1, 40);
    for (int x = -12; x <= 12; ++x) for (int y = -12; y <= 12; ++y) for (int z = -12; z <= 12; ++z) {
        if (x * x + y * y + z * z < 140) acc.setValue(openvdb::Coord(x, y, z), id(rng));
    }
    const Bricks bricks(*grid);
    ASSERT_GT(bricks.size(), 0u);
    const auto va = grid->getConstAccessor();
    std::uniform_real_distribution<double> u(-13.0, 13.0);
    int sampled = 0, rounded = 0;
    for (int i = 0; i < 20000; ++i) {
        const openvdb::Vec3d p(u(rng), u(rng), u(rng));
        const openvdb::Coord c(int(std::floor(p.x())), int(std::floor(p.y())), int(std::floor(p.z())));
        const Bricks::Brick* b = bricks.find(c);
        if (!b) continue;
        const float fx = float(p.x() - c.x()), fy = float(p.y() - c.y()), fz = float(p.z() - c.z());
        const int got = bricks.nearestLabel(*b, c.x() & 7, c.y() & 7, c.z() & 7, fx, fy, fz);
        ASSERT_EQ(got, openvdb::tools::PointSampler::sample(va, p)) << p;
        ++sampled;
        rounded += fx > 0.5f || fy > 0.5f || fz > 0.5f;
    }
    EXPECT_GT(sampled, 5000);
    EXPECT_GT(rounded, sampled / 2) << "most samples round up on some axis";
}

TEST(RaycastBricks, ThreadedEqualsSerialAndVisibilityIsConservative)
{
    auto grid = ballGrid();
    const Bricks a(*grid, true), b(*grid, false);
    ASSERT_EQ(a.size(), b.size());
    for (size_t i = 0; i < a.size(); ++i) {
        ASSERT_EQ(a.brick(i).origin, b.brick(i).origin);
        ASSERT_EQ(0, std::memcmp(a.brick(i).voxels, b.brick(i).voxels, sizeof(a.brick(i).voxels)));
    }
    // A cell is marked exactly when one of its corners reaches the threshold.
    const double threshold = 60.0;
    const auto masks = a.cellsReaching(threshold);
    for (size_t i = 0; i < a.size(); ++i) {
        const Bricks::Brick& br = a.brick(i);
        for (int x = 0; x < 8; ++x) for (int y = 0; y < 8; ++y) for (int z = 0; z < 8; ++z) {
            bool any = false;
            for (int k = 0; k < 8; ++k) {
                const auto& v = br.voxels[((x + (k >> 2)) * 9 + y + ((k >> 1) & 1)) * 9 + z + (k & 1)];
                any = any || double(a.value(v)) >= threshold;
            }
            ASSERT_EQ(any, masks[i].isOn(openvdb::Index((x << 6) | (y << 3) | z)));
        }
    }
}

TEST(RaycastProximity, LeapingNeverPassesAMaskLeaf)
{
    // Mask leaves: a hollow shell of leaves and a lone one far off.
    std::vector<openvdb::Coord> leaves;
    for (int x = -6; x <= 6; ++x) for (int y = -6; y <= 6; ++y) for (int z = -6; z <= 6; ++z) {
        const int r2 = x * x + y * y + z * z;
        if (r2 >= 16 && r2 <= 25) leaves.emplace_back(8 * x, 8 * y, 8 * z);
    }
    leaves.emplace_back(8 * 12, 8 * 3, -8 * 5);
    std::set<openvdb::Coord> set(leaves.begin(), leaves.end());
    const LeafProximity prox(leaves);
    ASSERT_FALSE(prox.empty());
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    int hits = 0, misses = 0, rejected = 0;
    for (int i = 0; i < 3000; ++i) {
        const openvdb::Vec3d eye(200.0 * u(rng), 200.0 * u(rng), 200.0 * u(rng));
        openvdb::Vec3d target(60.0 * u(rng), 60.0 * u(rng), 60.0 * u(rng));
        openvdb::Vec3d dir = target - eye;
        dir.normalize();
        const LeafProximity::RayT ray(eye, dir, 0.0);
        // Brute force: the first mask leaf met, stepping 0.01 voxel.
        double first = -1.0;
        for (double t = 0.0; t < 700.0; t += 0.01) {
            const openvdb::Vec3d p = ray(t);
            const openvdb::Coord l(int(std::floor(p.x() / 8)) * 8, int(std::floor(p.y() / 8)) * 8, int(std::floor(p.z() / 8)) * 8);
            if (set.count(l)) {
                first = t;
                break;
            }
        }
        double t = 0.0;
        const bool met = prox.advance(ray, t);
        if (first >= 0.0) {
            ++hits;
            ASSERT_TRUE(met) << "ray " << i;
            ASSERT_LE(t, first + 0.011) << "ray " << i;  // stops at or before the leaf
            ASSERT_GE(t, 0.0);
        } else {
            ++misses;
            // A ray that grazes a leaf within the brute-force step may still be kept.
            if (met) {
                EXPECT_GE(t, 0.0);
            }
            rejected += !met;
        }
    }
    EXPECT_GT(hits, 300);
    EXPECT_GT(misses, 300);
    EXPECT_GT(rejected, misses * 9 / 10);  // and misses are told apart without marching
}

TEST(RaycastTiles, EveryPixelWhoseRayMeetsALeafIsInALiveTile)
{
    // A scattered mask under an oblique, anisotropic transform, seen in perspective and
    // orthographic from many sides: a tile tilesReaching() leaves out holds no pixel whose
    // ray (Camera::ray through its centre) meets a leaf's box; and some tiles are left out.
    openvdb::initialize();
    auto mask = openvdb::BoolGrid::create(false);
    std::mt19937 rng(11);
    std::uniform_int_distribution<int> at(-6, 6);
    for (int i = 0; i < 40; ++i) mask->tree().touchLeaf(openvdb::Coord(8 * at(rng), 8 * at(rng), 4 * at(rng)))->setValuesOn();
    openvdb::Mat4d indexToWorld = openvdb::Mat4d::identity();
    indexToWorld.preScale(openvdb::Vec3d(0.8, 1.0, 2.5));
    indexToWorld.preRotate(openvdb::math::X_AXIS, 0.3);
    indexToWorld.preTranslate(openvdb::Vec3d(5.0, -3.0, 2.0));
    const openvdb::Mat4d worldToIndex = indexToWorld.inverse();
    size_t culled = 0, checked = 0;
    for (int view = 0; view < 12; ++view) {
        Camera camera = Camera::orbit(openvdb::Vec3d(5.0, -3.0, 2.0), 30.0 * view, 10.0 * (view % 5) - 20.0, 160.0 + 20.0 * (view % 3));
        camera.setImageSize(96, 80);
        if (view % 4 == 3) camera.setOrthographic(140.0);
        else camera.setPerspective(35.0);
        const std::vector<std::uint8_t> live = raycast::detail::tilesReaching(*mask, indexToWorld, camera, 4);
        ASSERT_FALSE(live.empty()) << view;
        for (int y = 0; y < 80; ++y) for (int x = 0; x < 96; ++x) {
            if (live[size_t(y / 4) * 24 + size_t(x / 4)]) continue;
            ++culled;
            openvdb::Vec3d o, d;
            camera.ray(x + 0.5, y + 0.5, o, d);
            const openvdb::Vec4d oi = worldToIndex * openvdb::Vec4d(o.x(), o.y(), o.z(), 1.0);
            const openvdb::Vec4d di = worldToIndex * openvdb::Vec4d(d.x(), d.y(), d.z(), 0.0);
            for (auto leaf = mask->tree().cbeginLeaf(); leaf; ++leaf) {
                openvdb::math::Ray<double> ray(openvdb::Vec3d(oi.x(), oi.y(), oi.z()), openvdb::Vec3d(di.x(), di.y(), di.z()));
                const openvdb::Vec3d lo = leaf->origin().asVec3d();
                ++checked;
                ASSERT_FALSE(ray.clip(openvdb::BBoxd(lo, lo + openvdb::Vec3d(8.0)))) << "view " << view << " pixel " << x << "," << y;
            }
        }
    }
    EXPECT_GT(culled, 1000u);
    EXPECT_GT(checked, 10000u);
}
