#include "Sheets.h"

#include <sparse/Sampling.h>
#include <sparse/pipeline/Classify.h>
#include <sparse/pipeline/Composite.h>
#include <sparse/pipeline/Fuse.h>

#include <openvdb/math/Ray.h>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <deque>
#include <limits>
#include <mutex>

namespace sparse::splat::detail {

// --- the sweep of one tile --------------------------------------------------------------

namespace {

/// A voxel queued in a tile: its depth and its record.
struct Pending
{
    float z;
    const float* record;
};

class TileSweep
{
public:
    explicit TileSweep(const SplatFrame& f) : mF(f), mK(f.padded), mL(f.labels), mN(f.inputs.size())
    {
        for (size_t i = 0; i < mN; ++i) mInputs[i] = f.inputs[i].res;
        // Perspective: opacity for the step between sheets along each pixel's ray.
        mStretchOpacity.reset(1.0, f.opacityStretchMax);
    }

    /// Start the tile [x0, x1) x [y0, y1) (one sweep per thread, its buffers reused).
    void reset(int x0, int y0, int x1, int y1)
    {
        const SplatFrame& f = mF;
        mX0 = x0;
        mY0 = y0;
        mW = x1 - x0;
        mH = y1 - y0;
        mDoneCount = 0;
        mLocal.clear();
        mStop = f.settings.earlyTermination;
        const size_t px = size_t(mW) * size_t(mH);
        mSheet.assign(px * size_t(mK), 0.0f);
        mMinR2.assign(px * size_t(std::max(1, mL)), kFar);
        mIds.assign(px * size_t(std::max(1, mL)), 0);
        mAcc.assign(px, pipeline::FrontToBack{});
        mDone.assign(size_t(mH), 0);
        mInvSzz = float(1.0 / f.kernel.szz);
        mCut2 = float(kCut * kCut);
        mCx0 = float(0.5 * f.camera.width() - 0.5);
        mCy0 = float(0.5 * f.camera.height() - 0.5);
        mRowLo.assign(size_t(mH), mW);
        mRowHi.assign(size_t(mH), -1);
        mStretch.assign(px, 1.0f);
        mToEye.assign(px, -openvdb::Vec3s(f.camera.forward()));
        mSamples.assign(px, 0);
        const Camera& cam = f.camera;
        bool anyClip = false;
        for (const SplatInput& in : f.inputs) anyClip = anyClip || !in.res->clips.empty();
        if (anyClip) mClips.resize(px * mN);
        for (int y = 0; y < mH; ++y) {
            for (int x = 0; x < mW; ++x) {
                openvdb::Vec3d o, d;
                cam.ray(x0 + x + 0.5, y0 + y + 0.5, o, d);
                const size_t p = size_t(y) * size_t(mW) + size_t(x);
                mStretch[p] = float(1.0 / d.dot(cam.forward()));
                mToEye[p] = -openvdb::Vec3s(d);
                if (anyClip) for (size_t i = 0; i < mN; ++i) mClips[p * mN + i] = pipeline::RayClip(f.inputs[i].res->clips, o, d);
            }
        }
        if (f.blend != BlendMode::Composite) {
            mBest.assign(px, f.blend == BlendMode::Maximum ? -HUGE_VAL : HUGE_VAL);
            mBestT.assign(px, std::numeric_limits<float>::infinity());
            mSum.assign(px, 0.0);
        }
        if (f.aov) mAovs.resize(px);
        for (auto& a : mAovs) a.reset(mN);
    }

