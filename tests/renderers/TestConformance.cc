// The renderer conformance suite (DESIGN.md section 8): closed forms and invariants that
// every registered renderer must meet, run once per name in sparse::registeredRenderers().
// A renderer joins by registering itself and being linked into sparse::renderers; its
// CTest names are Conformance/EveryRenderer.<Test>/<name>.
#include "RenderScenes.h"

#include <sparse/Phantom.h>
#include <sparse/Renderer.h>

#include <openvdb/tools/GridTransformer.h>

#include <cmath>

using namespace sparse;
using namespace sparse::test;

namespace {

class EveryRenderer : public ::testing::TestWithParam<std::string>
{
protected:
    /// @a scene as the suite's renderer takes it: a renderer of parallel projections only
    /// (shearwarp) is held to every test under an orthographic camera.
    Scene forRenderer(Scene scene) const
    {
        scene.renderer = GetParam();
        if (!makeRenderer(GetParam())->perspective()) scene.camera.orthographic = true;
        return scene;
    }
    /// Render @a scene of @a study with a new renderer of the suite's name.
    Image render(const Study& study, Scene scene, bool threaded = true) const
    {
        scene = forRenderer(scene);
        const std::unique_ptr<sparse::Renderer> r = makeRenderer(GetParam());
        r->setThreaded(threaded);
        return r->render(study, scene);
    }
    Image render(const Scene& scene) const { return render(phantomStudy(), scene); }
};

} // namespace

TEST_P(EveryRenderer, NameIsTheRegisteredOne)
{
    EXPECT_EQ(makeRenderer(GetParam())->name(), GetParam());
}

TEST_P(EveryRenderer, HomogeneousSlabFollowsBeerLambert)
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

TEST_P(EveryRenderer, PerspectiveSlabFollowsBeerLambertAlongEveryRay)
{
    // The slab above seen in perspective: a ray theta off the axis crosses 20 / cos(theta) mm
    // of it, and planes, sheets or steps along it are their spacing / cos(theta) apart. Near
    // the image's corner theta is about 19 degrees; an opacity not corrected for the spacing
    // along each ray would follow the axis's path.
    if (!makeRenderer(GetParam())->perspective()) GTEST_SKIP() << GetParam() << " renders parallel projections only";
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-60, -10, -60), openvdb::Coord(59, 9, 59)), 1.0f);
    const float a = 0.05f;
    Scene s = slabScene(a, 0.5);
    s.camera.orthographic = false;
    s.camera.fov = 40.0;
    const Image img = render(study, s);
    const double sigma = -std::log(1.0 - a);
    const Camera cam = resolveCamera(s, study);
    for (const auto& [x, y] : {std::pair<int, int>(32, 32), {4, 4}, {60, 8}}) {
        openvdb::Vec3d o, d;
        cam.ray(x + 0.5, y + 0.5, o, d);
        const double cosTheta = d.dot(cam.forward());
        const double expected = 1.0 - std::exp(-sigma * 20.0 / cosTheta);
        EXPECT_NEAR(img.rgba(x, y)[3], expected, 0.01) << x << ", " << y;
        if (x != 32) {
            EXPECT_GT(std::abs(expected - (1.0 - std::exp(-sigma * 20.0))), 0.02);
        }
    }
}

