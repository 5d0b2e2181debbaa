// Pre-integrated classification against brute-force integration of the transfer function
// along a segment, and label segments against their closed form.
#include <sparse/Exceptions.h>
#include <sparse/PreIntegration.h>

#include <gtest/gtest.h>

#include <cmath>

using namespace sparse;

namespace {

ControlPoint point(double value, float alpha, const openvdb::Vec3s& colour)
{
    ControlPoint p;
    p.value = value;
    p.alpha = alpha;
    p.colour = colour;
    return p;
}

/// The segment from value @a f to @a b (linear along it) of @a tf by a fine midpoint sum:
/// the opacity per reference length and the extinction-weighted diffuse blue.
void bruteForce(const TransferFunction1D& tf, double f, double b, double& alpha, double& blue)
{
    constexpr int kN = 200000;
    double tau = 0.0, weighted = 0.0;
    for (int i = 0; i < kN; ++i) {
        const Material m = tf.evaluate(f + (b - f) * (i + 0.5) / kN);
        const double t = -std::log(1.0 - double(m.alpha));
        tau += t / kN;
        weighted += t * m.diffuse[2] / kN;
    }
    alpha = 1.0 - std::exp(-tau);
    blue = tau > 0.0 ? weighted / tau : 0.0;
}

} // namespace

TEST(PreIntegration, SegmentsEqualTheIntegralOfTheFunction)
{
    // A narrow peak (0.50 to 0.54) from red to blue on [0, 1]; bin centres are i / 255.
    const TransferFunction1D tf({point(0.0, 0.0f, {1, 0, 0}), point(0.5, 0.0f, {1, 0, 0}), point(0.52, 0.9f, {0, 0, 1}),
                                 point(0.54, 0.0f, {0, 1, 0}), point(1.0, 0.0f, {0, 1, 0})});
    const PreIntegratedFunction pre(tf, 0.5f, 0.0, 1.0);
    int checked = 0;
    for (int f : {0, 100, 127, 128, 130, 135, 140, 255}) {
        for (int b : {0, 120, 128, 132, 133, 138, 200, 255}) {
            double alpha = 0.0, blue = 0.0;
            bruteForce(tf, f / 255.0, b / 255.0, alpha, blue);
            const Material& m = pre.material(f, b);
            EXPECT_NEAR(m.alpha, alpha, 2e-3) << f << " to " << b;
            if (alpha > 1e-3) EXPECT_NEAR(m.diffuse[2], blue, 2e-3) << f << " to " << b;
            // The step opacity: the reference opacity over half a reference length.
            EXPECT_NEAR(pre.stepAlpha(f, b), 1.0 - std::sqrt(1.0 - double(m.alpha)), 1e-5);
            EXPECT_EQ(pre.bin(float(f) / 255.0f), f);
            ++checked;
        }
    }
    EXPECT_EQ(checked, 64);
    // A segment across the whole peak shows it; the sample at either end alone would not.
    EXPECT_GT(pre.material(0, 255).alpha, 0.01f);
    EXPECT_EQ(tf.classify(0.0f).alpha, 0.0f);
    EXPECT_EQ(tf.classify(1.0f).alpha, 0.0f);
}

TEST(PreIntegration, ValuesBeyondTheFunctionAreNotSqueezedIntoIt)
{
    // The table spans the data's range: a segment from -1 to 1 across a step at 0.5 spends
    // a quarter of its length above 0.5, not all of it.
    const TransferFunction1D tf({point(0.5, 0.0f, {1, 1, 1}), point(0.500001, 0.5f, {1, 1, 1})});
    const PreIntegratedFunction pre(tf, 1.0f, -1.0, 1.0);
    const double tau = -std::log(0.5);
    const Material& m = pre.material(pre.bin(-1.0f), pre.bin(1.0f));
    EXPECT_NEAR(m.alpha, 1.0 - std::exp(-tau * 0.25), 0.01);  // a quarter of the segment is above 0.5
}

TEST(PreIntegration, LabelSegmentsAreHalfEachLabel)
{
    Material a, b;
    a.alpha = 0.75f;
    a.diffuse = openvdb::Vec3s(1, 0, 0);
    b.alpha = 0.0f;
    b.diffuse = openvdb::Vec3s(0, 1, 0);
    const Material half = labelSegment(a, b);
    EXPECT_NEAR(half.alpha, 1.0 - std::sqrt(0.25), 1e-6);  // exp(-tau_a / 2)
    EXPECT_NEAR(half.diffuse[0], 1.0f, 1e-6);               // only a has matter
    b.alpha = 0.75f;
    const Material even = labelSegment(a, b);
    EXPECT_NEAR(even.alpha, 0.75f, 1e-6);
    EXPECT_NEAR(even.diffuse[0], 0.5f, 1e-6);
    EXPECT_NEAR(even.diffuse[1], 0.5f, 1e-6);
    EXPECT_THROW(PreIntegratedFunction(TransferFunction1D({point(0, 1, {1, 1, 1})}), 0.0f, 0.0, 1.0), ValueError);
}
