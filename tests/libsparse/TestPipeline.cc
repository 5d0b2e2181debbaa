// The per-sample pipeline (sparse/pipeline/) on hand-computed samples: fusion in every mode,
// shading, the SIMD lanes against one lane, step opacity, compositors, resolved inputs.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/pipeline/Pipeline.h>

#include <random>

using namespace sparse;
using namespace sparse::pipeline;

namespace {

Material flat(float alpha, const openvdb::Vec3s& emission)
{
    Material m;
    m.alpha = alpha;
    m.emission = emission;
    return m;
}

/// A frame with volume shading and a step of one reference length (no opacity correction).
StageFrame volumeFrame()
{
    StageFrame f;
    f.shade = false;
    f.stepOpacity = StepOpacity(1.0f);
    return f;
}

void expectVec(const openvdb::Vec3s& got, const openvdb::Vec3s& want, float tol = 1e-6f)
{
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(got[k], want[k], tol) << "channel " << k;
}

} // namespace

TEST(Pipeline, MaterialFusionMixesMaterialsThenShades)
{
    const Material a = flat(0.4f, {1.0f, 0.0f, 0.0f}), b = flat(0.8f, {0.0f, 0.0f, 1.0f});
    SampleInputs s;
    s.mats[0] = &a;
    s.mats[1] = &b;
    s.g[0] = s.g[1] = openvdb::Vec3s(0.0f);
    s.beta[0] = 0.25f;
    s.beta[1] = 0.75f;
    openvdb::Vec3s c;
    float alpha = 0.0f;
    ASSERT_TRUE(fuseSample<FusionMode::Material>(s, 2, volumeFrame(), {0, 0, 1}, {0, 0, 0}, c, alpha));
    EXPECT_NEAR(alpha, 0.25f * 0.4f + 0.75f * 0.8f, 1e-6f);
    expectVec(c, {0.25f, 0.0f, 0.75f});
    // P&GF mixes the same way (equation 5 with the weights choosing).
    openvdb::Vec3s c2;
    float a2 = 0.0f;
    ASSERT_TRUE(fuseSample<FusionMode::PropertyGradient>(s, 2, volumeFrame(), {0, 0, 1}, {0, 0, 0}, c2, a2));
    EXPECT_EQ(c2, c);
    EXPECT_EQ(a2, alpha);
    // A zero weight drops its input entirely.
    s.beta[0] = 1.0f;
    s.beta[1] = 0.0f;
    ASSERT_TRUE(fuseSample<FusionMode::Material>(s, 2, volumeFrame(), {0, 0, 1}, {0, 0, 0}, c, alpha));
    EXPECT_NEAR(alpha, 0.4f, 1e-6f);
    expectVec(c, {1.0f, 0.0f, 0.0f});
}

TEST(Pipeline, ShadingFusionMixesColoursAndOpacities)
{
    SampleInputs s;
    s.shaded[0] = {1.0f, 0.5f, 0.0f};
    s.shaded[1] = {0.0f, 0.5f, 1.0f};
    s.alphas[0] = 0.2f;
    s.alphas[1] = 0.6f;
    s.beta[0] = s.beta[1] = 0.5f;
    openvdb::Vec3s c;
    float a = 0.0f;
    ASSERT_TRUE(fuseSample<FusionMode::Shading>(s, 2, volumeFrame(), {0, 0, 1}, {0, 0, 0}, c, a));
    EXPECT_NEAR(a, 0.4f, 1e-6f);
    expectVec(c, {0.5f, 0.5f, 0.5f});
    // Nothing opaque: transparent.
    s.alphas[0] = s.alphas[1] = 0.0f;
    EXPECT_FALSE(fuseSample<FusionMode::Shading>(s, 2, volumeFrame(), {0, 0, 1}, {0, 0, 0}, c, a));
}

TEST(Pipeline, ColourFusionWeighsColoursByOpacity)
{
    SampleInputs s;
    s.shaded[0] = {1.0f, 0.0f, 0.0f};
    s.shaded[1] = {0.0f, 1.0f, 0.0f};
    s.alphas[0] = 0.5f;
    s.alphas[1] = 0.25f;
    s.beta[0] = s.beta[1] = 0.5f;
    openvdb::Vec3s c;
    float a = 0.0f;
    ASSERT_TRUE(fuseSample<FusionMode::Colour>(s, 2, volumeFrame(), {0, 0, 1}, {0, 0, 0}, c, a));
    // a = 0.5 (0.5 + 0.25); colour = (0.25, 0.125, 0) / a.
    EXPECT_NEAR(a, 0.375f, 1e-6f);
    expectVec(c, {2.0f / 3.0f, 1.0f / 3.0f, 0.0f});
}