TEST_P(EveryRenderer, AColourModalityEmitsItsColourWithItsChannelsOpacity)
{
    // The slab of HomogeneousSlabFollowsBeerLambert in colour: orange (1, 0.5, 0), opacity
    // from the transfer function on the red channel. Volume shading: premultiplied colour =
    // alpha times the colour, less at the faces, where the colour fades into the background
    // within the opaque half of the cell (measured 1.3 %); the hue holds everywhere.
    openvdb::initialize();
    auto grid = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
    grid->setName("rgb");
    grid->denseFill(openvdb::CoordBBox(openvdb::Coord(-40, -10, -40), openvdb::Coord(39, 9, 39)),
                    openvdb::Vec3s(1.0f, 0.5f, 0.0f), true);
    Modality m(grid);
    m.setValueRange(0.0, 1.0);
    Study study;
    study.add(m);
    Scene s = slabScene(0.05f, 0.25);
    s.classification.channel = ColourChannel::Red;
    const Image img = render(study, s);
    const double expected = 1.0 - std::exp(std::log(1.0 - 0.05) * 20.0);
    const openvdb::Vec4s& c = img.rgba(32, 32);
    EXPECT_NEAR(c[3], expected, 0.01);
    EXPECT_LE(c[0], c[3]) << c;
    EXPECT_GT(c[0], 0.97f * c[3]) << c;
    EXPECT_NEAR(c[1], 0.5f * c[0], 1e-4) << c;
    EXPECT_NEAR(c[2], 0.0f, 1e-4) << c;
    // On the blue channel (0 everywhere) the function sees nothing.
    s.classification.channel = ColourChannel::Blue;
    EXPECT_EQ(meanAlpha(render(study, s)), 0.0);

    // Fused with weight 1 it renders as alone, in every mode that classifies per input.
    s.classification.channel = ColourChannel::Red;
    FusionSpec f;
    FusionInput in;
    in.modality = "rgb";
    in.classification = s.classification;
    f.inputs = {in, in};
    f.weights.constant = {1.0f, 0.0f};
    for (FusionMode mode : {FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading, FusionMode::Colour}) {
        f.mode = mode;
        Scene fused = s;
        fused.fusion = f;
        EXPECT_LT(meanAbsDiff(render(study, fused), img), 1e-5) << fusionModeName(mode);
    }
}

TEST_P(EveryRenderer, MaximumIntensityProjectionOfAConstantIsTheConstant)
{
    // The box holds 7.5 on voxels -10..10 (1 mm): seen along y, 40 mm over 64 pixels, the
    // pixels whose centres lie within 9.5 mm of the axis in x and z see only the constant
    // (on the top of the value range: white, opaque), and those more than 11 mm off it
    // see nothing of it (no sample, or the background's 0).
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-10), openvdb::Coord(10)), 7.5f);
    Scene s = slabScene(0.1f, 0.5);
    s.settings.blend = BlendMode::Maximum;
    const Image img = render(study, s);
    ASSERT_EQ(img.width(), 64);
    const double mm = s.camera.orthoHeight / double(s.height);
    int inside = 0, constant = 0, outside = 0, missed = 0;
    // To the float rounding of their sums: a trilinear cell and a normalised splat (a few
    // dozen weights) reproduce a constant.
    for (int y = 0; y < img.height(); ++y) {
        for (int x = 0; x < img.width(); ++x) {
            const double wx = std::abs((x + 0.5 - 32.0) * mm), wz = std::abs((y + 0.5 - 32.0) * mm);
            const openvdb::Vec4s& c = img.rgba(x, y);
            if (wx < 9.5 && wz < 9.5) {
                ++inside;
                const bool ok = std::abs(img.value(x, y) - 7.5f) <= 1e-5f && std::abs(c[0] - 1.0f) <= 1e-5f
                                && std::abs(c[1] - 1.0f) <= 1e-5f && std::abs(c[2] - 1.0f) <= 1e-5f && c[3] == 1.0f;
                constant += ok;
                EXPECT_TRUE(ok) << x << "," << y << ": value " << img.value(x, y) << ", rgba " << c;
            } else if (wx > 11.0 || wz > 11.0) {
                // Past the box and its interpolation: missed, or the background's 0 (black).
                ++outside;
                const bool none = std::isnan(img.value(x, y)) ? c[3] == 0.0f
                                                              : img.value(x, y) == 0.0f && c[0] == 0.0f && c[1] == 0.0f && c[2] == 0.0f;
                missed += none;
                EXPECT_TRUE(none) << x << "," << y << ": value " << img.value(x, y) << ", rgba " << c;
            }
        }
    }
    EXPECT_EQ(inside, 30 * 30);
    EXPECT_EQ(constant, inside) << "pixels of the constant";
    EXPECT_EQ(missed, outside) << "pixels that missed the box";
    EXPECT_GT(outside, 1500);
    EXPECT_TRUE(std::isnan(img.value(0, 0)));  // the ray missed every leaf
    s.settings.blend = BlendMode::Minimum;
    const Image minimum = render(study, s);
    EXPECT_NEAR(minimum.value(32, 32), 7.5f, 1e-5f);
    EXPECT_NEAR(minimum.value(20, 43), 7.5f, 1e-5f);
}

