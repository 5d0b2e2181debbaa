#include "Frame.h"

#include <sparse/Sampling.h>
#include <sparse/pipeline/Classify.h>
#include <sparse/pipeline/Fuse.h>

#include <openvdb/math/Ray.h>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

namespace sparse::slice::detail {

namespace {

/// One thread's sample record.
struct Scratch
{
    pipeline::InputReadings r;
    pipeline::SampleInputs s;
    pipeline::StageFrame stage;  ///< shadows: the frame's, its shadowing light dimmed per sample
    std::vector<float> channels;
    bool ready = false;
};

/// Narrow [lo, hi] to where a + b x >= 0.
inline void keepWhere(double a, double b, double& lo, double& hi)
{
    if (b == 0.0) {
        if (a < 0.0) hi = lo - 1.0;
        return;
    }
    if (b > 0.0) lo = std::max(lo, -a / b);
    else hi = std::min(hi, -a / b);
}

/// @brief Call @a fn(x, y, q, cell) for each pixel of [x0, x1] x [y0, y1] among the
/// candidates @a rowPixels(y) (bit x - @a baseX; x1 - baseX < 32) whose ray meets plane @a m
/// inside the cells of the brick at @a origin: q the reference index point, cell its cell (0
/// to 7 per axis). The rows' spans are solved from the three slabs, then every pixel checked on
/// floor(q), so that each sample of a plane falls in exactly one brick.
template<typename Fn, typename RowFn>
SPARSE_INLINE void rasterize(const PlaneMap& m, const openvdb::Mat4d& toIndex, const openvdb::Coord& origin, int baseX, int x0,
                             int y0, int x1, int y1, const RowFn& rowPixels, const Fn& fn)
{
    const openvdb::Vec3d t(toIndex(0, 3), toIndex(1, 3), toIndex(2, 3));
    auto linear = [&](const openvdb::Vec3d& v) {
        return openvdb::Vec3d(toIndex(0, 0) * v[0] + toIndex(0, 1) * v[1] + toIndex(0, 2) * v[2],
                              toIndex(1, 0) * v[0] + toIndex(1, 1) * v[1] + toIndex(1, 2) * v[2],
                              toIndex(2, 0) * v[0] + toIndex(2, 1) * v[1] + toIndex(2, 2) * v[2]);
    };
    const openvdb::Vec3d qx = linear(m.px) + t * m.wx;  // q's numerator per pixel along x
    const bool affine = m.wx == 0.0 && m.wy == 0.0;
    for (int y = y0; y <= y1; ++y) {
        std::uint32_t bits = rowPixels(y);
        if (!bits) continue;
        const double w = m.w0 + double(y) * m.wy;
        const openvdb::Vec3d q0 = linear(m.p0 + double(y) * m.py) + t * w;
        double lo = x0, hi = x1;
        keepWhere(w, m.wx, lo, hi);  // in front of the eye
        for (int e = 0; e < 3 && lo <= hi; ++e) {
            const double a = origin[e], b = origin[e] + 8.0;
            keepWhere(q0[e] - a * w, qx[e] - a * m.wx, lo, hi);
            keepWhere(b * w - q0[e], b * m.wx - qx[e], lo, hi);
        }
        if (lo > hi) continue;
        const int xa = std::max(x0, int(std::floor(lo)) - 1) - baseX, xb = std::min(x1, int(std::ceil(hi)) + 1) - baseX;
        bits &= (xb >= 31 ? ~0u : (1u << (xb + 1)) - 1u) & ~((1u << xa) - 1u);
        const double inv = affine ? 1.0 / w : 0.0;
        for (; bits; bits &= bits - 1u) {
            const int x = baseX + __builtin_ctz(bits);
            openvdb::Vec3d q = q0 + double(x) * qx;
            if (affine) {
                q *= inv;
            } else {
                const double den = w + double(x) * m.wx;
                if (!(den > 0.0)) continue;
                q /= den;
            }
            const openvdb::Coord c(floorToInt(q.x()) - origin.x(), floorToInt(q.y()) - origin.y(), floorToInt(q.z()) - origin.z());
            if (unsigned(c.x()) > 7u || unsigned(c.y()) > 7u || unsigned(c.z()) > 7u) continue;
            fn(x, y, q, c);
        }
    }
}

/// @brief The channels at reference index point @a q in cell @a c of brick @a b, the texture
/// fetch: the trilinear mix of its 8 corners, and the nearest corner's ids; false (nothing
/// read) where the cell cannot be visible.
SPARSE_INLINE bool trilinear(const SliceFrame& f, const Brick& b, const openvdb::Vec3d& q, const openvdb::Coord& c, float* out,
                             int* ids)
{
    if (!b.cells.isOn(openvdb::Index(c.x() * 64 + c.y() * 8 + c.z()))) return false;
    const size_t S = size_t(f.stride), dz = S, dy = S * kSide, dx = S * kSide * kSide;
    const float* p = b.data.data() + ((size_t(c.x()) * kSide + size_t(c.y())) * kSide + size_t(c.z())) * S;
    const float fx = float(q.x() - std::floor(q.x())), fy = float(q.y() - std::floor(q.y())), fz = float(q.z() - std::floor(q.z()));
    for (int k = 0; k < f.channels; ++k) {
        const float c00 = p[k] + fz * (p[dz + k] - p[k]);
        const float c01 = p[dy + k] + fz * (p[dy + dz + k] - p[dy + k]);
        const float c10 = p[dx + k] + fz * (p[dx + dz + k] - p[dx + k]);
        const float c11 = p[dx + dy + k] + fz * (p[dx + dy + dz + k] - p[dx + dy + k]);
        const float c0 = c00 + fy * (c01 - c00), c1 = c10 + fy * (c11 - c10);
        out[k] = c0 + fx * (c1 - c0);
    }
    if (f.labels) {
        const float* n = p + (fx >= 0.5f ? dx : 0) + (fy >= 0.5f ? dy : 0) + (fz >= 0.5f ? dz : 0) + size_t(f.channels);
        for (int l = 0; l < f.labels; ++l) ids[l] = int(n[l]);
    }
    return true;
}

/// @brief Whether input @a i has data at world point @a p (its field of view, its cutaways)
/// in brick @a brick.
SPARSE_INLINE bool hasData(const SliceFrame& f, size_t i, std::uint32_t brick, const openvdb::Vec3d& p)
{
    const pipeline::ChannelInput& in = f.inputs[i];
    if (!in.readable) return false;
    if ((f.wholeInField[brick] >> i) & 1u) return true;
    const pipeline::ResolvedInput& res = *in.res;
    if (res.field != kWholeIndexSpace) {
        const openvdb::Vec3d q = pipeline::apply(in.worldToIndex, p);
        if (!res.cellInField(openvdb::Coord(floorToInt(q.x()), floorToInt(q.y()), floorToInt(q.z())))) return false;
    }
    return res.clips.empty() || pipeline::keeps(res.clips, p);
}

/// The transmittance from the light to world point @a p (bilinear in the light buffer;
/// outside it, 1).
SPARSE_INLINE float lightAt(const SliceFrame& f, const std::vector<float>& buffer, const openvdb::Vec3d& p)
{
    const View& l = f.light;
    const openvdb::Vec3d d = p - l.o0;
    const double u = d.dot(l.ox) / l.ox.lengthSqr(), v = d.dot(l.oy) / l.oy.lengthSqr();
    const int iu = int(std::floor(u)), iv = int(std::floor(v));
    const float fu = float(u - iu), fv = float(v - iv);
    auto at = [&](int x, int y) {
        return x < 0 || y < 0 || x >= l.width || y >= l.height ? 1.0f : buffer[size_t(y) * size_t(l.width) + size_t(x)];
    };
    const float a = at(iu, iv) + fu * (at(iu + 1, iv) - at(iu, iv));
    const float b = at(iu, iv + 1) + fu * (at(iu + 1, iv + 1) - at(iu, iv + 1));
    return a + fv * (b - a);
}

/// The planes of item @a it in its order.
template<typename Fn>
SPARSE_INLINE void forEachPlane(const Item& it, const Fn& fn)
{
    const int dir = it.k1 >= it.k0 ? 1 : -1;
    for (int k = it.k0;; k += dir) {
        fn(k);
        if (k == it.k1) break;
    }
}

/// @brief One eye tile's samples: each plane of each item rasterised, sampled and
/// composited in the frame's order.
template<FusionMode M, pipeline::ChannelPath P, bool Project>
class EyeTile
{
public:
    EyeTile(const SliceFrame& f, Accumulation& acc, const std::vector<float>* light, Scratch& scratch, int tile)
        : mF(f), mAcc(acc), mLight(light), mSc(scratch), mN(f.inputs.size()), mTrace(acc.traces[size_t(tile)])
    {
        for (size_t i = 0; i < mN; ++i) mInputs[i] = f.inputs[i].res;
        const int tx = tile % acc.tilesX, ty = tile / acc.tilesX;
        mX0 = tx * kTile;
        mY0 = ty * kTile;
        mX1 = std::min(f.eye.width, mX0 + kTile) - 1;
        mY1 = std::min(f.eye.height, mY0 + kTile) - 1;
        for (int y = mY0; y <= mY1; ++y) {
            std::uint32_t& bits = mOpenBits[y - mY0];
            for (int x = mX0; x <= mX1; ++x) {
                if (f.project || !f.frontToBack || !acc.done[size_t(y) * size_t(f.eye.width) + size_t(x)]) bits |= 1u << (x - mX0);
            }
            mOpen += __builtin_popcount(bits);
        }
    }