TEST(Pipeline, PropertyFusionClassifiesTheWeightedValue)
{
    const float beta[3] = {0.2f, 0.3f, 0.5f}, u[3] = {1.0f, 0.5f, 0.0f};
    EXPECT_NEAR(fuseProperty(beta, u, 3), 0.35f, 1e-6f);
    const openvdb::Vec3s g[2] = {{1.0f, 0.0f, 0.0f}, {0.0f, 2.0f, 0.0f}};
    EXPECT_EQ(fuseGradient(beta, g, 2), openvdb::Vec3s(0.2f, 0.6f, 0.0f));

    StageFrame f = volumeFrame();
    ControlPoint lo, hi;
    lo.value = 0.0;
    lo.alpha = 0.0f;
    lo.colour = openvdb::Vec3s(0.0f);
    hi.value = 1.0;
    hi.alpha = 1.0f;
    hi.colour = openvdb::Vec3s(1.0f);
    f.fused.tf1 = TransferFunction1D({lo, hi});
    f.fusedStepAlpha = f.stepOpacity.exactTable(f.fused.tf1, TransferFunction1D::kTableSize);
    SampleInputs s;
    s.beta[0] = 0.5f;
    s.beta[1] = 0.5f;
    s.u[0] = 0.2f;
    s.u[1] = 0.6f;
    s.g[0] = s.g[1] = openvdb::Vec3s(0.0f);
    openvdb::Vec3s c;
    float a = 0.0f;
    ASSERT_TRUE(fuseSample<FusionMode::Property>(s, 2, f, {0, 0, 1}, {0, 0, 0}, c, a));
    // p = 0.4: the ramp's material there (table resolution 1/4095).
    EXPECT_NEAR(a, 0.4f, 1e-3f);
    expectVec(c, openvdb::Vec3s(0.4f), 1e-3f);
}

TEST(Pipeline, ShadingIsEquationThree)
{
    Material m;
    m.emission = {0.1f, 0.0f, 0.0f};
    m.ka = 0.2f;
    m.kd = 0.5f;
    m.ks = 0.25f;
    m.shininess = 8.0f;
    m.ambient = m.diffuse = {0.5f, 1.0f, 0.0f};
    m.specular = openvdb::Vec3s(1.0f);
    Lighting lighting;
    Light l;
    l.direction = {0.0, 0.0, -1.0};  // shines along -z onto a surface facing +z, where the eye is
    lighting.lights = {l};
    const ShadingLights lights(lighting);
    const openvdb::Vec3s n(0, 0, 1), toEye(0, 0, 1), pos(0.0f);
    // N.L = 1 and R.V = 1: C = E + w (ka O_a + kd O_d + ks O_s).
    const openvdb::Vec3s c = shadeLanes<float>(m, n, toEye, pos, lights, 1.0f, true);
    for (int k = 0; k < 3; ++k) {
        EXPECT_NEAR(c[k], m.emission[k] + 0.2f * m.ambient[k] + 0.5f * m.diffuse[k] + 0.25f, 1e-6f) << k;
    }
    // Two-sided: the normal flipped away from the eye lights the same.
    EXPECT_EQ(shadeLanes<float>(m, -n, toEye, pos, lights, 1.0f, true), c);
    // Half the ramp: half the surface term.
    const openvdb::Vec3s half = shadeLanes<float>(m, n, toEye, pos, lights, 0.5f, true);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(half[k] - m.emission[k], 0.5f * (c[k] - m.emission[k]), 1e-6f);
    // shadeSample: below the ramp, the emission alone.
    const SurfaceRamp ramp(0.1f, 0.3f);
    EXPECT_EQ(shadeSample<float>(m, openvdb::Vec3s(0.0f, 0.0f, 0.05f), true, ramp, lights, toEye, pos), m.emission);
    EXPECT_EQ(shadeSample<float>(m, openvdb::Vec3s(0.0f, 0.0f, 2.0f), false, ramp, lights, toEye, pos), m.emission);
    expectVec(shadeSample<float>(m, openvdb::Vec3s(0.0f, 0.0f, 2.0f), true, ramp, lights, toEye, pos), c);
    EXPECT_EQ(ramp.weight(0.1f), 0.0f);
    EXPECT_NEAR(ramp.weight(0.2f), 0.5f, 1e-6f);
    EXPECT_EQ(ramp.weight(0.3f), 1.0f);
}

