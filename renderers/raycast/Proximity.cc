#include "Proximity.h"

#include <sparse/Sampling.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace sparse::raycast {

namespace {

openvdb::Coord leafOf(const openvdb::Vec3d& p)
{
    return openvdb::Coord(floorToInt(0.125 * p.x()), floorToInt(0.125 * p.y()), floorToInt(0.125 * p.z()));
}

/// One pass of the separable chessboard distance transform along the line @a line (stride
/// @a stride, @a n cells): d(i) = min over j of max(|i - j|, d(j)).
void chessboardPass(std::uint8_t* line, size_t stride, int n, std::vector<std::uint8_t>& scratch)
{
    scratch.resize(size_t(n));
    for (int i = 0; i < n; ++i) scratch[size_t(i)] = line[size_t(i) * stride];
    for (int i = 0; i < n; ++i) {
        int best = scratch[size_t(i)];
        for (int r = 1; r < best; ++r) {
            if (i - r >= 0) best = std::min(best, std::max(r, int(scratch[size_t(i - r)])));
            if (i + r < n) best = std::min(best, std::max(r, int(scratch[size_t(i + r)])));
        }
        line[size_t(i) * stride] = std::uint8_t(best);
    }
}

} // namespace

LeafProximity::LeafProximity(const std::vector<openvdb::Coord>& leafOrigins, size_t maxCells)
{
    if (leafOrigins.empty()) return;
    openvdb::Coord lo(std::numeric_limits<int>::max()), hi(std::numeric_limits<int>::min());
    for (const openvdb::Coord& o : leafOrigins) {
        const openvdb::Coord l(o.x() >> 3, o.y() >> 3, o.z() >> 3);
        lo.minComponent(l);
        hi.maxComponent(l);
    }
    const openvdb::Coord dim = hi - lo + openvdb::Coord(1);
    const double cells = double(dim.x()) * double(dim.y()) * double(dim.z());
    if (cells > double(maxCells)) return;
    mMin = lo;
    mDim = dim;
    mDist.assign(size_t(cells), 255);
    const size_t sy = size_t(dim.z()), sx = size_t(dim.y()) * sy;
    for (const openvdb::Coord& o : leafOrigins) {
        const openvdb::Coord l = openvdb::Coord(o.x() >> 3, o.y() >> 3, o.z() >> 3) - lo;
        mDist[size_t(l.x()) * sx + size_t(l.y()) * sy + size_t(l.z())] = 0;
    }
    std::vector<std::uint8_t> scratch;
    for (int x = 0; x < dim.x(); ++x) for (int y = 0; y < dim.y(); ++y)
        chessboardPass(&mDist[size_t(x) * sx + size_t(y) * sy], 1, dim.z(), scratch);
    for (int x = 0; x < dim.x(); ++x) for (int z = 0; z < dim.z(); ++z)
        chessboardPass(&mDist[size_t(x) * sx + size_t(z)], sy, dim.y(), scratch);
    for (int y = 0; y < dim.y(); ++y) for (int z = 0; z < dim.z(); ++z)
        chessboardPass(&mDist[size_t(y) * sy + size_t(z)], sx, dim.x(), scratch);
}

LeafProximity::LeafProximity(StoredModel& in)
{
    const openvdb::Coord lo = *in.read<openvdb::Coord>(), dim = *in.read<openvdb::Coord>();
    const std::uint64_t n = *in.read<std::uint64_t>();
    const double cells = double(dim.x()) * double(dim.y()) * double(dim.z());
    if (n != 0 && (dim.x() <= 0 || dim.y() <= 0 || dim.z() <= 0 || double(n) != cells)) {
        throw FormatError("stored proximity: " + std::to_string(n) + " distances for a box of " + std::to_string(dim.x()) + " x " +
                          std::to_string(dim.y()) + " x " + std::to_string(dim.z()) + " leaves");
    }
    const std::uint8_t* d = in.read<std::uint8_t>(size_t(n));
    mMin = lo;
    mDim = dim;
    mDist.assign(d, d + n);
}

void LeafProximity::save(ModelWriter& out) const
{
    out.write(&mMin);
    out.write(&mDim);
    out.value(std::uint64_t(mDist.size()));
    out.write(mDist.data(), mDist.size());
}

bool LeafProximity::advance(const RayT& ray, double& t) const
{
    if (mDist.empty()) return true;
    // Enter the box of the leaves first.
    RayT r = ray;
    r.setTimes(t, std::numeric_limits<double>::max());
    const openvdb::Vec3d boxMin = 8.0 * mMin.asVec3d(), boxMax = 8.0 * (mMin + mDim).asVec3d();
    if (!r.clip(openvdb::BBoxd(boxMin, boxMax))) return false;
    t = r.t0();
    openvdb::Coord leaf = leafOf(ray(t)) - mMin;
    leaf.maxComponent(openvdb::Coord(0));
    leaf.minComponent(mDim - openvdb::Coord(1));
    const size_t sy = size_t(mDim.z()), sx = size_t(mDim.y()) * sy;
    const int maxSteps = 4 * (mDim.x() + mDim.y() + mDim.z());
    for (int step = 0; step < maxSteps; ++step) {
        const int d = mDist[size_t(leaf.x()) * sx + size_t(leaf.y()) * sy + size_t(leaf.z())];
        if (d == 0) return true;
        // The cube of leaves leaf - (d - 1) .. leaf + (d - 1) is empty: leave it.
        double exit = std::numeric_limits<double>::max();
        int axis = -1;
        for (int a = 0; a < 3; ++a) {
            const double dir = ray.dir()[a];
            if (dir == 0.0) continue;
            const int bound = dir > 0.0 ? leaf[a] + d : leaf[a] - (d - 1);
            const double ta = (8.0 * double(bound + mMin[a]) - ray.eye()[a]) * ray.invDir()[a];
            if (ta < exit) {
                exit = ta;
                axis = a;
            }
        }
        if (axis < 0) return false;
        t = std::max(t, exit);
        openvdb::Coord next = leafOf(ray(t)) - mMin;
        // The exit axis is known exactly; the others are where the point lies, and never
        // behind the cube (rounding at a face).
        for (int a = 0; a < 3; ++a) {
            if (a == axis) next[a] = ray.dir()[a] > 0.0 ? leaf[a] + d : leaf[a] - d;
            else if (ray.dir()[a] > 0.0) next[a] = std::max(next[a], leaf[a] - (d - 1));
            else if (ray.dir()[a] < 0.0) next[a] = std::min(next[a], leaf[a] + (d - 1));
            else next[a] = leaf[a];
        }
        if (unsigned(next.x()) >= unsigned(mDim.x()) || unsigned(next.y()) >= unsigned(mDim.y()) ||
            unsigned(next.z()) >= unsigned(mDim.z())) {
            return false;
        }
        leaf = next;
    }
    return true;  // no verdict: let the intersector march from here
}

} // namespace sparse::raycast
