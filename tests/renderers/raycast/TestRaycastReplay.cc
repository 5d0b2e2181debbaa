// Re-fusion from the ray record against closed forms: every replay path (the packed SSE
// paths under constant weights, the scalar one under rules, pgf's joint function) on a
// two-input phantom whose every ray crosses piecewise-constant segments.
#include "RenderScenes.h"

#include <sparse/RenderSession.h>
#include <sparse/raycast/Raycaster.h>

#include <cmath>

using namespace sparse;
using namespace sparse::test;

namespace {

/// Two slabs across the view: A 20 mm thick and B 10 mm thick in its middle, both value 1
/// on 1 mm voxels, wide in x and z. Each is shifted 0.1 mm along y so that no sample of the
/// quarter-millimetre lattice falls on a face (where the value crosses 0.5).
Study twoSlabs()
{
    Study s;
    for (const auto& [name, half] : {std::pair<const char*, int>{"A", 10}, {"B", 5}}) {
        auto xform = openvdb::math::Transform::createLinearTransform(1.0);
        xform->postTranslate(openvdb::Vec3d(0.0, 0.1, 0.0));
        s.add(boxModality(openvdb::CoordBBox(openvdb::Coord(-40, -half, -40), openvdb::Coord(39, half - 1, 39)), 1.0f, xform, name));
    }
    return s;
}

/// Transparent and black below a windowed value of 0.5, @a colour with opacity @a alpha per
/// mm above (black below, so that an input's transparent samples add no emission to a
/// material mix, as where it has no data).
ClassificationSpec stepAtHalf(openvdb::Vec3s colour, float alpha)
{
    ClassificationSpec c = stepFunction(0.5, colour, alpha);
    c.points[0].colour = openvdb::Vec3s(0.0f);
    return c;
}

const openvdb::Vec3s kA(0.9f, 0.5f, 0.2f), kB(0.2f, 0.4f, 1.0f);
constexpr float kAlphaA = 0.08f, kAlphaB = 0.15f;
constexpr double kStep = 0.25;

/// The segments every ray crosses, front to back: A alone (5 mm), A and B (10 mm), A alone.
struct Segment
{
    double mm;
    bool b;  ///< B is there
};
const Segment kSegments[] = {{5.0, false}, {10.0, true}, {5.0, false}};

/// Weights per segment: where B is there, and where not.
struct Weights
{
    openvdb::Vec2d withB, withoutB;
};

double stepOpacity(double perMm) { return 1.0 - std::pow(1.0 - perMm, kStep); }

/// The closed form of mode @a mode under volume shading (C = E): per segment one colour C
/// and step opacity a over n = mm / step samples, composited front to back:
/// C_pixel += T C (1 - (1 - a)^n), T *= (1 - a)^n.
openvdb::Vec4d expected(FusionMode mode, const Weights& w)
{
    openvdb::Vec3d rgb(0.0);
    double t = 1.0;
    for (const Segment& seg : kSegments) {
        const openvdb::Vec2d beta = seg.b ? w.withB : w.withoutB;
        const double alphaB = seg.b ? kAlphaB : 0.0;
        openvdb::Vec3d c;
        double a;
        if (mode == FusionMode::Colour) {
            // Each input's step opacity, the opacity-weighted colours mixed.
            const double aA = stepOpacity(kAlphaA), aB = stepOpacity(alphaB);
            a = beta[0] * aA + beta[1] * aB;
            c = (beta[0] * aA * openvdb::Vec3d(kA) + beta[1] * aB * openvdb::Vec3d(kB)) / a;
        } else {
            // Materials (pgf, mf) or shaded colours and opacities (sf) mixed: B adds nothing
            // but where it is there.
            a = stepOpacity(beta[0] * kAlphaA + beta[1] * alphaB);
            c = beta[0] * openvdb::Vec3d(kA) + (seg.b ? beta[1] : 0.0) * openvdb::Vec3d(kB);
        }
        const double through = std::pow(1.0 - a, seg.mm / kStep);
        rgb += t * (1.0 - through) * c;
        t *= through;
    }
    return openvdb::Vec4d(rgb[0], rgb[1], rgb[2], 1.0 - t);
}

Scene twoSlabScene(FusionMode mode)
{
    Scene s = slabScene(0.0f, kStep);
    s.width = s.height = 24;
    s.pipeline = Scene::Pipeline::Intermediate;
    s.settings.jitter = false;  // the lattice of twoSlabs(): no sample on a face
    FusionSpec f;
    f.mode = mode;
    for (const auto& [name, colour, alpha] : {std::tuple{"A", kA, kAlphaA}, std::tuple{"B", kB, kAlphaB}}) {
        FusionInput in;
        in.modality = name;
        in.classification = stepAtHalf(colour, alpha);
        f.inputs.push_back(in);
    }
    s.fusion = f;
    return s;
}

WeightFunction constant(const openvdb::Vec2d& beta)
{
    WeightFunction w;
    w.constant = {float(beta[0]), float(beta[1])};
    return w;
}

/// Rules: @a w.withB where B's value is above 0.5 (its step), else @a w.withoutB.
WeightFunction byB(const Weights& w)
{
    return oneRule([] { WeightCondition c; c.input = 1; c.above = 0.5; return c; }(),
                   {float(w.withB[0]), float(w.withB[1])}, {float(w.withoutB[0]), float(w.withoutB[1])});
}

/// Expect the middle of @a img to show @a want (every pixel there crosses the same segments),
/// its colour within @a tol[0], its opacity within @a tol[1].
void expectPixels(const Image& img, const openvdb::Vec4d& want, const openvdb::Vec2d& tol, const char* what)
{
    double worst = 0.0, worstAlpha = 0.0;
    for (int y = 8; y < 16; ++y) for (int x = 8; x < 16; ++x) {
        for (int k = 0; k < 3; ++k) worst = std::max(worst, std::abs(double(img.rgba(x, y)[k]) - want[k]));
        worstAlpha = std::max(worstAlpha, std::abs(double(img.rgba(x, y)[3]) - want[3]));
    }
    EXPECT_LT(worst, tol[0]) << what << ": expected " << want << ", got " << img.rgba(12, 12);
    EXPECT_LT(worstAlpha, tol[1]) << what << ": expected " << want << ", got " << img.rgba(12, 12);
}

/// Render @a scene under @a first (recording its rays on the second frame), then re-fuse
/// under @a second from the record alone; both against the closed form.
void expectReplay(Scene scene, const WeightFunction& first, const Weights& firstW, const WeightFunction& second,
                  const Weights& secondW)
{
    const FusionMode mode = scene.fusion->mode;
    // cf re-fuses what it recorded from the pre-shaded models, which classify before they
    // interpolate: at B's faces its colour blends over a voxel, which the closed form's
    // sharp faces leave out (seen: colour up to 0.024, opacity up to 0.005 where rules
    // switch the weights there). Every other mode classifies after interpolating.
    const openvdb::Vec2d tol = mode == FusionMode::Colour ? openvdb::Vec2d(0.03, 0.01) : openvdb::Vec2d(2e-3);
    scene.fusion->weights = first;
    RenderSession session(twoSlabs(), scene, std::make_unique<raycast::Raycaster>());
    RenderStats stats;
    expectPixels(session.render(&stats), expected(mode, firstW), tol, "marched");
    expectPixels(session.render(&stats), expected(mode, firstW), tol, "marched while recorded");
    EXPECT_EQ(stats.replayed, 0u);
    session.setWeights(second);
    const Image replayed = session.render(&stats);
    ASSERT_GT(stats.samples, 0u);
    EXPECT_EQ(stats.replayed, stats.samples) << "every sample re-fused from the record";
    expectPixels(replayed, expected(mode, secondW), tol, "replayed");
}

} // namespace