#if defined(__SSE2__)
TEST(Pipeline, FourLanesShadeAsOneLaneBitForBit)
{
    // The vectorised re-fusion's shading is the same template: lane by lane it must give the
    // scalar colour exactly, for point and directional lights and any shininess.
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> unit(0.0f, 1.0f), side(-1.0f, 1.0f);
    Lighting lighting;
    Light d, p;
    d.direction = openvdb::Vec3d(0.3, -0.5, 0.8).unit();
    p.type = Light::Type::Point;
    p.position = {40.0, -20.0, 60.0};
    p.colour = {1.0f, 0.9f, 0.8f};
    lighting.lights = {d, p};
    const ShadingLights lights(lighting);
    const SurfaceRamp ramp(0.05f, 0.4f);
    for (int trial = 0; trial < 200; ++trial) {
        Material m[4];
        openvdb::Vec3s g[4], pos[4];
        const openvdb::Vec3s toEye = openvdb::Vec3s(side(rng), side(rng), side(rng)).unitSafe();
        MaterialLanes<Float4> lanes;
        alignas(16) float v[20][4];
        for (int q = 0; q < 4; ++q) {
            m[q].emission = {unit(rng), unit(rng), unit(rng)};
            m[q].ambient = m[q].diffuse = {unit(rng), unit(rng), unit(rng)};
            m[q].ka = unit(rng);
            m[q].kd = unit(rng);
            m[q].ks = unit(rng);
            // Whole, fractional, small and large exponents (the pow lanes).
            const float shininess[] = {20.0f, 12.5f, 3.5f, 200.5f, 1.0f, 64.0f};
            m[q].shininess = shininess[(trial + q) % 6];
            g[q] = openvdb::Vec3s(side(rng), side(rng), side(rng)) * 0.5f;
            pos[q] = openvdb::Vec3s(side(rng), side(rng), side(rng)) * 50.0f;
            const float* parts[] = {&m[q].ka, &m[q].kd, &m[q].ks, &m[q].shininess};
            for (int k = 0; k < 4; ++k) v[k][q] = *parts[k];
            for (int k = 0; k < 3; ++k) {
                v[4 + k][q] = m[q].emission[k];
                v[7 + k][q] = m[q].ambient[k];
                v[10 + k][q] = m[q].diffuse[k];
                v[13 + k][q] = m[q].specular[k];
                v[16 + k][q] = g[q][k];
            }
        }
        lanes.ka = Float4::load(v[0]);
        lanes.kd = Float4::load(v[1]);
        lanes.ks = Float4::load(v[2]);
        lanes.shininess = Float4::load(v[3]);
        Vec3L<Float4> gl, pl, el;
        alignas(16) float pv[3][4];
        for (int k = 0; k < 3; ++k) {
            lanes.emission[k] = Float4::load(v[4 + k]);
            lanes.ambient[k] = Float4::load(v[7 + k]);
            lanes.diffuse[k] = Float4::load(v[10 + k]);
            lanes.specular[k] = Float4::load(v[13 + k]);
            gl[k] = Float4::load(v[16 + k]);
            for (int q = 0; q < 4; ++q) pv[k][q] = pos[q][k];
            pl[k] = Float4::load(pv[k]);
            el[k] = Float4(toEye[k]);
        }
        const Vec3L<Float4> c4 = shadeSample<Float4>(lanes, gl, true, ramp, lights, el, pl);
        alignas(16) float out[3][4];
        for (int k = 0; k < 3; ++k) c4[k].store(out[k]);
        for (int q = 0; q < 4; ++q) {
            const openvdb::Vec3s c1 = shadeSample<float>(m[q], g[q], true, ramp, lights, toEye, pos[q]);
            for (int k = 0; k < 3; ++k) EXPECT_EQ(out[k][q], c1[k]) << "trial " << trial << " lane " << q;
        }
    }
}
#endif

TEST(Pipeline, AColourBecomesTheEmissionAtTheFunctionsStrength)
{
    Material emissive;
    emissive.alpha = 0.3f;
    emissive.emission = emissive.diffuse = openvdb::Vec3s(0.8f);
    const Material a = colourMaterial(emissive, {1.0f, 0.5f, 0.0f});
    EXPECT_EQ(a.alpha, 0.3f);
    expectVec(a.emission, {1.0f, 0.5f, 0.0f});
    expectVec(a.diffuse, {1.0f, 0.5f, 0.0f});
    Material surface = emissive;
    surface.emission = 0.2f * surface.diffuse;  // ke = 0.2
    expectVec(colourMaterial(surface, {1.0f, 0.5f, 0.0f}).emission, {0.2f, 0.1f, 0.0f});
    EXPECT_EQ(colourScalar({1.0f, 0.0f, 0.0f}, ColourChannel::Luminance), 0.2126f);
    EXPECT_EQ(colourScalar({0.1f, 0.2f, 0.3f}, ColourChannel::Blue), 0.3f);
    EXPECT_THROW(parseColourChannel("alpha"), ValueError);
}