TEST_P(EveryRenderer, FusionWithBetaOneZeroEqualsTheFirstModality)
{
    for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material,
                            FusionMode::Shading, FusionMode::Colour}) {
        Scene s = phantomScene();
        s.fusion = mrPet(mode, {1.0f, 0.0f});
        const Image fused = render(s);
        const Image mono = render(monomodalScene(*s.fusion));
        ASSERT_GT(meanAlpha(mono), 0.05) << "the view must show the phantom";
        // PF classifies through a table over [0, 1] rather than over the MR's range: the
        // nearest-entry rounding differs, nothing else.
        EXPECT_LT(meanAbsDiff(fused, mono), 2e-3) << fusionModeName(mode);
    }
}

TEST_P(EveryRenderer, MaterialAndShadingFusionAgreeUnderVolumeShadingOnly)
{
    Scene s = phantomScene();
    s.fusion = mrPet(FusionMode::Material, {0.5f, 0.5f});
    s.shading = ShadingModel::Volume;
    const Image mfVolume = render(s);
    s.fusion->mode = FusionMode::Shading;
    const Image sfVolume = render(s);
    EXPECT_LT(meanAbsDiff(mfVolume, sfVolume), 1e-6);

    s.shading = ShadingModel::SurfaceAndVolume;
    const Image sfSurface = render(s);
    s.fusion->mode = FusionMode::Material;
    const Image mfSurface = render(s);
    // Each modality's own normal (SF) against the mixed normal (MF): the surfaces differ.
    EXPECT_GT(meanAbsDiff(mfSurface, sfSurface), 1e-3);
}

TEST_P(EveryRenderer, PropertyGradientWithGradientFreeRulesEqualsPropertyFusionSelection)
{
    // "MR where MR > 0.6, else PET" as a binary selection.
    Scene s = phantomScene();
    s.fusion = mrPet(FusionMode::Property, {});
    s.fusion->weights = selection(0, 0.6);
    const Image pf = render(s);
    s.fusion->mode = FusionMode::PropertyGradient;
    const Image pgf = render(s);
    // Same selection, same relative transfer functions: only PF's table rounding differs.
    EXPECT_LT(meanAbsDiff(pf, pgf), 2e-3);
    // And the selection shows: PET values replace the MR's lower ones.
    EXPECT_GT(meanAbsDiff(pgf, render(monomodalScene(*s.fusion))), 1e-3);
}

namespace {

const openvdb::Vec3s kMrColour(0.9f, 0.6f, 0.4f), kPetColour(0.3f, 0.5f, 1.0f);

/// The phantom's MR and PET in pgf, each a step function at 0.5 (so that a joint region
/// holds each input's material exactly), and a joint function over their values (and the
/// MR's gradient magnitude when @a gradientAxis) holding @a regions, first region first.
Scene jointScene(std::vector<JointRegion> regions, bool gradientAxis = false)
{
    Scene s = phantomScene();
    s.fusion = mrPet(FusionMode::PropertyGradient, {});
    s.fusion->inputs[0].classification = stepFunction(0.5, kMrColour, 0.6f);
    s.fusion->inputs[1].classification = stepFunction(0.5, kPetColour, 0.6f);
    JointFunction joint;
    joint.axes = {JointAxis{0, JointAxis::Quantity::Value}, JointAxis{1, JointAxis::Quantity::Value}};
    if (gradientAxis) joint.axes.push_back(JointAxis{0, JointAxis::Quantity::Gradient});
    joint.regions = std::move(regions);
    s.fusion->joint = joint;
    return s;
}

} // namespace

TEST_P(EveryRenderer, AJointFunctionOnOneAxisEqualsThatInputsTransferFunction)
{
    // The MR's step function, and a box over the MR's values above its step (the weights,
    // which fuse the gradient, the same): the function's table and its 1e-3 ramp against
    // the box's exact edge is all that differs.
    Scene joint = jointScene({jointBox(2, {{0, 0.5f}}, kMrColour, 0.6f)});
    joint.fusion->weights.constant = {1.0f, 0.0f};
    Scene own = joint;
    own.fusion->joint.reset();
    const Image a = render(joint), b = render(own);
    ASSERT_GT(meanAlpha(b), 0.05) << "the view must show the phantom";
    EXPECT_LT(meanAbsDiff(a, b), 1e-4);
    joint.fusion->joint->regions[0].lo[0] = 0.7f;
    EXPECT_GT(meanAbsDiff(render(joint), b), 5e-3);  // the test can tell
}

