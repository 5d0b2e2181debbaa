// Joint transfer functions (sparse/JointFunction.h): region coverage and blends against
// closed forms, visibility bounds, and scene parsing with errors that name the field.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/JointFunction.h>
#include <sparse/Scene.h>

#include <cmath>
#include <filesystem>
#include <limits>

#include <sys/stat.h>

using namespace sparse;
namespace fs = std::filesystem;

namespace {

JointRegion box(float x0, float x1, float y0, float y1, openvdb::Vec3s colour, float alpha)
{
    JointRegion r;
    r.lo[0] = x0;
    r.hi[0] = x1;
    r.lo[1] = y0;
    r.hi[1] = y1;
    r.point.colour = colour;
    r.point.alpha = alpha;
    return r;
}

JointFunction twoAxes(JointFunction::Blend blend, std::vector<JointRegion> regions)
{
    JointFunction f;
    f.axes = {JointAxis{0, JointAxis::Quantity::Value}, JointAxis{1, JointAxis::Quantity::Value}};
    f.blend = blend;
    f.regions = std::move(regions);
    f.validate(2, {false, false}, "joint");
    return f;
}

Material at(const JointFunction& f, float x, float y)
{
    const float p[2] = {x, y};
    return f.classify(p);
}

} // namespace

TEST(JointFunction, BlendsOfOverlappingBoxes)
{
    const openvdb::Vec3s red(1, 0, 0), blue(0, 0, 1);
    const auto a = box(0.2f, 0.6f, 0.2f, 0.6f, red, 0.5f), b = box(0.4f, 0.8f, 0.4f, 0.8f, blue, 0.25f);
    const JointFunction first = twoAxes(JointFunction::Blend::First, {a, b});
    // Each region alone, the overlap (the first region wins), outside (transparent), edges included.
    EXPECT_EQ(at(first, 0.3f, 0.3f).diffuse, red);
    EXPECT_FLOAT_EQ(at(first, 0.3f, 0.3f).alpha, 0.5f);
    EXPECT_EQ(at(first, 0.7f, 0.7f).diffuse, blue);
    EXPECT_EQ(at(first, 0.5f, 0.5f).diffuse, red);
    EXPECT_EQ(at(first, 0.1f, 0.5f).alpha, 0.0f);
    EXPECT_EQ(at(first, 0.2f, 0.6f).alpha, 0.5f);
    EXPECT_EQ(twoAxes(JointFunction::Blend::First, {b, a}).classify(std::array<float, 2>{0.5f, 0.5f}.data()).diffuse, blue);
    // Max: the higher opacity, whatever the order.
    EXPECT_EQ(at(twoAxes(JointFunction::Blend::Max, {b, a}), 0.5f, 0.5f).diffuse, red);
    // Mix: opacity 1 - (1 - 0.5)(1 - 0.25), colour the opacity-weighted mean.
    const Material mix = at(twoAxes(JointFunction::Blend::Mix, {a, b}), 0.5f, 0.5f);
    EXPECT_NEAR(mix.alpha, 0.625f, 1e-6f);
    EXPECT_NEAR(mix.diffuse.x(), 0.5f / 0.75f, 1e-6f);
    EXPECT_NEAR(mix.diffuse.z(), 0.25f / 0.75f, 1e-6f);
    EXPECT_NEAR(mix.emission.x(), 0.5f / 0.75f, 1e-6f);  // ke = 1
    EXPECT_EQ(at(twoAxes(JointFunction::Blend::Mix, {a, b}), 0.3f, 0.3f).diffuse, red);
}

