// The raycaster's lane kernels (lanes/March.h) against the scalar pipeline they replace:
// every lane of every instruction set this CPU runs gives the scalar sample's numbers bit
// for bit (reconstruction, classification, step opacity, shading), and a batch stops where
// the ray leaves its brick or passes t1.
#include "TestUtil.h"

#include "Bricks.h"
#include "lanes/Setup.h"

#include <sparse/TransferFunction.h>
#include <sparse/pipeline/Shading.h>

#include <cmath>
#include <cstring>
#include <random>

using namespace sparse;
using sparse::raycast::Bricks;
namespace lanes = sparse::raycast::lanes;

namespace {

/// A smooth field over a ball, so that bricks hold gradients of every direction.
openvdb::FloatGrid::Ptr fieldGrid()
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    auto acc = grid->getAccessor();
    for (int x = -20; x <= 20; ++x) for (int y = -20; y <= 20; ++y) for (int z = -20; z <= 20; ++z) {
        if (x * x + y * y + z * z < 18 * 18) {
            acc.setValue(openvdb::Coord(x, y, z), float(50.0 + 40.0 * std::cos(0.3 * x) * std::sin(0.23 * y + 0.2) + z));
        }
    }
    return grid;
}

/// The kernels this CPU runs.
std::vector<lanes::Kernel> runnable()
{
    std::vector<lanes::Kernel> out{{"sse2", 4, &lanes::marchSse2}};
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt")) out.push_back({"avx2", 8, &lanes::marchAvx2});
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq")) {
        out.push_back({"avx512", 16, &lanes::marchAvx512});
    }
    return out;
}

std::uint32_t bits(float x)
{
    std::uint32_t b;
    std::memcpy(&b, &x, sizeof b);
    return b;
}

} // namespace