    /// Sweep the sheets over @a leaves (indices into the frame's, sorted by depth).
    template<FusionMode M, Path P>
    void run(const std::vector<std::uint32_t>& leaves, LeafRecords* records)
    {
        const SplatFrame& f = mF;
        const double zReach = f.kernel.zReach;
        const bool persp = f.camera.projection() == Camera::Projection::Perspective;
        const double near = persp ? 1e-3 : -HUGE_VAL;
        size_t next = 0;
        // Voxels wait in the bucket of the first sheet their kernel reaches (in the order
        // leaves and records give, never the schedule's), then join the active list.
        std::deque<std::vector<Pending>> buckets;
        double kBase = 0.0;
        std::vector<Pending> active;
        double k = -HUGE_VAL;
        // The splat loop unrolled for the record's width.
        void (TileSweep::*splatFn)(const SheetFootprint&, const float*) = &TileSweep::splat<0>;
        switch (mK / 4) {
        case 1: splatFn = &TileSweep::splat<1>; break;
        case 2: splatFn = &TileSweep::splat<2>; break;
        case 3: splatFn = &TileSweep::splat<3>; break;
        case 4: splatFn = &TileSweep::splat<4>; break;
        case 5: splatFn = &TileSweep::splat<5>; break;
        case 6: splatFn = &TileSweep::splat<6>; break;
        default: break;
        }
        auto entry = [&](double z) { return std::ceil((z - zReach) / f.dz); };
        while (true) {
            if (active.empty()) {
                // Jump to the first sheet anything reaches.
                while (!buckets.empty() && buckets.front().empty()) {
                    buckets.pop_front();
                    kBase += 1.0;
                }
                double first = buckets.empty() ? HUGE_VAL : kBase;
                if (next < leaves.size()) first = std::min(first, entry(f.leaves[leaves[next]].z0));
                if (first == HUGE_VAL) break;
                k = std::max(k, first);
            }
            const double zk = k * f.dz;
            if (buckets.empty()) kBase = k;
            // Leaves whose kernels reach this sheet.
            while (next < leaves.size() && f.leaves[leaves[next]].z0 - zReach <= zk) {
                activate(leaves[next], records[leaves[next]], [&](const float* r) {
                    const double ke = std::max(k, entry(r[2]));
                    for (; ke < kBase; kBase -= 1.0) buckets.emplace_front();
                    const size_t slot = size_t(ke - kBase);
                    if (slot >= buckets.size()) buckets.resize(slot + 1);
                    buckets[slot].push_back(Pending{r[2], r});
                });
                ++next;
            }
            // The voxels entering at this sheet: a voxel whose footprint falls only on
            // opaque pixels is not splatted.
            while (!buckets.empty() && kBase <= k) {
                for (const Pending& v : buckets.front()) {
                    int x0, y0, x1, y1;
                    if (mDoneCount && (!voxelBox(v.record, x0, y0, x1, y1) || opaque(x0, y0, x1, y1))) continue;
                    active.push_back(v);
                }
                buckets.pop_front();
                kBase += 1.0;
            }
            if (zk > near && !active.empty()) {
                const SheetFootprint fp(f.kernel, zk, f.pixelsPerMm(zk), f.lowpass);
                mRy0 = mH; mRy1 = -1;
                size_t kept = 0;
                for (const Pending& v : active) {
                    if (v.z + zReach < zk) continue;  // passed
                    (this->*splatFn)(fp, v.record);
                    active[kept++] = v;
                }
                active.resize(kept);
                if (mRy1 >= mRy0) compositeSheet<M, P>(fp);
                if (mDoneCount == mW * mH) break;
            } else {
                active.erase(std::remove_if(active.begin(), active.end(), [&](const Pending& v) { return v.z + zReach < zk; }),
                             active.end());
            }
            k += 1.0;
        }
    }

    /// Write the tile's pixels to @a image; the stats.
    void finish(Image& image, std::uint64_t& samples, std::uint64_t& hits) const
    {
        const SplatFrame& f = mF;
        for (int y = 0; y < mH; ++y) {
            for (int x = 0; x < mW; ++x) {
                const size_t p = size_t(y) * size_t(mW) + size_t(x);
                const int ix = mX0 + x, iy = mY0 + y;
                samples += mSamples[p];
                hits += mSamples[p] > 0;
                if (f.blend == BlendMode::Composite) {
                    image.rgba(ix, iy) = mAcc[p].rgba();
                    image.depth(ix, iy) = mAcc[p].depth;
                } else {
                    projectPixel(image, p, ix, iy);
                }
                if (f.aov) mAovs[p].store(image, ix, iy, mN);
            }
        }
    }

private:
    static constexpr float kFar = std::numeric_limits<float>::max();