TEST(Pipeline, StepOpacityCorrectsForTheStep)
{
    const StepOpacity half(0.5f);
    // Two half steps of the corrected opacity transmit what one whole step of alpha does.
    for (float a : {0.1f, 0.5f, 0.9f}) {
        const float h = half(a);
        EXPECT_NEAR((1.0f - h) * (1.0f - h), 1.0f - a, 1e-5f) << a;
        EXPECT_NEAR(h, correctOpacity(a, 0.5f), 1e-5f) << a;
    }
    EXPECT_EQ(half(0.0f), 0.0f);
    EXPECT_EQ(half(1.0f), 1.0f);
}

TEST(Pipeline, CompositorsAgreeFrontToBackAndBackToFront)
{
    const openvdb::Vec3s c1(1, 0, 0), c2(0, 1, 0), c3(0, 0, 1);
    FrontToBack f;
    EXPECT_FALSE(f.add(c1, 0.25f, 1.0f, 0.98f, 0.5f));
    EXPECT_FALSE(f.add(c2, 0.5f, 2.0f, 0.98f, 0.5f));
    EXPECT_FALSE(f.add(c3, 0.5f, 3.0f, 0.98f, 0.5f));
    // Opacity 1 - 0.75 * 0.5 * 0.5; it passed 0.5 at the second sample.
    EXPECT_NEAR(f.alpha, 0.8125f, 1e-6f);
    EXPECT_EQ(f.depth, 2.0f);
    expectVec(f.rgb, {0.25f, 0.375f, 0.1875f});
    BackToFront b;
    b.add(c3, 0.5f);
    b.add(c2, 0.5f);
    b.add(c1, 0.25f);
    EXPECT_NEAR(b.alpha, f.alpha, 1e-6f);
    expectVec(b.rgb, f.rgb);
    // Early termination.
    FrontToBack g;
    EXPECT_TRUE(g.add(c1, 0.99f, 1.0f, 0.98f, 0.5f));

    Image out(2, 1), img(2, 1);
    img.rgba(0, 0) = openvdb::Vec4s(0.5f, 0.5f, 0.5f, 1.0f);
    img.depth(0, 0) = 3.0f;
    blendImage(out, img, 0.5f);
    blendImage(out, img, 0.5f);
    EXPECT_EQ(out.rgba(0, 0), img.rgba(0, 0));
    EXPECT_EQ(out.depth(0, 0), 3.0f);
    EXPECT_THROW(blendImage(out, Image(1, 1), 1.0f), ValueError);
}

TEST(Pipeline, ResolvedInputsHoldWindowsEmptyValuesAndVisibility)
{
    auto scalars = openvdb::FloatGrid::create(-100.0f);
    scalars->setName("ct");
    ControlPoint a, b;
    a.value = 200.0;
    a.alpha = 0.0f;
    b.value = 400.0;
    b.alpha = 0.5f;
    Classifier cls;
    cls.tf1 = TransferFunction1D({a, b});
    const ResolvedInput in = resolveInput(*scalars, -100.0, 300.0, cls, FusionMode::Material, nullptr, false);
    EXPECT_FALSE(in.label);
    EXPECT_EQ(in.lo, -100.0f);
    EXPECT_FLOAT_EQ(in.invRange, 1.0f / 400.0f);
    EXPECT_EQ(in.background, -100.0f);
    EXPECT_EQ(in.uEmpty, 0.0f);
    EXPECT_NEAR(in.visibleFrom, 200.0, 0.2);  // the function's first opaque value
    EXPECT_FALSE(in.needGradientMagnitude);
    EXPECT_TRUE(resolveInput(*scalars, -100.0, 300.0, cls, FusionMode::Material, nullptr, true).needGradientMagnitude);
    // Property fusion: visible from the fused function's first opaque value on the common scale.
    Classifier fused;
    ControlPoint f0, f1;
    f0.value = 0.5;
    f0.alpha = 0.0f;
    f1.value = 1.0;
    f1.alpha = 1.0f;
    fused.tf1 = TransferFunction1D({f0, f1});
    const ResolvedInput pf = resolveInput(*scalars, -100.0, 300.0, cls, FusionMode::Property, &fused, false);
    EXPECT_NEAR(pf.visibleFrom, -100.0 + 0.5 * 400.0, 0.2);

    auto labels = openvdb::Int32Grid::create(0);
    Classifier lc;
    lc.kind = Classifier::Kind::Labels;
    LabelTable t;
    LabelTable::Entry hidden;
    hidden.visible = false;
    t.set(3, hidden);
    LabelTable::Entry shown;
    shown.material.alpha = 0.5f;
    t.set(4, shown);
    lc.labels = t;
    const ResolvedInput li = resolveInput(*labels, 0.0, 1.0, lc, FusionMode::Material, nullptr, false);
    EXPECT_TRUE(li.label);
    EXPECT_FALSE(li.labelVisible(3));
    EXPECT_TRUE(li.labelVisible(4));
    Material store;
    EXPECT_EQ(li.classify(0.0f, 0.0f, 3, openvdb::Vec3s(0.0f), store)->alpha, 0.0f);

    // Colours: classified on their channel, coloured by their RGB.
    auto rgb = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.5f, 0.5f, 0.5f));
    Classifier red = cls;
    red.channel = ColourChannel::Red;
    const ResolvedInput ci = resolveInput(*rgb, 0.0, 1.0, red, FusionMode::Material, nullptr, false);
    EXPECT_TRUE(ci.colour);
    EXPECT_EQ(ci.background, 0.5f);
    const Material* cm = ci.classify(400.0f, 0.0f, 0, openvdb::Vec3s(0.2f, 0.4f, 0.6f), store);
    EXPECT_EQ(cm, &store);
    EXPECT_NEAR(cm->alpha, 0.5f, 1e-3f);
    EXPECT_EQ(cm->diffuse, openvdb::Vec3s(0.2f, 0.4f, 0.6f));
    EXPECT_THROW(resolveInput(*openvdb::BoolGrid::create(), 0.0, 1.0, cls, FusionMode::Material, nullptr, false), ValueError);
    EXPECT_THROW(resolveInput(*scalars, 1.0, 1.0, cls, FusionMode::Material, nullptr, false), ValueError);
}

