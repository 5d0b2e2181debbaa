/// @file pipeline/Clip.h
/// @brief Cutaways: crop boxes and clip planes in world space, and where a sample has data.
/// A sample outside an input's field of view or cut away from it reads "no data" (see
/// ResolvedInput::field and ResolvedInput::clips): it is empty, never classified.
#pragma once

#include <openvdb/openvdb.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace sparse::pipeline {

/// @brief A convex region of world space, the intersection of half-spaces n.p + d >= 0 (a
/// crop box is six of them), that a cutaway keeps, or cuts away when @c invert is set.
struct ClipRegion
{
    std::vector<openvdb::Vec4d> planes;  ///< (n, d): the region is where n.p + d >= 0 for all
    bool invert = false;                 ///< cut the region away instead of keeping it

    /// Add the plane through @a point whose normal @a normal points into the region.
    void addPlane(const openvdb::Vec3d& point, const openvdb::Vec3d& normal)
    {
        const openvdb::Vec3d n = normal.unit();
        planes.emplace_back(n.x(), n.y(), n.z(), -n.dot(point));
    }
    /// Add the six planes of the box [@a lo, @a hi].
    void addBox(const openvdb::Vec3d& lo, const openvdb::Vec3d& hi)
    {
        for (int a = 0; a < 3; ++a) {
            openvdb::Vec3d n(0.0);
            n[a] = 1.0;
            addPlane(lo, n);
            addPlane(hi, -n);
        }
    }

    bool inside(const openvdb::Vec3d& p) const
    {
        for (const openvdb::Vec4d& q : planes) {
            if (q.x() * p.x() + q.y() * p.y() + q.z() * p.z() + q.w() < 0.0) return false;
        }
        return true;
    }
    /// Whether the cutaway keeps world point @a p.
    bool keeps(const openvdb::Vec3d& p) const { return inside(p) != invert; }

    /// @brief The parameters [@a t0, @a t1] where the ray @a o + t @a d lies in the region
    /// (t0 > t1: it misses it).
    void interval(const openvdb::Vec3d& o, const openvdb::Vec3d& d, double& t0, double& t1) const
    {
        t0 = -HUGE_VAL;
        t1 = HUGE_VAL;
        for (const openvdb::Vec4d& q : planes) {
            const double a = q.x() * d.x() + q.y() * d.y() + q.z() * d.z();
            const double b = q.x() * o.x() + q.y() * o.y() + q.z() * o.z() + q.w();
            if (a == 0.0) {
                if (b < 0.0) { t0 = HUGE_VAL; t1 = -HUGE_VAL; return; }
                continue;
            }
            const double t = -b / a;
            if (a > 0.0) t0 = std::max(t0, t);
            else t1 = std::min(t1, t);
        }
    }

    /// @brief Whether the cutaway removes all of the convex hull of @a corners (eight
    /// points), conservatively: false where unsure.
    bool cutsAway(const openvdb::Vec3d* corners) const
    {
        if (invert) {
            for (int i = 0; i < 8; ++i) if (!inside(corners[i])) return false;
            return true;  // a convex region holding all corners holds their hull
        }
        for (const openvdb::Vec4d& q : planes) {
            bool allOut = true;
            for (int i = 0; i < 8 && allOut; ++i) {
                allOut = q.x() * corners[i].x() + q.y() * corners[i].y() + q.z() * corners[i].z() + q.w() < 0.0;
            }
            if (allOut) return true;
        }
        return false;
    }

    bool operator==(const ClipRegion& o) const { return invert == o.invert && planes == o.planes; }
    bool operator!=(const ClipRegion& o) const { return !(*this == o); }
};

/// A set of cutaways (the scene's and an input's own): a point is kept where all keep it.
using Clipping = std::vector<ClipRegion>;

inline bool keeps(const Clipping& clips, const openvdb::Vec3d& p)
{
    return std::all_of(clips.begin(), clips.end(), [&](const ClipRegion& r) { return r.keeps(p); });
}

/// Whether @a clips remove all of the hull of the eight @a corners (conservatively).
inline bool cutsAway(const Clipping& clips, const openvdb::Vec3d* corners)
{
    return std::any_of(clips.begin(), clips.end(), [&](const ClipRegion& r) { return r.cutsAway(corners); });
}

/// @brief A clipping along one ray: per region the interval the ray spends inside it, and
/// the hull of the parameters any sample can be kept at.
struct RayClip
{
    static constexpr int kMax = 4;
    double t0[kMax], t1[kMax];
    bool invert[kMax];
    int count = 0;
    double lo = -HUGE_VAL, hi = HUGE_VAL;  ///< kept samples lie in [lo, hi]

    RayClip() = default;
    /// @a clips (at most kMax regions) along the world ray @a o + t @a d.
    RayClip(const Clipping& clips, const openvdb::Vec3d& o, const openvdb::Vec3d& d)
    {
        for (const ClipRegion& r : clips) {
            if (count == kMax) break;
            r.interval(o, d, t0[count], t1[count]);
            invert[count] = r.invert;
            if (!r.invert) {
                lo = std::max(lo, t0[count]);
                hi = std::min(hi, t1[count]);
            }
            ++count;
        }
    }
    /// Whether the sample at parameter @a t is kept.
    bool keeps(double t) const
    {
        for (int i = 0; i < count; ++i) {
            if ((t >= t0[i] && t <= t1[i]) == invert[i]) return false;
        }
        return true;
    }
    bool empty() const { return count == 0; }
};

} // namespace sparse::pipeline