    /// The screen box of voxel record @a r over the sheets its kernel reaches (tile pixels).
    bool voxelBox(const float* r, int& ix0, int& iy0, int& ix1, int& iy1) const
    {
        const SplatFrame& f = mF;
        const LatticeKernel& k = f.kernel;
        const double z = r[2];
        const double zNear = std::max(z - k.zReach, 1e-3), zFar = z + k.zReach;
        const double sNear = f.pixelsPerMm(zNear), sFar = f.pixelsPerMm(zFar);
        const double s = std::max(sNear, sFar);
        const double hx = kCut * std::sqrt(s * s * k.cxx + f.lowpass * f.lowpass) + s * std::abs(k.mx) * k.zReach;
        const double hy = kCut * std::sqrt(s * s * k.cyy + f.lowpass * f.lowpass) + s * std::abs(k.my) * k.zReach;
        const double w2 = 0.5 * f.camera.width(), h2 = 0.5 * f.camera.height();
        const double xa = w2 + r[0] * sNear, xb = w2 + r[0] * sFar;
        const double ya = h2 - r[1] * sNear, yb = h2 - r[1] * sFar;
        ix0 = std::max(0, int(std::ceil(std::min(xa, xb) - hx - 0.5)) - mX0);
        ix1 = std::min(mW - 1, int(std::floor(std::max(xa, xb) + hx - 0.5)) - mX0);
        iy0 = std::max(0, int(std::ceil(std::min(ya, yb) - hy - 0.5)) - mY0);
        iy1 = std::min(mH - 1, int(std::floor(std::max(ya, yb) + hy - 0.5)) - mY0);
        return ix0 <= ix1 && iy0 <= iy1;
    }

    /// The bits of tile columns [x0, x1] in a row mask.
    static std::uint64_t span(int x0, int x1)
    {
        const std::uint64_t hi = x1 >= 63 ? ~std::uint64_t(0) : (std::uint64_t(2) << x1) - 1;
        return hi & ~((std::uint64_t(1) << x0) - 1);
    }
    bool done(size_t p) const { return (mDone[p / size_t(mW)] >> (p % size_t(mW))) & 1u; }

    /// Whether every pixel of the box is opaque.
    bool opaque(int ix0, int iy0, int ix1, int iy1) const
    {
        if (mDoneCount == 0) return false;
        const std::uint64_t bits = span(ix0, ix1);
        for (int y = iy0; y <= iy1; ++y) if ((mDone[size_t(y)] & bits) != bits) return false;
        return true;
    }

    /// Queue (@a queue(record)) the voxels of leaf @a i that reach this tile, unless the
    /// leaf is hidden.
    template<typename QueueFn>
    void activate(std::uint32_t i, LeafRecords& rec, const QueueFn& queue)
    {
        const SplatFrame& f = mF;
        const SplatLeaf& leaf = f.leaves[i];
        const int bx0 = std::max(0, int(std::floor(leaf.x0)) - mX0), bx1 = std::min(mW - 1, int(std::ceil(leaf.x1)) - mX0);
        const int by0 = std::max(0, int(std::floor(leaf.y0)) - mY0), by1 = std::min(mH - 1, int(std::ceil(leaf.y1)) - mY0);
        if (bx0 > bx1 || by0 > by1 || opaque(bx0, by0, bx1, by1)) return;  // occluded: not even read
        // The first tile to reach a leaf builds its records; another that finds them being
        // built builds its own copy (the same records), so no tile waits.
        const LeafRecords* use = &rec;
        int expected = 0;
        if (rec.state.load(std::memory_order_acquire) != 2) {
            if (rec.state.compare_exchange_strong(expected, 1, std::memory_order_acq_rel)) {
                buildLeafRecords(f, i, rec);
                rec.state.store(2, std::memory_order_release);
            } else if (expected == 1) {
                buildLeafRecords(f, i, mLocal.emplace_back());
                use = &mLocal.back();
            }
        }
        const size_t count = use->data.size() / size_t(f.recordStride);
        for (size_t v = 0; v < count; ++v) {
            const float* r = use->data.data() + v * size_t(f.recordStride);
            int x0, y0, x1, y1;
            if (voxelBox(r, x0, y0, x1, y1)) queue(r);
        }
    }

