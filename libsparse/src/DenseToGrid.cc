// Dense scan -> sparse grid. This is the only TU that includes openvdb/tools/Dense.h.
#include "DenseScan.h"
#include "Quantile.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Progress.h>
#include <sparse/Registration.h>

#include <openvdb/tools/Dense.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <sstream>
#include <type_traits>

namespace sparse::io {

void ConversionOptions::validate() const
{
    if (background && !std::isfinite(*background)) throw ValueError("background must be a finite number");
    if (background && std::abs(*background) > double(std::numeric_limits<float>::max())) {
        throw ValueError("background: expected a value within float range (magnitude up to "
            + formatNumber(std::numeric_limits<float>::max()) + "), got " + formatNumber(*background));
    }
    if (tolerance && (!(*tolerance >= 0.0) || !std::isfinite(*tolerance))) {
        throw ValueError("tolerance must be a finite number >= 0, got " + formatNumber(*tolerance));
    }
    if (window) {
        if (!std::isfinite(window->first) || !std::isfinite(window->second)
            || !(window->first < window->second)) {
            std::ostringstream got;
            got << window->first << " " << window->second;
            throw ValueError("value window: expected LO < HI, got " + got.str());
        }
    }
}

NanPolicy parseNanPolicy(const std::string& text)
{
    std::string t = text;
    for (char& c : t) c = char(std::tolower(static_cast<unsigned char>(c)));
    if (t == "no-data" || t == "nodata" || t == "inactive") return NanPolicy::NoData;
    if (t == "error") return NanPolicy::Error;
    throw ValueError("NaN policy: expected no-data (NaN voxels are inactive) or error (refuse a scan holding NaN), got '" + text
        + "'");
}

std::string defaultModalityName(const std::string& path)
{
    std::filesystem::path p(path);
    if (p.filename().empty()) p = p.parent_path();  // "dir/" -> "dir"
    std::string name = p.filename().string();
    for (const char* ext : {".nii.gz", ".nii", ".nrrd", ".nhdr", ".mha", ".mhd", ".raw", ".vdb"}) {
        const std::string e(ext);
        if (name.size() > e.size() && name.compare(name.size() - e.size(), e.size(), e) == 0) {
            name.resize(name.size() - e.size());
            break;
        }
    }
    return name.empty() ? std::string("scan") : name;
}

namespace {

std::string number(double v)
{
    std::ostringstream os;
    os << v;
    return os.str();
}

} // namespace

BackgroundChoice chooseBackground(ModalityKind kind, const float* values, const openvdb::Coord& dims, int components,
                                  std::pair<double, double> range, std::optional<double> padding,
                                  const ConversionOptions& options)
{
    using sparse::detail::quantile;
    BackgroundChoice out;
    const size_t nx = size_t(dims.x()), ny = size_t(dims.y()), nz = size_t(dims.z());
    const size_t n = nx * ny * nz;
    auto given = [&](BackgroundChoice c) {
        if (options.background) c.value = *options.background;
        if (options.tolerance) c.tolerance = *options.tolerance;
        if (options.background) {
            // A background the user gives is tested both ways, as before any kind had a default.
            c.atOrBelow = false;
            if (!options.tolerance) c.tolerance = 0.0;
            c.note = "given: " + number(c.value) + ", tolerance " + number(c.tolerance);
        } else if (options.tolerance) {
            c.note += " (tolerance given: " + number(c.tolerance) + ")";
        }
        return c;
    };
    if (options.background && options.tolerance) return given(out);
    const bool scalar = components == 1 && kind != ModalityKind::Label;
    if (n == 0 || !scalar || !values) {
        out.note = "0 (the default for " + kindName(kind) + ")";
        return given(out);
    }
    const double lo = range.first, hi = range.second;
    if (kind == ModalityKind::CT) {
        const double tol = std::min(200.0, 0.05 * (hi - lo));
        double air = std::max(lo, -1024.0);
        std::string why = lo <= -1024.0 ? "air in HU" : "the scan's minimum";
        if (padding && *padding >= -1024.0 && *padding >= lo && *padding <= hi) {
            air = *padding;
            why = "the DICOM pixel padding value";
        }
        out.value = air;
        out.tolerance = tol;
        out.atOrBelow = true;
        out.note = "CT air: " + number(air) + " (" + why + "), inactive at or below " + number(air + tol);
        return given(out);
    }
    if (kind == ModalityKind::MR || kind == ModalityKind::MRA || kind == ModalityKind::PET || kind == ModalityKind::SPECT) {
        // The six faces, two voxels deep (one where the scan is thinner); NaN is no data.
        std::vector<float> border;
        auto keep = [&](float v) {
            if (!std::isnan(v)) border.push_back(v);
        };
        const size_t dx = std::min<size_t>(2, nx), dy = std::min<size_t>(2, ny), dz = std::min<size_t>(2, nz);
        for (size_t z = 0; z < nz; ++z) {
            const bool zEdge = z < dz || z + dz >= nz;
            for (size_t y = 0; y < ny; ++y) {
                const bool yEdge = zEdge || y < dy || y + dy >= ny;
                const float* row = values + (z * ny + y) * nx;
                if (yEdge) {
                    for (size_t x = 0; x < nx; ++x) keep(row[x]);
                } else {
                    for (size_t x = 0; x < dx; ++x) keep(row[x]);
                    for (size_t x = nx - dx; x < nx; ++x) if (x >= dx) keep(row[x]);
                }
            }
        }
        // The faces are background when their top is well below the scan's bright end
        // (from a strided sample of at most ~1M voxels); else the scan is cropped to its
        // content, and nothing is made inactive.
        std::vector<float> sample;
        const size_t stride = std::max<size_t>(1, n >> 20);
        for (size_t i = 0; i < n; i += stride) {
            if (!std::isnan(values[i])) sample.push_back(values[i]);
        }
        for (size_t i = 0; sample.empty() && i < n; ++i) {  // the stride met NaN only
            if (!std::isnan(values[i])) sample.push_back(values[i]);
        }
        if (border.empty() || sample.empty()) {
            // A masked scan: NaN outside the mask, where the noise would be.
            out.note = kindName(kind) + ": the scan's faces are all NaN (no data): background 0, tolerance 0";
            return given(out);
        }
        const double bright = quantile(sample, 0.995);
        // The noise's median and spread from the faces' lower three quarters, which tissue
        // touching a face (a neck) does not reach: the floor is 5 spreads above the median,
        // 3.6 sigma of the Rayleigh noise of magnitude images, all of uniform noise.
        const double floorMedian = quantile(border, 0.5), upperQuartile = quantile(border, 0.75);
        const double floorTop = floorMedian + 5.0 * (upperQuartile - floorMedian);
        if (floorTop - lo < 0.5 * (bright - lo)) {
            out.value = floorMedian;
            out.tolerance = floorTop - floorMedian;
            out.atOrBelow = true;
            out.note = kindName(kind) + " noise floor: " + number(floorMedian) + " (median of " + std::to_string(border.size())
                + " face voxels), inactive at or below " + number(floorTop) + " (median + 5 x (upper quartile - median))";
        } else {
            out.note = kindName(kind) + ": the scan's faces are not darker than its content (cropped to it?): background 0, "
                "tolerance 0";
        }
        return given(out);
    }
    out.note = "0 (the default for " + kindName(kind) + ")";
    return given(out);
}

namespace detail {

namespace {

/// The finite values' range, and what else the values hold: NaN voxels (no data; a colour
/// voxel with a NaN channel is one) and infinite values, each with the first one's index.
struct Range
{
    float lo = std::numeric_limits<float>::max(), hi = -std::numeric_limits<float>::max();
    size_t nanVoxels = 0, infinite = 0;
    size_t firstNan = std::numeric_limits<size_t>::max(), firstInfinite = std::numeric_limits<size_t>::max();
};

Range valueRange(const std::vector<float>& v, int components)
{
    const size_t c = size_t(components), voxels = v.size() / c;
    return tbb::parallel_reduce(tbb::blocked_range<size_t>(0, voxels, 1 << 16), Range(),
        [&](const tbb::blocked_range<size_t>& r, Range acc) {
            for (size_t i = r.begin(); i != r.end(); ++i) {
                bool nan = false;
                float lo = acc.lo, hi = acc.hi;
                for (size_t k = 0; k < c; ++k) {
                    const float x = v[i * c + k];
                    if (std::isnan(x)) {
                        nan = true;
                    } else if (std::isinf(x)) {
                        if (acc.infinite++ == 0) acc.firstInfinite = i;
                    } else {
                        lo = std::min(lo, x);
                        hi = std::max(hi, x);
                    }
                }
                if (nan) {
                    if (acc.nanVoxels++ == 0) acc.firstNan = i;
                } else {  // a NaN voxel's other channels are no data either
                    acc.lo = lo;
                    acc.hi = hi;
                }
            }
            return acc;
        },
        [](Range a, const Range& b) {
            a.lo = std::min(a.lo, b.lo);
            a.hi = std::max(a.hi, b.hi);
            a.nanVoxels += b.nanVoxels;
            a.infinite += b.infinite;
            a.firstNan = std::min(a.firstNan, b.firstNan);
            a.firstInfinite = std::min(a.firstInfinite, b.firstInfinite);
            return a;
        });
}

std::string voxelName(const openvdb::Coord& dims, size_t index)
{
    const size_t nx = size_t(dims.x()), ny = size_t(dims.y());
    std::ostringstream os;
    os << "(" << index % nx << ", " << (index / nx) % ny << ", " << index / (nx * ny) << ")";
    return os.str();
}

/// Voxels the background test @a bg takes (within its tolerance, or at or below it), and NaN
/// voxels when @a nan says there are some (a colour voxel with one NaN channel), are set to
/// exactly the background, so that copyFromDense can run with a zero tolerance and makes them
/// inactive.
///
/// copyFromDense's own tolerance is not a background test: it also collapses any leaf-sized
/// block whose values lie within the tolerance of each other into one tile, which flattened
/// 8^3 blocks of soft tissue in the porcine CT at 300 HU. A zero tolerance keeps data exact.
template<typename ValueT>
void snapToBackground(ValueT* data, size_t n, const ValueT& background, const BackgroundChoice& bg, bool nan)
{
    const double tolerance = bg.tolerance;
    if (tolerance <= 0.0 && !bg.atOrBelow && !nan) return;
    tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 1 << 16), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            bool near;
            if constexpr (std::is_same_v<ValueT, openvdb::Vec3s>) {
                near = std::isnan(data[i][0]) || std::isnan(data[i][1]) || std::isnan(data[i][2])
                    || (std::abs(data[i][0] - background[0]) <= tolerance
                    && std::abs(data[i][1] - background[1]) <= tolerance
                    && std::abs(data[i][2] - background[2]) <= tolerance);
            } else if constexpr (std::is_floating_point_v<ValueT>) {
                near = std::isnan(data[i]) || (bg.atOrBelow ? double(data[i]) <= double(background) + tolerance
                                                            : std::abs(double(data[i]) - double(background)) <= tolerance);
            } else if (bg.atOrBelow) {
                near = double(data[i]) <= double(background) + tolerance;
            } else {
                near = std::abs(double(data[i]) - double(background)) <= tolerance;
            }
            if (near) data[i] = background;
        }
    });
}

