// Surfaces (level-set modalities) rendered by the raycaster against closed forms: a sphere's
// silhouette and n.l, a converted mesh box's edges in world space, a surface seen through a
// homogeneous slab, and a weight rule on the signed distance.
#include "RenderScenes.h"

#include <sparse/Exceptions.h>
#include <sparse/Renderer.h>
#include <sparse/Surface.h>
#include <sparse/pipeline/Jitter.h>
#include <sparse/raycast/Raycaster.h>

#include <openvdb/tools/LevelSetSphere.h>

#include <cmath>
#include <fstream>

using namespace sparse;
using namespace sparse::test;

namespace {

constexpr double kRadius = 12.0;

/// A level-set sphere of radius kRadius mm at @a centre on @a voxel mm voxels, as OpenVDB's
/// own tools make it (no sparse metadata), with a band of @a halfWidth voxels.
Modality sphere(const std::string& name, double voxel = 0.25, const openvdb::Vec3f& centre = openvdb::Vec3f(0.0f),
                float halfWidth = 3.0f)
{
    openvdb::initialize();
    auto grid = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(float(kRadius), centre, float(voxel), halfWidth);
    grid->setName(name);
    return Modality(grid);
}

/// Orthographic view along +y of a 40 mm square, @a size pixels; one white light along
/// @a light (world frame), no ambient light.
Scene surfaceScene(int size, const openvdb::Vec3d& light)
{
    Scene s = slabScene(0.0f, 0.25);
    s.classification = ClassificationSpec();  // a surface takes none
    s.width = s.height = size;
    s.lighting.ambient = openvdb::Vec3s(0.0f);
    Light l;
    l.direction = light.unit();
    s.lighting.lights = {l};
    s.lightInCameraFrame = {false};
    return s;
}

/// A diffuse white surface material: colour max(0, n.l) under one white light.
ControlPoint diffuseWhite(float alpha = 1.0f)
{
    ControlPoint p = defaultSurfaceMaterial();
    p.colour = openvdb::Vec3s(1.0f);
    p.alpha = alpha;
    p.ka = 0.0f;
    p.kd = 1.0f;
    p.ks = 0.0f;
    return p;
}

/// Where the ray of pixel (@a x, @a y) first meets the sphere of radius @a r at the origin
/// (false: it misses), and the distance from the sphere's axis along the view.
bool hitSphere(const Camera& cam, int x, int y, double r, openvdb::Vec3d& hit, double& fromAxis)
{
    openvdb::Vec3d o, d;
    cam.ray(x + 0.5, y + 0.5, o, d);
    const double b = o.dot(d), c = o.dot(o) - r * r;
    const openvdb::Vec3d closest = o - b * d;
    fromAxis = closest.length();
    if (b * b - c < 0.0) return false;
    hit = o + (-b - std::sqrt(b * b - c)) * d;
    return true;
}

} // namespace

TEST(RaycastSurface, SphereSilhouetteAndShadingFollowNDotL)
{
    Study study;
    study.add(sphere("sphere"));
    Scene s = surfaceScene(96, openvdb::Vec3d(0.6, 1.0, -0.5));
    s.modality = "sphere";
    s.surface = diffuseWhite();
    raycast::Raycaster r;
    const Image image = r.render(study, s);
    const Camera cam = resolveCamera(s, study);
    const openvdb::Vec3d toLight = -openvdb::Vec3d(0.6, 1.0, -0.5).unit();
    double worst = 0.0;
    int inside = 0, outside = 0;
    for (int y = 0; y < image.height(); ++y) {
        for (int x = 0; x < image.width(); ++x) {
            openvdb::Vec3d hit;
            double fromAxis = 0.0;
            const openvdb::Vec4s px = image.rgba(x, y);
            const bool hits = hitSphere(cam, x, y, kRadius, hit, fromAxis);
            if (fromAxis > kRadius + 0.25) {  // beyond a voxel of the silhouette: nothing
                EXPECT_EQ(px[3], 0.0f) << x << "," << y;
                ++outside;
                continue;
            }
            if (!hits || fromAxis > kRadius - 0.5) continue;  // the silhouette's own voxels
            ++inside;
            EXPECT_NEAR(px[3], 1.0f, 1e-5f) << x << "," << y;
            const double expected = std::max(0.0, hit.unit().dot(toLight));
            worst = std::max(worst, std::abs(px[0] - expected));
            EXPECT_NEAR(px[0], expected, 0.005) << x << "," << y;
            EXPECT_NEAR(px[1], px[0], 1e-6);
        }
    }
    EXPECT_GT(inside, 2000);
    EXPECT_GT(outside, 2000);
    RecordProperty("worst_ndotl_error", std::to_string(worst));
}