    /// Splat one voxel record into the sheet: per row the span inside the kernel's cut
    /// (rows already opaque skipped), channels accumulated four at a time.
    template<int Lanes>
    void splat(const SheetFootprint& fp, const float* r)
    {
        const SplatFrame& f = mF;
        const LatticeKernel& kn = f.kernel;
        const float dz = float(fp.z) - r[2];
        const float z2 = dz * dz * mInvSzz;
        if (z2 >= mCut2) return;
        const float reach = std::sqrt(mCut2 - z2);
        const float cx = mCx0 + (r[0] + float(kn.mx) * dz) * float(fp.scale);
        const float cy = mCy0 - (r[1] + float(kn.my) * dz) * float(fp.scale);
        const float hx = reach * fp.sx, hy = reach * fp.sy;
        // Image pixel coordinates throughout, so that no tile rounds differently.
        const int ix0 = std::max(0, floorToInt(cx - hx) + 1 - mX0), ix1 = std::min(mW - 1, floorToInt(cx + hx) - mX0);
        const int iy0 = std::max(0, floorToInt(cy - hy) + 1 - mY0), iy1 = std::min(mH - 1, floorToInt(cy + hy) - mY0);
        if (ix0 > ix1 || iy0 > iy1) return;
        const std::uint64_t bits = span(ix0, ix1);
        const float* ids = r + 3;
        const float* ch = ids + mL;
        const int K = Lanes > 0 ? 4 * Lanes : mK;
        const float amp = fp.amp;
        for (int iy = iy0; iy <= iy1; ++iy) {
            if ((mDone[size_t(iy)] & bits) == bits) continue;  // opaque already
            mRowLo[size_t(iy)] = std::min(mRowLo[size_t(iy)], ix0);
            mRowHi[size_t(iy)] = std::max(mRowHi[size_t(iy)], ix1);
            mRy0 = std::min(mRy0, iy);
            mRy1 = std::max(mRy1, iy);
            // The weight is exp(-(z2 + q) / 2), zero past the cut (the table's last entry).
            const float dy = float(iy + mY0) - cy;
            const float base = z2 + fp.qyy * dy * dy, bx = 2.0f * fp.qxy * dy;
            float* row = mSheet.data() + (size_t(iy) * size_t(mW)) * size_t(K);
            for (int ix = ix0; ix <= ix1; ++ix) {
                const float dx = float(ix + mX0) - cx;
                const float w = amp * f.table.cut((fp.qxx * dx + bx) * dx + base);
                float* dst = row + size_t(ix) * size_t(K);
#if defined(__SSE2__)
                const __m128 wv = _mm_set1_ps(w);
#pragma GCC unroll 8
                for (int c = 0; c < K; c += 4) {
                    _mm_storeu_ps(dst + c, _mm_add_ps(_mm_loadu_ps(dst + c), _mm_mul_ps(wv, _mm_loadu_ps(ch + c))));
                }
#else
                for (int c = 0; c < K; ++c) dst[c] += w * ch[c];
#endif
                if (mL && w > 0.0f) {
                    const float raw = z2 + (fp.rxx * dx + 2.0f * fp.rxy * dy) * dx + fp.ryy * dy * dy;
                    const size_t p = (size_t(iy) * size_t(mW) + size_t(ix)) * size_t(mL);
                    for (int l = 0; l < mL; ++l) {
                        if (raw < mMinR2[p + l]) {
                            mMinR2[p + l] = raw;
                            mIds[p + l] = int(ids[l]);
                        }
                    }
                }
            }
        }
    }

    /// The world position of tile pixel (x, y) on the sheet at depth @a z (scale @a s).
    openvdb::Vec3d sheetPoint(int x, int y, double z, double s) const
    {
        const Camera& cam = mF.camera;
        const double X = (mX0 + x + 0.5 - 0.5 * cam.width()) / s, Y = (0.5 * cam.height() - (mY0 + y + 0.5)) / s;
        return cam.eye() + X * cam.right() + Y * cam.up() + z * cam.forward();
    }

    /// Whether input @a i has data at world point @a pw, ray parameter @a t of pixel @a p.
    SPARSE_INLINE bool hasData(size_t i, float x, float y, double t, size_t p) const
    {
        const SplatInput& in = mF.inputs[i];
        if (!in.readable) return false;
        const pipeline::ResolvedInput& res = *in.res;
        if (res.field != kWholeIndexSpace) {
            const openvdb::Vec3s q = mIndex0[i] + x * mIndexX[i] + y * mIndexY[i];
            if (!res.cellInField(openvdb::Coord(floorToInt(q.x()), floorToInt(q.y()), floorToInt(q.z())))) return false;
        }
        if (!mClips.empty()) {
            const pipeline::RayClip& clip = mClips[p * mN + i];
            if (!clip.empty() && !clip.keeps(t)) return false;
        }
        return true;
    }

