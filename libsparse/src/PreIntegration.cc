#include <sparse/PreIntegration.h>

#include <sparse/Exceptions.h>

#include <algorithm>
#include <array>
#include <cmath>

namespace sparse {

namespace {

/// A material's components besides its opacity, as one vector to sum and scale.
constexpr size_t kComponents = 16;
using Components = std::array<double, kComponents>;

Components componentsOf(const Material& m)
{
    return {m.emission[0], m.emission[1], m.emission[2], m.ambient[0], m.ambient[1], m.ambient[2],
            m.diffuse[0],  m.diffuse[1],  m.diffuse[2],  m.specular[0], m.specular[1], m.specular[2],
            m.ka,          m.kd,          m.ks,          m.shininess};
}

Material materialOf(const Components& c, double extinction)
{
    Material m;
    m.alpha = float(1.0 - std::exp(-extinction));
    m.emission = openvdb::Vec3s(float(c[0]), float(c[1]), float(c[2]));
    m.ambient = openvdb::Vec3s(float(c[3]), float(c[4]), float(c[5]));
    m.diffuse = openvdb::Vec3s(float(c[6]), float(c[7]), float(c[8]));
    m.specular = openvdb::Vec3s(float(c[9]), float(c[10]), float(c[11]));
    m.ka = float(c[12]);
    m.kd = float(c[13]);
    m.ks = float(c[14]);
    m.shininess = float(c[15]);
    return m;
}

/// Extinction per reference length of opacity @a alpha (an opaque one: large, finite).
double extinctionOf(float alpha) { return -std::log(std::max(1e-7, 1.0 - double(alpha))); }

} // namespace

PreIntegratedFunction::PreIntegratedFunction(const TransferFunction1D& tf, float stepOverReference, double dataLo,
                                             double dataHi)
    : mStepOverReference(stepOverReference), mMaterials(size_t(kBins) * kBins), mStepAlpha(size_t(kBins) * kBins)
{
    if (!(stepOverReference > 0.0f && std::isfinite(stepOverReference))) {
        throw ValueError("pre-integration: expected a positive step, got " + std::to_string(stepOverReference));
    }
    const double lo = std::min(dataLo, tf.points().front().value), hi = std::max(dataHi, tf.points().back().value);
    const double width = hi > lo ? (hi - lo) / double(kBins - 1) : 1.0;
    mLo = float(lo);
    mScale = float(1.0 / width);
    // Prefix integrals over the value, in bin units, of the extinction and of the
    // extinction-weighted components, sampled kFine times per bin (trapezoids on the exact
    // piecewise-linear function).
    constexpr int kFine = 16;
    const int samples = (kBins - 1) * kFine + 1;
    std::vector<double> tau(static_cast<size_t>(samples));
    std::vector<Components> weighted(static_cast<size_t>(samples));
    for (int j = 0; j < samples; ++j) {
        const Material m = tf.evaluate(lo + width * double(j) / kFine);
        tau[size_t(j)] = extinctionOf(m.alpha);
        const Components c = componentsOf(m);
        for (size_t k = 0; k < kComponents; ++k) weighted[size_t(j)][k] = tau[size_t(j)] * c[k];
    }
    std::vector<double> sumTau(static_cast<size_t>(kBins), 0.0);
    std::vector<Components> sumWeighted(static_cast<size_t>(kBins));
    sumWeighted[0].fill(0.0);
    for (int b = 1; b < kBins; ++b) {
        double t = 0.0;
        Components w{};
        for (int j = (b - 1) * kFine; j < b * kFine; ++j) {
            t += 0.5 * (tau[size_t(j)] + tau[size_t(j) + 1]) / kFine;
            for (size_t k = 0; k < kComponents; ++k) w[k] += 0.5 * (weighted[size_t(j)][k] + weighted[size_t(j) + 1][k]) / kFine;
        }
        sumTau[size_t(b)] = sumTau[size_t(b) - 1] + t;
        for (size_t k = 0; k < kComponents; ++k) sumWeighted[size_t(b)][k] = sumWeighted[size_t(b) - 1][k] + w[k];
    }
    std::vector<Material> points(static_cast<size_t>(kBins));  // the function at each bin
    for (int b = 0; b < kBins; ++b) points[size_t(b)] = tf.evaluate(lo + width * b);
    for (int f = 0; f < kBins; ++f) {
        for (int b = 0; b < kBins; ++b) {
            const size_t at = size_t(f) * kBins + size_t(b);
            if (f == b) {
                mMaterials[at] = points[size_t(f)];
            } else {
                const int a = std::min(f, b), z = std::max(f, b);
                const double integral = sumTau[size_t(z)] - sumTau[size_t(a)];
                const double extinction = integral / double(z - a);
                Components c;
                if (integral > 1e-12) {
                    for (size_t k = 0; k < kComponents; ++k) c[k] = (sumWeighted[size_t(z)][k] - sumWeighted[size_t(a)][k]) / integral;
                } else {  // transparent all along: the mean of the two ends (shows nothing)
                    const Components p = componentsOf(points[size_t(f)]), q = componentsOf(points[size_t(b)]);
                    for (size_t k = 0; k < kComponents; ++k) c[k] = 0.5 * (p[k] + q[k]);
                }
                mMaterials[at] = materialOf(c, extinction);
            }
            mStepAlpha[at] = float(1.0 - std::pow(1.0 - std::min(double(mMaterials[at].alpha), 1.0 - 1e-7), double(stepOverReference)));
        }
    }
}

Material labelSegment(const Material& front, const Material& back)
{
    const double a = extinctionOf(front.alpha), b = extinctionOf(back.alpha);
    const double sum = a + b;
    const Components p = componentsOf(front), q = componentsOf(back);
    Components c;
    for (size_t k = 0; k < kComponents; ++k) c[k] = sum > 1e-12 ? (a * p[k] + b * q[k]) / sum : 0.5 * (p[k] + q[k]);
    return materialOf(c, 0.5 * sum);
}

} // namespace sparse