TEST(JointFunction, GaussianAndTriangleCoverage)
{
    JointRegion g;
    g.shape = JointRegion::Shape::Gaussian;
    g.centre[0] = 0.5f;
    g.centre[1] = 0.5f;
    g.sigma[0] = 0.1f;  // axis 1 unconstrained
    g.point.alpha = 0.8f;
    const JointFunction f = twoAxes(JointFunction::Blend::First, {g});
    EXPECT_FLOAT_EQ(at(f, 0.5f, 0.0f).alpha, 0.8f);
    EXPECT_NEAR(at(f, 0.6f, 0.9f).alpha, 0.8f * std::exp(-0.5f), 1e-5f);
    EXPECT_NEAR(at(f, 0.3f, 0.9f).alpha, 0.8f * std::exp(-2.0f), 1e-5f);
    EXPECT_EQ(at(f, 0.81f, 0.5f).alpha, 0.0f);  // beyond 3 sigma
    EXPECT_EQ(g.extent(0), std::make_pair(0.5f - 0.3f, 0.5f + 0.3f));

    JointRegion t;
    t.shape = JointRegion::Shape::Triangle;
    t.corners = {{{0.0f, 0.0f}, {1.0f, 0.0f}, {0.0f, 1.0f}}};
    t.point.alpha = 1.0f;
    JointRegion flipped = t;  // the other winding
    std::swap(flipped.corners[1], flipped.corners[2]);
    for (const JointRegion& r : {t, flipped}) {
        const JointFunction tf = twoAxes(JointFunction::Blend::First, {r});
        EXPECT_EQ(at(tf, 0.2f, 0.2f).alpha, 1.0f);
        EXPECT_EQ(at(tf, 0.5f, 0.5f).alpha, 1.0f);  // on the hypotenuse
        EXPECT_EQ(at(tf, 0.6f, 0.6f).alpha, 0.0f);
        EXPECT_EQ(at(tf, -0.1f, 0.5f).alpha, 0.0f);
    }
    t.corners[2] = {2.0f, 0.0f};
    EXPECT_THROW(twoAxes(JointFunction::Blend::First, {t}), ValueError);
}

TEST(JointFunction, VisibilityBoundsPerInput)
{
    JointFunction f = twoAxes(JointFunction::Blend::First,
                              {box(0.3f, 0.9f, 0.6f, 1.0f, openvdb::Vec3s(1.0f), 1.0f),
                               box(0.1f, 0.2f, 0.8f, 1.0f, openvdb::Vec3s(1.0f), 0.0f)});  // transparent: no bound
    EXPECT_FLOAT_EQ(f.visibleFrom(0), 0.3f);
    EXPECT_FLOAT_EQ(f.visibleFrom(1), 0.6f);
    EXPECT_EQ(f.visibleFrom(2), std::numeric_limits<float>::infinity());  // no axis
    // Bounded on input 0 alone: its cells find every sample of the region.
    const float inf = std::numeric_limits<float>::infinity();
    f.regions[0].lo[1] = -inf;
    EXPECT_FLOAT_EQ(f.visibleFrom(0), 0.3f);
    EXPECT_EQ(f.visibleFrom(1), inf);
    // Bounded on no value axis from below: the region can cover any sample.
    f.regions[0].lo[0] = -inf;
    EXPECT_EQ(f.visibleFrom(0), -inf);
    EXPECT_EQ(f.visibleFrom(1), -inf);
    // A gradient axis bounds no value.
    f.regions[0].lo[0] = 0.3f;
    f.axes[1].quantity = JointAxis::Quantity::Gradient;
    EXPECT_TRUE(f.usesGradients());
    EXPECT_FLOAT_EQ(f.visibleFrom(0), 0.3f);
    EXPECT_EQ(f.visibleFrom(1), inf);
    EXPECT_THROW(f.validate(2, {false, true}, "joint"), ValueError);  // a label has no gradient axis
    EXPECT_NE(fingerprint(f), fingerprint(twoAxes(JointFunction::Blend::First, {f.regions[0]})));
}

