#include <sparse/raycast/Raycaster.h>

#include "Bricks.h"
#include "Proximity.h"

#include <sparse/Exceptions.h>
#include <sparse/Gradient.h>
#include <sparse/Lighting.h>
#include <sparse/RenderSession.h>
#include <sparse/Sampling.h>

#include <openvdb/tools/RayIntersector.h>
#include <openvdb/tree/LeafManager.h>

#include <tbb/blocked_range.h>
#include <tbb/blocked_range2d.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <optional>
#include <sstream>
#include <type_traits>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace sparse::raycast {

namespace {

using RayT = openvdb::math::Ray<double>;
constexpr int kTile = 16;

double seconds(std::chrono::steady_clock::time_point since)
{
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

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
    bool set(openvdb::BoolGrid::Ptr leaves)
    {
        mask = std::move(leaves);
        intersector.reset();
        proximity.reset();
        if (mask->tree().empty()) return false;
        intersector = std::make_unique<Intersector>(*mask, 0);
        std::vector<openvdb::Coord> origins;
        for (auto leaf = mask->tree().cbeginLeaf(); leaf; ++leaf) origins.push_back(leaf->origin());
        proximity = std::make_unique<LeafProximity>(origins);
        return true;
    }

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

/// What the sample loop reads of one modality, scalar or label: bricks, the cells worth
/// sampling and the spans of the leaves that hold them.
struct VolumeBase
{
    /// Value (scalars) or label id (labels) and world gradient in padded bricks, and per
    /// brick the cells worth sampling (where a sample can be visible).
    std::unique_ptr<Bricks> bricks;
    std::vector<Bricks::CellMask> visible;
    openvdb::Mat4d indexToWorld;  ///< column convention
    double finestVoxel = 1.0;
    Spans spans;  ///< of the leaves holding visible cells

protected:
    /// Sample only the cells of @a masks (per brick); false if there are none.
    bool setVisible(std::vector<Bricks::CellMask> masks)
    {
        visible = std::move(masks);
        auto leaves = openvdb::BoolGrid::create(false);
        for (size_t i = 0; i < bricks->size(); ++i) {
            if (visible[i].isOff()) continue;
            auto* leaf = new openvdb::BoolTree::LeafNodeType(bricks->brick(i).origin, false);
            leaf->getValueMask() = visible[i];
            leaves->tree().addLeaf(leaf);
        }
        return spans.set(leaves);
    }
};

/// Everything about one modality that does not change with the camera.
template<typename GridT>
struct Volume : VolumeBase
{
    typename GridT::ConstPtr grid;      ///< the modality's grid, in its own transform
    openvdb::CoordBBox field;

    Volume(typename GridT::ConstPtr g, const openvdb::CoordBBox& fieldBox)
        : grid(std::move(g)), field(fieldBox)
    {
        indexToWorld = grid->transform().baseMap()->getAffineMap()->getMat4().transpose();
        spans.worldToIndex = indexToWorld.inverse();
        const openvdb::Vec3d vs = grid->voxelSize();
        finestVoxel = std::min(vs.x(), std::min(vs.y(), vs.z()));
        bricks = std::make_unique<Bricks>(*grid, *worldGradient(*grid));
    }

    /// @brief Scalar grids: restrict sampling to where a sample can reach @a threshold
    /// (empty-space leaping inside the active region: for a transfer function, whatever lies
    /// below its first opaque value is empty). A cell is sampled when the largest of its
    /// eight corners reaches the threshold. -inf: every cell near an active voxel.
    /// @return false if nothing is left to sample.
    bool setSpanThreshold(double threshold)
    {
        static_assert(std::is_same_v<GridT, openvdb::FloatGrid>);
        if (spans.intersector && threshold == mThreshold) return true;
        mThreshold = threshold;
        return setVisible(threshold == HUGE_VAL ? std::vector<Bricks::CellMask>(bricks->size())
                                                : bricks->cellsReaching(threshold));
    }

    /// Label grids: sample only the cells with a corner whose id is @a visible.
    /// @return false if nothing is left to sample.
    bool setVisibleLabels(const std::function<bool(int)>& isVisible)
    {
        static_assert(std::is_same_v<GridT, openvdb::Int32Grid>);
        std::vector<char> key;
        for (int id : bricks->labels()) key.push_back(isVisible(id));
        if (spans.intersector && key == mVisibleIds) return true;
        mVisibleIds = std::move(key);
        return setVisible(bricks->cellsWithLabels(isVisible));
    }

private:
    double mThreshold = std::numeric_limits<double>::quiet_NaN();  ///< of the current spans
    std::vector<char> mVisibleIds;                                  ///< of the current spans
};

/// Per-frame constants of the sample loop.
struct Frame
{
    Camera camera;
    ShadingLights lights;
    RaycastSettings settings;
    double step = 0.5;                   ///< world step (mm)
    double window = 32.0;                ///< first span window (mm; SpanWindows, 32 voxels measured best)
    float stepOverUnit = 0.5f;           ///< step / opacity unit length
    float surfaceLo = 0, surfaceHi = 1;  ///< absolute gradient magnitudes per mm
    float surfaceScale = 1;              ///< 1 / (surfaceHi - surfaceLo)

    void setSurface(float lo, float hi)
    {
        surfaceLo = lo;
        surfaceHi = hi;
        surfaceScale = hi > lo ? 1.0f / (hi - lo) : 0.0f;
    }
    /// surfaceWeight(gm, surfaceLo, surfaceHi) for gm > surfaceLo, without a division.
    float surfaceWeight(float gm) const
    {
        if (gm >= surfaceHi) return 1.0f;
        const float t = (gm - surfaceLo) * surfaceScale;
        return t * t * (3.0f - 2.0f * t);
    }
    float valueLo = 0, valueHi = 1;      ///< window for the grey of projections
    /// Opacity of each 1D transfer-function table entry corrected for this frame's step
    /// (one pow per entry per frame instead of one per sample).
    std::vector<float> stepAlpha;
    /// correctOpacity(a, stepOverUnit) at a = i / kOpacitySteps, for stepOpacity().
    static constexpr int kOpacitySteps = 1024;
    std::vector<float> opacityTable;

    /// Opacity @a a corrected for the step, from the table (linear between entries: within
    /// 1e-6 for a <= 0.9), so that fused samples, whose materials are mixed per sample, do
    /// not pay a pow each.
#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline float stepOpacity(float a) const
    {
        if (a <= 0.0f) return 0.0f;
        if (a >= 1.0f) return 1.0f;
        const float x = a * float(kOpacitySteps);
        const int i = int(x);
        const float t = x - float(i);
        return opacityTable[size_t(i)] + t * (opacityTable[size_t(i) + 1] - opacityTable[size_t(i)]);
    }
};

/// What one ray produced.
struct RayResult
{
    openvdb::Vec4s rgba{0.0f};
    float depth = std::numeric_limits<float>::infinity();
    float value = std::numeric_limits<float>::quiet_NaN();
    std::uint64_t samples = 0;
    std::uint64_t replayed = 0;  ///< of them, re-fused from a ray record
};

enum class CellState { kNoLeaf, kOff, kOn };

/// Ray parameter where @a ray leaves the 8^3 block at @a origin.
double blockExit(const RayT& ray, const openvdb::Coord& origin)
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

/// Finds the brick and visibility of a cell, with the current brick cached.
class BrickCursor
{
public:
    BrickCursor(const Bricks& bricks, const std::vector<Bricks::CellMask>& visible)
        : mBricks(&bricks), mVisible(&visible) {}

#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline CellState state(const openvdb::Coord& c)
    {
        const openvdb::Coord origin = c & ~7;
        if (origin != mOrigin || !mValid) {
            mBrick = mBricks->find(c);
            if (mBrick) mMask = &(*mVisible)[mBricks->indexOf(mBrick)];
            mOrigin = origin;
            mValid = true;
        }
        if (!mBrick) return CellState::kNoLeaf;
        return mMask->isOn(openvdb::Index(((c.x() & 7) << 6) | ((c.y() & 7) << 3) | (c.z() & 7))) ? CellState::kOn
                                                                                                 : CellState::kOff;
    }
    const openvdb::Coord& origin() const { return mOrigin; }

    /// (gradient, value) in the cell of the last state() call, which must have been kOn.
#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline openvdb::Vec4s trilinear(const openvdb::Coord& c, float fx, float fy, float fz) const
    {
        return mBricks->trilinear(*mBrick, c.x() & 7, c.y() & 7, c.z() & 7, fx, fy, fz);
    }

    /// Index of the brick of the last state() call (not kNoLeaf).
    size_t index() const { return mBricks->indexOf(mBrick); }

    /// Label bricks: the nearest id in the cell of the last state() call (not kNoLeaf).
    int nearestLabel(const openvdb::Coord& c, float fx, float fy, float fz) const
    {
        return mBricks->nearestLabel(*mBrick, c.x() & 7, c.y() & 7, c.z() & 7, fx, fy, fz);
    }

private:
    const Bricks* mBricks;
    const std::vector<Bricks::CellMask>* mVisible;
    const Bricks::Brick* mBrick = nullptr;
    const Bricks::CellMask* mMask = nullptr;
    openvdb::Coord mOrigin{0};
    bool mValid = false;
};

/// Per-task state: intersector copy (shares the master's tree) and cached readers. Cells
/// are read from the bricks; invisible cells are skipped.
template<typename GridT>
struct TaskState
{
    Intersector inter;
    LeafCachedSampler<typename GridT::TreeType> sampler;  ///< exact values, for projections
    BrickCursor cursor;
    explicit TaskState(const Volume<GridT>& v)
        : inter(*v.spans.intersector), sampler(v.grid->tree()), cursor(*v.bricks, v.visible) {}

    /// Whether to skip the sample in the cell @a c (leaping over an absent brick).
#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline bool skip(const RayT& ray, const openvdb::Coord& c, double step, double& k)
    {
        const CellState st = cursor.state(c);
        if (st == CellState::kOn) return false;
        if (st == CellState::kNoLeaf) leapBlock(ray, cursor.origin(), step, k);
        return true;
    }
};

/// A sample position split into its cell and the fractions inside it. Single precision:
/// index coordinates stay far below 2^24, and float floors and products are cheaper in the
/// sample loop.
struct Cell
{
    openvdb::Coord c;
    float fx = 0, fy = 0, fz = 0;
    Cell() = default;
    explicit Cell(const openvdb::Vec3s& p)
    {
        const int x = floorToInt(p.x()), y = floorToInt(p.y()), z = floorToInt(p.z());
        c = openvdb::Coord{x, y, z};
        fx = p.x() - float(x);
        fy = p.y() - float(y);
        fz = p.z() - float(z);
    }
};

/// @brief The spans of a ray from @a start, marched in windows of growing length.
///
/// The intersector reports a span only once it has marched to the span's end, so a ray that
/// terminates early in a long span (the chord of a head) would pay for marching all of it.
/// Windows split spans at their ends; the sample lattice is fixed to the eye, so the samples
/// do not change (the caller skips lattice points it has taken).
template<typename IntersectorT>
class SpanWindows
{
public:
    SpanWindows(IntersectorT& inter, const RayT& ray, double start, double window)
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
    IntersectorT& mInter;
    RayT mRay;
    double mWindow, mFrom = 0.0, mEnd = -1.0;
    bool mOpen = false;
};

/// Front-to-back composition, equation (2), with early ray termination.
struct Accumulator
{
    openvdb::Vec3s rgb{0.0f};
    float alpha = 0.0f;

    /// Add a sample of colour @a c and step opacity @a a at @a t (recording the depth where
    /// the opacity passes the threshold); true once the ray may stop (then @a r is final).
#if defined(__GNUC__)
    __attribute__((always_inline))
#endif
    inline bool add(const openvdb::Vec3s& c, float a, double t, const RaycastSettings& s, RayResult& r)
    {
        const float wgt = (1.0f - alpha) * a;
        rgb += wgt * c;
        const float before = alpha;
        alpha += wgt;
        if (before < s.depthThreshold && alpha >= s.depthThreshold) r.depth = float(t);
        if (alpha < s.earlyTermination) return false;
        finish(r);
        return true;
    }
    void finish(RayResult& r) const { r.rgba = openvdb::Vec4s(rgb[0], rgb[1], rgb[2], alpha); }
};

enum class ClassKind { Tf1, Tf2, Labels };

/// Front-to-back composition of one ray, equation (2). Templated on the classification and
/// shading so the sample loop has no per-sample dispatch.
template<typename GridT, ClassKind K, bool Shade>
RayResult composite(TaskState<GridT>& ts, const Classifier& cls, const Frame& f, const RayT& ray, double start,
                    const openvdb::Vec3d& worldDir)
{
    RayResult r;
    Accumulator acc;
    const openvdb::Vec3s toEye = -openvdb::Vec3s(worldDir);
    const openvdb::Vec3s eye(ray.eye()), dir(ray.dir());
    SpanWindows<Intersector> spans(ts.inter, ray, start, f.window);
    double t0, t1, k = -HUGE_VAL;
    while (spans.next(t0, t1)) {
        // Samples sit on a lattice fixed to the ray origin, so spans never shift them; k
        // carries over so that a lattice point on a window's end is not taken twice.
        for (k = std::max(k, std::ceil(t0 / f.step)); k * f.step <= t1; k += 1.0) {
            const double t = k * f.step;
            const openvdb::Vec3s ps = eye + dir * float(t);
            const Cell cell(ps);
            if (ts.skip(ray, cell.c, f.step, k)) continue;
            const Material* mat = nullptr;
            Material mat2;
            float a = 0.0f;
            openvdb::Vec3s g(0.0f);
            if constexpr (K == ClassKind::Labels) {
                ++r.samples;
                mat = &cls.labels.classify(ts.cursor.nearestLabel(cell.c, cell.fx, cell.fy, cell.fz));
                if (mat->alpha <= 0.0f) continue;
                a = correctOpacity(mat->alpha, f.stepOverUnit);
                if constexpr (Shade) {
                    const openvdb::Vec4s vg = ts.cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
                    g = openvdb::Vec3s(vg[0], vg[1], vg[2]);
                }
            } else if constexpr (K == ClassKind::Tf1) {
                ++r.samples;
                int index;
                const openvdb::Vec4s vg = ts.cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
                index = cls.tf1.tableIndex(vg[3]);
                if constexpr (Shade) g = openvdb::Vec3s(vg[0], vg[1], vg[2]);
                a = f.stepAlpha[size_t(index)];
                if (a <= 0.0f) continue;  // empty: no shading
                mat = &cls.tf1.tableEntry(index);
            } else {
                ++r.samples;
                const openvdb::Vec4s vg = ts.cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
                const float v = vg[3];
                g = openvdb::Vec3s(vg[0], vg[1], vg[2]);
                mat2 = cls.tf2.classify(v, g.length());
                if (mat2.alpha <= 0.0f) continue;
                mat = &mat2;
                a = correctOpacity(mat2.alpha, f.stepOverUnit);
            }
            openvdb::Vec3s c = mat->emission;
            if constexpr (Shade) {
                const float gm = g.length();
                const float w = surfaceWeight(gm, f.surfaceLo, f.surfaceHi);
                if (w > 0.0f) {
                    const openvdb::Vec3s pw = f.lights.anyPoint ? openvdb::Vec3s(f.camera.eye() + t * worldDir)
                                                                : openvdb::Vec3s(0.0f);
                    c = shadeSurface(*mat, g / gm, toEye, pw, f.lights, w);
                }
            }
            if (acc.add(c, a, t, f.settings, r)) return r;
        }
    }
    acc.finish(r);
    return r;
}

/// Maximum, minimum or average intensity projection of one ray. The projected value goes to
/// the image's value channel, and as grey (windowed on the value range) to RGB.
template<typename GridT, BlendMode B>
RayResult project(TaskState<GridT>& ts, const Volume<GridT>& vol, const Frame& f, const RayT& ray, double start)
{
    RayResult r;
    RayT spans = ray;
    spans.setMinTime(start);
    if (!ts.inter.setIndexRay(spans)) return r;
    // The average runs over the whole length inside the field of view: skipped empty space
    // counts as background, as in a radiograph.
    double fovT0 = -HUGE_VAL, fovT1 = HUGE_VAL;
    if constexpr (B == BlendMode::Average) {
        RayT fov = ray;
        const openvdb::BBoxd box(vol.field.min().asVec3d() - openvdb::Vec3d(0.5),
                                 vol.field.max().asVec3d() + openvdb::Vec3d(0.5));
        if (!fov.clip(box)) return r;
        fovT0 = fov.t0();
        fovT1 = fov.t1();
    }
    double best = B == BlendMode::Maximum ? -HUGE_VAL : HUGE_VAL, sum = 0.0, bestT = 0.0;
    double t0, t1;
    while (ts.inter.march(t0, t1)) {
        t0 = std::max(t0, fovT0);
        t1 = std::min(t1, fovT1);
        for (double k = std::ceil(t0 / f.step); k * f.step <= t1; k += 1.0) {
            const double t = k * f.step;
            const openvdb::Vec3d p = ray(t);
            const Cell cell{openvdb::Vec3s(p)};
            if (ts.skip(ray, cell.c, f.step, k)) continue;
            // The minimum of empty space is the background: look inside the data only.
            if (B == BlendMode::Minimum && !ts.sampler.cellActive(p)) continue;
            const double v = double(ts.sampler.trilinear(cell.c, cell.fx, cell.fy, cell.fz));
            ++r.samples;
            if constexpr (B == BlendMode::Average) {
                sum += v;
            } else if (B == BlendMode::Maximum ? v > best : v < best) {
                best = v;
                bestT = t;
            }
        }
    }
    if (r.samples == 0) return r;
    double value = best;
    if constexpr (B == BlendMode::Average) {
        const double total = std::max(double(r.samples),
                                      std::floor(fovT1 / f.step) - std::ceil(fovT0 / f.step) + 1.0);
        value = (sum + (total - double(r.samples)) * double(vol.grid->background())) / total;
    } else {
        r.depth = float(bestT);
    }
    const float grey = std::min(1.0f, std::max(0.0f, (float(value) - f.valueLo) / (f.valueHi - f.valueLo)));
    r.rgba = openvdb::Vec4s(grey, grey, grey, 1.0f);
    r.value = float(value);
    return r;
}

/// @brief Render every pixel of @a image: @a pixel(TaskT&, x, y) returns its RayResult, with
/// one TaskT per thread from @a makeTask, kept across its tiles (caches stay warm; pixels do
/// not depend on them, so the image does not depend on the schedule).
template<typename TaskT, typename MakeFn, typename PixelFn>
void renderTiles(Image& image, bool threaded, RenderStats& stats, const ProgressFn& progress, const MakeFn& makeTask,
                 const PixelFn& pixel)
{
    const int w = image.width(), h = image.height();
    const int tilesX = (w + kTile - 1) / kTile, tilesY = (h + kTile - 1) / kTile;
    std::atomic<std::uint64_t> samples{0}, replayed{0}, hits{0};
    std::atomic<int> done{0};
    std::mutex progressMutex;
    tbb::enumerable_thread_specific<std::unique_ptr<TaskT>> states;
    auto tile = [&](int tx, int ty) {
        auto& state = states.local();
        if (!state) state = makeTask();
        std::uint64_t localSamples = 0, localReplayed = 0, localHits = 0;
        for (int y = ty * kTile; y < std::min(h, (ty + 1) * kTile); ++y) {
            for (int x = tx * kTile; x < std::min(w, (tx + 1) * kTile); ++x) {
                const RayResult r = pixel(*state, x, y);
                localSamples += r.samples;
                localReplayed += r.replayed;
                localHits += r.samples > 0;
                image.rgba(x, y) = r.rgba;
                image.depth(x, y) = r.depth;
                image.value(x, y) = r.value;
            }
        }
        samples += localSamples;
        replayed += localReplayed;
        hits += localHits;
        if (progress) {
            const int n = ++done;
            std::lock_guard<std::mutex> lock(progressMutex);
            progress(double(n) / double(tilesX * tilesY));
        }
    };
    if (threaded) {
        tbb::parallel_for(tbb::blocked_range2d<int>(0, tilesY, 1, 0, tilesX, 1),
            [&](const tbb::blocked_range2d<int>& r) {
                for (int ty = r.rows().begin(); ty != r.rows().end(); ++ty)
                    for (int tx = r.cols().begin(); tx != r.cols().end(); ++tx) tile(tx, ty);
            },
            tbb::simple_partitioner());
    } else {
        for (int ty = 0; ty < tilesY; ++ty)
            for (int tx = 0; tx < tilesX; ++tx) tile(tx, ty);
    }
    stats.samples += samples;
    stats.replayed += replayed;
    stats.raysHit += hits;
    stats.rays += std::uint64_t(w) * std::uint64_t(h);
}

/// Render all pixels with @a rayFn (RayResult(TaskState&, const RayT&, double start, const Vec3d& dir)):
/// the index ray from the eye and where its first leaf can be.
template<typename GridT, typename RayFn>
void renderImage(const Volume<GridT>& vol, const Frame& f, bool threaded, Image& image, RenderStats& stats,
                 const ProgressFn& progress, const RayFn& rayFn)
{
    renderTiles<TaskState<GridT>>(image, threaded, stats, progress,
        [&] { return std::make_unique<TaskState<GridT>>(vol); },
        [&](TaskState<GridT>& ts, int x, int y) {
            openvdb::Vec3d o, d;
            f.camera.ray(x + 0.5, y + 0.5, o, d);
            const RayT ray = vol.spans.indexRay(o, d);
            const double start = vol.spans.start(ray);
            if (start < 0.0) return RayResult{};
            return rayFn(ts, ray, start, d);
        });
}

template<typename GridT>
void renderVolume(const Volume<GridT>& vol, const Classifier& cls, const Frame& f, ShadingModel shading,
                  bool threaded, Image& image, RenderStats& stats, const ProgressFn& progress)
{
    auto run = [&](auto fn) { renderImage(vol, f, threaded, image, stats, progress, fn); };
    const bool shade = shading == ShadingModel::SurfaceAndVolume;
    switch (f.settings.blend) {
    case BlendMode::Maximum:
        return run([&](TaskState<GridT>& ts, const RayT& r, double t, const openvdb::Vec3d&) { return project<GridT, BlendMode::Maximum>(ts, vol, f, r, t); });
    case BlendMode::Minimum:
        return run([&](TaskState<GridT>& ts, const RayT& r, double t, const openvdb::Vec3d&) { return project<GridT, BlendMode::Minimum>(ts, vol, f, r, t); });
    case BlendMode::Average:
        return run([&](TaskState<GridT>& ts, const RayT& r, double t, const openvdb::Vec3d&) { return project<GridT, BlendMode::Average>(ts, vol, f, r, t); });
    case BlendMode::Composite:
        break;
    }
#define SPARSE_COMPOSITE(KIND, SHADE) \
    return run([&](TaskState<GridT>& ts, const RayT& r, double t, const openvdb::Vec3d& d) { return composite<GridT, KIND, SHADE>(ts, cls, f, r, t, d); })
    if constexpr (std::is_same_v<GridT, openvdb::Int32Grid>) {
        if (shade) SPARSE_COMPOSITE(ClassKind::Labels, true);
        SPARSE_COMPOSITE(ClassKind::Labels, false);
    } else {
        if (cls.kind == Classifier::Kind::Function2D) {
            if (shade) SPARSE_COMPOSITE(ClassKind::Tf2, true);
            SPARSE_COMPOSITE(ClassKind::Tf2, false);
        }
        if (shade) SPARSE_COMPOSITE(ClassKind::Tf1, true);
        SPARSE_COMPOSITE(ClassKind::Tf1, false);
    }
#undef SPARSE_COMPOSITE
}


// ---------------------------------------------------------------------------------------
// Fused rendering of several modalities (DESIGN.md section 4).

/// One input of a fused render, ready for the sample loop.
struct FusedInput
{
    const VolumeBase* volume = nullptr;
    bool label = false;
    bool readable = false;  ///< has bricks (an empty modality has none)
    bool visible = false;   ///< has cells where it can be visible, and so spans
    bool needGradientMagnitude = false;  ///< for a 2D transfer function or the weights
    const Bricks* shaded = nullptr;      ///< pre-shaded RGBA, same brick indices as volume's
    openvdb::Vec3s shadedEmpty{0.0f};    ///< its colour and step opacity where it has no data
    float shadedEmptyAlpha = 0.0f;
    Classifier cls;
    float lo = 0.0f, invRange = 1.0f;  ///< window: u = (v - lo) * invRange
    float background = 0.0f;
    float uEmpty = 0.0f;  ///< u where the input has no data (background; 0 for labels)
    int labelBackground = 0;
};

struct FusedFrame
{
    FusionMode mode = FusionMode::Material;
    std::vector<FusedInput> inputs;
    const Spans* spans = nullptr;     ///< the union of the inputs' spans
    WeightFunction weights;
    Classifier fused;                 ///< property fusion's transfer function on [0, 1]
    std::vector<float> fusedStepAlpha;
    bool shade = true;
    bool preshaded = false;         ///< cf from pre-shaded models (the intermediate pipeline)
    bool weightsReadValues = false;  ///< rules or tables: the inputs' values are needed
};

/// @brief The leaves, in the index space of @a common, that may hold a visible cell of one of
/// @a inputs: each input's span leaves mapped there conservatively (the box around the
/// mapped corners of the leaf's cells). One intersector then finds the spans of all inputs
/// at once; the sample loop still tests each input's own cells.
openvdb::BoolGrid::Ptr unionLeaves(const std::vector<const VolumeBase*>& inputs, const VolumeBase& common)
{
    auto out = openvdb::BoolGrid::create(false);
    openvdb::BoolTree& tree = out->tree();
    for (const VolumeBase* in : inputs) {
        const openvdb::Mat4d toCommon = common.spans.worldToIndex * in->indexToWorld;
        for (auto leaf = in->spans.mask->tree().cbeginLeaf(); leaf; ++leaf) {
            touchLeavesReached(tree, leaf->origin(), [&](const openvdb::Vec3d& p) {
                const openvdb::Vec4d m = toCommon * openvdb::Vec4d(p.x(), p.y(), p.z(), 1.0);
                return openvdb::Vec3d(m.x(), m.y(), m.z());
            });
        }
    }
    // The intersector bounds its rays by the active voxels.
    for (auto leaf = tree.beginLeaf(); leaf; ++leaf) leaf->setValuesOn();
    return out;
}

/// Material sum: sum of w_i m_i over the components (weights sum to one).
inline void addMaterial(Material& out, const Material& m, float w)
{
    out.alpha += w * m.alpha;
    out.emission += w * m.emission;
    out.ka += w * m.ka;
    out.kd += w * m.kd;
    out.ks += w * m.ks;
    out.shininess += w * m.shininess;
    out.ambient += w * m.ambient;
    out.diffuse += w * m.diffuse;
    out.specular += w * m.specular;
}

/// Colour of material @a m under the frame's shading with common-scale gradient @a g.
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
inline openvdb::Vec3s shadeFused(const Material& m, const openvdb::Vec3s& g, bool shade, const Frame& f,
                                 const openvdb::Vec3s& toEye, const openvdb::Vec3s& pw)
{
    if (!shade) return m.emission;
    // Below the surface threshold no square root is needed.
    const float gm2 = g.lengthSqr();
    if (gm2 <= f.surfaceLo * f.surfaceLo) return m.emission;
    const float gm = std::sqrt(gm2);
    return shadeSurface(m, g * (1.0f / gm), toEye, pw, f.lights, f.surfaceWeight(gm));
}

/// What the fusion stage reads of each input at one sample (all modes but PF).
struct StageInputs
{
    const Material* mats[8];  ///< pgf, mf
    openvdb::Vec3s g[8];      ///< pgf, mf: gradients on the common scale
    openvdb::Vec3s shaded[8]; ///< sf, cf: each input's shaded colour
    float alphas[8];          ///< material opacities (cf: step opacities)
    float beta[8];
};

/// @brief Fuse one sample in mode @a M (not PF) into colour @a c and step opacity @a a; false
/// where the fused sample is transparent. PGF and MF mix the materials and shade the mix with
/// the mixed gradient (@a pw: the world position, for point lights); SF mixes the shaded
/// colours and the opacities; CF the opacity-weighted colours and the step opacities.
template<FusionMode M>
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
inline bool fuseStage(const StageInputs& s, size_t n, const FusedFrame& ff, const Frame& f, const openvdb::Vec3s& toEye,
                      const openvdb::Vec3s& pw, openvdb::Vec3s& c, float& a)
{
    if constexpr (M == FusionMode::PropertyGradient || M == FusionMode::Material) {
        Material m;
        m.alpha = 0.0f;
        m.emission = m.ambient = m.diffuse = m.specular = openvdb::Vec3s(0.0f);
        m.ka = m.kd = m.ks = m.shininess = 0.0f;
        openvdb::Vec3s gf(0.0f);
        for (size_t i = 0; i < n; ++i) {
            if (s.beta[i] <= 0.0f) continue;
            addMaterial(m, *s.mats[i], s.beta[i]);
            gf += s.beta[i] * s.g[i];
        }
        a = f.stepOpacity(m.alpha);
        if (a <= 0.0f) return false;
        c = shadeFused(m, gf, ff.shade, f, toEye, pw);
    } else if constexpr (M == FusionMode::Shading) {
        float am = 0.0f;
        c = openvdb::Vec3s(0.0f);
        for (size_t i = 0; i < n; ++i) {
            if (s.beta[i] <= 0.0f) continue;
            am += s.beta[i] * s.alphas[i];
            c += s.beta[i] * s.shaded[i];
        }
        a = f.stepOpacity(am);
        if (a <= 0.0f) return false;
    } else {  // Colour: opacity-weighted RGBA of each input's whole pipeline
        static_assert(M == FusionMode::Colour);
        openvdb::Vec3s premult(0.0f);
        a = 0.0f;
        for (size_t i = 0; i < n; ++i) {
            if (s.beta[i] <= 0.0f || s.alphas[i] <= 0.0f) continue;
            a += s.beta[i] * s.alphas[i];
            premult += s.beta[i] * s.alphas[i] * s.shaded[i];
        }
        if (a <= 0.0f) return false;
        c = premult / a;
    }
    return true;
}

/// @brief The ray record: the fusion stage's inputs along every ray of one camera, the
/// raycaster's intermediate model for re-fusion in pgf, mf, sf and cf (see Raycaster.h).
///
/// Per sample its ray parameter and, per input, four 16-bit channels: for pgf and mf the
/// transfer function's table index (labels: the index of the id among the bricks' ids) and
/// the gradient on the common scale; for sf the input's shaded colour and material opacity;
/// for cf its shaded colour and step opacity. Where the weights read values, also each
/// input's windowed value, gradient magnitude and id. A ray is recorded past the image's
/// early termination, until its transmittance is a twentieth of the termination's; a
/// re-fusion whose weights need more marches on from where the record stops.
struct RayRecord
{
    using Channels = std::array<std::uint16_t, 4>;
    struct Extra
    {
        float u, gm;
        int id;
    };
    struct Ray
    {
        std::uint32_t begin = 0, count = 0;  ///< samples in the ray's tile
        double kNext = -1.0;                 ///< lattice index to march on from; < 0: the ray is complete
    };
    struct Tile
    {
        std::vector<float> t;
        std::vector<Channels> stage;  ///< inputs per sample
        std::vector<Extra> extra;     ///< inputs per sample, where the weights read values
    };
    static constexpr float kColourMax = 4.0f;  ///< shaded colours are clamped here
    static constexpr float kMargin = 20.0f;    ///< transmittance ratio recorded past termination
    static constexpr std::uint16_t kNoLabel = 0xffff;  ///< the label input has no data here

    size_t inputs = 0;
    bool extra = false;
    int width = 0, tilesX = 0;
    std::vector<Ray> rays;    ///< per pixel, row by row
    std::vector<Tile> tiles;  ///< per image tile, row by row
    std::vector<float> gradientStep;          ///< per input: gradient per channel unit (pgf, mf)
    std::vector<std::vector<int>> labelIds;   ///< per label input: its bricks' ids
    /// What the record's key names by address, held so that no other can take the address.
    std::vector<std::shared_ptr<const void>> keyed;

    RayRecord(const FusedFrame& ff, int w, int h)
        : inputs(ff.inputs.size()), extra(ff.weightsReadValues), width(w), tilesX((w + kTile - 1) / kTile),
          rays(size_t(w) * size_t(h)), tiles(size_t(tilesX) * size_t((h + kTile - 1) / kTile)),
          gradientStep(inputs, 1.0f), labelIds(inputs)
    {
        for (size_t i = 0; i < inputs; ++i) {
            const FusedInput& in = ff.inputs[i];
            if (!in.readable) continue;
            gradientStep[i] = in.volume->bricks->gradientStep() * in.invRange;
            if (in.label) labelIds[i] = in.volume->bricks->labels();
        }
    }
    Tile& tile(int x, int y) { return tiles[size_t(y / kTile) * size_t(tilesX) + size_t(x / kTile)]; }
    const Tile& tile(int x, int y) const { return tiles[size_t(y / kTile) * size_t(tilesX) + size_t(x / kTile)]; }
    Ray& ray(int x, int y) { return rays[size_t(y) * size_t(width) + size_t(x)]; }
    const Ray& ray(int x, int y) const { return rays[size_t(y) * size_t(width) + size_t(x)]; }

    size_t memUsage() const
    {
        size_t bytes = sizeof(*this) + rays.capacity() * sizeof(Ray) + tiles.capacity() * sizeof(Tile);
        for (const Tile& t : tiles) {
            bytes += t.t.capacity() * sizeof(float) + t.stage.capacity() * sizeof(Channels) + t.extra.capacity() * sizeof(Extra);
        }
        for (const auto& ids : labelIds) bytes += ids.capacity() * sizeof(int);
        return bytes;
    }

    static std::uint16_t unorm(float x, float max)
    {
        const float q = x / max;
        return std::uint16_t(q <= 0.0f ? 0.0f : q >= 1.0f ? 65535.0f : q * 65535.0f + 0.5f);
    }
    static float fromUnorm(std::uint16_t q, float max) { return float(q) * (max / 65535.0f); }
    static std::uint16_t snorm(float x, float step)
    {
        const float q = std::round(x / step);
        return std::uint16_t(std::int16_t(q <= -32767.0f ? -32767.0f : q >= 32767.0f ? 32767.0f : q));
    }
    static float fromSnorm(std::uint16_t q, float step) { return float(std::int16_t(q)) * step; }
};

/// Per-task state of a fused render: the union's intersector, and per readable input a brick
/// cursor; and the tile a recording render writes.
struct FusedTask
{
    Intersector inter;
    std::vector<std::optional<BrickCursor>> cursors;
    RayT ray;                    ///< this pixel's ray in the union's index space
    double start = 0.0;          ///< where it may start marching
    std::vector<RayT> rays;      ///< and in each input's
    RayRecord* record = nullptr;       ///< recording renders: the record,
    RayRecord::Tile* tile = nullptr;   ///< the pixel's tile
    double kNext = -1.0;               ///< and where its ray's record stops
    explicit FusedTask(const FusedFrame& ff)
        : inter(*ff.spans->intersector), cursors(ff.inputs.size()), rays(ff.inputs.size())
    {
        for (size_t i = 0; i < ff.inputs.size(); ++i) {
            const FusedInput& in = ff.inputs[i];
            if (in.readable) cursors[i].emplace(*in.volume->bricks, in.volume->visible);
        }
    }
};

/// Write sample @a t's fusion inputs (see RayRecord) to the task's record tile.
template<FusionMode M>
void recordSample(FusedTask& ts, const FusedFrame& ff, double t, const StageInputs& s, const float* values, const float* u,
                  const float* gm, const int* ids)
{
    const size_t n = ff.inputs.size();
    RayRecord& rec = *ts.record;
    RayRecord::Tile& tile = *ts.tile;
    tile.t.push_back(float(t));
    for (size_t i = 0; i < n; ++i) {
        const FusedInput& in = ff.inputs[i];
        RayRecord::Channels ch;
        if constexpr (M == FusionMode::PropertyGradient || M == FusionMode::Material) {
            if (in.label) {
                const std::vector<int>& known = rec.labelIds[i];
                const auto it = std::lower_bound(known.begin(), known.end(), ids[i]);
                ch[0] = it != known.end() && *it == ids[i] ? std::uint16_t(it - known.begin()) : RayRecord::kNoLabel;
            } else {
                ch[0] = std::uint16_t(in.cls.tf1.tableIndex(values[i]));
            }
            for (int a = 0; a < 3; ++a) ch[size_t(a) + 1] = RayRecord::snorm(s.g[i][a], rec.gradientStep[i]);
        } else {
            for (int a = 0; a < 3; ++a) ch[size_t(a)] = RayRecord::unorm(s.shaded[i][a], RayRecord::kColourMax);
            ch[3] = RayRecord::unorm(s.alphas[i], 1.0f);
        }
        tile.stage.push_back(ch);
        if (rec.extra) tile.extra.push_back(RayRecord::Extra{u[i], gm[i], ids[i]});
    }
}

/// @brief Front-to-back composition of one ray through all inputs, fused in mode @a M, from
/// lattice index @a kFrom with what the ray gathered before in @a acc and @a r. @a Preshaded:
/// cf from pre-shaded models. @a Record: also write the ray's fusion inputs to the task's
/// record tile (every input classified and shaded, whatever its weight), past termination.
template<FusionMode M, bool Preshaded = false, bool Record = false>
RayResult fusedComposite(FusedTask& ts, const FusedFrame& ff, const Frame& f, const openvdb::Vec3d& worldDir,
                         Accumulator acc = {}, RayResult r = {}, double kFrom = -HUGE_VAL)
{
    const std::vector<RayT>& rays = ts.rays;
    const size_t n = ff.inputs.size();
    SpanWindows<Intersector> spans(ts.inter, ts.ray, ts.start, f.window);
    const openvdb::Vec3s toEye = -openvdb::Vec3s(worldDir);
    float values[8], u[8], gm[8];
    int ids[8];
    openvdb::Vec3s eyes[8], dirs[8];
    Cell cells[8];
    CellState states[8];
    Material store[8];           ///< 2D transfer functions classify into these
    StageInputs s;
    // What input i reads where it has no data; inputs without data keep it throughout.
    auto setEmpty = [&](size_t i) {
        const FusedInput& in = ff.inputs[i];
        ids[i] = in.labelBackground;
        s.g[i] = openvdb::Vec3s(0.0f);
        gm[i] = 0.0f;
        values[i] = in.background;
        u[i] = in.uEmpty;
        s.shaded[i] = in.shadedEmpty;
        s.alphas[i] = in.shadedEmptyAlpha;
    };
    size_t live[8], nLive = 0;
    for (size_t i = 0; i < n; ++i) {
        const FusedInput& in = ff.inputs[i];
        setEmpty(i);
        states[i] = CellState::kNoLeaf;
        if (!in.readable) continue;
        live[nLive++] = i;
        eyes[i] = openvdb::Vec3s(rays[i].eye());
        dirs[i] = openvdb::Vec3s(rays[i].dir());
    }
    // A recording render keeps the image's result at termination and records on.
    RayResult image;
    bool imageDone = false;
    const float recordStop = 1.0f - (1.0f - f.settings.earlyTermination) / RayRecord::kMargin;
    double t0, t1, k = kFrom;
    while (spans.next(t0, t1)) {
        for (k = std::max(k, std::ceil(t0 / f.step)); k * f.step <= t1; k += 1.0) {
            const double t = k * f.step;
            // First the cells alone: most lattice points inside the union of spans lie in no
            // input's visible cells and need no interpolation.
            bool anyOn = false;
            for (size_t j = 0; j < nLive; ++j) {
                const size_t i = live[j];
                cells[i] = Cell(eyes[i] + dirs[i] * float(t));
                states[i] = ts.cursors[i]->state(cells[i].c);
                anyOn = anyOn || states[i] == CellState::kOn;
            }
            if (!anyOn) continue;
            bool anyVisible = false;
            for (size_t j = 0; j < nLive; ++j) {
                const size_t i = live[j];
                const FusedInput& in = ff.inputs[i];
                const Cell& cell = cells[i];
                if (states[i] == CellState::kNoLeaf) {
                    setEmpty(i);
                    continue;
                }
                const BrickCursor& cursor = *ts.cursors[i];
                const bool on = states[i] == CellState::kOn;
                if constexpr (Preshaded) {
                    // Colour and opacity interpolated from the pre-shaded voxels (the brick of
                    // the same index); the value only where the weights read it.
                    const Bricks& sb = *in.shaded;
                    const openvdb::Vec4s c = sb.trilinear(sb.brick(cursor.index()), cell.c.x() & 7, cell.c.y() & 7,
                                                          cell.c.z() & 7, cell.fx, cell.fy, cell.fz);
                    s.shaded[i] = openvdb::Vec3s(c[0], c[1], c[2]);
                    s.alphas[i] = f.stepOpacity(c[3]);
                    anyVisible = anyVisible || on;
                    if (!ff.weightsReadValues) continue;
                }
                const openvdb::Vec4s vg = cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
                s.g[i] = openvdb::Vec3s(vg[0], vg[1], vg[2]) * in.invRange;
                if (in.label) {
                    const int id = cursor.nearestLabel(cell.c, cell.fx, cell.fy, cell.fz);
                    ids[i] = id;
                    u[i] = id != in.labelBackground ? 1.0f : 0.0f;
                    if constexpr (!Preshaded) {
                        anyVisible = anyVisible ||
                            (on && (M == FusionMode::Property || in.cls.labels.classify(id).alpha > 0.0f));
                    }
                } else {
                    values[i] = vg[3];
                    u[i] = (vg[3] - in.lo) * in.invRange;
                    if constexpr (!Preshaded) anyVisible = anyVisible || on;
                }
                if (in.needGradientMagnitude) gm[i] = s.g[i].length();
            }
            if (!anyVisible) continue;
            ++r.samples;
            const openvdb::Vec3s pw = f.lights.anyPoint ? openvdb::Vec3s(f.camera.eye() + t * worldDir) : openvdb::Vec3s(0.0f);
            // Materials (all modes but PF) from each input's own transfer function: only of the
            // inputs with a weight, unless the weights are derived from the materials or the
            // ray is recorded.
            auto classify = [&](size_t i) {
                const FusedInput& in = ff.inputs[i];
                if (in.label) {
                    s.mats[i] = &in.cls.labels.classify(ids[i]);
                } else if (in.cls.kind == Classifier::Kind::Function2D) {
                    // The function's gradient axis is in the modality's own units.
                    store[i] = in.cls.tf2.classify(values[i], gm[i] / in.invRange);
                    s.mats[i] = &store[i];
                } else {
                    s.mats[i] = &in.cls.tf1.classify(values[i]);
                }
                // Colour fusion mixes the step opacities of whole pipelines.
                s.alphas[i] = M == FusionMode::Colour ? f.stepOpacity(s.mats[i]->alpha) : s.mats[i]->alpha;
            };
            if constexpr (M == FusionMode::Property || Preshaded) {
                ff.weights.evaluate(u, gm, ids, s.alphas, s.beta, n);
            } else if (Record || ff.weights.kind == WeightFunction::Kind::Opacity) {
                for (size_t i = 0; i < n; ++i) classify(i);
                ff.weights.evaluate(u, gm, ids, s.alphas, s.beta, n);
            } else {
                ff.weights.evaluate(u, gm, ids, s.alphas, s.beta, n);
                for (size_t i = 0; i < n; ++i) if (s.beta[i] > 0.0f) classify(i);
            }
            if constexpr ((M == FusionMode::Shading || M == FusionMode::Colour) && !Preshaded) {
                // Each input shaded with its own normal, equations (7) to (9).
                for (size_t i = 0; i < n; ++i) {
                    const bool used = (Record || s.beta[i] > 0.0f) && (M == FusionMode::Shading || s.alphas[i] > 0.0f);
                    s.shaded[i] = used ? shadeFused(*s.mats[i], s.g[i], ff.shade, f, toEye, pw) : openvdb::Vec3s(0.0f);
                }
            }
            // A sample where no input has opacity is transparent under any weights: it is
            // not recorded.
            if constexpr (Record && M != FusionMode::Property) {
                if (std::any_of(s.alphas, s.alphas + n, [](float a) { return a > 0.0f; })) recordSample<M>(ts, ff, t, s, values, u, gm, ids);
            }
            float a = 0.0f;
            openvdb::Vec3s c(0.0f);
            if constexpr (M == FusionMode::Property) {
                float pv = 0.0f;
                openvdb::Vec3s gf(0.0f);
                for (size_t i = 0; i < n; ++i) {
                    pv += s.beta[i] * u[i];
                    gf += s.beta[i] * s.g[i];
                }
                Material m2;
                const Material* m;
                if (ff.fused.kind == Classifier::Kind::Function2D) {
                    m2 = ff.fused.tf2.classify(pv, gf.length());
                    m = &m2;
                    a = f.stepOpacity(m2.alpha);
                } else {
                    const int index = ff.fused.tf1.tableIndex(pv);
                    a = ff.fusedStepAlpha[size_t(index)];
                    m = &ff.fused.tf1.tableEntry(index);
                }
                if (a <= 0.0f) continue;
                c = shadeFused(*m, gf, ff.shade, f, toEye, pw);
            } else if (!fuseStage<M>(s, n, ff, f, toEye, pw, c, a)) {
                continue;
            }
            if (acc.add(c, a, t, f.settings, r)) {
                if constexpr (!Record) return r;
                if (!imageDone) {
                    image = r;
                    imageDone = true;
                }
                if (acc.alpha >= recordStop) {
                    ts.kNext = k + 1.0;
                    image.samples = r.samples;
                    return image;
                }
            }
        }
    }
    if constexpr (Record) {
        ts.kNext = -1.0;
        if (imageDone) {
            image.samples = r.samples;
            return image;
        }
    }
    acc.finish(r);
    return r;
}

#if defined(__SSE2__)
// Packed re-fusion for pgf and mf (without SSE2, replayRecord() serves them).

/// A material as five groups of four floats, scaled by an input's constant weight, so that
/// material fusion's sum is five vector additions per input and shading reads colours whole:
/// (emission, alpha), (ambient colour, k_a), (diffuse colour, k_d), (specular colour, k_s),
/// (shininess, 0, 0, 0).
struct alignas(16) PackedMaterial
{
    float v[20];
    PackedMaterial() = default;
    PackedMaterial(const Material& m, float w)
    {
        const float in[20] = {m.emission[0], m.emission[1], m.emission[2], m.alpha,
                              m.ambient[0], m.ambient[1], m.ambient[2], m.ka,
                              m.diffuse[0], m.diffuse[1], m.diffuse[2], m.kd,
                              m.specular[0], m.specular[1], m.specular[2], m.ks,
                              m.shininess, 0.0f, 0.0f, 0.0f};
        for (int c = 0; c < 20; ++c) v[c] = w * in[c];
    }
};

/// Per input with a weight, its materials by record index (pgf and mf under constant weights;
/// labels: by id index, the background last), each scaled by the weight.
struct PackedTables
{
    struct Input
    {
        size_t index = 0;            ///< of the input
        const PackedMaterial* table = nullptr;
        size_t last = 0;             ///< the table's last entry (labels: the background)
        /// (0, s, s, s) with s the weight times the record's gradient step: the record's
        /// channels (table index, gradient) to the weighted gradient in lanes 1 to 3.
        __m128 gradientScale = _mm_setzero_ps();
    };
    std::vector<Input> inputs;  ///< those with a weight
    std::vector<std::vector<PackedMaterial>> tables;
};

PackedTables packTables(const FusedFrame& ff, const RayRecord& rec, const float* beta)
{
    PackedTables out;
    for (size_t i = 0; i < ff.inputs.size(); ++i) {
        if (beta[i] <= 0.0f) continue;
        const FusedInput& in = ff.inputs[i];
        const std::vector<int>& ids = rec.labelIds[i];
        const size_t count = in.label ? ids.size() + 1 : size_t(TransferFunction1D::kTableSize);
        std::vector<PackedMaterial> table(count);
        for (size_t e = 0; e < count; ++e) {
            const Material& m = !in.label ? in.cls.tf1.tableEntry(int(e))
                              : in.cls.labels.classify(e < ids.size() ? ids[e] : in.labelBackground);
            table[e] = PackedMaterial(m, beta[i]);
        }
        out.tables.push_back(std::move(table));
        const float scale = beta[i] * rec.gradientStep[i];
        out.inputs.push_back(PackedTables::Input{i, out.tables.back().data(), count - 1, _mm_setr_ps(0.0f, scale, scale, scale)});
    }
    return out;
}

/// specularPower() on four lanes: the same products in the same order, so the same results.
inline __m128 specularPower4(__m128 x, __m128 n)
{
    const __m128i k = _mm_cvttps_epi32(n);
    const __m128 kf = _mm_cvtepi32_ps(k);
    // Lanes that specularPower() hands to std::pow: fractional n under 8, or n over 128.
    const __m128 powMask = _mm_or_ps(_mm_and_ps(_mm_castsi128_ps(_mm_cmplt_epi32(k, _mm_set1_epi32(8))), _mm_cmpneq_ps(kf, n)),
                                     _mm_castsi128_ps(_mm_cmpgt_epi32(k, _mm_set1_epi32(128))));
    const int powLanes = _mm_movemask_ps(powMask);
    alignas(16) int ks[4];
    _mm_store_si128(reinterpret_cast<__m128i*>(ks), k);
    int bits = 0;
    for (int i = 0; i < 4; ++i) bits |= powLanes & (1 << i) ? 0 : ks[i];
    __m128 result = _mm_set1_ps(1.0f), base = x;
    for (int bit = 1; bit <= bits; bit <<= 1) {  // bits < 256: the pow lanes hold k > 128
        const __m128i b = _mm_set1_epi32(bit);
        const __m128 set = _mm_castsi128_ps(_mm_cmpeq_epi32(_mm_and_si128(k, b), b));
        result = _mm_or_ps(_mm_and_ps(set, _mm_mul_ps(result, base)), _mm_andnot_ps(set, result));
        base = _mm_mul_ps(base, base);
    }
    const __m128 f = _mm_sub_ps(n, kf);
    const __m128 blended = _mm_mul_ps(result, _mm_add_ps(_mm_sub_ps(_mm_set1_ps(1.0f), f), _mm_mul_ps(f, x)));
    const __m128 fractional = _mm_cmpgt_ps(f, _mm_setzero_ps());
    result = _mm_or_ps(_mm_and_ps(fractional, blended), _mm_andnot_ps(fractional, result));
    if (powLanes) {
        alignas(16) float xs[4], ns[4], rs[4];
        _mm_store_ps(xs, x);
        _mm_store_ps(ns, n);
        _mm_store_ps(rs, result);
        for (int i = 0; i < 4; ++i) {
            if (powLanes & (1 << i)) rs[i] = std::pow(xs[i], ns[i]);
        }
        result = _mm_load_ps(rs);
    }
    return result;
}

/// @brief Re-fusion of one recorded ray in pgf or mf under constant weights, from @a packed:
/// as replayRecord(), four samples at a time: their fused materials summed four floats at a
/// time, then turned to one sample per lane and shaded together (shadeSurface()'s equation
/// (3), lane by lane the same operations), then composited in order.
bool replayPacked(const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray, const FusedFrame& ff,
                  const Frame& f, const openvdb::Vec3d& worldDir, const PackedTables& packed, Accumulator& acc,
                  RayResult& r)
{
    const size_t n = rec.inputs, live = packed.inputs.size();
    const openvdb::Vec3s toEye = -openvdb::Vec3s(worldDir);
    const __m128 zero = _mm_setzero_ps(), one = _mm_set1_ps(1.0f), sign = _mm_set1_ps(-0.0f);
    const __m128 eye[3] = {_mm_set1_ps(toEye[0]), _mm_set1_ps(toEye[1]), _mm_set1_ps(toEye[2])};
    auto dot = [](const __m128* a, const __m128* b) {
        return _mm_add_ps(_mm_add_ps(_mm_mul_ps(a[0], b[0]), _mm_mul_ps(a[1], b[1])), _mm_mul_ps(a[2], b[2]));
    };
    auto select = [](__m128 mask, __m128 a, __m128 b) { return _mm_or_ps(_mm_and_ps(mask, a), _mm_andnot_ps(mask, b)); };
    openvdb::Vec3s rgb = acc.rgb;
    float alpha = acc.alpha;
    bool done = false;
    const std::uint32_t end = ray.begin + ray.count;
    for (std::uint32_t j0 = ray.begin; j0 < end && !done; j0 += 4) {
        const std::uint32_t m = std::min<std::uint32_t>(4, end - j0);
        // mat[group][sample]: (emission, alpha), (ambient colour, k_a), (diffuse colour, k_d),
        // (specular colour, k_s), (shininess, 0, 0, 0); grad[sample]: (0, gradient).
        __m128 mat[5][4], grad[4];
        for (std::uint32_t q = 0; q < 4; ++q) {
            __m128 s0 = zero, s1 = zero, s2 = zero, s3 = zero, s4 = zero, g = zero;
            const RayRecord::Channels* ch = q < m ? &tile.stage[size_t(j0 + q) * n] : nullptr;
            for (size_t l = 0; ch && l < live; ++l) {
                const PackedTables::Input& in = packed.inputs[l];
                const RayRecord::Channels& c = ch[in.index];
                const float* v = in.table[std::min(size_t(c[0]), in.last)].v;
                s0 = _mm_add_ps(s0, _mm_load_ps(v));
                s1 = _mm_add_ps(s1, _mm_load_ps(v + 4));
                s2 = _mm_add_ps(s2, _mm_load_ps(v + 8));
                s3 = _mm_add_ps(s3, _mm_load_ps(v + 12));
                s4 = _mm_add_ps(s4, _mm_load_ps(v + 16));
                // The four 16-bit channels sign-extended to 32 bits (the scale zeroes the index's lane).
                const __m128i raw = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(c.data()));
                const __m128 qs = _mm_cvtepi32_ps(_mm_srai_epi32(_mm_unpacklo_epi16(raw, raw), 16));
                g = _mm_add_ps(g, _mm_mul_ps(in.gradientScale, qs));
            }
            mat[0][q] = s0;
            mat[1][q] = s1;
            mat[2][q] = s2;
            mat[3][q] = s3;
            mat[4][q] = s4;
            grad[q] = g;
        }
        // One sample per lane: mat[group][channel], grad[1 + axis].
        for (auto& group : mat) _MM_TRANSPOSE4_PS(group[0], group[1], group[2], group[3]);
        _MM_TRANSPOSE4_PS(grad[0], grad[1], grad[2], grad[3]);
        __m128 c[3] = {mat[0][0], mat[0][1], mat[0][2]};
        // Equation (3) on the fused materials: emission, plus the surface terms where the
        // fused gradient is steep enough.
        const __m128* g = grad + 1;
        const __m128 gm2 = dot(g, g);
        const __m128 surfaceLanes = ff.shade ? _mm_cmpgt_ps(gm2, _mm_set1_ps(f.surfaceLo * f.surfaceLo)) : zero;
        if (_mm_movemask_ps(surfaceLanes)) {
            const __m128 gm = _mm_sqrt_ps(gm2);
            const __m128 t = _mm_mul_ps(_mm_sub_ps(gm, _mm_set1_ps(f.surfaceLo)), _mm_set1_ps(f.surfaceScale));
            const __m128 w = select(_mm_cmpge_ps(gm, _mm_set1_ps(f.surfaceHi)), one,
                                    _mm_mul_ps(_mm_mul_ps(t, t), _mm_sub_ps(_mm_set1_ps(3.0f), _mm_add_ps(t, t))));
            const __m128 inv = _mm_div_ps(one, gm);
            __m128 nrm[3] = {_mm_mul_ps(g[0], inv), _mm_mul_ps(g[1], inv), _mm_mul_ps(g[2], inv)};
            const __m128 flip = _mm_and_ps(_mm_cmplt_ps(dot(nrm, eye), zero), sign);
            for (__m128& x : nrm) x = _mm_xor_ps(x, flip);
            __m128 surface[3];
            for (int k = 0; k < 3; ++k) {
                surface[k] = _mm_mul_ps(_mm_mul_ps(mat[1][k], mat[1][3]), _mm_set1_ps(f.lights.ambient[k]));
            }
            __m128 pw[3] = {zero, zero, zero};
            if (f.lights.anyPoint) {
                alignas(16) float p[3][4] = {};
                for (std::uint32_t q = 0; q < m; ++q) {
                    const openvdb::Vec3s x(f.camera.eye() + double(tile.t[j0 + q]) * worldDir);
                    for (int k = 0; k < 3; ++k) p[k][q] = x[k];
                }
                for (int k = 0; k < 3; ++k) pw[k] = _mm_load_ps(p[k]);
            }
            for (const ShadingLights::Entry& l : f.lights.lights) {
                // lightGeometry() lane by lane.
                __m128 toLight[3] = {_mm_set1_ps(l.vector[0]), _mm_set1_ps(l.vector[1]), _mm_set1_ps(l.vector[2])};
                __m128 reach = surfaceLanes;
                if (l.point) {
                    for (int k = 0; k < 3; ++k) toLight[k] = _mm_sub_ps(toLight[k], pw[k]);
                    const __m128 len = _mm_sqrt_ps(dot(toLight, toLight));
                    reach = _mm_and_ps(reach, _mm_cmpgt_ps(len, zero));
                    for (__m128& x : toLight) x = _mm_div_ps(x, len);
                }
                const __m128 ndl = dot(nrm, toLight);
                reach = _mm_and_ps(reach, _mm_cmpgt_ps(ndl, zero));
                if (!_mm_movemask_ps(reach)) continue;
                const __m128 twoNdl = _mm_add_ps(ndl, ndl);
                __m128 reflected[3];
                for (int k = 0; k < 3; ++k) reflected[k] = _mm_sub_ps(_mm_mul_ps(twoNdl, nrm[k]), toLight[k]);
                const __m128 rdv = _mm_max_ps(zero, dot(reflected, eye));
                const __m128 diffuse = _mm_mul_ps(mat[2][3], ndl);
                const __m128 specular = _mm_mul_ps(mat[3][3], specularPower4(rdv, mat[4][0]));
                for (int k = 0; k < 3; ++k) {
                    const __m128 lit = _mm_add_ps(_mm_mul_ps(diffuse, mat[2][k]), _mm_mul_ps(specular, mat[3][k]));
                    surface[k] = _mm_add_ps(surface[k], _mm_and_ps(reach, _mm_mul_ps(_mm_set1_ps(l.radiance[k]), lit)));
                }
            }
            for (int k = 0; k < 3; ++k) c[k] = select(surfaceLanes, _mm_add_ps(c[k], _mm_mul_ps(w, surface[k])), c[k]);
        }
        // Front-to-back, as Accumulator::add().
        alignas(16) float colour[3][4], alphas[4];
        for (int k = 0; k < 3; ++k) _mm_store_ps(colour[k], c[k]);
        _mm_store_ps(alphas, mat[0][3]);
        for (std::uint32_t q = 0; q < m && !done; ++q) {
            ++r.samples;
            const float a = f.stepOpacity(alphas[q]);
            if (a <= 0.0f) continue;
            const float wgt = (1.0f - alpha) * a;
            for (int k = 0; k < 3; ++k) rgb[k] += wgt * colour[k][q];
            const float before = alpha;
            alpha += wgt;
            if (before < f.settings.depthThreshold && alpha >= f.settings.depthThreshold) r.depth = tile.t[j0 + q];
            done = alpha >= f.settings.earlyTermination;
        }
    }
    acc.rgb = rgb;
    acc.alpha = alpha;
    if (done) acc.finish(r);
    return done;
}

/// @brief Re-fusion of one recorded ray in sf or cf under the constant weights @a beta: as
/// replayRecord(), with each input's four channels (shaded colour, opacity) decoded and
/// weighted as one vector.
template<FusionMode M>
bool replayPackedShaded(const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray, const Frame& f,
                        const float* beta, Accumulator& acc, RayResult& r)
{
    static_assert(M == FusionMode::Shading || M == FusionMode::Colour);
    const size_t n = rec.inputs;
    size_t live[8], count = 0;
    for (size_t i = 0; i < n; ++i) {
        if (beta[i] > 0.0f) live[count++] = i;
    }
    // RayRecord::fromUnorm() on four lanes: shaded colour, opacity.
    const float colourUnit = RayRecord::kColourMax / 65535.0f;
    const __m128 unit = _mm_setr_ps(colourUnit, colourUnit, colourUnit, 1.0f / 65535.0f);
    const __m128 opacityLane = _mm_castsi128_ps(_mm_setr_epi32(0, 0, 0, -1));
    const __m128i zeroi = _mm_setzero_si128();
    for (std::uint32_t j = ray.begin; j < ray.begin + ray.count; ++j) {
        const RayRecord::Channels* ch = &tile.stage[size_t(j) * n];
        __m128 sum = _mm_setzero_ps();
        for (size_t l = 0; l < count; ++l) {
            const size_t i = live[l];
            const __m128i raw = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(ch[i].data()));
            const __m128 v = _mm_mul_ps(_mm_cvtepi32_ps(_mm_unpacklo_epi16(raw, zeroi)), unit);
            if constexpr (M == FusionMode::Shading) {
                // (colour, opacity) += beta (shaded colour, material opacity)
                sum = _mm_add_ps(sum, _mm_mul_ps(_mm_set1_ps(beta[i]), v));
            } else {
                // (premultiplied colour, opacity) += beta alpha (shaded colour, 1)
                const __m128 ba = _mm_mul_ps(_mm_set1_ps(beta[i]), _mm_shuffle_ps(v, v, _MM_SHUFFLE(3, 3, 3, 3)));
                sum = _mm_add_ps(sum, _mm_mul_ps(ba, _mm_or_ps(_mm_andnot_ps(opacityLane, v), _mm_and_ps(opacityLane, _mm_set1_ps(1.0f)))));
            }
        }
        ++r.samples;
        alignas(16) float x[4];
        _mm_store_ps(x, sum);
        float a;
        openvdb::Vec3s c(x[0], x[1], x[2]);
        if constexpr (M == FusionMode::Shading) {
            a = f.stepOpacity(x[3]);
            if (a <= 0.0f) continue;
        } else {
            a = x[3];
            if (a <= 0.0f) continue;
            c = c / a;
        }
        if (acc.add(c, a, tile.t[j], f.settings, r)) return true;
    }
    return false;
}
#endif