TEST_P(EveryRenderer, AJointLookupImageOnOneAxisEqualsThatInputsTransferFunction)
{
    // The MR's piecewise-linear function (mrPet's) baked into a 256 x 1 lookup image over
    // (MR, PET): bilinear between texel centres is the function wherever it is linear there.
    Scene own = phantomScene();
    own.fusion = mrPet(FusionMode::PropertyGradient, {1.0f, 0.0f});
    const TransferFunction1D tf(own.fusion->inputs[0].classification.points);
    auto lookup = std::make_shared<JointLookup>();
    lookup->width = 256;
    lookup->height = 1;
    for (int i = 0; i < lookup->width; ++i) {
        const Material m = tf.evaluate((i + 0.5) / lookup->width);
        lookup->texels.emplace_back(m.diffuse[0], m.diffuse[1], m.diffuse[2], m.alpha);
    }
    lookup->point = own.fusion->inputs[0].classification.points[0];  // the points' Phong terms
    lookup->point.alpha = 1.0f;
    Scene joint = own;
    JointFunction f;
    f.axes = {JointAxis{0, JointAxis::Quantity::Value}, JointAxis{1, JointAxis::Quantity::Value}};
    f.lookup = lookup;
    joint.fusion->joint = f;
    const Image a = render(joint), b = render(own);
    ASSERT_GT(meanAlpha(b), 0.05);
    EXPECT_LT(meanAbsDiff(a, b), 1e-3);
}

TEST_P(EveryRenderer, JointBoxesEqualTheBinarySelectionTheyEncode)
{
    // "MR where MR > 0.6, else PET" as rules, and as two boxes: MR above 0.6, then PET above
    // its step. The rules' weights fuse the gradient in both.
    Scene joint = jointScene({jointBox(2, {{0, 0.6f}}, kMrColour, 0.6f), jointBox(2, {{1, 0.5f}}, kPetColour, 0.6f)});
    joint.fusion->weights = selection(0, 0.6);
    Scene rules = joint;
    rules.fusion->joint.reset();
    const Image a = render(joint), b = render(rules);
    ASSERT_GT(meanAlpha(b), 0.05);
    EXPECT_LT(meanAbsDiff(a, b), 1e-4);
    std::swap(joint.fusion->joint->regions[0].point.colour, joint.fusion->joint->regions[1].point.colour);
    EXPECT_GT(meanAbsDiff(render(joint), b), 5e-3);
}

TEST_P(EveryRenderer, AJointRegionOnGradientMagnitudeReplacesOnlyEdges)
{
    // The paper's Figure 2: where the MR's gradient magnitude is high (its edges), PET's
    // material replaces the MR's. As rules on the MR's gradient, and as regions over (MR,
    // PET, MR's gradient magnitude): PET at the edges, nothing else at the edges, MR elsewhere.
    const float edge = 0.02f;
    JointRegion petAtEdges = jointBox(3, {{1, 0.5f}, {2, edge}}, kPetColour, 0.6f);
    JointRegion clearAtEdges = jointBox(3, {{2, edge}}, kPetColour, 0.0f);
    Scene joint = jointScene({petAtEdges, clearAtEdges, jointBox(3, {{0, 0.5f}}, kMrColour, 0.6f)}, true);
    const WeightFunction rules = gradientSelection(0, edge, {0.0f, 1.0f}, {1.0f, 0.0f});
    joint.fusion->weights = rules;
    Scene byRules = joint;
    byRules.fusion->joint.reset();
    const Image a = render(joint), b = render(byRules);
    ASSERT_GT(meanAlpha(b), 0.05);
    EXPECT_LT(meanAbsDiff(a, b), 1e-4);
    // Without the edge regions the MR shows alone: the edges did change the image.
    Scene mrOnly = jointScene({jointBox(3, {{0, 0.5f}}, kMrColour, 0.6f)}, true);
    mrOnly.fusion->weights = rules;
    EXPECT_GT(meanAbsDiff(render(mrOnly), a), 1e-3);
}