TEST(JointFunction, ScenesParseAndNameWhatIsWrong)
{
    auto scene = [](const std::string& joint, const std::string& mode = "pgf") {
        return R"({"fusion": {"mode": ")" + mode + R"(", "inputs": [{"modality": "T1"}, {"modality": "SPECT"}],
                   "joint": )" + joint + "}}";
    };
    const std::string axes = R"("axes": [{"modality": "T1"}, {"modality": "SPECT"}, {"modality": "T1", "quantity": "gradient"}])";
    const Scene s = parseScene(scene("{" + axes + R"(, "blend": "mix", "regions": [
        {"box": {"min": [0.4, 0.6, null], "max": [0.8, null, 0.5]}, "colour": [1, 0.5, 0], "alpha": 0.7, "ks": 0.5},
        {"gaussian": {"centre": [0.5, 0.9, 0], "sigma": [0.05, 0.1, 0]}, "colour": [0, 1, 0]},
        {"triangle": {"corners": [[0, 0], [1, 0], [0, 1]], "max": [null, null, 2]}}]})"), "joint.json");
    ASSERT_TRUE(s.fusion && s.fusion->joint);
    const JointFunction& f = *s.fusion->joint;
    ASSERT_EQ(f.axes.size(), 3u);
    EXPECT_EQ(f.axes[2].input, 0);
    EXPECT_EQ(f.axes[2].quantity, JointAxis::Quantity::Gradient);
    EXPECT_EQ(f.blend, JointFunction::Blend::Mix);
    ASSERT_EQ(f.regions.size(), 3u);
    EXPECT_FLOAT_EQ(f.regions[0].lo[0], 0.4f);
    EXPECT_EQ(f.regions[0].hi[1], std::numeric_limits<float>::infinity());
    EXPECT_EQ(f.regions[0].lo[2], -std::numeric_limits<float>::infinity());
    EXPECT_FLOAT_EQ(f.regions[0].point.ks, 0.5f);
    EXPECT_FLOAT_EQ(f.regions[1].point.alpha, 1.0f);  // the default peak opacity
    EXPECT_EQ(f.regions[1].shape, JointRegion::Shape::Gaussian);
    EXPECT_FLOAT_EQ(f.regions[2].hi[2], 2.0f);
    EXPECT_EQ(f.regions[2].corners[1][0], 1.0f);

    auto expectError = [&](const std::string& text, const std::string& needle) {
        try {
            parseScene(text, "joint.json");
            ADD_FAILURE() << "accepted " << text;
        } catch (const Exception& e) {
            EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
        }
    };
    const std::string one = R"("regions": [{"box": {"min": [0, 0]}}])";
    const std::string two = R"("axes": [{"modality": "T1"}, {"modality": "SPECT"}])";
    expectError(scene("{" + two + ", " + one + "}", "mf"), "fusion.joint: a joint transfer function classifies property-and-gradient fusion");
    expectError(scene(R"({"axes": [{"modality": "T1"}, {"modality": "CT"}], )" + one + "}"), "'CT' is not one of the fusion's inputs");
    expectError(scene(R"({"axes": [{"modality": "T1"}], )" + one + "}"), "fusion.joint.axes: expected an array of 2 to 6 axes");
    expectError(scene("{" + two + R"(, "regions": [{"box": {"min": [0]}}]})"), "fusion.joint.regions[0].box.min: expected an array of 2 coordinates");
    expectError(scene("{" + two + R"(, "regions": [{"box": {"min": [0, 0]}, "gaussian": {}}]})"), "expected exactly one of box, gaussian, triangle");
    expectError(scene("{" + two + R"(, "regions": [{"box": {"min": [0.5, 0], "max": [0.4, 1]}}]})"), "fusion.joint.regions[0]: axis 0: expected min <= max");
    expectError(scene("{" + two + R"(, "regions": [{"gaussian": {"centre": [0, 0], "sigma": [0, 0]}}]})"), "a Gaussian needs a sigma above 0");
    expectError(scene("{" + two + R"(, "blend": "over", )" + one + "}"), "fusion.joint.blend: expected one of first, max, mix, got 'over'");
    expectError(scene(R"({"axes": [{"modality": "T1"}, {"modality": "T1"}], )" + one + "}"), "fusion.joint.axes[1]: the same axis as axes[0]");
}