/// @brief Re-fusion of one recorded ray in mode @a M: its recorded samples fused under the
/// frame's weights into @a acc and @a r; true once the ray terminates.
template<FusionMode M>
bool replayRecord(const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray, const FusedFrame& ff,
                  const Frame& f, const openvdb::Vec3d& worldDir, const float* constantBeta, Accumulator& acc, RayResult& r)
{
    const size_t n = rec.inputs;
    const openvdb::Vec3s toEye = -openvdb::Vec3s(worldDir);
    StageInputs s;
    float u[8] = {}, gm[8] = {};  // read by the weights only where the record has them
    int ids[8] = {};
    if (constantBeta) std::copy(constantBeta, constantBeta + n, s.beta);
    for (std::uint32_t j = ray.begin; j < ray.begin + ray.count; ++j) {
        const RayRecord::Channels* ch = &tile.stage[size_t(j) * n];
        for (size_t i = 0; i < n; ++i) {
            if constexpr (M == FusionMode::PropertyGradient || M == FusionMode::Material) {
                const FusedInput& in = ff.inputs[i];
                if (in.label) {
                    const int id = ch[i][0] == RayRecord::kNoLabel ? in.labelBackground : rec.labelIds[i][ch[i][0]];
                    s.mats[i] = &in.cls.labels.classify(id);
                } else {
                    s.mats[i] = &in.cls.tf1.tableEntry(ch[i][0]);
                }
                const float step = rec.gradientStep[i];
                s.g[i] = openvdb::Vec3s(RayRecord::fromSnorm(ch[i][1], step), RayRecord::fromSnorm(ch[i][2], step),
                                        RayRecord::fromSnorm(ch[i][3], step));
                s.alphas[i] = s.mats[i]->alpha;
            } else {
                s.shaded[i] = openvdb::Vec3s(RayRecord::fromUnorm(ch[i][0], RayRecord::kColourMax),
                                             RayRecord::fromUnorm(ch[i][1], RayRecord::kColourMax),
                                             RayRecord::fromUnorm(ch[i][2], RayRecord::kColourMax));
                s.alphas[i] = RayRecord::fromUnorm(ch[i][3], 1.0f);
            }
        }
        if (!constantBeta) {
            if (rec.extra) {
                const RayRecord::Extra* e = &tile.extra[size_t(j) * n];
                for (size_t i = 0; i < n; ++i) {
                    u[i] = e[i].u;
                    gm[i] = e[i].gm;
                    ids[i] = e[i].id;
                }
            }
            ff.weights.evaluate(u, gm, ids, s.alphas, s.beta, n);
        }
        ++r.samples;
        const double t = tile.t[j];
        const openvdb::Vec3s pw = f.lights.anyPoint ? openvdb::Vec3s(f.camera.eye() + t * worldDir) : openvdb::Vec3s(0.0f);
        openvdb::Vec3s c;
        float a;
        if (!fuseStage<M>(s, n, ff, f, toEye, pw, c, a)) continue;
        if (acc.add(c, a, t, f.settings, r)) return true;
    }
    return false;
}