    std::uint64_t run(const std::vector<Item>& items)
    {
        const SliceFrame& f = mF;
        const bool stop = !Project && f.frontToBack;
        if (stop && mOpen == 0) return 0;
        for (const Item& it : items) {
            const Brick& brick = (*f.bricks)[it.brick];
            const openvdb::Coord& o = (*f.origins)[it.brick];
            const PixelBox& box = f.eyeBoxes[it.brick];
            const int x0 = std::max(box.x0, mX0), y0 = std::max(box.y0, mY0), x1 = std::min(box.x1, mX1), y1 = std::min(box.y1, mY1);
            if (x0 > x1 || y0 > y1) continue;
            forEachPlane(it, [&](int k) {
                const PlaneMap m = f.eye.plane(f.normal, f.planeOffset + double(k) * f.spacing);
                rasterize(m, f.worldToIndex, o, mX0, x0, y0, x1, y1, [&](int y) { return mOpenBits[y - mY0]; },
                          [&](int x, int y, const openvdb::Vec3d& q, const openvdb::Coord& c) { sample(x, y, it.brick, brick, q, c); });
            });
            if (stop && mOpen == 0) break;
        }
        return mSamples;
    }

private:
    SPARSE_INLINE void sample(int x, int y, std::uint32_t index, const Brick& brick, const openvdb::Vec3d& q,
                              const openvdb::Coord& c)
    {
        const SliceFrame& f = mF;
        const size_t pix = size_t(y) * size_t(f.eye.width) + size_t(x);
        float* a = mSc.channels.data();
        int ids[kMaxInputs] = {};
        if (!trilinear(f, brick, q, c, a, ids)) return;
        if constexpr (Project) {
            if (!pipeline::projectionCounts(f.blend, a[f.dataChannel])) return;
            const openvdb::Vec3d p = pipeline::apply(f.indexToWorld, q);
            if (!hasData(f, 0, index, p)) return;
            ++mSamples;
            ++mAcc.samples[pix];
            pipeline::addToProjection(f.blend, f.projectedValue(a, 1.0f, ids), double(f.inputs[0].res->background),
                                      float(f.depthOf(p, pix)), mAcc.best[pix], mAcc.bestT[pix], mAcc.sum[pix]);
        } else {
            if (!f.mayBeVisible(a, 1.0f, ids)) return;
            const openvdb::Vec3d p = pipeline::apply(f.indexToWorld, q);
            const openvdb::Vec3s& toEye = f.toEyeAt(pix);
            const openvdb::Vec3s pws = f.stage.lights.anyPoint ? openvdb::Vec3s(p) : openvdb::Vec3s(0.0f);
            const pipeline::StageFrame* stage = &f.stage;
            if (mLight) {
                const size_t l = f.shadowLight;
                mSc.stage.lights.lights[l].radiance = f.stage.lights.lights[l].radiance * lightAt(f, *mLight, p);
                stage = &mSc.stage;
            }
            pipeline::SampleInputs& s = mSc.s;
            if (!f.template classifyChannels<M, P>(mInputs, a, 1.0f, ids, [&](size_t i) { return hasData(f, i, index, p); }, *stage,
                                                   f.aov, toEye, pws, mSc.r, s)) {
                return;
            }
            openvdb::Vec3s colour;
            float alpha = 0.0f;
            const pipeline::StepOpacity* stretch = f.stretch.empty() ? nullptr : f.stretchOpacity.at(f.stretch[pix]);
            if (!pipeline::fuseStretched<M>(s, mN, *stage, stretch, toEye, pws, colour, alpha)) return;
            const float t = float(f.depthOf(p, pix));
            ++mSamples;
            ++mAcc.samples[pix];
            if (f.frontToBack) {
                pipeline::FrontToBack& acc = mAcc.front[pix];
                if (f.aov) mAcc.aovs[pix].template add<M>(s, mN, *stage, colour, alpha, acc.alpha, t, f.settings.depthThreshold);
                if (acc.add(colour, alpha, t, f.settings.earlyTermination, f.settings.depthThreshold)) {
                    mAcc.done[pix] = 1;
                    --mOpen;
                    mOpenBits[y - mY0] &= ~(1u << (x - mX0));
                }
            } else {
                mAcc.back[pix].add(colour, alpha);
                if (f.aov) mAcc.aovs[pix].template addInFront<M>(s, mN, *stage, colour, alpha);
                // The depth needs the samples in front: kept, resolved front to back.
                mTrace.push_back(float((y - mY0) * kTile + (x - mX0)));
                mTrace.push_back(t);
                mTrace.push_back(alpha);
                if (f.aov) for (size_t i = 0; i < mN; ++i) mTrace.push_back(pipeline::InputAovs::ownStep<M>(s, i, *stage, alpha));
            }
        }
    }