TEST_P(EveryRenderer, ATiltedPlaneOnARotatedAnisotropicGridIsLitByNDotL)
{
    // A plane through the origin with unit normal n (towards the camera), as a linear ramp of
    // 8 mm across the iso-value 0.5 on a grid of 0.5 x 1 x 1.5 mm voxels rotated about an
    // oblique axis. The transfer function is opaque above 0.5, diffuse only (kd 1, no
    // emission, ambient or specular): each pixel that sees the plane shows max(0, n.l) for
    // the light towards l, whatever the voxels' shape and orientation.
    const openvdb::Vec3d n = openvdb::Vec3d(0.3, -1.0, 0.4).unit();
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    m.setToRotation(openvdb::Vec3d(0.4, 1.0, -0.3).unit(), 25.0 * M_PI / 180.0);
    m.preScale(openvdb::Vec3d(0.5, 1.0, 1.5));  // row vectors: scale the index first
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("plane");
    grid->setTransform(openvdb::math::Transform::createLinearTransform(m));
    const openvdb::CoordBBox box = grid->transform().worldToIndexNodeCentered(openvdb::BBoxd(openvdb::Vec3d(-20), openvdb::Vec3d(20)));
    auto acc = grid->getAccessor();
    for (auto it = box.begin(); it; ++it) {
        const double d = n.dot(grid->transform().indexToWorld(*it));
        acc.setValue(*it, float(std::clamp(0.5 - d / 8.0, 0.0, 1.0)));
    }
    Modality plane(grid);
    plane.setValueRange(0.0, 1.0);
    Study study;
    study.add(plane);

    Scene s = slabScene(1.0f, 0.25);
    s.shading = ShadingModel::SurfaceAndVolume;
    s.camera.orthoHeight = 16.0;
    s.width = s.height = 32;
    for (ControlPoint& p : s.classification.points) {
        p.ke = p.ka = p.ks = 0.0f;
        p.kd = 1.0f;
    }
    s.lighting.ambient = openvdb::Vec3s(0.0f);
    for (const openvdb::Vec3d toLight : {openvdb::Vec3d(0, -1, 0), openvdb::Vec3d(0.7, -0.5, 0.5), openvdb::Vec3d(-0.8, -0.3, 0.6),
                                         openvdb::Vec3d(0.2, -0.3, -0.9)}) {
        Light l;
        l.direction = -toLight.unit();
        s.lighting.lights = {l};
        s.lightInCameraFrame = {false};
        const double expected = std::max(0.0, n.dot(toLight.unit()));
        const Image img = render(study, s);
        double worst = 0.0;
        for (int y = 8; y < 24; ++y) for (int x = 8; x < 24; ++x) {
            const openvdb::Vec4s& c = img.rgba(x, y);
            ASSERT_NEAR(c[3], 1.0, 1e-3) << "the plane is opaque at " << x << "," << y;
            for (int k = 0; k < 3; ++k) worst = std::max(worst, std::abs(double(c[k]) - expected));
        }
        EXPECT_LT(worst, 0.02) << "light towards " << toLight << ": n.l = " << expected;
    }
}

TEST_P(EveryRenderer, ALabelBoxsSilhouetteEdgesSitHalfAVoxelOutsideItsOuterVoxels)
{
    // Labels take the nearest voxel's id: a box of label voxels i in [-5, 4] on 2 mm voxels
    // (shifted 0.3 mm) covers x in [2 (-5) - 1, 2 (4) + 1] + 0.3 = [-10.7, 9.3]. Seen along
    // +y at 0.5 mm a pixel, the opacity steps there, within 0.3 mm (a lookup from the cell's
    // origin corner would move both edges 1 mm).
    openvdb::initialize();
    auto grid = openvdb::Int32Grid::create(0);
    grid->setName("box");
    auto xform = openvdb::math::Transform::createLinearTransform(2.0);
    xform->postTranslate(openvdb::Vec3d(0.3, 0.0, 0.3));
    grid->setTransform(xform);
    grid->denseFill(openvdb::CoordBBox(openvdb::Coord(-5), openvdb::Coord(4)), 3, true);
    Study study;
    study.add(Modality(grid));
    Scene s = slabScene(0.2f, 0.25);
    s.classification = ClassificationSpec();
    s.classification.kind = ClassificationSpec::Kind::Labels;
    s.classification.labelsGiven = true;
    LabelTable::Entry e;
    e.material.alpha = 0.2f;
    s.classification.labels.set(3, e);
    s.camera.orthoHeight = 32.0;
    const Image img = render(study, s);
    // Where the middle row's opacity crosses half its peak, between pixel centres.
    const int row = 32;
    float peak = 0.0f;
    for (int x = 0; x < 64; ++x) peak = std::max(peak, img.rgba(x, row)[3]);
    ASSERT_GT(peak, 0.5f);
    std::vector<double> edges;
    for (int x = 0; x + 1 < 64; ++x) {
        const double a = img.rgba(x, row)[3] - 0.5 * peak, b = img.rgba(x + 1, row)[3] - 0.5 * peak;
        if ((a < 0.0) != (b < 0.0)) edges.push_back(-16.0 + 0.5 * (x + 0.5 + a / (a - b)));
    }
    ASSERT_EQ(edges.size(), 2u);
    EXPECT_NEAR(edges[0], -10.7, 0.3);
    EXPECT_NEAR(edges[1], 9.3, 0.3);
}