/// @brief Render all pixels of a fused frame; into @a record (which it fills) or from
/// @a replay (a record of the same rays), when given.
void renderFusedImage(const FusedFrame& ff, const Frame& f, bool threaded, Image& image, RenderStats& stats,
                      const ProgressFn& progress, RayRecord* record = nullptr, const RayRecord* replay = nullptr)
{
    const size_t n = ff.inputs.size();
    std::vector<float> constantBeta;
    if (ff.weights.kind == WeightFunction::Kind::Constant) {
        constantBeta.resize(n);
        ff.weights.evaluate(nullptr, nullptr, nullptr, nullptr, constantBeta.data(), n);
    }
#if defined(__SSE2__)
    std::optional<PackedTables> packed;
    if (replay && !constantBeta.empty() &&
        (ff.mode == FusionMode::PropertyGradient || ff.mode == FusionMode::Material)) {
        packed = packTables(ff, *replay, constantBeta.data());
    }
#endif
    renderTiles<FusedTask>(image, threaded, stats, progress, [&] { return std::make_unique<FusedTask>(ff); },
        [&](FusedTask& ts, int x, int y) {
            // A recorded ray with no samples that is complete shows nothing.
            if (replay && replay->ray(x, y).count == 0 && replay->ray(x, y).kNext < 0.0) return RayResult{};
            openvdb::Vec3d o, d;
            f.camera.ray(x + 0.5, y + 0.5, o, d);
            Accumulator acc;
            RayResult r;
            double kFrom = -HUGE_VAL;
            if (replay) {
                const RayRecord::Ray& ray = replay->ray(x, y);
                bool done = false;
                const RayRecord::Tile& tile = replay->tile(x, y);
                const float* beta = constantBeta.empty() ? nullptr : constantBeta.data();
#if defined(__SSE2__)
                // Constant weights: the packed re-fusions, vectorised (replayRecord() up to rounding).
                if (packed) {
                    done = replayPacked(*replay, tile, ray, ff, f, d, *packed, acc, r);
                } else if (beta && ff.mode == FusionMode::Shading) {
                    done = replayPackedShaded<FusionMode::Shading>(*replay, tile, ray, f, beta, acc, r);
                } else if (beta && ff.mode == FusionMode::Colour) {
                    done = replayPackedShaded<FusionMode::Colour>(*replay, tile, ray, f, beta, acc, r);
                } else
#endif
                switch (ff.mode) {
                case FusionMode::PropertyGradient:  // fused as mf is (equation 5 mixes the materials too)
                case FusionMode::Material:
                    done = replayRecord<FusionMode::Material>(*replay, tile, ray, ff, f, d, beta, acc, r);
                    break;
                case FusionMode::Shading: done = replayRecord<FusionMode::Shading>(*replay, tile, ray, ff, f, d, beta, acc, r); break;
                default: done = replayRecord<FusionMode::Colour>(*replay, tile, ray, ff, f, d, beta, acc, r);
                }
                r.replayed = r.samples;
                if (done || ray.kNext < 0.0) {
                    if (!done) acc.finish(r);
                    return r;
                }
                kFrom = ray.kNext;  // the new weights see deeper than the record: march on
            }
            ts.ray = ff.spans->indexRay(o, d);
            ts.start = ff.spans->start(ts.ray);
            if (ts.start < 0.0) return RayResult{};
            for (size_t i = 0; i < n; ++i) {
                if (ff.inputs[i].readable) ts.rays[i] = ff.inputs[i].volume->spans.indexRay(o, d);
            }
            if (record) {
                ts.record = record;
                ts.tile = &record->tile(x, y);
                RayRecord::Ray& ray = record->ray(x, y);
                ray.begin = std::uint32_t(ts.tile->t.size());
                RayResult out;
                switch (ff.mode) {
                case FusionMode::PropertyGradient: out = fusedComposite<FusionMode::PropertyGradient, false, true>(ts, ff, f, d); break;
                case FusionMode::Material: out = fusedComposite<FusionMode::Material, false, true>(ts, ff, f, d); break;
                case FusionMode::Shading: out = fusedComposite<FusionMode::Shading, false, true>(ts, ff, f, d); break;
                default:
                    out = ff.preshaded ? fusedComposite<FusionMode::Colour, true, true>(ts, ff, f, d)
                                       : fusedComposite<FusionMode::Colour, false, true>(ts, ff, f, d);
                }
                ray.count = std::uint32_t(ts.tile->t.size()) - ray.begin;
                ray.kNext = ts.kNext;
                return out;
            }
            switch (ff.mode) {
            case FusionMode::Property: return fusedComposite<FusionMode::Property>(ts, ff, f, d, acc, r, kFrom);
            case FusionMode::PropertyGradient: return fusedComposite<FusionMode::PropertyGradient>(ts, ff, f, d, acc, r, kFrom);
            case FusionMode::Material: return fusedComposite<FusionMode::Material>(ts, ff, f, d, acc, r, kFrom);
            case FusionMode::Shading: return fusedComposite<FusionMode::Shading>(ts, ff, f, d, acc, r, kFrom);
            case FusionMode::Colour:
            case FusionMode::Image: break;
            }
            if (ff.preshaded) return fusedComposite<FusionMode::Colour, true>(ts, ff, f, d, acc, r, kFrom);
            return fusedComposite<FusionMode::Colour>(ts, ff, f, d, acc, r, kFrom);
        });
}

} // namespace