    /// Classify, fuse, shade and composite every touched pixel of the sheet, and clear it.
    template<FusionMode M, Path P>
    void compositeSheet(const SheetFootprint& fp)
    {
        const SplatFrame& f = mF;
        const int K = mK;
        const double z = fp.z;
        const pipeline::StageFrame& stage = f.stage;
        const bool project = f.blend != BlendMode::Composite;
        pipeline::InputReadings r;
        pipeline::SampleInputs s;
        // Index positions are linear in the image pixel on a sheet.
        const openvdb::Vec3d w0 = sheetPoint(-mX0, -mY0, z, fp.scale), wx = sheetPoint(1 - mX0, -mY0, z, fp.scale) - w0,
                             wy = sheetPoint(-mX0, 1 - mY0, z, fp.scale) - w0;
        auto linear = [&](const openvdb::Mat4d& m, openvdb::Vec3s& o, openvdb::Vec3s& dx, openvdb::Vec3s& dy) {
            const openvdb::Vec3d a = apply(m, w0);
            o = openvdb::Vec3s(a);
            dx = openvdb::Vec3s(apply(m, w0 + wx) - a);
            dy = openvdb::Vec3s(apply(m, w0 + wy) - a);
        };
        linear(f.refWorldToIndex, mRef0, mRefX, mRefY);
        for (size_t i = 0; i < mN; ++i) linear(f.inputs[i].worldToIndex, mIndex0[i], mIndexX[i], mIndexY[i]);
        for (int y = mRy0; y <= mRy1; ++y) {
            const int x0 = mRowLo[size_t(y)], x1 = mRowHi[size_t(y)];
            mRowLo[size_t(y)] = mW;
            mRowHi[size_t(y)] = -1;
            for (int x = x0; x <= x1; ++x) {
                const size_t p = size_t(y) * size_t(mW) + size_t(x);
                float* a = mSheet.data() + p * size_t(K);
                if (a[0] == 0.0f) continue;
                int* ids = mIds.data() + p * size_t(mL);
                float* minR2 = mMinR2.data() + p * size_t(mL);
                // Normalised by the weights' sum: a partition of unity.
                const float inv = 1.0f / a[0];
                if (!done(p) && (project || f.mayBeVisible(a, inv, ids))) {
                    const float fx = float(x + mX0), fy = float(y + mY0);
                    // Labels: the nearest voxel's id where that voxel was splatted, else the
                    // background (a voxel without data is not splatted).
                    if (mL) {
                        const openvdb::Vec3s q = mRef0 + fx * mRefX + fy * mRefY;
                        const openvdb::Vec3s d(q.x() - float(floorToInt(q.x() + 0.5f)), q.y() - float(floorToInt(q.y() + 0.5f)),
                                               q.z() - float(floorToInt(q.z() + 0.5f)));
                        const float nearest = float(d.lengthSqr() / (f.kernel.sigma * f.kernel.sigma));
                        for (size_t i = 0; i < mN; ++i) {
                            const int slot = f.inputs[i].labelSlot;
                            if (slot >= 0 && !(minR2[slot] <= nearest + 1e-3f)) ids[slot] = f.inputs[i].res->labelBackground;
                        }
                    }
                    const double t = z * double(mStretch[p]);
                    if (project) {
                        projectSample(p, a, inv, ids, t);
                    } else {
                        // Where no input can be visible the sample is transparent under any
                        // weights: nothing to classify.
                        const openvdb::Vec3s& toEye = mToEye[p];
                        const openvdb::Vec3s pws = stage.lights.anyPoint ? openvdb::Vec3s(sheetPoint(x, y, z, fp.scale))
                                                                         : openvdb::Vec3s(0.0f);
                        // A record keeps every input shaded, whatever its weight.
                        if (!f.template classifyChannels<M, P>(mInputs, a, inv, ids, [&](size_t i) { return hasData(i, fx, fy, t, p); },
                                                               stage, f.aov || (P != Path::Post && mRecord), toEye, pws, r, s)) {
                            std::fill(a, a + K, 0.0f);
                            for (int l = 0; l < mL; ++l) minR2[l] = kFar;
                            continue;
                        }
                        ++mSamples[p];
                        if constexpr (P != Path::Post && (M == FusionMode::Shading || M == FusionMode::Colour)) {
                            if (mRecord) recordSample(p, t, r, s);
                        }
                        if (fuseAndComposite<M>(p, s, toEye, pws, t)) {
                            mDone[size_t(y)] |= std::uint64_t(1) << x;
                            ++mDoneCount;
                            if (mRecord) mOpen[p] = 1;
                        }
                    }
                }
                std::fill(a, a + K, 0.0f);
                for (int l = 0; l < mL; ++l) minR2[l] = kFar;
            }
        }
    }