TEST_P(EveryRenderer, AnEmptyInputWithWeightZeroChangesNothing)
{
    Study study = phantomStudy();
    auto empty = openvdb::FloatGrid::create(0.0f);
    empty->setName("EMPTY");
    empty->setTransform(openvdb::math::Transform::createLinearTransform(0.7));
    Modality m(empty);
    m.setValueRange(0.0, 1.0);
    study.add(m);
    for (FusionMode mode : {FusionMode::Material, FusionMode::Colour}) {
        Scene s = phantomScene();
        s.fusion = mrPet(mode, {0.6f, 0.4f});
        const Image two = render(study, s);
        FusionInput e;
        e.modality = "EMPTY";
        e.classification.preset = "grey";
        s.fusion->inputs.push_back(e);
        s.fusion->weights.constant = {0.6f, 0.4f, 0.0f};
        const Image three = render(study, s);
        ASSERT_GT(meanAlpha(two), 0.05);
        EXPECT_EQ(meanAbsDiff(two, three), 0.0) << fusionModeName(mode);
    }
}

TEST_P(EveryRenderer, ThreadedEqualsSerialBitForBit)
{
    const Study study = makePhantom([] { PhantomOptions o; o.voxelScale = 2.0; return o; }());
    for (const char* name : {"MR", "labels"}) {
        Scene s = defaultScene();
        s.modality = name;
        s.width = 70;  // not a multiple of a tile size
        s.height = 50;
        const Image threaded = render(study, s, true);
        const Image serial = render(study, s, false);
        EXPECT_TRUE(threaded.identical(serial)) << name;
        EXPECT_GT(meanAlpha(threaded), 0.03) << name << " rendered nothing";
    }
    Scene s = phantomScene();
    s.fusion = mrPet(FusionMode::Shading, {0.5f, 0.5f});
    EXPECT_TRUE(render(phantomStudy(), s, true).identical(render(phantomStudy(), s, false))) << "sf";
}

TEST_P(EveryRenderer, RotatingGridAndCameraTogetherChangesNothing)
{
    const Study base = makePhantom([] { PhantomOptions o; o.voxelScale = 2.0; return o; }());
    Scene s = forRenderer(defaultScene());
    s.modality = "CT";
    s.width = s.height = 80;
    const Camera cam = resolveCamera(s, base);
    s.camera.orthoHeight = cam.orthoHeight();  // orthographic: the same view height, not a new fit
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
    double worst = 0.0;
    for (int y = 0; y < 80; ++y) for (int x = 0; x < 80; ++x) {
        for (int c = 0; c < 4; ++c) worst = std::max(worst, double(std::abs(before.rgba(x, y)[c] - after.rgba(x, y)[c])));
    }
    ASSERT_GT(meanAlpha(before), 0.05);
    EXPECT_LT(meanAbsDiff(before, after), 1e-3);
    EXPECT_LT(worst, 0.05);
}