/// Cached preparation of the last rendered modality.
/// Cached preparation of the grids last rendered (bricks, gradients, masks), by grid.
struct Raycaster::Prepared
{
    struct Entry
    {
        openvdb::GridBase::ConstPtr source;
        std::unique_ptr<Volume<openvdb::FloatGrid>> scalar;
        std::unique_ptr<Volume<openvdb::Int32Grid>> label;
        const VolumeBase* volume() const
        {
            return scalar ? static_cast<const VolumeBase*>(scalar.get()) : label.get();
        }
    };
    std::vector<Entry> entries;
    /// The union of the last fused render's spans, and what it was built from: the common
    /// space's span mask, then each visible input's.
    std::vector<openvdb::BoolGrid::ConstPtr> unionKey;
    Spans unionSpans;
    /// Pre-shaded models in bricks (the last intermediate render's), by model grid.
    struct Shaded
    {
        std::shared_ptr<const Vec4SGrid> source;
        const Bricks* layout = nullptr;
        std::unique_ptr<Bricks> bricks;
    };
    std::vector<Shaded> shaded;
    /// The ray-record key of the last fused render (empty: none could be recorded), and of
    /// the last record made.
    std::string lastRayKey, recordKey;

    const Bricks& shadedBricks(const std::shared_ptr<const Vec4SGrid>& model, const Bricks& layout)
    {
        for (const Shaded& s : shaded) if (s.source == model && s.layout == &layout) return *s.bricks;
        // One model per input at a time: a new one replaces the input's old one.
        shaded.erase(std::remove_if(shaded.begin(), shaded.end(), [&](const Shaded& s) { return s.layout == &layout; }),
                     shaded.end());
        shaded.push_back(Shaded{model, &layout, std::make_unique<Bricks>(layout, *model)});
        return *shaded.back().bricks;
    }