TEST(RaycastSurface, AConvertedMeshBoxHasItsEdgesWhereTheMeshSays)
{
    TempDir dir;
    // A box x in [-7, 13], z in [-9, 5] mm, 10 mm deep, shifted so no edge sits on a voxel.
    const std::string obj = dir.file("box.obj");
    {
        std::ofstream out(obj);
        const double lo[3] = {-7.0, -5.0, -9.0}, hi[3] = {13.0, 5.0, 5.0};
        for (int i = 0; i < 8; ++i) out << "v " << (i & 1 ? hi[0] : lo[0]) << " " << (i & 2 ? hi[1] : lo[1]) << " " << (i & 4 ? hi[2] : lo[2]) << "\n";
        out << "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
    }
    SurfaceOptions o;
    o.name = "box";
    o.voxelSize = 0.3;
    Study study;
    study.add(meshToSurface(io::readMesh(obj), o));
    Scene s = surfaceScene(200, openvdb::Vec3d(0.0, 1.0, 0.0));
    s.camera.orthoHeight = 40.0;
    s.camera.fit = CameraSpec::Fit::Study;
    s.modality = "box";
    s.surface = diffuseWhite();
    raycast::Raycaster r;
    const Image image = r.render(study, s);
    const Camera cam = resolveCamera(s, study);
    // Along the row and the column through the box's middle, the world x (z) where the
    // opacity crosses 1/2, interpolated between pixel centres.
    auto edges = [&](bool row) {
        std::vector<double> out;
        const int n = row ? image.width() : image.height();
        openvdb::Vec3d centre(0.0);
        cam.project(openvdb::Vec3d(3.0, 0.0, -2.0), centre.x(), centre.y());
        auto world = [&](double i) {
            openvdb::Vec3d origin, d;
            cam.ray(row ? i + 0.5 : centre.x(), row ? centre.y() : i + 0.5, origin, d);
            return row ? origin.x() : origin.z();
        };
        for (int i = 0; i + 1 < n; ++i) {
            const int cx = int(centre.x()), cy = int(centre.y());
            const float a = row ? image.rgba(i, cy)[3] : image.rgba(cx, i)[3];
            const float b = row ? image.rgba(i + 1, cy)[3] : image.rgba(cx, i + 1)[3];
            if ((a < 0.5f) != (b < 0.5f)) out.push_back(world(i + (0.5 - a) / (b - a)));
        }
        std::sort(out.begin(), out.end());
        return out;
    };
    const std::vector<double> x = edges(true), z = edges(false);
    ASSERT_EQ(x.size(), 2u);
    ASSERT_EQ(z.size(), 2u);
    EXPECT_NEAR(x[0], -7.0, 0.2);
    EXPECT_NEAR(x[1], 13.0, 0.2);
    EXPECT_NEAR(z[0], -9.0, 0.2);
    EXPECT_NEAR(z[1], 5.0, 0.2);
    // The face toward the eye is lit head-on: colour 1.
    double cx = 0.0, cy = 0.0;
    cam.project(openvdb::Vec3d(3.0, 0.0, -2.0), cx, cy);
    EXPECT_NEAR(image.rgba(int(cx), int(cy))[0], 1.0f, 0.01f);
}