template<typename ValueT>
typename openvdb::Grid<typename openvdb::tree::Tree4<ValueT, 5, 4, 3>::Type>::Ptr
denseToGrid(const openvdb::Coord& dims, ValueT* data, const ValueT& background, const BackgroundChoice& bg, bool nan)
{
    using GridT = openvdb::Grid<typename openvdb::tree::Tree4<ValueT, 5, 4, 3>::Type>;
    const openvdb::CoordBBox bbox(openvdb::Coord(0), dims - openvdb::Coord(1));
    snapToBackground(data, size_t(bbox.volume()), background, bg, nan);
    auto grid = GridT::create(background);
    // Our buffers are x fastest, which OpenVDB calls LayoutXYZ. Exactly uniform leaf-sized
    // blocks still become tiles (lossless).
    openvdb::tools::Dense<ValueT, openvdb::tools::LayoutXYZ> dense(bbox, data);
    openvdb::tools::copyFromDense(dense, *grid, openvdb::zeroVal<ValueT>());
    return grid;
}

} // namespace

Modality buildModality(DenseScan& scan, const ConversionOptions& options)
{
    options.validate();
    const std::string& src = scan.source;
    const size_t n = scan.voxelCount();
    if (n == 0) throw FormatError(src + ": the scan has no voxels");
    if (scan.values.size() != n * size_t(scan.components)) {
        throw FormatError(src + ": internal: voxel buffer size does not match the dims");
    }
    if (scan.components != 1 && scan.components != 3) {
        throw FormatError(src + ": unsupported number of components per voxel: expected 1 or 3, got "
            + std::to_string(scan.components));
    }
    const Range range = valueRange(scan.values, scan.components);
    if (range.infinite > 0) {
        throw FormatError(src + ": " + std::to_string(range.infinite) + " voxel values are infinite, or beyond float range "
            "(the first at voxel " + voxelName(scan.dims, range.firstInfinite) + "): expected finite values (NaN reads as no data)");
    }
    if (range.nanVoxels > 0 && options.nan == NanPolicy::Error) {
        throw FormatError(src + ": " + std::to_string(range.nanVoxels) + " voxels are NaN (the first at voxel "
            + voxelName(scan.dims, range.firstNan) + "): expected finite values (the NaN policy is error; no-data would "
            "make them inactive)");
    }
    if (range.nanVoxels == n) {
        throw FormatError(src + ": every voxel (" + std::to_string(n) + ") is NaN: the scan holds no data");
    }
    const bool nan = range.nanVoxels > 0;

    ModalityKind kind = options.kind ? *options.kind
        : (scan.components == 3 ? ModalityKind::Colour : ModalityKind::Other);
    if (scan.components == 3 && kind == ModalityKind::Label) {
        throw ValueError(src + ": a label volume must have one component per voxel, got 3");
    }
    if (scan.components == 1 && kind == ModalityKind::Colour) {
        throw ValueError(src + ": a colour scan must have 3 components per voxel, got 1");
    }

    if (options.window) {
        const float lo = float(options.window->first), hi = float(options.window->second);
        tbb::parallel_for(tbb::blocked_range<size_t>(0, scan.values.size(), 1 << 16),
            [&](const tbb::blocked_range<size_t>& r) {
                for (size_t i = r.begin(); i != r.end(); ++i) {
                    // NaN stays NaN (no data), where std::max(lo, NaN) would make it lo.
                    if (!std::isnan(scan.values[i])) scan.values[i] = std::min(hi, std::max(lo, scan.values[i]));
                }
            });
    }

    const openvdb::Mat4d& m = scan.indexToWorld;
    validateRegistration(m, src + ": index-to-world matrix");
    ProgressTask progress("converting " + (options.name.empty() ? defaultModalityName(src) : options.name), 3);
    // The range the background sees: the scan's, windowed as its values now are.
    std::pair<double, double> seen(range.lo, range.hi);
    if (options.window) {
        auto clamp = [&](double v) { return std::min(options.window->second, std::max(options.window->first, v)); };
        seen = {clamp(seen.first), clamp(seen.second)};
    }
    const BackgroundChoice bg = chooseBackground(kind, scan.values.data(), scan.dims, scan.components, seen, scan.paddingValue,
                                                 options);
    progress.advance();

    openvdb::GridBase::Ptr grid;
    if (kind == ModalityKind::Label) {
        std::vector<openvdb::Int32> labels(n);
        const openvdb::Int32 background = openvdb::Int32(std::lround(bg.value));
        for (size_t i = 0; i < n; ++i) {
            const float v = scan.values[i];
            if (std::isnan(v)) {
                labels[i] = background;  // no data: inactive
                continue;
            }
            if (v != std::nearbyint(v) || std::abs(v) > float(1 << 24)) {
                std::ostringstream got;
                got << v;
                throw FormatError(src + ": label volume: expected integer label ids, got "
                    + got.str() + " at voxel " + voxelName(scan.dims, i));
            }
            labels[i] = openvdb::Int32(v);
        }
        scan.values = std::vector<float>();
        grid = denseToGrid<openvdb::Int32>(scan.dims, labels.data(), background, bg, false);
    } else if (scan.components == 3) {
        static_assert(sizeof(openvdb::Vec3s) == 3 * sizeof(float), "Vec3s must be packed");
        auto* data = reinterpret_cast<openvdb::Vec3s*>(scan.values.data());
        grid = denseToGrid<openvdb::Vec3s>(scan.dims, data, openvdb::Vec3s(float(bg.value)), bg, nan);
        scan.values = std::vector<float>();
    } else {
        grid = denseToGrid<float>(scan.dims, scan.values.data(), float(bg.value), bg, nan);
        scan.values = std::vector<float>();
        grid->setSaveFloatAsHalf(options.half);
    }

    progress.advance();
    grid->setTransform(openvdb::math::Transform::createLinearTransform(toVdbConvention(m)));
    grid->setName(options.name.empty() ? defaultModalityName(src) : options.name);
    Modality modality(grid);
    modality.setKind(kind);
    modality.setUnits(options.units);
    modality.setSourceFile(src);
    modality.setValueRange(range.lo, range.hi);
    modality.setIndexDims(scan.dims);
    modality.setBackgroundNote(bg.note);
    modality.setNanVoxelCount(range.nanVoxels);
    if (scan.frame) modality.setFrame(*scan.frame);
    modality.computeRobustRange();
    return modality;
}

} // namespace detail
} // namespace sparse::io