    Entry& get(const Modality& m)
    {
        for (Entry& e : entries) if (e.source == m.grid()) return e;
        Entry e;
        e.source = m.grid();
        if (m.voxelClass() == VoxelClass::Label) {
            e.label = std::make_unique<Volume<openvdb::Int32Grid>>(m.gridAs<openvdb::Int32Grid>(), m.indexBBox());
        } else {
            e.scalar = std::make_unique<Volume<openvdb::FloatGrid>>(m.gridAs<openvdb::FloatGrid>(), m.indexBBox());
        }
        entries.push_back(std::move(e));
        return entries.back();
    }

    /// Drop the grids not in @a used.
    void keep(const std::vector<openvdb::GridBase::ConstPtr>& used)
    {
        entries.erase(std::remove_if(entries.begin(), entries.end(), [&](const Entry& e) {
            return std::find(used.begin(), used.end(), e.source) == used.end();
        }), entries.end());
        // Pre-shaded bricks live as long as the bricks whose layout they share.
        shaded.erase(std::remove_if(shaded.begin(), shaded.end(), [&](const Shaded& s) {
            return std::none_of(entries.begin(), entries.end(),
                                [&](const Entry& e) { return e.volume()->bricks.get() == s.layout; });
        }), shaded.end());
    }
};