TEST(RaycastSurface, ASurfaceInsideAHomogeneousSlabIsAttenuatedByItsDepth)
{
    // A slab of 0.06 per mm from y = -20 to 20 mm, and an opaque sphere inside it; the
    // weights give the slab all of every sample and the surface all of its crossing (a
    // rule on the distance: zero at the crossing).
    constexpr float kAlpha = 0.06f;
    Study study;
    study.add(boxModality(openvdb::CoordBBox(openvdb::Coord(-30, -20, -30), openvdb::Coord(30, 19, 30)), 1.0f, nullptr, "slab"));
    study.add(sphere("ball"));
    Scene s = surfaceScene(64, openvdb::Vec3d(0.0, 1.0, 0.0));
    s.lighting.ambient = openvdb::Vec3s(1.0f);
    FusionSpec f;
    f.mode = FusionMode::Material;
    FusionInput slab;
    slab.modality = "slab";
    slab.classification = stepFunction(0.5, openvdb::Vec3s(0.2f, 0.6f, 1.0f), kAlpha);
    FusionInput ball;
    ball.modality = "ball";
    ball.windowGiven = true;
    ball.windowLo = -1.0;
    ball.windowHi = 1.0;
    ball.surface = diffuseWhite();
    ball.surface.ka = 1.0f;  // ambient only: the surface's colour is its own
    ball.surface.kd = 0.0f;
    ball.surface.colour = openvdb::Vec3s(1.0f, 0.5f, 0.0f);
    f.inputs = {slab, ball};
    WeightCondition atSurface;
    atSurface.input = 1;
    atSurface.above = 0.5 - 1e-4;  // |distance| <= 0.2 micrometres
    atSurface.below = 0.5 + 1e-4;
    f.weights = oneRule(atSurface, {0.0f, 1.0f}, {1.0f, 0.0f});
    s.fusion = f;
    raycast::Raycaster r;
    const Image image = r.render(study, s);
    const Camera cam = resolveCamera(s, study);
    int checked = 0;
    for (int y = 0; y < image.height(); ++y) {
        for (int x = 0; x < image.width(); ++x) {
            openvdb::Vec3d hit;
            double fromAxis = 0.0;
            if (!hitSphere(cam, x, y, kRadius, hit, fromAxis) || fromAxis > kRadius - 1.0) continue;
            // The slab in front of the surface: from its face at value 1/2, half a voxel
            // before its first voxel's centre (y = -20), to the crossing. Its samples lie on
            // the lattice k step - shift from the ray's origin, shift the pixel's jitter (one
            // on the face: value 1/2 is opaque already): the depth they cover is n step.
            openvdb::Vec3d o, d;
            cam.ray(x + 0.5, y + 0.5, o, d);
            const double step = s.settings.step;  // mm: the slab's voxels are 1 mm
            const double from = o.y() - step * pipeline::rayOffset(x, y);
            // A lattice point within 0.01 mm of either end may fall on either side of it (the
            // level set's sphere is not the exact one): skip those rays.
            auto nearLattice = [&](double y) {
                const double k = (y - from) / step;
                return std::abs(k - std::round(k)) * step < 0.01;
            };
            if (nearLattice(hit.y()) || nearLattice(-20.5)) continue;
            const double n = std::ceil((hit.y() - from) / step) - std::ceil((-20.5 - from) / step);
            const double depth = n * step;
            const double t = std::pow(1.0 - kAlpha, depth);  // exp(-sigma depth), sigma = -ln(1 - alpha)
            const openvdb::Vec4s px = image.rgba(x, y);
            EXPECT_NEAR(px[3], 1.0f, 1e-5f);
            // The slab's emission is its colour (stepFunction: ke 1), behind it the surface's.
            EXPECT_NEAR(px[0], 0.2 * (1.0 - t) + 1.0 * t, 1e-3) << x << "," << y << " depth " << depth;
            EXPECT_NEAR(px[1], 0.6 * (1.0 - t) + 0.5 * t, 1e-3) << x << "," << y;
            EXPECT_NEAR(px[2], 1.0 * (1.0 - t), 1e-3) << x << "," << y;
            ++checked;
        }
    }
    EXPECT_GT(checked, 500);
}