TEST(RaycastReplay, PackedReFusionUnderConstantWeightsFollowsTheClosedForm)
{
    // pgf and mf: the packed material tables; sf and cf: the packed shaded channels.
    const openvdb::Vec2d one(0.7, 0.3), two(0.25, 0.75);
    for (FusionMode mode : {FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        SCOPED_TRACE(fusionModeName(mode));
        expectReplay(twoSlabScene(mode), constant(one), {one, one}, constant(two), {two, two});
    }
}

TEST(RaycastReplay, ScalarReFusionUnderRulesFollowsTheClosedForm)
{
    // Weights that differ between the segments, read from the record's values.
    const Weights one{{0.3, 0.7}, {0.8, 0.2}}, two{{0.6, 0.4}, {0.1, 0.9}};
    for (FusionMode mode : {FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        SCOPED_TRACE(fusionModeName(mode));
        expectReplay(twoSlabScene(mode), byB(one), one, byB(two), two);
    }
}

TEST(RaycastReplay, JointFunctionReFusionFollowsTheClosedForm)
{
    // pgf through a joint function: B's material where both are above their steps, else A's
    // where A is; the weights fuse only the gradient, which volume shading does not read, so
    // each segment is one input's own material whatever the weights.
    Scene scene = twoSlabScene(FusionMode::PropertyGradient);
    JointFunction joint;
    joint.axes = {JointAxis{0, JointAxis::Quantity::Value}, JointAxis{1, JointAxis::Quantity::Value}};
    joint.regions = {jointBox(2, {{0, 0.5f}, {1, 0.5f}}, kB, kAlphaB), jointBox(2, {{0, 0.5f}}, kA, kAlphaA)};
    scene.fusion->joint = joint;
    // B alone where it is there (weights (0, 1)), A alone elsewhere: the mf closed form.
    const Weights regions{{0.0, 1.0}, {1.0, 0.0}};
    expectReplay(scene, constant({0.7, 0.3}), regions, constant({0.2, 0.8}), regions);
}