Raycaster::Raycaster() : mPrepared(std::make_unique<Prepared>()) {}
Raycaster::~Raycaster() = default;

namespace {

void checkRenderable(const Modality& m)
{
    if (m.voxelClass() == VoxelClass::Colour) {
        throw ValueError("modality '" + m.name() + "': colour (RGB) grids are not rendered by the raycaster yet");
    }
}

/// Per-frame camera, lights and step, for a frame whose finest voxel is @a finest.
Frame makeFrame(const Scene& scene, const Study& study, double finest)
{
    Frame f;
    f.camera = resolveCamera(scene, study);
    f.lights = ShadingLights(resolveLighting(scene, f.camera));
    f.settings = scene.raycast;
    f.step = scene.raycast.step * finest;
    f.window = 32.0 * finest;
    f.stepOverUnit = float(f.step / scene.raycast.opacityUnitMm);
    f.opacityTable.resize(Frame::kOpacitySteps + 1);
    for (int i = 0; i <= Frame::kOpacitySteps; ++i) {
        f.opacityTable[size_t(i)] = correctOpacity(float(i) / float(Frame::kOpacitySteps), f.stepOverUnit);
    }
    return f;
}

std::vector<float> stepAlphaTable(const TransferFunction1D& tf, float stepOverUnit)
{
    std::vector<float> out(TransferFunction1D::kTableSize);
    for (int i = 0; i < TransferFunction1D::kTableSize; ++i) out[size_t(i)] = correctOpacity(tf.tableEntry(i).alpha, stepOverUnit);
    return out;
}

/// @brief The cache key of a fused frame's ray record: what the fusion stage's inputs along
/// each ray depend on (the weights only by what they read). Grids and models are named by
/// address; @a keyed receives them, for the record to hold.
std::string rayRecordKey(const Study& study, const Scene& scene, const FusedFrame& ff, const Frame& f,
                         const IntermediateModels* models, std::vector<std::shared_ptr<const void>>& keyed)
{
    const FusionSpec& spec = *scene.fusion;
    const bool shadedBefore = spec.mode == FusionMode::Shading || spec.mode == FusionMode::Colour;
    Fingerprint fp;
    fp.add(scene.width).add(scene.height).add(f.step).add(f.stepOverUnit).add(f.settings.earlyTermination)
        .add(f.settings.depthThreshold).add(ff.weightsReadValues).add(spec.weights.usesGradients())
        .add(ff.shade).add(ff.preshaded);
    if (shadedBefore) {
        fp.add(fingerprint(resolveLighting(scene, f.camera))).add(f.surfaceLo).add(f.surfaceHi);
    }
    std::ostringstream key;
    key << "rays/" << fusionModeName(spec.mode) << "/camera=" << std::hex << fingerprint(f.camera);
    for (size_t i = 0; i < ff.inputs.size(); ++i) {
        const Modality& m = study.at(spec.inputs[i].modality);
        const FusedInput& in = ff.inputs[i];
        keyed.push_back(m.grid());
        key << "/" << m.name() << "@" << static_cast<const void*>(m.grid().get()) << ",tf=" << fingerprint(in.cls);
        fp.add(in.lo).add(in.invRange);
        if (ff.preshaded && models) {
            keyed.push_back(models->shaded[i]);
            key << ",shaded@" << static_cast<const void*>(models->shaded[i].get());
        }
    }
    key << "/" << fp.value();
    return key.str();
}

} // namespace

