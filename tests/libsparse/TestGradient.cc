// worldGradient() against closed forms: a linear ramp has the same world gradient on any
// grid, however its voxels are scaled, rotated or sheared.
#include "TestUtil.h"

#include <sparse/Gradient.h>

#include <cmath>

using namespace sparse;

namespace {

/// Index-to-world maps w = A i + t built from anisotropic voxels, a rotation and a shear.
struct Geometry
{
    const char* name;
    openvdb::Mat3d a;  ///< column-vector form
    openvdb::Vec3d t;
};

openvdb::Mat3d rotation(const openvdb::Vec3d& axis, double degrees)
{
    return openvdb::math::rotation<openvdb::Mat3d>(axis.unit(), degrees * M_PI / 180.0);
}

std::vector<Geometry> geometries()
{
    const openvdb::Mat3d scale(0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0);  // 0.5 x 1 x 2 mm voxels
    openvdb::Mat3d shear = openvdb::Mat3d::identity();
    shear(0, 1) = 0.35;  // x shifts with y: a gantry-tilted CT's shear
    shear(2, 0) = -0.2;
    const openvdb::Mat3d rot = rotation(openvdb::Vec3d(0.3, -0.5, 0.8), 37.0);
    return {
        {"anisotropic", scale, openvdb::Vec3d(0)},
        {"rotated anisotropic", rot * scale, openvdb::Vec3d(3.0, -7.0, 11.0)},
        {"sheared rotated anisotropic", rot * shear * scale, openvdb::Vec3d(-4.5, 2.0, 0.25)},
    };
}

openvdb::math::Transform::Ptr transformOf(const Geometry& g)
{
    // OpenVDB maps row vectors: world = ijk * M, so M's linear part is A transposed.
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    m.setMat3(g.a.transpose());
    m.setTranslation(g.t);
    return openvdb::math::Transform::createLinearTransform(m);
}

} // namespace

TEST(Gradient, LinearRampHasItsWorldGradientOnAnisotropicRotatedAndShearedGrids)
{
    openvdb::initialize();
    const openvdb::Vec3d slope(0.3, -0.7, 1.1);  // value units per mm
    const openvdb::CoordBBox box(openvdb::Coord(-12), openvdb::Coord(11));
    for (const Geometry& geo : geometries()) {
        SCOPED_TRACE(geo.name);
        auto grid = openvdb::FloatGrid::create(0.0f);
        grid->setTransform(transformOf(geo));
        const openvdb::Vec3d probe = grid->transform().indexToWorld(openvdb::Coord(1, 2, 3));
        ASSERT_NEAR((probe - (geo.a * openvdb::Vec3d(1, 2, 3) + geo.t)).length(), 0.0, 1e-9) << "the transform is A i + t";
        auto acc = grid->getAccessor();
        for (auto it = box.begin(); it; ++it) {
            acc.setValue(*it, float(slope.dot(grid->transform().indexToWorld(*it)) + 5.0));
        }
        for (bool threaded : {false, true}) {
            const auto grad = worldGradient(*grid, threaded);
            EXPECT_TRUE(grad->transform() == grid->transform());
            size_t checked = 0;
            double worst = 0.0;
            const openvdb::CoordBBox interior(box.min().offsetBy(1), box.max().offsetBy(-1));
            for (auto it = interior.begin(); it; ++it) {
                const openvdb::Vec3d g(grad->tree().getValue(*it));
                worst = std::max(worst, (g - slope).length());
                ++checked;
            }
            EXPECT_EQ(checked, size_t(interior.volume()));
            EXPECT_LT(worst, 2e-4 * slope.length()) << "threaded " << threaded;
        }
        // GradientBox reads the same values for any box.
        GradientBox<openvdb::FloatGrid> gb(*grid);
        std::vector<openvdb::Vec3s> out(3 * 4 * 5);
        gb(openvdb::Coord(-3, 0, 2), openvdb::Coord(3, 4, 5), out.data());
        for (const openvdb::Vec3s& g : out) EXPECT_LT((openvdb::Vec3d(g) - slope).length(), 2e-4 * slope.length());
    }
}

TEST(Gradient, LabelIndicatorGradientPointsIntoTheLabelOnAnyGrid)
{
    // A label half-space x_w < 0 (world) on each grid: the indicator's gradient at the voxels
    // next to the boundary points into the label (towards -x in world).
    openvdb::initialize();
    const openvdb::CoordBBox box(openvdb::Coord(-12), openvdb::Coord(11));
    for (const Geometry& geo : geometries()) {
        SCOPED_TRACE(geo.name);
        auto grid = openvdb::Int32Grid::create(0);
        grid->setTransform(transformOf(geo));
        auto acc = grid->getAccessor();
        for (auto it = box.begin(); it; ++it) {
            acc.setValue(*it, grid->transform().indexToWorld(*it).x() < 0.0 ? 7 : 0);
        }
        const auto grad = worldGradient(*grid);
        const openvdb::CoordBBox interior(box.min().offsetBy(1), box.max().offsetBy(-1));
        size_t boundary = 0;
        double meanX = 0.0;
        for (auto it = interior.begin(); it; ++it) {
            const openvdb::Vec3d g(grad->tree().getValue(*it));
            if (g.lengthSqr() == 0.0) continue;
            ++boundary;
            meanX += g.unit().x();
        }
        ASSERT_GT(boundary, 100u);
        EXPECT_LT(meanX / double(boundary), -0.6) << "mostly along -x (seen: -0.74 to -1)";
    }
}