    /// @brief Fuse sample @a s of pixel @a p (at ray parameter @a t) and composite it, its
    /// opacity corrected in perspective for the ray's length between sheets (cf: each
    /// input's, which its per-input output reads); whether the pixel is now opaque.
    template<FusionMode M>
    SPARSE_INLINE bool fuseAndComposite(size_t p, pipeline::SampleInputs& s, const openvdb::Vec3s& toEye,
                                        const openvdb::Vec3s& pw, double t)
    {
        const SplatFrame& f = mF;
        openvdb::Vec3s c;
        float alpha = 0.0f;
        if (!pipeline::fuseStretched<M>(s, mN, f.stage, mStretchOpacity.at(mStretch[p]), toEye, pw, c, alpha)) return false;
        pipeline::FrontToBack& acc = mAcc[p];
        if (f.aov) mAovs[p].template add<M>(s, mN, f.stage, c, alpha, acc.alpha, float(t), f.settings.depthThreshold);
        return acc.add(c, alpha, float(t), mStop, f.settings.depthThreshold);
    }

    /// Keep what the fusion of sample @a s of pixel @a p reads (sf, cf from the models).
    void recordSample(size_t p, double t, const pipeline::InputReadings& r, const pipeline::SampleInputs& s)
    {
        if (std::none_of(s.alphas, s.alphas + mN, [](float a) { return a > 0.0f; })) return;  // transparent under any weights
        std::vector<float>& out = mPixelRecords[p];
        out.push_back(float(t));
        for (size_t i = 0; i < mN; ++i) {
            out.insert(out.end(), {s.shaded[i][0], s.shaded[i][1], s.shaded[i][2], s.alphas[i]});
            if (mRecord->values) out.insert(out.end(), {s.u[i], r.gm[i], float(r.ids[i])});
        }
    }

public:
    /// Start recording the tile into @a tile (null: stop).
    void recordInto(SheetRecord::Tile* tile, const SheetRecord* record)
    {
        mRecord = tile ? record : nullptr;
        mRecordTile = tile;
        const float et = mF.settings.earlyTermination;
        mStop = tile ? 1.0f - (1.0f - et) / SheetRecord::kMargin : et;
        if (tile) {
            mPixelRecords.assign(size_t(mW) * size_t(mH), {});
            mOpen.assign(size_t(mW) * size_t(mH), 0);
        }
    }

    /// Flatten the recording into its tile.
    void finishRecord()
    {
        SheetRecord::Tile& tile = *mRecordTile;
        tile.begin.assign(1, 0);
        for (const std::vector<float>& v : mPixelRecords) {
            tile.data.insert(tile.data.end(), v.begin(), v.end());
            tile.begin.push_back(std::uint32_t(tile.data.size() / size_t(mRecord->stride)));
        }
        tile.open = mOpen;
        std::vector<std::vector<float>>().swap(mPixelRecords);
        recordInto(nullptr, nullptr);
    }

    /// @brief Re-fuse the tile from @a tile of @a record in mode @a M (sf or cf): false where a
    /// pixel stays transparent enough to need samples past its record.
    template<FusionMode M>
    bool replay(const SheetRecord& record, const SheetRecord::Tile& tile)
    {
        const SplatFrame& f = mF;
        pipeline::InputReadings r;
        pipeline::SampleInputs s;
        for (size_t i = 0; i < mN; ++i) {
            r.gm[i] = 0.0f;
            r.ids[i] = mInputs[i]->labelBackground;
            s.u[i] = mInputs[i]->uEmpty;
        }
        const openvdb::Vec3s pw(0.0f);  // sf and cf fuse shaded colours: no position read
        mAcc.assign(mAcc.size(), pipeline::FrontToBack{});
        mSamples.assign(mSamples.size(), 0);
        for (size_t p = 0; p + 1 < tile.begin.size(); ++p) {
            bool done = false;
            for (std::uint32_t j = tile.begin[p]; j < tile.begin[p + 1] && !done; ++j) {
                const float* d = tile.data.data() + size_t(j) * size_t(record.stride);
                const float t = *d++;
                for (size_t i = 0; i < mN; ++i) {
                    s.shaded[i] = openvdb::Vec3s(d[0], d[1], d[2]);
                    s.alphas[i] = d[3];
                    d += 4;
                    if (record.values) {
                        s.u[i] = d[0];
                        r.gm[i] = d[1];
                        r.ids[i] = int(d[2]);
                        d += 3;
                    }
                }
                f.weights.evaluate(s.u, r.gm, r.ids, s.alphas, s.beta, mN);
                ++mSamples[p];
                done = fuseAndComposite<M>(p, s, mToEye[p], pw, t);
            }
            if (!done && tile.open[p]) return false;
        }
        return true;
    }

private:
    /// Projections (monomodal): the sample's value.
    void projectSample(size_t p, const float* a, float inv, const int* ids, double t)
    {
        const SplatFrame& f = mF;
        const SplatInput& in = f.inputs[0];
        if (!pipeline::projectionCounts(f.blend, a[f.dataChannel] * inv)) return;
        ++mSamples[p];
        pipeline::addToProjection(f.blend, f.projectedValue(a, inv, ids), double(in.res->background), float(t), mBest[p], mBestT[p],
                                  mSum[p]);
    }

