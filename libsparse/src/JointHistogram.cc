#include <sparse/Exceptions.h>
#include <sparse/JointHistogram.h>

#include <openvdb/tools/Interpolation.h>

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <map>
#include <optional>

namespace sparse {

namespace {

/// @a v in at most 4 significant digits.
std::string formatNumber(double v)
{
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.4g", v);
    return buf;
}

/// A modality's grid read at continuous index points: trilinear for scalars, the nearest
/// voxel for labels (one accessor per reader: one per thread).
class PointReader
{
public:
    explicit PointReader(const Modality& m)
        : mLabels(m.voxelClass() == VoxelClass::Label ? m.gridAs<openvdb::Int32Grid>() : nullptr),
          mScalars(mLabels ? nullptr : m.gridAs<openvdb::FloatGrid>())
    {
        if (mLabels) mLabelAcc.emplace(mLabels->getConstAccessor());
        else mScalarAcc.emplace(mScalars->getConstAccessor());
    }
    double at(const openvdb::Vec3d& ijk)
    {
        if (mLabels) return double(mLabelAcc->getValue(openvdb::Coord::round(ijk)));
        return double(openvdb::tools::BoxSampler::sample(*mScalarAcc, ijk));
    }
    double atVoxel(const openvdb::Coord& ijk) { return mLabels ? double(mLabelAcc->getValue(ijk)) : double(mScalarAcc->getValue(ijk)); }

private:
    openvdb::Int32Grid::ConstPtr mLabels;
    openvdb::FloatGrid::ConstPtr mScalars;
    std::optional<openvdb::Int32Grid::ConstAccessor> mLabelAcc;
    std::optional<openvdb::FloatGrid::ConstAccessor> mScalarAcc;
};

HistogramAxis axisOf(const Modality& m, const std::optional<std::pair<double, double>>& window, const char* which)
{
    if (m.voxelClass() == VoxelClass::Colour) {
        throw ValueError(std::string("joint histogram: modality ") + which + " '" + m.name() + "' is a colour grid; expected scalars or labels");
    }
    HistogramAxis axis;
    axis.name = m.name();
    axis.label = m.voxelClass() == VoxelClass::Label;
    if (axis.label && window) {
        throw ValueError("joint histogram: '" + m.name() + "' is a label modality: its axis takes ids, not a window");
    }
    auto [lo, hi] = window ? *window : m.valueRange();
    if (axis.label) {
        // The ids present (and the background), whatever range the study stored.
        const openvdb::Int32Grid& g = *m.gridAs<openvdb::Int32Grid>();
        int idLo = g.background(), idHi = g.background();
        for (auto it = g.cbeginValueOn(); it; ++it) {
            idLo = std::min(idLo, *it);
            idHi = std::max(idHi, *it);
        }
        lo = idLo;
        hi = idHi;
    }
    if (!std::isfinite(lo) || !std::isfinite(hi) || (!axis.label && !(hi > lo)) || hi < lo) {
        throw ValueError("joint histogram: '" + m.name() + "': expected a window lo < hi, got [" + formatNumber(lo) + ", " +
                         formatNumber(hi) + "]");
    }
    axis.lo = lo;
    axis.hi = hi;
    return axis;
}

} // namespace

JointHistogram jointHistogram(const Modality& a, const Modality& b, int bins, std::optional<std::pair<double, double>> windowA,
                              std::optional<std::pair<double, double>> windowB, bool threaded)
{
    if (bins < 2 || bins > 4096) throw ValueError("joint histogram: expected 2 to 4096 bins, got " + std::to_string(bins));
    JointHistogram h;
    h.a = axisOf(a, windowA, "A");
    h.b = axisOf(b, windowB, "B");
    h.bins = bins;
    h.counts.assign(size_t(bins) * size_t(bins), 0);
    // The points: the finer modality's voxels (the smaller voxel volume).
    auto volume = [](const Modality& m) {
        const openvdb::Vec3d v = m.grid()->voxelSize();
        return v.x() * v.y() * v.z();
    };
    const bool aFiner = volume(a) <= volume(b);
    const Modality& fine = aFiner ? a : b;
    const Modality& other = aFiner ? b : a;
    const openvdb::CoordBBox box = fine.indexBBox();  // its scanned box (else its active voxels' box)
    const openvdb::CoordBBox otherField = other.fieldOfView();
    const openvdb::BBoxd otherHull(otherField.min().asVec3d(), otherField.max().asVec3d());
    const openvdb::math::Transform& fineXform = fine.grid()->transform();
    const openvdb::math::Transform& otherXform = other.grid()->transform();
    struct Local
    {
        std::vector<std::uint64_t> counts;
        std::uint64_t samples = 0;
    };
    tbb::enumerable_thread_specific<Local> locals([&] { return Local{std::vector<std::uint64_t>(h.counts.size(), 0), 0}; });
    auto slab = [&](const tbb::blocked_range<int>& r) {
        Local& local = locals.local();
        PointReader fineReader(fine), otherReader(other);
        for (int x = r.begin(); x < r.end(); ++x) {
            for (int y = box.min().y(); y <= box.max().y(); ++y) {
                for (int z = box.min().z(); z <= box.max().z(); ++z) {
                    const openvdb::Coord ijk(x, y, z);
                    const openvdb::Vec3d q = otherXform.worldToIndex(fineXform.indexToWorld(ijk));
                    if (!otherHull.isInside(q)) continue;
                    const double vf = fineReader.atVoxel(ijk), vo = otherReader.at(q);
                    const double va = aFiner ? vf : vo, vb = aFiner ? vo : vf;
                    const int ia = h.bin(h.a.fraction(h.a.coordinate(va))), ib = h.bin(h.b.fraction(h.b.coordinate(vb)));
                    ++local.counts[size_t(ib) * size_t(bins) + size_t(ia)];
                    ++local.samples;
                }
            }
        }
    };
    const tbb::blocked_range<int> xs(box.min().x(), box.max().x() + 1, 1);
    if (threaded) tbb::parallel_for(xs, slab);
    else slab(xs);
    for (const Local& local : locals) {
        for (size_t i = 0; i < h.counts.size(); ++i) h.counts[i] += local.counts[i];
        h.samples += local.samples;
    }
    if (h.samples == 0) {
        throw ValueError("joint histogram: '" + a.name() + "' and '" + b.name() + "' do not overlap: no voxel of one lies in the other's field of view");
    }
    return h;
}

namespace {

/// A 5x7 bitmap font: per glyph seven rows, the top first, bit 4 the leftmost column.
const std::map<char, std::array<std::uint8_t, 7>>& font()
{
    static const std::map<char, std::array<std::uint8_t, 7>> kFont = {
        {'0', {14, 17, 19, 21, 25, 17, 14}}, {'1', {4, 12, 4, 4, 4, 4, 14}},    {'2', {14, 17, 1, 2, 4, 8, 31}},
        {'3', {31, 2, 4, 2, 1, 17, 14}},     {'4', {2, 6, 10, 18, 31, 2, 2}},   {'5', {31, 16, 30, 1, 1, 17, 14}},
        {'6', {6, 8, 16, 30, 17, 17, 14}},   {'7', {31, 1, 2, 4, 8, 8, 8}},     {'8', {14, 17, 17, 14, 17, 17, 14}},
        {'9', {14, 17, 17, 15, 1, 2, 12}},   {'A', {14, 17, 17, 31, 17, 17, 17}}, {'B', {30, 17, 17, 30, 17, 17, 30}},
        {'C', {14, 17, 16, 16, 16, 17, 14}}, {'D', {28, 18, 17, 17, 17, 18, 28}}, {'E', {31, 16, 16, 30, 16, 16, 31}},
        {'F', {31, 16, 16, 30, 16, 16, 16}}, {'G', {14, 17, 16, 23, 17, 17, 15}}, {'H', {17, 17, 17, 31, 17, 17, 17}},
        {'I', {14, 4, 4, 4, 4, 4, 14}},      {'J', {7, 2, 2, 2, 2, 18, 12}},    {'K', {17, 18, 20, 24, 20, 18, 17}},
        {'L', {16, 16, 16, 16, 16, 16, 31}}, {'M', {17, 27, 21, 21, 17, 17, 17}}, {'N', {17, 17, 25, 21, 19, 17, 17}},
        {'O', {14, 17, 17, 17, 17, 17, 14}}, {'P', {30, 17, 17, 30, 16, 16, 16}}, {'Q', {14, 17, 17, 17, 21, 18, 13}},
        {'R', {30, 17, 17, 30, 20, 18, 17}}, {'S', {15, 16, 16, 14, 1, 1, 30}}, {'T', {31, 4, 4, 4, 4, 4, 4}},
        {'U', {17, 17, 17, 17, 17, 17, 14}}, {'V', {17, 17, 17, 17, 17, 10, 4}}, {'W', {17, 17, 17, 21, 21, 21, 10}},
        {'X', {17, 17, 10, 4, 10, 17, 17}},  {'Y', {17, 17, 10, 4, 4, 4, 4}},   {'Z', {31, 1, 2, 4, 8, 16, 31}},
        {' ', {0, 0, 0, 0, 0, 0, 0}},        {'.', {0, 0, 0, 0, 0, 12, 12}},    {'-', {0, 0, 0, 31, 0, 0, 0}},
        {'+', {0, 4, 4, 31, 4, 4, 0}},       {':', {0, 12, 12, 0, 12, 12, 0}},  {',', {0, 0, 0, 0, 12, 4, 8}},
        {'(', {2, 4, 8, 8, 8, 4, 2}},        {')', {8, 4, 2, 2, 2, 4, 8}},      {'/', {0, 1, 2, 4, 8, 16, 0}},
        {'_', {0, 0, 0, 0, 0, 0, 31}},       {'=', {0, 0, 31, 0, 31, 0, 0}},    {'%', {24, 25, 2, 4, 8, 19, 3}},
        {'[', {14, 8, 8, 8, 8, 8, 14}},      {']', {14, 2, 2, 2, 2, 2, 14}},    {'?', {14, 17, 1, 2, 4, 0, 4}},
    };
    return kFont;
}

class Canvas
{
public:
    Canvas(Image& image) : mImage(image) {}
    void set(int x, int y, const openvdb::Vec3s& c)
    {
        if (x < 0 || y < 0 || x >= mImage.width() || y >= mImage.height()) return;
        mImage.rgba(x, y) = openvdb::Vec4s(c[0], c[1], c[2], 1.0f);
    }
    /// @a text at (@a x, @a y) (its top left), @a scale pixels per font pixel; letters upper case.
    void text(int x, int y, const std::string& text, int scale, const openvdb::Vec3s& c)
    {
        for (char ch : text) {
            const char up = char(std::toupper(static_cast<unsigned char>(ch)));
            const auto it = font().find(up);
            const auto& rows = it != font().end() ? it->second : font().at('?');
            for (int r = 0; r < 7; ++r) for (int col = 0; col < 5; ++col) {
                if (!((rows[size_t(r)] >> (4 - col)) & 1)) continue;
                for (int dy = 0; dy < scale; ++dy) for (int dx = 0; dx < scale; ++dx) set(x + col * scale + dx, y + r * scale + dy, c);
            }
            x += 6 * scale;
        }
    }
    static int textWidth(const std::string& text, int scale) { return int(text.size()) * 6 * scale; }
    /// A line of width 2 from (x0, y0) to (x1, y1).
    void line(double x0, double y0, double x1, double y1, const openvdb::Vec3s& c)
    {
        const int n = int(std::ceil(std::max(std::abs(x1 - x0), std::abs(y1 - y0)))) + 1;
        for (int i = 0; i <= n; ++i) {
            const double t = double(i) / double(n);
            const int x = int(std::lround(x0 + t * (x1 - x0))), y = int(std::lround(y0 + t * (y1 - y0)));
            set(x, y, c);
            set(x + 1, y, c);
            set(x, y + 1, c);
        }
    }

private:
    Image& mImage;
};

openvdb::Vec3s heat(float t)
{
    t = std::min(1.0f, std::max(0.0f, t));
    return openvdb::Vec3s(std::min(1.0f, 3.0f * t), std::min(1.0f, std::max(0.0f, 3.0f * t - 1.0f)), std::max(0.0f, 3.0f * t - 2.0f));
}

} // namespace

Image drawJointHistogram(const JointHistogram& h, bool logScale, int plot, const JointFunction* joint, int axisA, int axisB)
{
    if (plot < 64 || plot > 4096) throw ValueError("joint histogram plot: expected 64 to 4096 pixels, got " + std::to_string(plot));
    const int left = 16, top = 40, bottom = 56, right = 16;
    Image image(left + plot + right, top + plot + bottom);
    Canvas canvas(image);
    const openvdb::Vec3s white(1.0f), grey(0.6f);
    for (int y = 0; y < image.height(); ++y) for (int x = 0; x < image.width(); ++x) canvas.set(x, y, openvdb::Vec3s(0.08f));
    const std::uint64_t most = *std::max_element(h.counts.begin(), h.counts.end());
    const double norm = logScale ? std::log1p(double(most)) : double(most);
    for (int py = 0; py < plot; ++py) for (int px = 0; px < plot; ++px) {
        const int ia = px * h.bins / plot, ib = (plot - 1 - py) * h.bins / plot;
        const double c = double(h.at(ia, ib));
        canvas.set(left + px, top + py, heat(float((logScale ? std::log1p(c) : c) / norm)));
    }
    // Axes and their labels: a along the bottom, b along the top.
    canvas.line(left - 2, top + plot + 1, left + plot, top + plot + 1, grey);
    canvas.line(left - 2, top, left - 2, top + plot + 1, grey);
    auto range = [](const HistogramAxis& axis) {
        return axis.label ? "ids " + formatNumber(axis.lo) + " to " + formatNumber(axis.hi)
                          : formatNumber(axis.lo) + " to " + formatNumber(axis.hi);
    };
    canvas.text(left, top + plot + 8, formatNumber(h.a.label ? h.a.lo : 0.0), 2, white);
    const std::string aHi = h.a.label ? formatNumber(h.a.hi) : "1";
    canvas.text(left + plot - Canvas::textWidth(aHi, 2), top + plot + 8, aHi, 2, white);
    const std::string aName = "X: " + h.a.name + " (" + range(h.a) + ")" + (logScale ? "  LOG COUNTS" : "");
    canvas.text(left, top + plot + 32, aName, 2, white);
    canvas.text(left, 4, "Y: " + h.b.name + " (" + range(h.b) + ")", 2, white);
    const std::string bHi = h.b.label ? formatNumber(h.b.hi) : "1";
    canvas.text(left + plot - Canvas::textWidth("TOP " + bHi, 2), 22, "TOP " + bHi, 2, grey);
    if (!joint) return image;
    auto none = [&](int axis) { return axis < 0 || size_t(axis) >= joint->axes.size(); };
    if (none(axisA) || none(axisB)) {
        throw ValueError("joint histogram: '" + (none(axisA) ? h.a.name : h.b.name) +
                         "' is none of the joint function's axes: expected a histogram of two modalities it spans");
    }
    // The regions, projected onto (a, b): in plot pixels, x = left + f_a plot, y = top + (1 - f_b) plot.
    auto px = [&](double c) { return left + std::min(1.0, std::max(0.0, h.a.fraction(c))) * plot; };
    auto py = [&](double c) { return top + (1.0 - std::min(1.0, std::max(0.0, h.b.fraction(c)))) * plot; };
    auto bound = [&](float v, bool hi, const HistogramAxis& axis) {
        if (std::isfinite(v)) return double(v);
        return hi ? (axis.label ? axis.hi + 0.5 : 1.0) : (axis.label ? axis.lo - 0.5 : 0.0);
    };
    for (const JointRegion& r : joint->regions) {
        // The region's hue at full brightness, so that dark colours show on the ramp too.
        const float peak = std::max({r.point.colour[0], r.point.colour[1], r.point.colour[2], 1e-3f});
        const openvdb::Vec3s c = r.point.colour / peak;
        const auto ea = axisA >= 0 ? r.extent(size_t(axisA)) : std::make_pair(-HUGE_VALF, HUGE_VALF);
        const auto eb = axisB >= 0 ? r.extent(size_t(axisB)) : std::make_pair(-HUGE_VALF, HUGE_VALF);
        const double x0 = px(bound(ea.first, false, h.a)), x1 = px(bound(ea.second, true, h.a));
        const double y0 = py(bound(eb.first, false, h.b)), y1 = py(bound(eb.second, true, h.b));
        const bool plane = r.shape == JointRegion::Shape::Triangle && ((axisA == 0 && axisB == 1) || (axisA == 1 && axisB == 0));
        if (plane) {
            for (size_t k = 0; k < 3; ++k) {
                const auto& p = r.corners[k];
                const auto& q = r.corners[(k + 1) % 3];
                const size_t ia = axisA == 0 ? 0 : 1, ib = 1 - ia;
                canvas.line(px(p[ia]), py(p[ib]), px(q[ia]), py(q[ib]), c);
            }
        } else if (r.shape == JointRegion::Shape::Gaussian) {
            const bool sa = axisA >= 0 && r.sigma[size_t(axisA)] > 0.0f, sb = axisB >= 0 && r.sigma[size_t(axisB)] > 0.0f;
            for (double k : {1.0, 2.0}) {
                const int steps = 180;
                for (int i = 0; i < steps; ++i) {
                    auto at = [&](int j, double& x, double& y) {
                        const double t = 2.0 * M_PI * j / steps;
                        x = sa ? px(r.centre[size_t(axisA)] + k * r.sigma[size_t(axisA)] * std::cos(t)) : (std::cos(t) > 0 ? x1 : x0);
                        y = sb ? py(r.centre[size_t(axisB)] + k * r.sigma[size_t(axisB)] * std::sin(t)) : (std::sin(t) > 0 ? y1 : y0);
                    };
                    double ax, ay, bx, by;
                    at(i, ax, ay);
                    at(i + 1, bx, by);
                    canvas.line(ax, ay, bx, by, c);
                }
            }
        } else {
            canvas.line(x0, y0, x1, y0, c);
            canvas.line(x1, y0, x1, y1, c);
            canvas.line(x1, y1, x0, y1, c);
            canvas.line(x0, y1, x0, y0, c);
        }
    }
    return image;
}

} // namespace sparse