TEST_P(EveryRenderer, NonAlignedPairRendersLikeThePairResampledIntoOneGrid)
{
    // MR (1 mm, rotated) and PET (3x3x2.5 mm, rotated the other way), fused as they are and
    // after resampling both into one axis-aligned 1 mm grid: the images agree within the
    // resampling error, and well below the difference the MR misregistered by 4 mm makes.
    const Study& native = phantomStudy();
    auto resampled = [&](double shiftMm) {
        Study s;
        const auto target = openvdb::math::Transform::createLinearTransform(1.0);
        for (const char* name : {"MR", "PET"}) {
            const Modality& m = native.at(name);
            auto src = m.gridAs<openvdb::FloatGrid>();
            auto dst = openvdb::FloatGrid::create(src->background());
            dst->setName(name);
            if (std::string(name) == "MR" && shiftMm != 0.0) {
                auto moved = src->deepCopy();
                moved->transform().postTranslate(openvdb::Vec3d(shiftMm, 0.0, 0.0));
                src = moved;
            }
            dst->setTransform(target->copy());
            openvdb::tools::resampleToMatch<openvdb::tools::BoxSampler>(*src, *dst);
            Modality r(dst);
            const auto [lo, hi] = m.valueRange();
            r.setValueRange(lo, hi);
            s.add(r);
        }
        return s;
    };
    Scene s = phantomScene();
    s.fusion = mrPet(FusionMode::Colour, {0.5f, 0.5f});
    // The resampled grids have other boxes: fix the camera rather than fit it to the study.
    s.camera.eye = openvdb::Vec3d(260.0, -420.0, 180.0);
    s.camera.target = openvdb::Vec3d(0.0);
    s.camera.up = openvdb::Vec3d(0.0, 0.0, 1.0);
    s.camera.orthoHeight = resolveCamera(forRenderer(s), native).orthoHeight();  // orthographic: one height
    const Image a = render(native, s);
    const Image b = render(resampled(0.0), s);
    const Image c = render(resampled(4.0), s);
    const double aligned = meanAbsDiff(a, b), misregistered = meanAbsDiff(a, c);
    ASSERT_GT(meanAlpha(a), 0.05);
    EXPECT_LT(aligned, 0.01);
    // Measured (raycast): 0.008 against 0.022.
    EXPECT_LT(aligned * 2.0, misregistered) << aligned << " vs " << misregistered;
}

TEST_P(EveryRenderer, AovSharesFollowTheWeightedOpacities)
{
    // Two inputs on one box, the same value everywhere, opacities 0.02 and 0.08 per mm under
    // equal weights: each layer's share of every sample, hence of the pixel, is its
    // weighted opacity's share (0.2 and 0.8) in pgf, mf, sf and cf, which classify each
    // input; pf's inputs have no opacity of their own, and split by weight (0.5 and 0.5).
    const openvdb::CoordBBox box(openvdb::Coord(-12, -8, -12), openvdb::Coord(11, 7, 11));
    Study study;
    study.add(boxModality(box, 1.0f, nullptr, "a"));
    study.add(boxModality(box, 1.0f, nullptr, "b"));
    Scene s = slabScene(0.0f, 0.5);
    s.width = s.height = 24;
    s.aov = true;
    for (FusionMode mode : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                            FusionMode::Colour}) {
        FusionSpec f;
        f.mode = mode;
        FusionInput a, b;
        a.modality = "a";
        a.classification = stepFunction(0.5, openvdb::Vec3s(1.0f, 0.2f, 0.1f), 0.02f);
        b.modality = "b";
        b.classification = stepFunction(0.5, openvdb::Vec3s(0.1f, 0.3f, 1.0f), 0.08f);
        f.inputs = {a, b};
        f.weights.constant = {0.5f, 0.5f};
        f.fused = stepFunction(0.5, openvdb::Vec3s(1.0f), 0.05f);
        f.fusedGiven = true;
        s.fusion = f;
        const Image img = render(study, s);
        ASSERT_EQ(img.layers().size(), 2u);
        const double want = mode == FusionMode::Property ? 0.5 : 0.2;
        int seen = 0;
        double worst = 0.0;
        for (int y = 0; y < img.height(); ++y) {
            for (int x = 0; x < img.width(); ++x) {
                const float alpha = img.rgba(x, y)[3];
                if (alpha < 0.05f) continue;
                const size_t p = img.layers()[0].index(x, y, img.width());
                const double share = img.layers()[0].rgba[p][3] / alpha, other = img.layers()[1].rgba[p][3] / alpha;
                worst = std::max(worst, std::max(std::abs(share - want), std::abs(other - (1.0 - want))));
                ++seen;
            }
        }
        EXPECT_GT(seen, 100) << fusionModeName(mode) << ": the box must show";
        // cf composites step opacities, whose shares differ from the per-mm ones a little.
        EXPECT_LT(worst, mode == FusionMode::Colour ? 0.01 : 1e-4) << fusionModeName(mode) << ": layer a's share of the opacity, want "
                                                                 << want;
    }
}

