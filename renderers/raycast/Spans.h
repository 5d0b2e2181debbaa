/// @file raycast/Spans.h
/// @brief Where a ray has something to sample: the spans of a boolean mask of leaves found
/// by OpenVDB's VolumeRayIntersector, marched in growing windows, with leaps over empty
/// leaves before the first span (proximity clouds) and over absent leaves inside spans.
#pragma once

#include "Proximity.h"

#include <sparse/Camera.h>

#include <openvdb/openvdb.h>
#include <openvdb/tools/RayIntersector.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <vector>

namespace sparse::raycast::detail {

using RayT = openvdb::math::Ray<double>;

/// Leaf-level HDDA over a boolean mask of the leaves worth sampling. (Marching internal nodes
/// and leaping over absent leaves in the sample loop instead measured 20% slower on Colin27.)
using Intersector = openvdb::tools::VolumeRayIntersector<openvdb::BoolGrid, 0, RayT>;

/// @brief The spans a ray crosses in a boolean mask of leaves, and how far it may leap to the
/// first. VolumeRayIntersector only takes grids with uniform voxels, but scans are often
/// anisotropic or oblique. It marches in index space, so the mask has a unit transform and
/// the rays are mapped to its index space here. The index ray keeps the world direction's
/// length, so its parameter t stays the world distance.
struct Spans
{
    openvdb::Mat4d worldToIndex;  ///< column convention
    openvdb::BoolGrid::Ptr mask;
    std::unique_ptr<Intersector> intersector;
    std::unique_ptr<LeafProximity> proximity;  ///< of the mask's leaves

    /// Use @a leaves (in the index space of worldToIndex); false if it is empty.
    bool set(openvdb::BoolGrid::Ptr leaves);

    /// @brief Spans over leaves whose voxels are all on (unionLeaves()) as saveAllOn() wrote
    /// them: the leaves' origins and the proximity cloud, so neither is found again.
    /// @throw FormatError for origins that are not leaves'.
    void loadAllOn(StoredModel& in);
    /// Write the mask's leaf origins (into @a origins, which must outlive @a out's storing)
    /// and the proximity cloud.
    void saveAllOn(ModelWriter& out, std::vector<openvdb::Coord>& origins) const;

    RayT indexRay(const openvdb::Vec3d& o, const openvdb::Vec3d& d) const
    {
        const openvdb::Vec4d oi = worldToIndex * openvdb::Vec4d(o.x(), o.y(), o.z(), 1.0);
        const openvdb::Vec4d di = worldToIndex * openvdb::Vec4d(d.x(), d.y(), d.z(), 0.0);
        return RayT(openvdb::Vec3d(oi.x(), oi.y(), oi.z()), openvdb::Vec3d(di.x(), di.y(), di.z()), 0.0);
    }

    /// Where the index ray @a ray may start marching: past the empty leaves before the first
    /// mask leaf it can meet (the intersector takes it from just before there, so its spans
    /// are the same as from the eye). < 0: it meets none.
    double start(const RayT& ray) const
    {
        double t = 0.0;
        return proximity->advance(ray, t) ? std::max(0.0, t - 1e-3) : -1.0;
    }
};

/// @brief Per tile of @a tile x @a tile pixels of @a camera's image (row by row), whether a
/// pixel's ray there can meet the box of one of @a mask's leaves (in the index space of
/// @a indexToWorld): each box's eight corners projected, two pixels wider on each side. Empty
/// (every tile) where a box reaches behind the eye or the mask has more than @a maxLeaves
/// leaves. Rays of other tiles meet no span.
std::vector<std::uint8_t> tilesReaching(const openvdb::BoolGrid& mask, const openvdb::Mat4d& indexToWorld, const Camera& camera,
                                        int tile, size_t maxLeaves = 200000);

/// Ray parameter where @a ray leaves the 8^3 block at @a origin.
inline double blockExit(const RayT& ray, const openvdb::Coord& origin)
{
    double t = HUGE_VAL;
    for (int a = 0; a < 3; ++a) {
        const double d = ray.dir()[a];
        if (d == 0.0) continue;
        const double bound = origin[a] + (d > 0.0 ? 8.0 : 0.0);
        t = std::min(t, (bound - ray.eye()[a]) * ray.invDir()[a]);
    }
    return t;
}

/// Leaps over an absent leaf: moves the lattice index @a k to the last sample inside the
/// block at @a origin, so that the loop's next step lands past it.
inline void leapBlock(const RayT& ray, const openvdb::Coord& origin, double step, double& k)
{
    k = std::max(k, std::ceil(blockExit(ray, origin) / step) - 1.0);
}

/// @brief The spans of a ray from @a start, marched in windows of growing length.
///
/// The intersector reports a span only once it has marched to the span's end, so a ray that
/// terminates early in a long span (the chord of a head) would pay for marching all of it.
/// Windows split spans at their ends; the sample lattice is fixed to the eye, so the samples
/// do not change (the caller skips lattice points it has taken).
class SpanWindows
{
public:
    SpanWindows(Intersector& inter, const RayT& ray, double start, double window)
        : mInter(inter), mRay(ray), mWindow(window)
    {
        RayT r = ray;
        r.setTimes(start, std::numeric_limits<double>::max());
        const openvdb::CoordBBox& b = inter.bbox();
        if (r.clip(openvdb::BBoxd(b.min().asVec3d(), b.max().asVec3d()))) {
            mFrom = r.t0();
            mEnd = r.t1();
        }
    }

    bool next(double& t0, double& t1)
    {
        for (;;) {
            if (mOpen && mInter.march(t0, t1)) return true;
            mOpen = false;
            if (!(mFrom < mEnd)) return false;
            const double to = std::min(mEnd, mFrom + mWindow);
            RayT w = mRay;
            w.setTimes(mFrom, to);
            mOpen = mInter.setIndexRay(w);
            mFrom = to;
            mWindow *= 2.0;
        }
    }

private:
    Intersector& mInter;
    RayT mRay;
    double mWindow, mFrom = 0.0, mEnd = -1.0;
    bool mOpen = false;
};

} // namespace sparse::raycast::detail