    void projectPixel(Image& image, size_t p, int ix, int iy) const
    {
        const SplatFrame& f = mF;
        if (mSamples[p] == 0) return;
        double value = mBest[p];
        if (f.blend == BlendMode::Average) {
            // Over every sheet inside the field of view along the ray; the sheets without
            // data hold the background, as in a radiograph.
            openvdb::Vec3d o, d;
            f.camera.ray(ix + 0.5, iy + 0.5, o, d);
            const pipeline::ResolvedInput& res = *f.inputs[0].res;
            const openvdb::BBoxd box(res.field.min().asVec3d() - openvdb::Vec3d(0.5), res.field.max().asVec3d() + openvdb::Vec3d(0.5));
            const openvdb::Vec3d oi = apply(f.refWorldToIndex, o);
            const openvdb::Vec3d di = apply(f.refWorldToIndex, o + d) - oi;
            openvdb::math::Ray<double> ray(oi, di);
            double total = double(mSamples[p]);
            if (ray.clip(box)) {
                const double c = double(mStretch[p]) * f.dz;  // ray length between sheets
                total = std::max(total, std::floor(ray.t1() / c) - std::ceil(ray.t0() / c) + 1.0);
            }
            value = double(res.background) + mSum[p] / total;
        } else if (!std::isfinite(value)) {
            return;
        } else {
            image.depth(ix, iy) = mBestT[p];
        }
        pipeline::writeProjection(image, ix, iy, value, f.valueLo, f.valueHi);
    }