    const SliceFrame& mF;
    Accumulation& mAcc;
    const std::vector<float>* mLight;
    Scratch& mSc;
    const size_t mN;
    std::vector<float>& mTrace;
    const pipeline::ResolvedInput* mInputs[kMaxInputs];
    int mX0 = 0, mY0 = 0, mX1 = -1, mY1 = -1;
    int mOpen = 0;                      ///< the tile's pixels not yet opaque (front to back)
    std::uint32_t mOpenBits[kTile] = {};  ///< and per row, bit x - mX0
    std::uint64_t mSamples = 0;
};

/// @brief One light-buffer tile: each item's plane rasterised along the light, the fused
/// opacity of each sample taken out of the transmittance.
template<FusionMode M, pipeline::ChannelPath P>
void lightTile(const SliceFrame& f, const std::vector<Item>& items, Scratch& sc, int tile, int tilesX, std::vector<float>& buffer)
{
    const View& l = f.light;
    const int x0t = (tile % tilesX) * kTile, y0t = (tile / tilesX) * kTile;
    const int x1t = std::min(l.width, x0t + kTile) - 1, y1t = std::min(l.height, y0t + kTile) - 1;
    const size_t n = f.inputs.size();
    const pipeline::ResolvedInput* inputs[kMaxInputs];
    for (size_t i = 0; i < n; ++i) inputs[i] = f.inputs[i].res;
    const openvdb::Vec3s toLight(-l.r0);
    for (const Item& it : items) {
        const Brick& brick = (*f.bricks)[it.brick];
        const PixelBox& box = f.lightBoxes[it.brick];
        const int x0 = std::max(box.x0, x0t), y0 = std::max(box.y0, y0t), x1 = std::min(box.x1, x1t), y1 = std::min(box.y1, y1t);
        if (x0 > x1 || y0 > y1) continue;
        const PlaneMap m = l.plane(f.normal, f.planeOffset + double(it.k0) * f.spacing);
        rasterize(m, f.worldToIndex, (*f.origins)[it.brick], x0t, x0, y0, x1, y1, [](int) { return ~0u; },
                  [&](int x, int y, const openvdb::Vec3d& q, const openvdb::Coord& c) {
                      float& T = buffer[size_t(y) * size_t(l.width) + size_t(x)];
                      if (T <= 0.0f) return;
                      float* a = sc.channels.data();
                      int ids[kMaxInputs] = {};
                      if (!trilinear(f, brick, q, c, a, ids) || !f.mayBeVisible(a, 1.0f, ids)) return;
                      const openvdb::Vec3d p = pipeline::apply(f.indexToWorld, q);
                      const openvdb::Vec3s pws = f.stage.lights.anyPoint ? openvdb::Vec3s(p) : openvdb::Vec3s(0.0f);
                      if (!f.template classifyChannels<M, P, false>(inputs, a, 1.0f, ids, [&](size_t i) { return hasData(f, i, it.brick, p); },
                                                                    f.stage, false, toLight, pws, sc.r, sc.s)) {
                          return;
                      }
                      // Half-angle planes are as far apart along the light as along the view:
                      // the frame's step opacity holds.
                      T *= 1.0f - pipeline::fuseOpacity<M>(sc.s, n, f.stage);
                  });
    }
}

Scratch& scratchFor(tbb::enumerable_thread_specific<Scratch>& all, const SliceFrame& f)
{
    Scratch& sc = all.local();
    if (!sc.ready) {
        sc.stage = f.stage;
        sc.channels.assign(size_t(std::max(1, f.channels)), 0.0f);
        sc.ready = true;
    }
    return sc;
}

} // namespace

void resetAccumulation(const SliceFrame& f, Accumulation& acc)
{
    const size_t pixels = size_t(f.eye.width) * size_t(f.eye.height);
    acc.tilesX = (f.eye.width + kTile - 1) / kTile;
    acc.tilesY = (f.eye.height + kTile - 1) / kTile;
    acc.samples.assign(pixels, 0);
    acc.front.clear();
    acc.back.clear();
    acc.traces.resize(size_t(acc.tilesX) * size_t(acc.tilesY));
    // Their memory is kept for the next frame (12 bytes a sample back to front): growing them
    // anew every frame cost a quarter of the frame.
    for (std::vector<float>& t : acc.traces) t.clear();
    if (f.project) {
        acc.best.assign(pixels, f.blend == BlendMode::Maximum ? -HUGE_VAL : HUGE_VAL);
        acc.sum.assign(pixels, 0.0);
        acc.bestT.assign(pixels, std::numeric_limits<float>::infinity());
        return;
    }
    if (f.frontToBack) {
        acc.front.assign(pixels, pipeline::FrontToBack());
        acc.done.assign(pixels, 0);
    } else {
        acc.back.assign(pixels, pipeline::BackToFront());
    }
    if (f.aov) {
        acc.aovs.resize(pixels);
        for (pipeline::InputAovs& a : acc.aovs) a.reset(f.inputs.size());
    }
}

std::uint64_t compositeItems(const SliceFrame& f, const std::vector<std::vector<Item>>& bins, const std::vector<float>* lightBuffer,
                             bool threaded, Accumulation& acc)
{
    tbb::enumerable_thread_specific<Scratch> scratch;
    std::atomic<std::uint64_t> samples{0};
    auto tile = [&](int t) {
        if (bins[size_t(t)].empty()) return;
        Scratch& sc = scratchFor(scratch, f);
        if (f.project) {
            samples += EyeTile<FusionMode::Material, pipeline::ChannelPath::Post, true>(f, acc, nullptr, sc, t).run(bins[size_t(t)]);
            return;
        }
        pipeline::dispatchModePath(f.mode, f.path, [&](auto mode, auto path) {
            samples += EyeTile<decltype(mode)::value, decltype(path)::value, false>(f, acc, lightBuffer, sc, t).run(bins[size_t(t)]);
        });
    };
    const int tiles = int(bins.size());
    if (threaded) tbb::parallel_for(0, tiles, tile);
    else for (int t = 0; t < tiles; ++t) tile(t);
    return samples;
}

void attenuateLight(const SliceFrame& f, const std::vector<std::vector<Item>>& bins, bool threaded, std::vector<float>& buffer)
{
    tbb::enumerable_thread_specific<Scratch> scratch;
    const int tilesX = (f.light.width + kTile - 1) / kTile;
    auto tile = [&](int t) {
        if (bins[size_t(t)].empty()) return;
        Scratch& sc = scratchFor(scratch, f);
        pipeline::dispatchModePath(f.mode, f.path, [&](auto mode, auto path) {
            lightTile<decltype(mode)::value, decltype(path)::value>(f, bins[size_t(t)], sc, t, tilesX, buffer);
        });
    };
    const int tiles = int(bins.size());
    if (threaded) tbb::parallel_for(0, tiles, tile);
    else for (int t = 0; t < tiles; ++t) tile(t);
}

void resolveImage(const SliceFrame& f, Accumulation& acc, bool threaded, Image& image)
{
    const int W = f.eye.width;
    const size_t n = f.inputs.size();
    // Back to front: each pixel's depths from its samples taken front to back (each tile's
    // trace read backwards).
    std::vector<pipeline::FrontToBack> depth;
    std::vector<float> own;
    if (!f.project && !f.frontToBack) {
        depth.assign(acc.back.size(), pipeline::FrontToBack());
        if (f.aov) own.assign(acc.back.size() * n, 0.0f);
        const size_t entry = 3 + (f.aov ? n : 0);
        auto tile = [&](size_t t) {
            const std::vector<float>& tr = acc.traces[t];
            const int x0 = int(t % size_t(acc.tilesX)) * kTile, y0 = int(t / size_t(acc.tilesX)) * kTile;
            for (size_t e = tr.size(); e >= entry; e -= entry) {
                const float* r = tr.data() + e - entry;
                const int local = int(r[0]);
                const size_t pix = size_t(y0 + local / kTile) * size_t(W) + size_t(x0 + local % kTile);
                depth[pix].add(openvdb::Vec3s(0.0f), r[2], r[1], 1.0f, f.settings.depthThreshold);
                for (size_t i = 0; i < (f.aov ? n : 0); ++i) {
                    float& o = own[pix * n + i];
                    const float was = o;
                    o += (1.0f - o) * r[3 + i];
                    if (was < f.settings.depthThreshold && o >= f.settings.depthThreshold) acc.aovs[pix].depth[i] = r[1];
                }
            }
        };
        if (threaded) tbb::parallel_for(size_t(0), acc.traces.size(), tile);
        else for (size_t t = 0; t < acc.traces.size(); ++t) tile(t);
    }
    const pipeline::ResolvedInput& res0 = *f.inputs[0].res;
    auto row = [&](int y) {
        for (int x = 0; x < W; ++x) {
            const size_t p = size_t(y) * size_t(W) + size_t(x);
            if (f.project) {
                if (acc.samples[p] == 0) continue;
                double value = acc.best[p];
                if (f.blend == BlendMode::Average) {
                    // Over every plane inside the field of view along the ray; the planes
                    // without data hold the background, as in a radiograph.
                    double total = double(acc.samples[p]);
                    if (res0.field != kWholeIndexSpace) {
                        const openvdb::BBoxd box(res0.field.min().asVec3d() - openvdb::Vec3d(0.5),
                                                 res0.field.max().asVec3d() + openvdb::Vec3d(0.5));
                        const openvdb::Vec3d o = f.eye.origin(x, y), d = f.eye.direction(x, y);
                        const openvdb::Vec3d oi = pipeline::apply(f.inputs[0].worldToIndex, o);
                        openvdb::math::Ray<double> ray(oi, pipeline::apply(f.inputs[0].worldToIndex, o + d) - oi);
                        // The ray parameter is the depth of view-aligned planes.
                        if (ray.clip(box)) total = std::max(total, std::floor(ray.t1() / f.spacing) - std::ceil(std::max(0.0, ray.t0()) / f.spacing) + 1.0);
                    }
                    value = double(res0.background) + acc.sum[p] / total;
                } else {
                    image.depth(x, y) = acc.bestT[p];
                }
                pipeline::writeProjection(image, x, y, value, f.valueLo, f.valueHi);
                continue;
            }
            const openvdb::Vec4s rgba = f.frontToBack ? acc.front[p].rgba() : acc.back[p].rgba();
            if (rgba[3] <= 0.0f) continue;
            image.rgba(x, y) = rgba;
            image.depth(x, y) = f.frontToBack ? acc.front[p].depth : depth[p].depth;
            if (f.aov) acc.aovs[p].store(image, x, y, n);
        }
    };
    if (threaded) tbb::parallel_for(0, f.eye.height, row);
    else for (int y = 0; y < f.eye.height; ++y) row(y);
}

} // namespace sparse::slice::detail