TEST(Pipeline, BatchedCompositionEqualsSampleBySample)
{
    // Rays of 1 to 40 samples (partial batches, rays that stop early and rays that do not):
    // the batched composition gives the same colour, opacity, depth and stopping sample as
    // shading and compositing one sample at a time, bit for bit.
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> unit(0.0f, 1.0f), side(-1.0f, 1.0f);
    Lighting lighting;
    Light d, p;
    d.direction = openvdb::Vec3d(-0.2, 0.6, 0.7).unit();
    p.type = Light::Type::Point;
    p.position = {-30.0, 10.0, 45.0};
    lighting.lights = {d, p};
    StageFrame stage;
    stage.lights = ShadingLights(lighting);
    stage.ramp = SurfaceRamp(0.05f, 0.4f);
    const float stop = 0.95f, depthAt = 0.5f;
    int stopped = 0;
    for (int trial = 0; trial < 300; ++trial) {
        const openvdb::Vec3s toEye = openvdb::Vec3s(side(rng), side(rng), side(rng)).unitSafe();
        const int n = 1 + trial % 40;
        FrontToBack one, many;
        BatchedFrontToBack batched(many, stage, toEye);
        int oneAt = -1, manyAt = -1;
        for (int i = 0; i < n; ++i) {
            Material m;
            m.emission = {unit(rng), unit(rng), unit(rng)};
            m.ambient = m.diffuse = {unit(rng), unit(rng), unit(rng)};
            m.ka = unit(rng);
            m.kd = unit(rng);
            m.ks = unit(rng);
            m.shininess = (trial % 3) ? 16.0f : 7.5f;
            const openvdb::Vec3s g = openvdb::Vec3s(side(rng), side(rng), side(rng)) * 0.5f;
            const openvdb::Vec3s pos = openvdb::Vec3s(side(rng), side(rng), side(rng)) * 50.0f;
            const float a = 0.3f * unit(rng), t = float(i);
            if (oneAt < 0) {
                const openvdb::Vec3s c = shadeSample<float>(m, g, true, stage.ramp, stage.lights, toEye, pos);
                if (one.add(c, a, t, stop, depthAt)) oneAt = i;
            }
            if (manyAt < 0 && batched.add(m, g, pos, a, t, stop, depthAt)) manyAt = i;
        }
        batched.flush();
        EXPECT_EQ(oneAt, manyAt);
        stopped += oneAt >= 0;
        for (int c = 0; c < 3; ++c) ASSERT_EQ(one.rgb[c], many.rgb[c]) << "trial " << trial;
        ASSERT_EQ(one.alpha, many.alpha);
        ASSERT_EQ(one.depth, many.depth);
    }
    EXPECT_GT(stopped, 50);   // early termination was exercised
    EXPECT_LT(stopped, 280);  // and so were rays that run to their end
}