TEST(RaycastLanes, EveryLaneIsTheScalarSampleBitForBit)
{
    const auto grid = fieldGrid();
    const Bricks bricks(*grid, false);
    // Half the cells visible, so that lanes skip some.
    const std::vector<Bricks::CellMask> visible = bricks.cellsReaching(40.0, false);
    // Phong terms that vary along the table (gathered per lane), whole, fractional and
    // small shininesses (repeated squaring, the fractional blend, pow).
    std::vector<ControlPoint> points(4);
    const double values[4] = {10.0, 40.0, 70.0, 100.0};
    const float shininess[4] = {2.5f, 12.5f, 24.0f, 100.0f};
    for (int i = 0; i < 4; ++i) {
        points[size_t(i)].value = values[i];
        points[size_t(i)].colour = openvdb::Vec3s(0.2f * float(i), 1.0f - 0.2f * float(i), 0.5f);
        points[size_t(i)].alpha = i == 0 ? 0.0f : 0.3f * float(i);
        points[size_t(i)].ke = 0.1f * float(i + 1);
        points[size_t(i)].ka = 0.1f + 0.05f * float(i);
        points[size_t(i)].kd = 0.7f - 0.1f * float(i);
        points[size_t(i)].ks = 0.2f + 0.1f * float(i);
        points[size_t(i)].shininess = shininess[i];
    }
    const TransferFunction1D tf(points);
    std::vector<float> stepAlpha(TransferFunction1D::kTableSize);
    for (int i = 0; i < TransferFunction1D::kTableSize; ++i) {
        stepAlpha[size_t(i)] = pipeline::correctOpacity(tf.tableEntry(i).alpha, 0.5f);
    }
    Lighting lighting;
    lighting.ambient = openvdb::Vec3s(0.9f, 0.8f, 1.0f);
    Light sun;
    sun.direction = openvdb::Vec3d(0.3, -0.5, -0.8).unit();
    Light lamp;
    lamp.type = Light::Type::Point;
    lamp.position = openvdb::Vec3d(30.0, 10.0, -40.0);
    lamp.colour = openvdb::Vec3s(1.0f, 0.9f, 0.7f);
    lighting.lights = {sun, lamp};
    const ShadingLights lights(lighting);
    const pipeline::SurfaceRamp ramp(0.5f, 4.0f);

    lanes::Tables tables;
    tables.stepAlpha = stepAlpha.data();
    tables.materials = &tf.tableEntry(0).alpha;
    tables.tfLo = tf.tableLo();
    tables.tfScale = tf.tableScale();
    tables.tfLast = TransferFunction1D::kTableSize - 1;
    for (int c = 0; c < 4; ++c) {
        tables.scale[c] = bricks.scales()[c];
        tables.offset[c] = bricks.offsets()[c];
    }
    tables.shade = true;
    tables.ramp = ramp;
    std::vector<lanes::Light> laneLights;
    lanes::setLights(lights, laneLights, tables.lights);

    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    size_t compared = 0, lit = 0, stopped = 0;
    for (const lanes::Kernel& kernel : runnable()) {
        SCOPED_TRACE(kernel.isa);
        for (int trial = 0; trial < 3000; ++trial) {
            // A ray through the ball; lattice point k lies in a brick.
            openvdb::Vec3d dir(u(rng), u(rng), u(rng));
            if (dir.length() < 0.1) continue;
            dir.normalize();
            const openvdb::Vec3d eye = openvdb::Vec3d(u(rng), u(rng), u(rng)) * 15.0 - dir * 30.0;
            const double step = trial % 2 ? 0.5 : 0.37;
            const double k = std::floor(30.0 / step) + double(trial % 9);
            const double t1 = trial % 3 == 0 ? (k + 5.0) * step : HUGE_VAL;
            const openvdb::Vec3s eyeF(eye), dirF(dir);
            auto cellOf = [&](double t, openvdb::Coord& c, float f[3]) {
                const openvdb::Vec3s p = eyeF + dirF * float(t);
                for (int a = 0; a < 3; ++a) {
                    const int i = int(p[a]);
                    c[a] = i - int(p[a] < float(i));
                    f[a] = p[a] - float(c[a]);
                }
            };
            openvdb::Coord c0;
            float f0[3];
            cellOf(k * step, c0, f0);
            const Bricks::Brick* b = bricks.find(c0);
            if (!b) continue;
            lanes::Ray ray;
            for (int a = 0; a < 3; ++a) {
                ray.eye[a] = eyeF[a];
                ray.dir[a] = dirF[a];
                ray.toEye[a] = -dirF[a];
                ray.origin[a] = eye[a];
                ray.worldDir[a] = dir[a];
            }
            ray.step = step;
            ray.clipLo = trial % 5 == 0 ? (k + 2.0) * step : -HUGE_VAL;
            ray.clipHi = HUGE_VAL;
            ray.pointLights = true;
            const Bricks::CellMask& mask = visible[bricks.indexOf(b)];
            const lanes::Brick brick{b->voxels[0].data(), reinterpret_cast<const std::uint32_t*>(&mask),
                                     {b->origin.x() >> 3, b->origin.y() >> 3, b->origin.z() >> 3}};
            lanes::Batch out;
            kernel.march(tables, ray, brick, k, t1, out);
            ASSERT_GE(out.taken, 1);
            ASSERT_LE(out.taken, kernel.lanes);
            for (int i = 0; i <= out.taken && i < kernel.lanes; ++i) {
                const double t = (k + double(i)) * step;
                openvdb::Coord c;
                float f[3];
                cellOf(t, c, f);
                const bool inBrick = (c & ~7) == b->origin && t <= t1;
                if (i == out.taken) {  // the lane that ended the batch
                    EXPECT_FALSE(inBrick) << "lane " << i;
                    ++stopped;
                    break;
                }
                ASSERT_TRUE(inBrick) << "lane " << i;
                const bool kept = t >= ray.clipLo;
                const bool on = mask.isOn(openvdb::Index(((c.x() & 7) << 6) | ((c.y() & 7) << 3) | (c.z() & 7)));
                ASSERT_EQ(((out.sampled >> i) & 1u) != 0, kept && on) << "lane " << i;
                if (!(kept && on)) {
                    EXPECT_EQ(out.alpha[i], 0.0f);
                    continue;
                }
                const openvdb::Vec4s vg = bricks.trilinear(*b, c.x() & 7, c.y() & 7, c.z() & 7, f[0], f[1], f[2]);
                const int index = tf.tableIndex(vg[3]);
                ASSERT_EQ(bits(out.alpha[i]), bits(stepAlpha[size_t(index)])) << "lane " << i;
                ++compared;
                if (out.alpha[i] <= 0.0f) continue;
                ++lit;
                const openvdb::Vec3s position(eye + t * dir);
                const openvdb::Vec3s want = pipeline::shadeSample<float>(tf.tableEntry(index), openvdb::Vec3s(vg[0], vg[1], vg[2]),
                                                                         true, ramp, lights, openvdb::Vec3s(-dirF), position);
                for (int ch = 0; ch < 3; ++ch) ASSERT_EQ(bits(out.rgb[ch][i]), bits(want[ch])) << "lane " << i << " channel " << ch;
                ASSERT_EQ(bits(out.t[i]), bits(float(t)));
            }
        }
    }
    // Enough of every kind of lane was seen.
    EXPECT_GT(compared, 5000u);
    EXPECT_GT(lit, 2000u);
    EXPECT_GT(stopped, 1000u);
}