TEST(JointFunction, LookupImagesSampleBilinearlyOverTheirRanges)
{
    // A 2x2 EXR: (left, top) red, (right, top) green, (left, bottom) blue, (right, bottom)
    // transparent; axis 0 over [0, 2], axis 1 over [0, 1].
    test::TempDir dir;
    const std::string path = (dir.path() / "lut.exr").string();
    Image img(2, 2);
    img.rgba(0, 0) = openvdb::Vec4s(1, 0, 0, 1);
    img.rgba(1, 0) = openvdb::Vec4s(0, 0.5f, 0, 0.5f);  // premultiplied: green at opacity 0.5
    img.rgba(0, 1) = openvdb::Vec4s(0, 0, 1, 1);
    img.write(path, openvdb::Vec4s(0.0f), false);
    const Scene s = parseScene(R"({"fusion": {"mode": "pgf", "inputs": [{"modality": "T1"}, {"modality": "SPECT"}],
        "joint": {"axes": [{"modality": "T1"}, {"modality": "SPECT"}], "image": "lut.exr", "range": [[0, 2], [0, 1]],
                  "alpha": 0.5, "ks": 0.4}}})", (dir.path() / "scene.json").string());
    ASSERT_TRUE(s.fusion->joint && s.fusion->joint->lookup);
    const JointFunction& f = *s.fusion->joint;
    const JointLookup& l = *f.lookup;
    ASSERT_EQ(l.width, 2);
    ASSERT_EQ(l.height, 2);
    // Texel centres at x = 0.5, 1.5 and y = 0.75 (top), 0.25 (bottom).
    const Material red = at(f, 0.5f, 0.75f);
    EXPECT_EQ(red.diffuse, openvdb::Vec3s(1, 0, 0));
    EXPECT_FLOAT_EQ(red.alpha, 0.5f);  // scaled by the function's alpha
    EXPECT_FLOAT_EQ(red.ks, 0.4f);
    EXPECT_NEAR(at(f, 1.5f, 0.75f).diffuse.y(), 1.0f, 1e-3f);
    EXPECT_NEAR(at(f, 1.5f, 0.75f).alpha, 0.25f, 1e-3f);
    EXPECT_EQ(at(f, 0.5f, 0.25f).diffuse, openvdb::Vec3s(0, 0, 1));
    EXPECT_EQ(at(f, 1.5f, 0.25f).alpha, 0.0f);
    // Half way between the top texels: the mean of their straight RGBA.
    const Material mid = at(f, 1.0f, 0.75f);
    EXPECT_NEAR(mid.alpha, 0.5f * 0.75f, 1e-3f);
    EXPECT_NEAR(mid.diffuse.x(), 0.5f, 1e-3f);
    // Half way between the left texels (rows): the mean of red and blue; a quarter of the way
    // down, three quarters red.
    const Material between = at(f, 0.5f, 0.5f);
    EXPECT_NEAR(between.diffuse.x(), 0.5f, 1e-3f);
    EXPECT_NEAR(between.diffuse.z(), 0.5f, 1e-3f);
    EXPECT_NEAR(at(f, 0.5f, 0.625f).diffuse.x(), 0.75f, 1e-3f);
    EXPECT_NEAR(at(f, 0.5f, 0.625f).diffuse.z(), 0.25f, 1e-3f);
    // Beyond the texel centres the edge texels hold; outside the ranges, nothing.
    EXPECT_FLOAT_EQ(at(f, 0.1f, 0.9f).alpha, 0.5f);
    EXPECT_EQ(at(f, 2.1f, 0.5f).alpha, 0.0f);
    EXPECT_EQ(at(f, 0.5f, -0.1f).alpha, 0.0f);
    // Cells are worth sampling from one texel below the lowest opaque one.
    EXPECT_FLOAT_EQ(f.visibleFrom(0), -0.5f);
    EXPECT_FLOAT_EQ(f.visibleFrom(1), -0.25f);

    auto expectError = [&](const std::string& joint, const std::string& needle) {
        try {
            parseScene(R"({"fusion": {"mode": "pgf", "inputs": [{"modality": "T1"}, {"modality": "SPECT"}], "joint": )" + joint + "}}",
                       (dir.path() / "scene.json").string());
            ADD_FAILURE() << "accepted " << joint;
        } catch (const Exception& e) {
            EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
        }
    };
    const std::string axes = R"("axes": [{"modality": "T1"}, {"modality": "SPECT"}])";
    expectError("{" + axes + R"(, "image": "missing.png"})", "missing.png: no such image file");
    expectError("{" + axes + R"(, "image": "lut.exr", "regions": []})", "needs axes, and regions or an image");
    expectError("{" + axes + R"(, "image": "lut.exr", "range": [[1, 0], [0, 1]]})", "fusion.joint.range[0]: expected lo < hi");
    expectError("{" + axes + R"(, "regions": [{"box": {"min": [0, 0]}}], "alpha": 0.5})", "range and the material fields go with an image");
}

