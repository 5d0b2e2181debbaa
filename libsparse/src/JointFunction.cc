#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/JointFunction.h>
#include <sparse/ModelCache.h>

#include <algorithm>
#include <cmath>

namespace sparse {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

/// Twice the signed area of the triangle (a, b, p).
float edge(const std::array<float, 2>& a, const std::array<float, 2>& b, float px, float py)
{
    return (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
}

} // namespace

float JointRegion::coverage(const float* x, size_t dims) const
{
    for (size_t a = 0; a < dims; ++a) {
        if (lo[a] == -kInf && hi[a] == kInf) continue;  // unbounded: any value, or none (NaN)
        if (!(x[a] >= lo[a] && x[a] <= hi[a])) return 0.0f;
    }
    switch (shape) {
    case Shape::Box: return 1.0f;
    case Shape::Triangle: {
        // Inside (edges included) whichever way the corners wind.
        const float e0 = edge(corners[0], corners[1], x[0], x[1]);
        const float e1 = edge(corners[1], corners[2], x[0], x[1]);
        const float e2 = edge(corners[2], corners[0], x[0], x[1]);
        const bool inside = (e0 >= 0.0f && e1 >= 0.0f && e2 >= 0.0f) || (e0 <= 0.0f && e1 <= 0.0f && e2 <= 0.0f);
        return inside ? 1.0f : 0.0f;
    }
    case Shape::Gaussian: {
        float d2 = 0.0f;
        for (size_t a = 0; a < dims; ++a) {
            if (sigma[a] <= 0.0f) continue;
            const float d = (x[a] - centre[a]) / sigma[a];
            if (!(std::abs(d) <= 3.0f)) return 0.0f;  // beyond 3 sigma, or no value (NaN)
            d2 += d * d;
        }
        return std::exp(-0.5f * d2);
    }
    }
    return 0.0f;
}

std::pair<float, float> JointRegion::extent(size_t a) const
{
    float l = lo[a], h = hi[a];
    if (shape == Shape::Triangle && a < 2) {
        const float cl = std::min({corners[0][a], corners[1][a], corners[2][a]});
        const float ch = std::max({corners[0][a], corners[1][a], corners[2][a]});
        l = std::max(l, cl);
        h = std::min(h, ch);
    } else if (shape == Shape::Gaussian && sigma[a] > 0.0f) {
        l = std::max(l, centre[a] - 3.0f * sigma[a]);
        h = std::min(h, centre[a] + 3.0f * sigma[a]);
    }
    return {l, h};
}

openvdb::Vec4s JointLookup::sample(float x, float y) const
{
    // Texel centres at (i + 0.5) / width of the range; rows from the top.
    const float fx = (x - range[0][0]) / (range[0][1] - range[0][0]), fy = (y - range[1][0]) / (range[1][1] - range[1][0]);
    if (!(fx >= 0.0f && fx <= 1.0f && fy >= 0.0f && fy <= 1.0f)) return openvdb::Vec4s(0.0f);
    const float px = std::min(std::max(fx * float(width) - 0.5f, 0.0f), float(width - 1));
    const float py = std::min(std::max((1.0f - fy) * float(height) - 0.5f, 0.0f), float(height - 1));
    const int x0 = int(px), y0 = int(py), x1 = std::min(x0 + 1, width - 1), y1 = std::min(y0 + 1, height - 1);
    const float tx = px - float(x0), ty = py - float(y0);
    auto at = [&](int i, int k) { return texels[size_t(k) * size_t(width) + size_t(i)]; };
    const openvdb::Vec4s top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * tx;
    const openvdb::Vec4s bottom = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * tx;
    return top + (bottom - top) * ty;
}

float JointLookup::lowest(size_t a) const
{
    int best = -1;  // the lowest column (a = 0) or row from the bottom (a = 1) with opacity
    for (int k = 0; k < height; ++k) for (int i = 0; i < width; ++i) {
        if (texels[size_t(k) * size_t(width) + size_t(i)][3] <= 0.0f) continue;
        const int index = a == 0 ? i : height - 1 - k;
        best = best < 0 ? index : std::min(best, index);
    }
    if (best < 0) return kInf;
    const int n = a == 0 ? width : height;
    return range[a][0] + (range[a][1] - range[a][0]) * (float(best) - 0.5f) / float(n);
}

void JointFunction::validate(size_t inputs, const std::vector<bool>& labels, const std::string& where) const
{
    if (axes.size() < 2 || axes.size() > kMaxJointAxes) {
        throw ValueError(where + ".axes: expected 2 to " + std::to_string(kMaxJointAxes) + " axes, got " +
                         std::to_string(axes.size()));
    }
    for (size_t a = 0; a < axes.size(); ++a) {
        const std::string w = where + ".axes[" + std::to_string(a) + "]";
        const JointAxis& ax = axes[a];
        if (ax.input < 0 || size_t(ax.input) >= inputs) {
            throw ValueError(w + ": expected one of the fusion's " + std::to_string(inputs) + " inputs, got input " +
                             std::to_string(ax.input));
        }
        if (ax.quantity == JointAxis::Quantity::Gradient && size_t(ax.input) < labels.size() && labels[size_t(ax.input)]) {
            throw ValueError(w + ": a label input has no gradient-magnitude axis (its axis takes ids)");
        }
        for (size_t b = 0; b < a; ++b) {
            if (axes[b].input == ax.input && axes[b].quantity == ax.quantity) {
                throw ValueError(w + ": the same axis as axes[" + std::to_string(b) + "]");
            }
        }
    }
    if (lookup) {
        if (axes.size() != 2) throw ValueError(where + ".image: a lookup image spans exactly two axes, got " + std::to_string(axes.size()));
        if (!regions.empty()) throw ValueError(where + ": give regions or an image, not both");
        if (lookup->width < 1 || lookup->height < 1 || lookup->texels.size() != size_t(lookup->width) * size_t(lookup->height)) {
            throw ValueError(where + ".image: " + lookup->path + ": expected a non-empty image");
        }
        for (size_t a = 0; a < 2; ++a) {
            const auto& r = lookup->range[a];
            if (!std::isfinite(r[0]) || !std::isfinite(r[1]) || !std::isfinite(r[1] - r[0])) {
                throw ValueError(where + ".range[" + std::to_string(a) + "]: expected finite bounds (single precision), got [" +
                                 formatNumber(r[0]) + ", " + formatNumber(r[1]) + "]");
            }
            if (!(r[1] > r[0])) throw ValueError(where + ".range[" + std::to_string(a) + "]: expected lo < hi");
        }
        return;
    }
    if (regions.empty()) throw ValueError(where + ".regions: expected at least one region");
    for (size_t r = 0; r < regions.size(); ++r) {
        const std::string w = where + ".regions[" + std::to_string(r) + "]";
        const JointRegion& reg = regions[r];
        for (size_t a = 0; a < axes.size(); ++a) {
            if (std::isnan(reg.lo[a]) || std::isnan(reg.hi[a]) || reg.lo[a] > reg.hi[a]) {
                throw ValueError(w + ": axis " + std::to_string(a) + ": expected min <= max, got [" +
                                 formatNumber(reg.lo[a]) + ", " + formatNumber(reg.hi[a]) + "]");
            }
            if (reg.shape == JointRegion::Shape::Gaussian) {
                if (!std::isfinite(reg.centre[a]) || !(reg.sigma[a] >= 0.0f) || !std::isfinite(reg.sigma[a])) {
                    throw ValueError(w + ": axis " + std::to_string(a) + ": expected a finite centre and sigma >= 0");
                }
                const size_t in = size_t(axes[a].input);
                if (reg.sigma[a] > 0.0f && axes[a].quantity == JointAxis::Quantity::Value && in < labels.size() && labels[in]) {
                    throw ValueError(w + ": axis " + std::to_string(a) + " takes label ids: give it a box range, not a sigma");
                }
            }
        }
        if (reg.shape == JointRegion::Shape::Triangle) {
            for (const auto& c : reg.corners) {
                if (!std::isfinite(c[0]) || !std::isfinite(c[1])) throw ValueError(w + ": triangle corners must be finite");
            }
            if (std::abs(edge(reg.corners[0], reg.corners[1], reg.corners[2][0], reg.corners[2][1])) <= 0.0f) {
                throw ValueError(w + ": the triangle's corners lie on one line");
            }
        }
        if (reg.shape == JointRegion::Shape::Gaussian &&
            std::none_of(reg.sigma.begin(), reg.sigma.begin() + std::ptrdiff_t(axes.size()), [](float s) { return s > 0.0f; })) {
            throw ValueError(w + ": a Gaussian needs a sigma above 0 on some axis");
        }
    }
}

Material JointFunction::classify(const float* x) const
{
    const size_t dims = axes.size();
    Material out;
    out.alpha = 0.0f;
    if (lookup) {
        const openvdb::Vec4s v = lookup->sample(x[0], x[1]);
        if (!(v[3] > 0.0f)) return out;
        ControlPoint p = lookup->point;
        p.colour = openvdb::Vec3s(v[0], v[1], v[2]);
        out = materialOf(p);
        out.alpha = std::min(1.0f, v[3] * lookup->point.alpha);
        return out;
    }
    switch (blend) {
    case Blend::First:
        for (const JointRegion& r : regions) {
            const float c = r.coverage(x, dims);
            if (c <= 0.0f) continue;
            out = materialOf(r.point);
            out.alpha *= c;
            return out;
        }
        return out;
    case Blend::Max: {
        float best = 0.0f;
        for (const JointRegion& r : regions) {
            const float a = r.point.alpha * r.coverage(x, dims);
            if (a <= best) continue;
            best = a;
            out = materialOf(r.point);
            out.alpha = a;
        }
        return out;
    }
    case Blend::Mix: {
        // The opacity-weighted mean of the covering regions' materials.
        Material mean;
        float weight = 0.0f, clear = 1.0f;
        for (const JointRegion& r : regions) {
            const float a = r.point.alpha * r.coverage(x, dims);
            if (a <= 0.0f) continue;
            const Material m = materialOf(r.point);
            mean = weight > 0.0f ? Material::lerp(mean, m, a / (weight + a)) : m;
            weight += a;
            clear *= 1.0f - a;
        }
        if (weight <= 0.0f) return out;
        mean.alpha = 1.0f - clear;
        return mean;
    }
    }
    return out;
}

bool JointFunction::usesGradients() const
{
    return std::any_of(axes.begin(), axes.end(), [](const JointAxis& a) { return a.quantity == JointAxis::Quantity::Gradient; });
}

float JointFunction::visibleFrom(int input) const
{
    // A sample in region r has every value axis r bounds from below at or above that bound,
    // so it is enough that one of those inputs finds its cell worth sampling: each takes
    // the bound. A region that bounds no value axis from below can cover any sample: every
    // input on a value axis must sample every cell.
    bool onAxis = false;
    for (const JointAxis& axis : axes) onAxis = onAxis || (axis.input == input && axis.quantity == JointAxis::Quantity::Value);
    if (!onAxis) return kInf;
    if (lookup) {
        // One region bounded on both axes by the image's opaque texels.
        float from = kInf;
        for (size_t a = 0; a < 2; ++a) {
            if (axes[a].input == input && axes[a].quantity == JointAxis::Quantity::Value) from = std::min(from, lookup->lowest(a));
        }
        return from;
    }
    float from = kInf;
    for (const JointRegion& r : regions) {
        if (r.point.alpha <= 0.0f) continue;
        bool bounded = false;
        float own = kInf;
        for (size_t a = 0; a < axes.size(); ++a) {
            if (axes[a].quantity != JointAxis::Quantity::Value) continue;
            const float lo = r.extent(a).first;
            if (lo == -kInf) continue;
            bounded = true;
            if (axes[a].input == input) own = std::min(own, lo);
        }
        from = std::min(from, bounded ? own : -kInf);
    }
    return from;
}

std::uint64_t fingerprint(const JointFunction& joint)
{
    Fingerprint f;
    f.add(joint.blend).add(joint.axes.size());
    for (const JointAxis& a : joint.axes) f.add(a.input).add(a.quantity);
    if (joint.lookup) {
        const JointLookup& l = *joint.lookup;
        f.add(l.width).add(l.height).add(l.range).add(l.point.alpha).add(l.point.ke).add(l.point.ka).add(l.point.kd).add(l.point.ks)
            .add(l.point.shininess);
        f.bytes(l.texels.data(), l.texels.size() * sizeof(openvdb::Vec4s));
    }
    f.add(joint.regions.size());
    for (const JointRegion& r : joint.regions) {
        f.add(r.shape).add(r.lo).add(r.hi).add(r.centre).add(r.sigma).add(r.corners);
        const ControlPoint& p = r.point;
        f.add(p.colour).add(p.alpha).add(p.ke).add(p.ka).add(p.kd).add(p.ks).add(p.shininess);
    }
    return f.value();
}

} // namespace sparse