ModelNeeds Raycaster::modelNeeds(FusionMode mode) const
{
    ModelNeeds n;
    n.fusedProperty = mode == FusionMode::Property;
    n.shaded = mode == FusionMode::Colour;
    return n;
}

Image Raycaster::render(const Study& study, const Scene& scene, RenderStats* statsOut, const ProgressFn& progress)
{
    scene.validate();
    if (scene.fusion) return renderFused(study, scene, statsOut, progress);
    Image image = renderMonomodal(study, scene, statsOut, progress);
    mPrepared->keep({sceneModality(scene, study).grid()});
    return image;
}

Image Raycaster::renderMonomodal(const Study& study, const Scene& scene, RenderStats* statsOut, const ProgressFn& progress)
{
    RenderStats stats;
    const auto setupStart = std::chrono::steady_clock::now();
    const Modality& m = sceneModality(scene, study);
    checkRenderable(m);
    if (m.activeVoxelCount() == 0) throw ValueError("modality '" + m.name() + "' has no active voxels to render");
    const Classifier cls = resolveClassifier(scene, m);
    Prepared::Entry& e = mPrepared->get(m);
    const double finest = e.scalar ? e.scalar->finestVoxel : e.label->finestVoxel;
    Frame f = makeFrame(scene, study, finest);
    const auto [lo, hi] = m.valueRange();
    const double range = hi > lo ? hi - lo : 1.0;
    // Label surfaces: the indicator's gradient is ~0.5 per voxel at a boundary.
    const double gradScale = m.voxelClass() == VoxelClass::Label ? 1.0 / finest : range;
    f.setSurface(float(scene.surfaceLo * gradScale), float(scene.surfaceHi * gradScale));
    if (cls.kind == Classifier::Kind::Function1D && m.voxelClass() == VoxelClass::Scalar) {
        f.stepAlpha = stepAlphaTable(cls.tf1, f.stepOverUnit);
    }
    f.valueLo = float(lo);
    f.valueHi = float(hi > lo ? hi : lo + 1.0);

    // Composition with a 1D function samples only leaves that reach its first opaque value.
    const bool leap = scene.raycast.blend == BlendMode::Composite && cls.kind == Classifier::Kind::Function1D;
    const double threshold = leap ? cls.tf1.firstOpaqueValue() : -HUGE_VAL;
    bool anything;
    if (e.scalar) {
        anything = e.scalar->setSpanThreshold(threshold);
    } else if (scene.raycast.blend == BlendMode::Composite) {
        anything = e.label->setVisibleLabels([&](int id) { return cls.labels.classify(id).alpha > 0.0f; });
    } else {
        anything = e.label->setVisibleLabels([](int) { return true; });
    }
    stats.setupSeconds = seconds(setupStart);

    const auto renderStart = std::chrono::steady_clock::now();
    Image image(scene.width, scene.height);
    if (!anything) {
        // Nothing can be visible: the image stays transparent.
    } else if (e.scalar) {
        renderVolume(*e.scalar, cls, f, scene.shading, mThreaded, image, stats, progress);
    } else {
        renderVolume(*e.label, cls, f, scene.shading, mThreaded, image, stats, progress);
    }
    stats.renderSeconds = seconds(renderStart);
    if (statsOut) *statsOut = stats;
    return image;
}