    const SplatFrame& mF;
    int mX0 = 0, mY0 = 0, mW = 0, mH = 0;
    const int mK, mL;
    const size_t mN;
    const pipeline::ResolvedInput* mInputs[kMaxInputs];
    std::vector<float> mSheet, mMinR2;
    std::vector<int> mIds;
    std::vector<pipeline::FrontToBack> mAcc;
    std::vector<std::uint64_t> mDone;  ///< per tile row: the opaque pixels
    int mDoneCount = 0;
    std::vector<float> mStretch;
    std::vector<openvdb::Vec3s> mToEye;
    std::vector<std::uint32_t> mSamples;
    std::vector<pipeline::RayClip> mClips;
    std::vector<double> mBest, mSum;
    std::vector<float> mBestT;
    std::vector<pipeline::InputAovs> mAovs;
    pipeline::StretchOpacity mStretchOpacity;
    std::deque<LeafRecords> mLocal;  ///< records built while another tile built them too
    float mStop = 1.0f;              ///< the opacity at which a pixel is done
    const SheetRecord* mRecord = nullptr;       ///< recording: the record
    SheetRecord::Tile* mRecordTile = nullptr;   ///< and this tile's part
    std::vector<std::vector<float>> mPixelRecords;  ///< per pixel, while recording
    std::vector<std::uint8_t> mOpen;                ///< per pixel: the recording reached its termination
    openvdb::Vec3s mRef0, mRefX, mRefY;  ///< the sheet's reference index position: base, per pixel in x and y
    openvdb::Vec3s mIndex0[kMaxInputs], mIndexX[kMaxInputs], mIndexY[kMaxInputs];  ///< each input's
    float mInvSzz = 1.0f, mCut2 = 9.0f;     ///< the kernel's depth variance, its cut squared
    float mCx0 = 0.0f, mCy0 = 0.0f;         ///< the image centre in pixel coordinates
    int mRy0 = 0, mRy1 = -1;                ///< the sheet's touched rows
    std::vector<int> mRowLo, mRowHi;        ///< and their touched columns
};

} // namespace

bool renderSheets(const SplatFrame& f, bool threaded, Image& image, RenderStats& stats, const ProgressFn& progress,
                  SheetRecord* record, const SheetRecord* replay)
{
    const int w = image.width(), h = image.height(), ts = f.tile;
    const int tilesX = (w + ts - 1) / ts, tilesY = (h + ts - 1) / ts;
    // Bin the leaves into the tiles their screen boxes reach, each tile's by depth.
    std::vector<std::vector<std::uint32_t>> bins(size_t(tilesX) * size_t(tilesY));
    for (size_t i = 0; i < f.leaves.size(); ++i) {
        const SplatLeaf& l = f.leaves[i];
        const int tx0 = std::max(0, int(std::floor(l.x0)) / ts), tx1 = std::min(tilesX - 1, int(std::ceil(l.x1)) / ts);
        const int ty0 = std::max(0, int(std::floor(l.y0)) / ts), ty1 = std::min(tilesY - 1, int(std::ceil(l.y1)) / ts);
        if (l.x1 < 0.0f || l.y1 < 0.0f) continue;
        for (int ty = ty0; ty <= ty1; ++ty)
            for (int tx = tx0; tx <= tx1; ++tx) bins[size_t(ty) * size_t(tilesX) + size_t(tx)].push_back(std::uint32_t(i));
    }
    // A leaf's records are freed once every tile that reads them is done.
    std::unique_ptr<std::atomic<int>[]> readers(new std::atomic<int>[f.leaves.size()]);
    for (size_t i = 0; i < f.leaves.size(); ++i) readers[i] = 0;
    for (auto& b : bins) {
        std::stable_sort(b.begin(), b.end(), [&](std::uint32_t a, std::uint32_t c) { return f.leaves[a].z0 < f.leaves[c].z0; });
        for (std::uint32_t i : b) ++readers[i];
    }
    std::atomic<std::uint64_t> samples{0}, hits{0}, replayedSamples{0};
    std::atomic<bool> incomplete{false};
    if (record) record->tiles.assign(size_t(tilesX) * size_t(tilesY), {});
    std::atomic<int> done{0};
    std::mutex progressMutex;
    tbb::enumerable_thread_specific<std::unique_ptr<TileSweep>> sweeps;
    auto tile = [&](int t) {
        const int tx = t % tilesX, ty = t / tilesX;
        std::unique_ptr<TileSweep>& local = sweeps.local();
        if (!local) local = std::make_unique<TileSweep>(f);
        TileSweep& sweep = *local;
        sweep.reset(tx * ts, ty * ts, std::min(w, (tx + 1) * ts), std::min(h, (ty + 1) * ts));
        const auto& leaves = bins[size_t(t)];
        auto refuse = [&](auto mode) {
            // sf and cf re-fused from the record (and the record's own image made so).
            const SheetRecord& from = replay ? *replay : *record;
            if (!sweep.template replay<decltype(mode)::value>(from, from.tiles[size_t(t)])) incomplete = true;
        };
        if (replay) {
            if (f.mode == FusionMode::Shading) refuse(std::integral_constant<FusionMode, FusionMode::Shading>{});
            else refuse(std::integral_constant<FusionMode, FusionMode::Colour>{});
        }
        if (record) sweep.recordInto(&record->tiles[size_t(t)], record);
        auto run = [&](auto mode, auto path) {
            if (replay) return;
            sweep.template run<decltype(mode)::value, decltype(path)::value>(leaves, f.records.get());
        };
        pipeline::dispatchModePath(f.mode, f.path, run);
        if (record) {
            sweep.finishRecord();
            if (f.mode == FusionMode::Shading) refuse(std::integral_constant<FusionMode, FusionMode::Shading>{});
            else refuse(std::integral_constant<FusionMode, FusionMode::Colour>{});
        }
        std::uint64_t s = 0, hit = 0;
        sweep.finish(image, s, hit);
        if (replay) replayedSamples += s;
        for (std::uint32_t i : leaves) {
            if (--readers[i] == 0) std::vector<float>().swap(f.records[i].data);
        }
        samples += s;
        hits += hit;
        if (progress) {
            const int n = ++done;
            std::lock_guard<std::mutex> lock(progressMutex);
            progress(double(n) / double(tilesX * tilesY));
        }
    };
    const int count = tilesX * tilesY;
    if (threaded) {
        tbb::parallel_for(0, count, [&](int t) { tile(t); }, tbb::simple_partitioner());
    } else {
        for (int t = 0; t < count; ++t) tile(t);
    }
    if (incomplete) return false;
    stats.samples += samples;
    stats.replayed += replayedSamples;
    stats.raysHit += hits;
    stats.rays += std::uint64_t(w) * std::uint64_t(h);
    return true;
}

} // namespace sparse::splat::detail