TEST(RaycastSurface, AWeightRuleOnTheDistanceSelectsAShellAroundTheSurface)
{
    // "The volume only within 5 mm of the surface": a homogeneous box, shown by a rule on
    // the sphere's distance in [-5, 5] mm; the surface itself is transparent.
    constexpr float kAlpha = 0.05f;
    constexpr double kShell = 5.0;
    Study study;
    study.add(boxModality(openvdb::CoordBBox(openvdb::Coord(-30), openvdb::Coord(29)), 1.0f, nullptr, "volume"));
    study.add(sphere("tumour", 0.5, openvdb::Vec3f(0.0f), 14.0f));  // a band of 7 mm
    Scene s = surfaceScene(64, openvdb::Vec3d(0.0, 1.0, 0.0));
    FusionSpec f;
    f.mode = FusionMode::Material;
    FusionInput volume;
    volume.modality = "volume";
    volume.classification = stepFunction(0.5, openvdb::Vec3s(1.0f), kAlpha);
    FusionInput tumour;
    tumour.modality = "tumour";
    tumour.windowGiven = true;
    tumour.windowLo = -kShell;
    tumour.windowHi = kShell;
    tumour.surface.alpha = 0.0f;
    f.inputs = {volume, tumour};
    WeightCondition near;
    near.input = 1;
    near.above = 0.0;
    near.below = 1.0;
    f.weights = oneRule(near, {1.0f, 0.0f}, {0.0f, 1.0f});
    s.fusion = f;
    raycast::Raycaster r;
    const Image image = r.render(study, s);
    const Camera cam = resolveCamera(s, study);
    auto chord = [](double radius, double fromAxis) {
        return fromAxis < radius ? 2.0 * std::sqrt(radius * radius - fromAxis * fromAxis) : 0.0;
    };
    int shell = 0, empty = 0;
    for (int y = 0; y < image.height(); ++y) {
        for (int x = 0; x < image.width(); ++x) {
            openvdb::Vec3d hit;
            double fromAxis = 0.0;
            hitSphere(cam, x, y, kRadius, hit, fromAxis);
            const double mm = chord(kRadius + kShell, fromAxis) - chord(kRadius - kShell, fromAxis);
            // Near the shell's two spheres the chords change fast: skip their pixels.
            if (std::abs(fromAxis - (kRadius + kShell)) < 1.0 || std::abs(fromAxis - (kRadius - kShell)) < 1.0) continue;
            const float a = image.rgba(x, y)[3];
            EXPECT_NEAR(a, 1.0 - std::pow(1.0 - kAlpha, mm), 0.01) << x << "," << y << ": " << mm << " mm of shell";
            (mm > 0.0 ? shell : empty) += 1;
        }
    }
    EXPECT_GT(shell, 1000);
    EXPECT_GT(empty, 100);
}

TEST(RaycastSurface, OtherRenderersSayTheyCannotDrawSurfacesYet)
{
    Study study;
    study.add(sphere("sphere", 0.5));
    Scene s = surfaceScene(16, openvdb::Vec3d(0.0, 1.0, 0.0));
    int others = 0;
    for (const std::string& name : registeredRenderers()) {
        if (name == "raycast") continue;
        ++others;
        auto r = makeRenderer(name);
        s.renderer = name;
        try {
            r->render(study, s);
            ADD_FAILURE() << name << " rendered a surface";
        } catch (const ValueError& e) {
            EXPECT_NE(std::string(e.what()).find("surface"), std::string::npos) << e.what();
            EXPECT_NE(std::string(e.what()).find("raycast"), std::string::npos) << e.what();
        }
    }
    EXPECT_EQ(others + 1, int(registeredRenderers().size())) << "raycast is registered";
    EXPECT_GT(others, 0);
}

