#include <sparse/pipeline/Channels.h>

#include <sparse/Camera.h>
#include <sparse/Exceptions.h>
#include <sparse/Sampling.h>

#include <openvdb/math/Ray.h>
#include <openvdb/tools/Interpolation.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>

namespace sparse::pipeline {

namespace {

struct Sum
{
    double sum = 0.0, max = 0.0;
    std::uint64_t n = 0;
    void add(const Sum& o)
    {
        sum += o.sum;
        max = std::max(max, o.max);
        n += o.n;
    }
};

/// The error for one scalar (or label) modality @a m against the lattice of @a ref.
template<typename GridT>
Sum measure(const GridT& grid, const openvdb::CoordBBox& field, double range, const openvdb::Mat4d& refIndexToWorld,
            const Camera& camera, double step)
{
    const openvdb::Mat4d toIndex = indexToWorldOf(grid).inverse();
    const openvdb::Mat4d refToWorld = refIndexToWorld, worldToRef = refIndexToWorld.inverse();
    constexpr bool kLabel = std::is_same_v<typename GridT::ValueType, int>;
    const auto bg = grid.background();
    const openvdb::BBoxd box(field.min().asVec3d(), field.max().asVec3d());
    const int w = camera.width(), h = camera.height();
    return tbb::parallel_reduce(tbb::blocked_range<int>(0, h), Sum{},
        [&](const tbb::blocked_range<int>& rows, Sum acc) {
            typename GridT::ConstAccessor a = grid.getConstAccessor();
            auto at = [&](const openvdb::Vec3d& q) -> double {
                if constexpr (kLabel) {
                    return double(a.getValue(openvdb::Coord(floorToInt(q.x() + 0.5), floorToInt(q.y() + 0.5), floorToInt(q.z() + 0.5))));
                } else {
                    return double(openvdb::tools::BoxSampler::sample(a, q));
                }
            };
            for (int y = rows.begin(); y != rows.end(); ++y) {
                for (int x = 0; x < w; ++x) {
                    openvdb::Vec3d o, d;
                    camera.ray(x + 0.5, y + 0.5, o, d);
                    // The ray through the field of view, in the modality's index space.
                    const openvdb::Vec3d oi = apply(toIndex, o), di = apply(toIndex, o + d) - oi;
                    openvdb::math::Ray<double> ray(oi, di);
                    if (!ray.clip(box)) continue;
                    for (double t = std::ceil(ray.t0() / step) * step; t <= ray.t1(); t += step) {
                        const openvdb::Vec3d pw = o + t * d;
                        const double original = at(apply(toIndex, pw));
                        // The aligned model: the modality read at the reference voxel centres,
                        // interpolated on the reference lattice.
                        const openvdb::Vec3d r = apply(worldToRef, pw);
                        const openvdb::Coord c(floorToInt(r.x()), floorToInt(r.y()), floorToInt(r.z()));
                        double aligned;
                        if constexpr (kLabel) {
                            const openvdb::Coord n(floorToInt(r.x() + 0.5), floorToInt(r.y() + 0.5), floorToInt(r.z() + 0.5));
                            aligned = at(apply(toIndex, apply(refToWorld, n.asVec3d())));
                        } else {
                            const double fx = r.x() - c.x(), fy = r.y() - c.y(), fz = r.z() - c.z();
                            aligned = 0.0;
                            for (int k = 0; k < 8; ++k) {
                                const int ix = (k >> 2) & 1, iy = (k >> 1) & 1, iz = k & 1;
                                const double wk = (ix ? fx : 1.0 - fx) * (iy ? fy : 1.0 - fy) * (iz ? fz : 1.0 - fz);
                                if (wk == 0.0) continue;
                                aligned += wk * at(apply(toIndex, apply(refToWorld, c.offsetBy(ix, iy, iz).asVec3d())));
                            }
                        }
                        if (original == double(bg) && aligned == double(bg)) continue;
                        const double e = kLabel ? (original != aligned ? 1.0 : 0.0) : std::abs(original - aligned) / range;
                        acc.sum += e;
                        acc.max = std::max(acc.max, e);
                        ++acc.n;
                    }
                }
            }
            return acc;
        },
        [](Sum a, const Sum& b) { a.add(b); return a; });
}

} // namespace

std::vector<AlignmentError> alignmentError(const Study& study, const std::string& reference, const Camera& camera,
                                           double step)
{
    const Modality& ref = study.at(reference);
    const openvdb::Mat4d refIndexToWorld = indexToWorldOf(*ref.grid());
    std::vector<AlignmentError> out;
    for (const Modality& m : study.modalities()) {
        if (m.name() == reference || m.voxelClass() == VoxelClass::Colour) continue;
        const auto [lo, hi] = m.valueRange();
        const double range = hi > lo ? hi - lo : 1.0;
        const Sum s = m.voxelClass() == VoxelClass::Label
            ? measure(*m.gridAs<openvdb::Int32Grid>(), m.fieldOfView(), range, refIndexToWorld, camera, step)
            : measure(*m.gridAs<openvdb::FloatGrid>(), m.fieldOfView(), range, refIndexToWorld, camera, step);
        AlignmentError e;
        e.modality = m.name();
        e.samples = s.n;
        e.meanRelative = s.n ? s.sum / double(s.n) : 0.0;
        e.maxRelative = s.max;
        out.push_back(e);
    }
    return out;
}

} // namespace sparse::pipeline