TEST(JointFunction, LookupImagesOutOfRangeAreRefusedBeforeTheyAreDecoded)
{
    test::TempDir dir;
    auto parse = [&](const std::string& image, const std::string& range = "[[0, 1], [0, 1]]") {
        parseScene(R"({"fusion": {"mode": "pgf", "inputs": [{"modality": "T1"}, {"modality": "SPECT"}],
            "joint": {"axes": [{"modality": "T1"}, {"modality": "SPECT"}], "image": ")" + image + R"(", "range": )" + range + "}}}",
                   (dir.path() / "scene.json").string());
    };
    auto expectError = [&](const std::string& image, const std::string& needle, const std::string& range = "[[0, 1], [0, 1]]") {
        try {
            parse(image, range);
            ADD_FAILURE() << "accepted " << image << " " << range;
        } catch (const Exception& e) {
            EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
            EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
        }
    };
    auto exr = [&](const std::string& name, const openvdb::Vec4s& texel) {
        Image img(2, 1);
        img.rgba(0, 0) = openvdb::Vec4s(0.2f, 0.2f, 0.2f, 1.0f);
        img.rgba(1, 0) = texel;  // premultiplied, as EXR stores it
        img.write((dir.path() / name).string(), openvdb::Vec4s(0.0f), false);
    };
    const float inf = std::numeric_limits<float>::infinity();
    exr("ok.exr", openvdb::Vec4s(0.5f, 0.0f, 0.0f, 0.5f));
    EXPECT_NO_THROW(parse("ok.exr"));
    exr("inf.exr", openvdb::Vec4s(inf, 0.0f, 0.0f, 1.0f));
    expectError("inf.exr", "inf.exr: texel (1, 0) has red (straight, not premultiplied) inf: expected a finite value in [0, 1]");
    exr("nan.exr", openvdb::Vec4s(std::nanf(""), 0.0f, 0.0f, 1.0f));
    expectError("nan.exr", "texel (1, 0) has red");
    exr("negative.exr", openvdb::Vec4s(0.0f, 0.0f, 0.0f, -0.5f));
    expectError("negative.exr", "texel (1, 0) has alpha -0.5: expected a finite value in [0, 1]");
    exr("bright.exr", openvdb::Vec4s(0.0f, 2.0f, 0.0f, 0.5f));  // straight green 4
    expectError("bright.exr", "has green (straight, not premultiplied) 4");
    // Bounded by side from the header: a 4097-pixel row is refused, 4096 accepted.
    Image(4097, 1).write((dir.path() / "wide.png").string(), openvdb::Vec4s(0, 0, 0, 1), false);
    expectError("wide.png", "wide.png: a 4097x1 image: expected 1 to 4096 pixels on a side");
    Image(4096, 1).write((dir.path() / "widest.png").string(), openvdb::Vec4s(0, 0, 0, 1), false);
    EXPECT_NO_THROW(parse("widest.png"));
    // Not a regular file: said as what it is.
    fs::create_directory(dir.path() / "folder.png");
    expectError("folder.png", "folder.png: expected an image file, got a directory");
    ASSERT_EQ(::mkfifo((dir.path() / "fifo.png").c_str(), 0600), 0);
    expectError("fifo.png", "fifo.png: expected an image file, got a FIFO");
    expectError("/dev/zero", "/dev/zero: unknown image format ''");
    // Ranges beyond single precision, printed short.
    expectError("ok.exr", "fusion.joint.range[0][1]: expected a bound within single precision (|x| <= 3.4e+38), got 1e+39",
                "[[0, 1e39], [0, 1]]");
}