TEST(RaycastSurface, ASurfaceTakesNoTransferFunction)
{
    Study study;
    study.add(sphere("sphere", 0.5));
    Scene s = surfaceScene(16, openvdb::Vec3d(0.0, 1.0, 0.0));
    s.modality = "sphere";
    raycast::Raycaster r;
    // Without a function it renders; with one, given alone or as a fusion input's, it is
    // refused, naming the surface and why.
    EXPECT_GT(r.render(study, s).rgba(8, 8)[3], 0.5f);
    auto expectRefused = [&](const Scene& scene, const std::string& field) {
        try {
            r.render(study, scene);
            ADD_FAILURE() << field << ": a transfer function on a surface was taken";
        } catch (const ValueError& e) {
            const std::string what = e.what();
            for (const std::string& part : {field, std::string("'sphere' is a surface"), std::string("takes no transfer function")}) {
                EXPECT_NE(what.find(part), std::string::npos) << "'" << part << "' not in: " << what;
            }
        }
    };
    s.classification.preset = "grey";
    expectRefused(s, "transfer_function");
    Scene fused = surfaceScene(16, openvdb::Vec3d(0.0, 1.0, 0.0));
    fused.fusion.emplace();
    fused.fusion->mode = FusionMode::Material;
    FusionInput in;
    in.modality = "sphere";
    in.classification.kind = ClassificationSpec::Kind::Points;
    ControlPoint p;
    p.alpha = 0.5f;
    in.classification.points = {p};
    fused.fusion->inputs = {in};
    expectRefused(fused, "fusion.inputs[0].transfer_function");
}

TEST(RaycastSurface, TheIntermediatePipelineDrawsTheSameCrossings)
{
    // cf from the pre-shaded models: the volume pre-classified, the surface's crossings
    // found in its distances as in the full pipeline.
    Study study;
    study.add(boxModality(openvdb::CoordBBox(openvdb::Coord(-30, -20, -30), openvdb::Coord(30, 19, 30)), 1.0f, nullptr, "slab"));
    study.add(sphere("ball", 0.5));
    Scene s = surfaceScene(48, openvdb::Vec3d(0.3, 1.0, 0.2));
    FusionSpec f;
    f.mode = FusionMode::Colour;
    FusionInput slab;
    slab.modality = "slab";
    slab.classification = stepFunction(0.5, openvdb::Vec3s(0.2f, 0.6f, 1.0f), 0.03f);
    FusionInput ball;
    ball.modality = "ball";
    ball.surface = diffuseWhite();
    f.inputs = {slab, ball};
    s.fusion = f;
    raycast::Raycaster r;
    const Image full = r.render(study, s);
    s.pipeline = Scene::Pipeline::Intermediate;
    const Image models = r.render(study, s);
    EXPECT_GT(meanAlpha(full), 0.3);
    // Inside the disc the two differ only where the slab's faces are pre-classified.
    const Camera cam = resolveCamera(s, study);
    int checked = 0;
    for (int y = 0; y < full.height(); ++y) {
        for (int x = 0; x < full.width(); ++x) {
            openvdb::Vec3d hit;
            double fromAxis = 0.0;
            if (!hitSphere(cam, x, y, kRadius, hit, fromAxis) || fromAxis > kRadius - 1.0) continue;
            for (int c = 0; c < 4; ++c) EXPECT_NEAR(models.rgba(x, y)[c], full.rgba(x, y)[c], 0.02) << x << "," << y;
            ++checked;
        }
    }
    EXPECT_GT(checked, 200);
}