TEST_P(EveryRenderer, ACropBoxKeepsItsBoxOnly)
{
    // A constant box (1 mm voxels, -20..19) cropped to [-6.5, 9.5] x [-8.5, 3.5] x [-4.5,
    // 11.5] mm (a scene file's "clip.box"; faces between voxels, so that shear-warp's slices
    // at the voxels count 12 too), seen along y: inside the crop's footprint each ray crosses
    // 12 mm of it, alpha 1 - (1 - a)^12; outside, nothing.
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-20), openvdb::Coord(19)), 1.0f);
    const float a = 0.05f;
    Scene s = slabScene(a, 0.25);
    s.clip = parseScene(R"({"clip": {"box": {"min": [-6.5, -8.5, -4.5], "max": [9.5, 3.5, 11.5]}}})", "crop.json").clip;
    ASSERT_EQ(s.clip.size(), 1u);
    const Image img = render(study, s);
    const Camera cam = resolveCamera(forRenderer(s), study);
    const double expected = 1.0 - std::pow(1.0 - a, 12.0);
    int in = 0, out = 0;
    for (int y = 0; y < img.height(); ++y) {
        for (int x = 0; x < img.width(); ++x) {
            openvdb::Vec3d o, d;
            cam.ray(x + 0.5, y + 0.5, o, d);
            const double wx = o.x(), wz = o.z();
            const float alpha = img.rgba(x, y)[3];
            if (wx > -5.5 && wx < 8.5 && wz > -3.5 && wz < 10.5) {
                EXPECT_NEAR(alpha, expected, 0.015) << x << "," << y << " (" << wx << ", " << wz << ")";
                ++in;
            } else if (wx < -7.5 || wx > 10.5 || wz < -5.5 || wz > 12.5) {
                EXPECT_EQ(alpha, 0.0f) << x << "," << y << " (" << wx << ", " << wz << ")";
                ++out;
            }
        }
    }
    EXPECT_GT(in, 400);
    EXPECT_GT(out, 1000);
}

TEST_P(EveryRenderer, AClipPlaneKeepsTheBandBesideIt)
{
    // A box 20 mm thick along y whose voxels (1 mm) end at x = 7, the last of a leaf (x 0..7),
    // kept where x >= 7.1 mm. Its cells reach on to x = 8, the values falling from 1 to 0:
    // above the function's step at 0.5 up to x = 7.5. Seen along y at 1/16 mm a pixel, the
    // rays of the band from the plane to 7.4 mm cross the whole slab; those before the plane
    // or past 7.6 mm cross nothing. (Shear-warp composites at the voxels' columns, 7 cut away
    // and 8 empty, and warps between them: it has no band.)
    const Study study = boxStudy(openvdb::CoordBBox(openvdb::Coord(-16, -10, -16), openvdb::Coord(7, 9, 15)), 1.0f);
    const float a = 0.05f;
    Scene s = slabScene(a, 0.25);
    s.camera.eye = openvdb::Vec3d(7, -100, 0);
    s.camera.target = openvdb::Vec3d(7, 0, 0);
    s.camera.orthoHeight = 4.0;
    pipeline::ClipRegion keep;
    keep.addPlane(openvdb::Vec3d(7.1, 0, 0), openvdb::Vec3d(1, 0, 0));
    s.clip = {keep};
    const Image img = render(study, s);
    const Camera cam = resolveCamera(forRenderer(s), study);
    const double expected = 1.0 - std::pow(1.0 - a, 20.0);
    const bool band = GetParam() != "shearwarp";
    int inBand = 0, outside = 0;
    for (int y = 16; y < 48; ++y) {
        for (int x = 0; x < img.width(); ++x) {
            openvdb::Vec3d o, d;
            cam.ray(x + 0.5, y + 0.5, o, d);
            const double wx = o.x();
            const float alpha = img.rgba(x, y)[3];
            if (band && wx > 7.15 && wx < 7.4) {
                EXPECT_NEAR(alpha, expected, 0.03) << x << "," << y << ": x = " << wx << " mm, in the band";
                ++inBand;
            } else if (wx < 7.05 || wx > 7.6) {
                EXPECT_EQ(alpha, 0.0f) << x << "," << y << ": x = " << wx << " mm";
                ++outside;
            }
        }
    }
    if (band) EXPECT_GE(inBand, 3 * 32);
    EXPECT_GT(outside, 40 * 32);
}

INSTANTIATE_TEST_SUITE_P(Conformance, EveryRenderer, ::testing::ValuesIn(registeredRenderers()),
                         [](const ::testing::TestParamInfo<std::string>& info) { return info.param; });