Image Raycaster::renderFusedProperty(const Study& study, const Scene& scene, std::shared_ptr<const openvdb::FloatGrid> fused,
                                     RenderStats* statsOut, const ProgressFn& progress)
{
    // The fused property is one scalar grid on [0, 1]: render it as a modality with the
    // fused transfer function, under the camera the study itself gives.
    const FusionSpec& spec = *scene.fusion;
    Modality m(std::const_pointer_cast<openvdb::FloatGrid>(fused));
    m.setValueRange(0.0, 1.0);
    Study one;
    one.add(m);
    Scene s = scene;
    s.fusion.reset();
    s.modality = m.name();
    s.classification = spec.fused;
    if (!spec.fusedGiven) {
        s.classification = ClassificationSpec{};
        s.classification.preset = "grey";
    }
    const Camera cam = resolveCamera(scene, study);
    s.camera.eye = cam.eye();
    s.camera.target = cam.eye() + cam.forward();
    s.camera.up = cam.up();
    s.camera.view.clear();
    if (cam.projection() == Camera::Projection::Orthographic) s.camera.orthoHeight = cam.orthoHeight();
    Image image = renderMonomodal(one, s, statsOut, progress);
    std::vector<openvdb::GridBase::ConstPtr> used{fused};
    for (const FusionInput& in : spec.inputs) used.push_back(study.at(in.modality).grid());
    mPrepared->keep(used);
    return image;
}

Image Raycaster::renderFused(const Study& study, const Scene& scene, RenderStats* statsOut, const ProgressFn& progress)
{
    const FusionSpec& spec = *scene.fusion;
    RenderStats stats;
    if (spec.mode == FusionMode::Image) {
        // Image-level intermixing: each input rendered alone, premultiplied images blended.
        if (spec.weights.kind != WeightFunction::Kind::Constant) {
            throw ValueError("fusion.weights: image-level intermixing takes constant weights only");
        }
        const size_t n = spec.inputs.size();
        Image out(scene.width, scene.height);
        std::vector<openvdb::GridBase::ConstPtr> used;
        for (size_t i = 0; i < n; ++i) {
            Scene one = scene;
            one.fusion.reset();
            one.modality = spec.inputs[i].modality;
            one.classification = spec.inputs[i].classification;
            const float b = spec.weights.constant.empty() ? 1.0f / float(n) : spec.weights.constant[i];
            RenderStats s1;
            used.push_back(study.at(one.modality).grid());
            const Image img = renderMonomodal(study, one, &s1, {});
            stats.setupSeconds += s1.setupSeconds;
            stats.renderSeconds += s1.renderSeconds;
            stats.samples += s1.samples;
            stats.rays += s1.rays;
            stats.raysHit = std::max(stats.raysHit, s1.raysHit);
            for (int y = 0; y < out.height(); ++y) for (int x = 0; x < out.width(); ++x) {
                out.rgba(x, y) += b * img.rgba(x, y);
                out.depth(x, y) = std::min(out.depth(x, y), img.depth(x, y));
            }
            if (progress) progress(double(i + 1) / double(n));
        }
        mPrepared->keep(used);
        if (statsOut) *statsOut = stats;
        return out;
    }

    const auto setupStart = std::chrono::steady_clock::now();
    FusedFrame ff;
    ff.mode = spec.mode;
    ff.weights = spec.weights;
    ff.shade = scene.shading == ShadingModel::SurfaceAndVolume;
    if (spec.mode == FusionMode::Property) ff.fused = resolveFusedClassifier(spec);
    ff.preshaded = scene.pipeline == Scene::Pipeline::Intermediate && spec.mode == FusionMode::Colour;
    ff.weightsReadValues = spec.weights.kind == WeightFunction::Kind::Rules || spec.weights.kind == WeightFunction::Kind::Table;
    const bool intermediate = scene.pipeline == Scene::Pipeline::Intermediate;
    std::shared_ptr<const IntermediateModels> models;
    if (intermediate && (spec.mode == FusionMode::Property || spec.mode == FusionMode::Colour)) {
        models = mModels;
        const bool fits = models && (spec.mode == FusionMode::Property ? models->fusedProperty != nullptr
                                                                        : models->shaded.size() == spec.inputs.size());
        if (!fits) {
            // No session: build them for this render alone.
            ModelCache scratch;
            models = std::make_shared<const IntermediateModels>(
                buildIntermediateModels(study, scene, scratch, true, modelNeeds(spec.mode)));
        }
        if (spec.mode == FusionMode::Property) return renderFusedProperty(study, scene, models->fusedProperty, statsOut, progress);
    }
    std::vector<openvdb::GridBase::ConstPtr> used;
    double finest = HUGE_VAL;
    const bool gradientWeights = spec.weights.usesGradients();
    for (size_t i = 0; i < spec.inputs.size(); ++i) {
        const Modality& m = study.at(spec.inputs[i].modality);
        checkRenderable(m);
        if (m.voxelClass() == VoxelClass::Label && spec.inputs[i].windowGiven) {
            throw ValueError("fusion.inputs[" + std::to_string(i) + "].window: '" + m.name()
                             + "' is a label volume, whose fusion value is 1 inside a label and 0 outside: it takes no window");
        }
        used.push_back(m.grid());
    }
    for (const FusionInput& input : spec.inputs) {
        const Modality& m = study.at(input.modality);
        Prepared::Entry& e = mPrepared->get(m);
        FusedInput in;
        in.label = e.label != nullptr;
        in.volume = e.volume();
        in.cls = resolveClassifier(input.classification, m);
        in.needGradientMagnitude = gradientWeights || in.cls.kind == Classifier::Kind::Function2D;
        // A cell is worth sampling when its input's own transfer function can see it; for
        // property fusion, when the input's value on the common scale reaches the fused
        // function's first opaque value p0 (the fused value is a convex mix, never above the
        // largest).
        const double p0 = spec.mode != FusionMode::Property ? std::numeric_limits<double>::quiet_NaN()
                        : ff.fused.kind == Classifier::Kind::Function1D ? ff.fused.tf1.firstOpaqueValue()
                        : -HUGE_VAL;
        if (!in.label) {
            const auto [lo, hi] = fusionWindow(input, m);
            in.lo = float(lo);
            in.invRange = float(1.0 / (hi - lo));
            in.background = e.scalar->grid->background();
            in.uEmpty = (in.background - in.lo) * in.invRange;
            double threshold = -HUGE_VAL;
            if (spec.mode == FusionMode::Property) {
                threshold = std::isfinite(p0) ? lo + p0 * (hi - lo) : p0;
            } else if (in.cls.kind == Classifier::Kind::Function1D) {
                threshold = in.cls.tf1.firstOpaqueValue();
            }
            in.visible = e.scalar->setSpanThreshold(threshold);
        } else {
            const int bg = e.label->grid->background();
            in.labelBackground = bg;
            const Classifier& cls = in.cls;
            in.visible = spec.mode == FusionMode::Property
                ? e.label->setVisibleLabels([&](int id) { return (id != bg ? 1.0 : 0.0) >= p0; })
                : e.label->setVisibleLabels([&](int id) { return cls.labels.classify(id).alpha > 0.0f; });
        }
        if (models) {
            const auto& model = models->shaded[ff.inputs.size()];
            in.shaded = &mPrepared->shadedBricks(model, *in.volume->bricks);
            const openvdb::Vec4s bg = model->background();
            in.shadedEmpty = openvdb::Vec3s(bg[0], bg[1], bg[2]);
            in.shadedEmptyAlpha = bg[3];  // corrected for the step below
        }
        // The step follows the finest grid with something to show.
        in.readable = in.volume->bricks->size() > 0;
        if (in.visible) finest = std::min(finest, in.volume->finestVoxel);
        ff.inputs.push_back(std::move(in));
    }
    mPrepared->keep(used);
    if (finest == HUGE_VAL) finest = 1.0;  // nothing to show: any step
    // One set of spans for all inputs, in the index space of the finest.
    const VolumeBase* common = nullptr;
    std::vector<const VolumeBase*> visible;
    for (const FusedInput& in : ff.inputs) {
        if (!in.visible) continue;
        visible.push_back(in.volume);
        if (!common || in.volume->finestVoxel < common->finestVoxel) common = in.volume;
    }
    bool anything = common != nullptr;
    if (anything) {
        std::vector<openvdb::BoolGrid::ConstPtr> key{common->spans.mask};
        for (const VolumeBase* v : visible) key.push_back(v->spans.mask);
        Prepared& p = *mPrepared;
        if (key != p.unionKey) {
            p.unionSpans.worldToIndex = common->spans.worldToIndex;
            p.unionSpans.set(unionLeaves(visible, *common));
            p.unionKey = key;
        }
        ff.spans = &p.unionSpans;
    }
    Frame f = makeFrame(scene, study, finest);
    for (FusedInput& in : ff.inputs) in.shadedEmptyAlpha = f.stepOpacity(in.shadedEmptyAlpha);
    // Gradients on the common scale (value windows mapped to [0, 1]), per mm.
    f.setSurface(scene.surfaceLo, scene.surfaceHi);
    if (spec.mode == FusionMode::Property && ff.fused.kind == Classifier::Kind::Function1D) {
        ff.fusedStepAlpha = stepAlphaTable(ff.fused.tf1, f.stepOverUnit);
    }
    stats.setupSeconds = seconds(setupStart);

    const auto renderStart = std::chrono::steady_clock::now();
    Image image(scene.width, scene.height);
    // The intermediate pipeline of pgf, mf, sf and cf keeps a ray record in the session's
    // cache; re-fusion (only the weights changed) replays it.
    const bool recordable = intermediate && mCache && spec.mode != FusionMode::Property &&
        (spec.mode == FusionMode::Shading || spec.mode == FusionMode::Colour ||
         std::none_of(ff.inputs.begin(), ff.inputs.end(),
                      [](const FusedInput& in) { return in.cls.kind == Classifier::Kind::Function2D; }));
    std::vector<std::shared_ptr<const void>> keyed;
    const std::string rayKey = anything && recordable ? rayRecordKey(study, scene, ff, f, models.get(), keyed) : "";
    // A record is made by the second render of the same rays, so that a camera orbit never
    // pays for one, and replayed by every later render of them.
    // The renderer keeps one record, its current rays': records of other views are seldom
    // seen again, and each is the size of several grid models.
    if (!rayKey.empty() && (rayKey == mPrepared->lastRayKey || mCache->contains(rayKey))) {
        bool rendered = false;
        const std::shared_ptr<const RayRecord> record = mCache->get<RayRecord>(rayKey,
            [&]() -> std::shared_ptr<const RayRecord> {
                if (!mPrepared->recordKey.empty()) mCache->erase(mPrepared->recordKey);
                mPrepared->recordKey = rayKey;
                auto out = std::make_shared<RayRecord>(ff, scene.width, scene.height);
                renderFusedImage(ff, f, mThreaded, image, stats, progress, out.get());
                for (RayRecord::Tile& t : out->tiles) {
                    t.t.shrink_to_fit();
                    t.stage.shrink_to_fit();
                    t.extra.shrink_to_fit();
                }
                out->keyed = std::move(keyed);
                rendered = true;
                return out;
            },
            [](const RayRecord& r) { return r.memUsage(); });
        if (!rendered) renderFusedImage(ff, f, mThreaded, image, stats, progress, nullptr, record.get());
    } else if (anything) {
        renderFusedImage(ff, f, mThreaded, image, stats, progress);
    }
    mPrepared->lastRayKey = rayKey;
    stats.renderSeconds = seconds(renderStart);
    if (statsOut) *statsOut = stats;
    return image;
}

} // namespace sparse::raycast
