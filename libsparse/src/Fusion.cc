#include <sparse/Exceptions.h>
#include <sparse/Fusion.h>

#include <algorithm>
#include <cmath>
#include <sstream>

namespace sparse {

const char* fusionModeName(FusionMode mode)
{
    switch (mode) {
    case FusionMode::Property: return "pf";
    case FusionMode::PropertyGradient: return "pgf";
    case FusionMode::Material: return "mf";
    case FusionMode::Shading: return "sf";
    case FusionMode::Colour: return "cf";
    case FusionMode::Image: return "image";
    }
    return "?";
}

FusionMode parseFusionMode(const std::string& name)
{
    for (FusionMode m : {FusionMode::Property, FusionMode::PropertyGradient, FusionMode::Material, FusionMode::Shading,
                         FusionMode::Colour, FusionMode::Image}) {
        if (name == fusionModeName(m)) return m;
    }
    throw ValueError("fusion mode: expected one of pf, pgf, mf, sf, cf, image, got '" + name + "'");
}

namespace {

void checkWeights(const std::vector<float>& w, size_t n, const std::string& where)
{
    std::ostringstream os;
    if (w.size() != n) {
        os << where << ": expected " << n << " weights (one per input), got " << w.size();
        throw ValueError(os.str());
    }
    double sum = 0.0;
    for (size_t i = 0; i < n; ++i) {
        if (!(w[i] >= 0.0f)) {
            os << where << "[" << i << "]: weights must be non-negative, got " << w[i];
            throw ValueError(os.str());
        }
        sum += w[i];
    }
    if (std::abs(sum - 1.0) > 1e-4) {
        os << where << ": weights must sum to 1, got " << sum;
        throw ValueError(os.str());
    }
}

bool holds(const WeightCondition& c, const float* u, const float* gm, const int* ids)
{
    const size_t i = size_t(c.input);
    if (!(u[i] >= c.above && u[i] <= c.below)) return false;
    if (!(gm[i] >= c.gradientAbove && gm[i] <= c.gradientBelow)) return false;
    if (!c.ids.empty() && std::find(c.ids.begin(), c.ids.end(), ids[i]) == c.ids.end()) return false;
    return true;
}

} // namespace

void WeightFunction::validate(size_t n, FusionMode mode, const std::string& where) const
{
    if (mode == FusionMode::Image && kind != Kind::Constant) {
        throw ValueError(where + ": image-level intermixing blends whole images: constant weights only");
    }
    switch (kind) {
    case Kind::Constant:
        if (!constant.empty()) checkWeights(constant, n, where + ".constant");
        break;
    case Kind::Rules:
        for (size_t r = 0; r < rules.size(); ++r) {
            const std::string at = where + ".rules[" + std::to_string(r) + "]";
            for (size_t c = 0; c < rules[r].conditions.size(); ++c) {
                const int in = rules[r].conditions[c].input;
                if (in < 0 || size_t(in) >= n) {
                    throw ValueError(at + ".if[" + std::to_string(c) + "]: no such input " + std::to_string(in));
                }
            }
            checkWeights(rules[r].weights, n, at + ".weights");
        }
        checkWeights(otherwise, n, where + ".otherwise");
        break;
    case Kind::Table:
        if (tableInput < 0 || size_t(tableInput) >= n) throw ValueError(where + ".table: no such input");
        if (tableValues.empty()) throw ValueError(where + ".table.points: expected at least one point");
        for (size_t i = 0; i < tableValues.size(); ++i) {
            if (i > 0 && !(tableValues[i] > tableValues[i - 1])) {
                throw ValueError(where + ".table.points[" + std::to_string(i) + "]: values must increase");
            }
            checkWeights(tableWeights[i], n, where + ".table.points[" + std::to_string(i) + "].weights");
        }
        break;
    case Kind::Opacity:
        if (mode == FusionMode::Property || mode == FusionMode::PropertyGradient || mode == FusionMode::Image) {
            throw ValueError(where + ": opacity weights need per-modality materials (mf, sf or cf), not "
                             + std::string(fusionModeName(mode)));
        }
        break;
    }
}

bool WeightFunction::usesGradients() const
{
    if (kind != Kind::Rules) return false;
    for (const WeightRule& r : rules) {
        for (const WeightCondition& c : r.conditions) {
            if (std::isfinite(c.gradientAbove) || std::isfinite(c.gradientBelow)) return true;
        }
    }
    return false;
}

void WeightFunction::evaluate(const float* u, const float* gm, const int* ids, const float* alpha, float* beta,
                              size_t n) const
{
    switch (kind) {
    case Kind::Constant:
        for (size_t i = 0; i < n; ++i) beta[i] = constant.empty() ? 1.0f / float(n) : constant[i];
        return;
    case Kind::Rules:
        for (const WeightRule& r : rules) {
            bool all = true;
            for (const WeightCondition& c : r.conditions) all = all && holds(c, u, gm, ids);
            if (all) {
                std::copy(r.weights.begin(), r.weights.end(), beta);
                return;
            }
        }
        std::copy(otherwise.begin(), otherwise.end(), beta);
        return;
    case Kind::Table: {
        const float v = u[tableInput];
        const auto it = std::upper_bound(tableValues.begin(), tableValues.end(), v);
        if (it == tableValues.begin()) {
            std::copy(tableWeights.front().begin(), tableWeights.front().end(), beta);
        } else if (it == tableValues.end()) {
            std::copy(tableWeights.back().begin(), tableWeights.back().end(), beta);
        } else {
            const size_t j = size_t(it - tableValues.begin());
            const float t = (v - tableValues[j - 1]) / (tableValues[j] - tableValues[j - 1]);
            for (size_t i = 0; i < n; ++i) beta[i] = (1.0f - t) * tableWeights[j - 1][i] + t * tableWeights[j][i];
        }
        return;
    }
    case Kind::Opacity: {
        float sum = 0.0f;
        for (size_t i = 0; i < n; ++i) sum += alpha[i];
        for (size_t i = 0; i < n; ++i) beta[i] = sum > 0.0f ? alpha[i] / sum : 1.0f / float(n);
        return;
    }
    }
}

} // namespace sparse
