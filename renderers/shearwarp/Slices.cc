#include "Frame.h"

#include <sparse/pipeline/Classify.h>
#include <sparse/Sampling.h>
#include <sparse/pipeline/Fuse.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <mutex>

namespace sparse::shearwarp::detail {

namespace {

/// Intermediate scanlines per task: small enough to balance, large enough to keep a slice's
/// leaves warm.
constexpr int kBlock = 8;

/// Where each of the axes a, b, c sits in a leaf's voxel offset (x * 64 + y * 8 + z).
constexpr int kShift[3] = {6, 3, 0};

/// @brief One block of intermediate scanlines swept through every slice front to back: the
/// sheared slices resampled bilinearly (the weights are one pair per slice), and between two
/// slices, where the frame takes several samples per slice interval (ShearFrame::subSlices),
/// the two slices' bilinear samples mixed linearly (trilinear); transparent
/// voxels skipped by the records' visibility masks, opaque pixels by a run/offset image
/// (each opaque pixel holds the distance to a pixel that may not be, path-compressed as in
/// Lacroute's algorithm).
class SliceSweep
{
public:
    SliceSweep(const ShearFrame& f, const std::vector<const Records::Leaf*>& rowLeaves, Intermediate& out)
        : mF(f), mRowLeaves(rowLeaves), mOut(out), mN(f.inputs.size())
    {
        const Records& rec = *f.records;
        mLeavesA = rec.dims[f.axis[0]];
        mLoB = rec.lo[f.axis[1]];
        mLoC = rec.lo[f.axis[2]];
        mDimsB = rec.dims[f.axis[1]];
        mDimsC = rec.dims[f.axis[2]];
        mNoLeaves.assign(size_t(mLeavesA) + 2, nullptr);
        mShiftA = kShift[f.axis[0]];
        mStride = size_t(rec.stride);
        mEmpty = rec.empty.data();
        for (size_t i = 0; i < mN; ++i) mInputs[i] = f.inputs[i].res;
        const int K = f.channels;
        mColA.assign(size_t(K), 0.0f);
        mColB.assign(size_t(K), 0.0f);
        mSample.assign(size_t(K), 0.0f);
        mWords = size_t((f.aHi - f.aLo + 1 + 63) / 64 + 1);
        mVisible.assign(mWords, 0);
        for (std::vector<Row>* rows : {&mRows, &mNextRows}) {
            rows->resize(size_t(kBlock + 1));
            for (Row& r : *rows) r.bits.assign(mWords, 0);
        }
        mToEye = openvdb::Vec3s(-f.camera.forward());
        // Each input's index position of sample (u, v, k) is linear in u, v, k.
        for (size_t i = 0; i < mN; ++i) {
            const openvdb::Mat4d& m = f.inputs[i].worldToIndex;
            const openvdb::Vec3d o = pipeline::apply(m, f.w0);
            mQ0[i] = o;
            mQu[i] = pipeline::apply(m, f.w0 + f.wu) - o;
            mQv[i] = pipeline::apply(m, f.w0 + f.wv) - o;
            mQk[i] = pipeline::apply(m, f.w0 + f.wk) - o;
        }
        mAnyClip = std::any_of(f.resolved.begin(), f.resolved.end(), [](const pipeline::ResolvedInput& r) { return !r.clips.empty(); });
    }

    template<FusionMode M, pipeline::ChannelPath P, bool Project>
    void run(int vBegin, int vEnd)
    {
        const ShearFrame& f = mF;
        const int W = f.width;
        mSkip.assign(size_t(W) * size_t(vEnd - vBegin), 0);
        mOpaque.assign(size_t(vEnd - vBegin), 0);
        int rowsDone = 0;
        const int slices = (f.k1 - f.k0) / f.kStep + 1, n = f.subSlices;
        // Sample s lies on slice k + j / n along the principal axis (toward the next slice).
        for (int s = 0; s < (slices - 1) * n + 1 && rowsDone < vEnd - vBegin; ++s) {
            const int k = f.k0 + (s / n) * f.kStep, j = s % n;
            const double kk = k + double(f.kStep) * double(j) / double(n);
            const double fa = f.u0 + kk * f.sa, fb = f.v0 + kk * f.sb;
            const int ia = int(std::floor(fa)), ib = int(std::floor(fb));
            const float wa = float(fa - ia), wb = float(fb - ib);
            mWc = float(double(j) / double(n));
            // The voxel rows this block's scanlines read on slice k (and the next): vBegin + ib
            // to vEnd + ib.
            for (int v = vBegin; v <= vEnd; ++v) {
                setRow(mRows[size_t(v - vBegin)], v + ib, k);
                if (j > 0) setRow(mNextRows[size_t(v - vBegin)], v + ib, k + f.kStep);
            }
            for (int v = vBegin; v < vEnd; ++v) {
                const int row = v - vBegin;
                if (mOpaque[size_t(row)] == W) continue;
                const Row& r0 = mRows[size_t(row)];
                const Row& r1 = mRows[size_t(row) + 1];
                const Row& r2 = mNextRows[size_t(row)];
                const Row& r3 = mNextRows[size_t(row) + 1];
                const bool next = j > 0 && (r2.any || r3.any);
                if (!r0.any && !r1.any && !next) continue;
                for (size_t w = 0; w < mWords; ++w) mVisible[w] = r0.bits[w] | r1.bits[w];
                if (next) for (size_t w = 0; w < mWords; ++w) mVisible[w] |= r2.bits[w] | r3.bits[w];
                mRow0 = &r0;
                mRow1 = &r1;
                mRow2 = &r2;
                mRow3 = &r3;
                setRowBase(v, kk);
                // Pixel u reads voxels u + ia and u + ia + 1: a run of visible voxels [r0, r1]
                // reaches the pixels [r0 - ia - 1, r1 - ia].
                forEachRun([&](int r0, int r1) {
                    const int p0 = std::max(0, r0 - ia - 1), p1 = std::min(W - 1, r1 - ia);
                    if (p0 <= p1) sweepRun<M, P, Project>(v, row, ia, wa, wb, p0, p1);
                });
                if (mOpaque[size_t(row)] == W) ++rowsDone;
            }
        }
    }

    std::uint64_t samples() const { return mSampleCount; }

private:
    /// One voxel row (b, k) along a: its leaves, its voxels' offset within them, and its
    /// visible voxels (bit r: voxel aLo + r).
    struct Row
    {
        const Records::Leaf* const* leaves = nullptr;  ///< per leaf along a (from the records' box)
        int base = 0;
        bool any = false;
        std::vector<std::uint64_t> bits;
        int b = std::numeric_limits<int>::min(), k = 0;  ///< the row it holds
    };

    /// Row (b, k): its leaves, and the visible voxels from the leaves' masks read a word at a
    /// time (a along z: one byte of a word; along y: one bit of each byte; along x: one bit
    /// of each word).
    void setRow(Row& r, int b, int k) const
    {
        // The samples between two slices read the rows their slices did, until the shear
        // moves them on.
        if (r.b == b && r.k == k) return;
        r.b = b;
        r.k = k;
        const ShearFrame& f = mF;
        std::fill(r.bits.begin(), r.bits.end(), 0);
        r.any = false;
        const int lb = (b >> 3) - mLoB, lc = (k >> 3) - mLoC;
        if (unsigned(lb) >= unsigned(mDimsB) || unsigned(lc) >= unsigned(mDimsC)) {
            r.leaves = mNoLeaves.data() + 1;
            return;
        }
        r.leaves = mRowLeaves.data() + (size_t(lb) * size_t(mDimsC) + size_t(lc)) * size_t(mLeavesA + 2) + 1;
        const int sa = kShift[f.axis[0]], sb = kShift[f.axis[1]], sc = kShift[f.axis[2]];
        r.base = ((b & 7) << sb) | ((k & 7) << sc);
        for (int la = 0; la < mLeavesA; ++la) {
            const Records::Leaf* leaf = r.leaves[la];
            if (!leaf) continue;
            const openvdb::util::NodeMask<3>& m = leaf->visible;
            std::uint64_t bits;
            if (sa == 0) {  // a is z: word x, byte y
                bits = (m.template getWord<std::uint64_t>(openvdb::Index(r.base >> 6)) >> (r.base & 63)) & 0xff;
            } else if (sa == 3) {  // a is y: word x, bit z of each byte
                const std::uint64_t w = m.template getWord<std::uint64_t>(openvdb::Index(r.base >> 6)) >> (r.base & 63);
                bits = ((w & 0x0101010101010101ull) * 0x0102040810204080ull) >> 56;
            } else {  // a is x: bit (y, z) of each word
                bits = 0;
                for (int t = 0; t < 8; ++t) bits |= ((m.template getWord<std::uint64_t>(openvdb::Index(t)) >> r.base) & 1) << t;
            }
            if (!bits) continue;
            r.any = true;
            const int at = la * 8;  // aLo is the box's first voxel
            r.bits[size_t(at >> 6)] |= bits << (at & 63);
            if ((at & 63) > 56) r.bits[size_t(at >> 6) + 1] |= bits >> (64 - (at & 63));
        }
    }

    /// The records of voxel @a a of row @a r, aLo - 1 <= a <= aHi + 1: a pixel reads the
    /// voxels next to a visible one, which may lie on the box's faces (a leaf that dilation
    /// added can hold visible voxels on its far side), and each row's leaves have a null on
    /// either side.
    SPARSE_INLINE const float* voxel(const Row& r, int a) const
    {
        const Records::Leaf* leaf = r.leaves[(a - mF.aLo) >> 3];
        if (!leaf) return mEmpty;
        return leaf->data.data() + size_t(r.base | ((a & 7) << mShiftA)) * mStride;
    }

    /// Call @a fn(r0, r1) for each run of visible voxels (absolute indices along a).
    template<typename Fn>
    void forEachRun(const Fn& fn) const
    {
        const int n = int(mWords) * 64;
        int r = 0;
        while (r < n) {
            // The next set bit from r, then the next clear one.
            std::uint64_t w = mVisible[size_t(r >> 6)] >> (r & 63);
            if (!w) { r = (r | 63) + 1; continue; }
            r += __builtin_ctzll(w);
            int e = r;
            for (;;) {
                const std::uint64_t x = ~mVisible[size_t(e >> 6)] >> (e & 63);
                if (x) { e += __builtin_ctzll(x); break; }
                e = (e | 63) + 1;
                if (e >= n) break;
            }
            fn(r + mF.aLo, e - 1 + mF.aLo);
            r = e;
        }
    }

    /// The first pixel at or after @a u of the row that is not opaque (path-compressed).
    SPARSE_INLINE int nextOpen(int* skip, int u, int width) const
    {
        int x = u;
        while (x < width && skip[x] > 0) x += skip[x];
        for (int y = u; y < x;) {
            const int next = y + skip[y];
            skip[y] = x - y;
            y = next;
        }
        return x;
    }

    /// Column i of the bilinear pair: the rows mixed by @a wb; between slices, mixed by mWc
    /// with the next slice's.
    SPARSE_INLINE void column(int i, float wb, float* out) const
    {
        const float* p = voxel(*mRow0, i);
        const float* q = voxel(*mRow1, i);
        for (int c = 0; c < mF.channels; ++c) out[c] = p[c] + wb * (q[c] - p[c]);
        if (mWc == 0.0f) return;
        const float* p2 = voxel(*mRow2, i);
        const float* q2 = voxel(*mRow3, i);
        for (int c = 0; c < mF.channels; ++c) out[c] = out[c] + mWc * (p2[c] + wb * (q2[c] - p2[c]) - out[c]);
    }

    /// Set the current row's linear bases (scanline @a v, slice @a k, fractional between
    /// slices): sample u then lies at world mRowW + u wu and at each input's index
    /// mRowQ[i] + u mQu[i].
    void setRowBase(int v, double k)
    {
        mRowW = mF.w0 + double(v) * mF.wv + double(k) * mF.wk;
        for (size_t i = 0; i < mN; ++i) mRowQ[i] = mQ0[i] + double(v) * mQv[i] + double(k) * mQk[i];
    }
    openvdb::Vec3d position(int u) const { return mRowW + double(u) * mF.wu; }

    /// Whether input @a i has data at sample u of the current row.
    SPARSE_INLINE bool hasData(size_t i, int u) const
    {
        const pipeline::ChannelInput& in = mF.inputs[i];
        if (!in.readable) return false;
        const pipeline::ResolvedInput& res = *in.res;
        if (res.field != kWholeIndexSpace) {
            const openvdb::Vec3d q = mRowQ[i] + double(u) * mQu[i];
            if (!res.cellInField(openvdb::Coord(floorToInt(q.x()), floorToInt(q.y()), floorToInt(q.z())))) return false;
        }
        if (mAnyClip && !res.clips.empty() && !pipeline::keeps(res.clips, position(u))) return false;
        return true;
    }

    template<FusionMode M, pipeline::ChannelPath P, bool Project>
    void sweepRun(int v, int row, int ia, float wa, float wb, int p0, int p1)
    {
        const ShearFrame& f = mF;
        const int W = f.width, K = f.channels, L = f.labels;
        int* skip = mSkip.data() + size_t(row) * size_t(W);
        float* colA = mColA.data();
        float* colB = mColB.data();
        float* a = mSample.data();
        int ids[kMaxInputs] = {};
        int cached = std::numeric_limits<int>::min();  // the voxel whose column colB holds
        for (int u = Project ? p0 : nextOpen(skip, p0, W); u <= p1; u = Project ? u + 1 : nextOpen(skip, u + 1, W)) {
            const int i = u + ia;
            if (cached == i) std::swap(colA, colB);
            else column(i, wb, colA);
            column(i + 1, wb, colB);
            cached = i + 1;
            for (int c = 0; c < K; ++c) a[c] = colA[c] + wa * (colB[c] - colA[c]);
            if (L) {
                const bool nextSlice = mWc >= 0.5f;
                const Row& nearRow = wb < 0.5f ? (nextSlice ? *mRow2 : *mRow0) : (nextSlice ? *mRow3 : *mRow1);
                const float* near = voxel(nearRow, wa < 0.5f ? i : i + 1) + K;
                for (int l = 0; l < L; ++l) ids[l] = int(near[l]);
            }
            const size_t p = size_t(v) * size_t(W) + size_t(u);
            if constexpr (Project) {
                project(p, a, ids, u);
            } else {
                if (!f.mayBeVisible(a, 1.0f, ids)) continue;
                const openvdb::Vec3d pw = position(u);
                const openvdb::Vec3s pws = f.stage.lights.anyPoint ? openvdb::Vec3s(pw) : openvdb::Vec3s(0.0f);
                if (!f.template classifyChannels<M, P>(mInputs, a, 1.0f, ids, [&](size_t n) { return hasData(n, u); }, f.stage,
                                                       f.aov, mToEye, pws, mR, mS)) {
                    continue;
                }
                ++mSampleCount;
                ++mOut.samples[p];
                const float t = float(f.depthOf(pw));
                openvdb::Vec3s c;
                float alpha = 0.0f;
                if (!pipeline::fuseSample<M>(mS, mN, f.stage, mToEye, pws, c, alpha)) continue;
                pipeline::FrontToBack& acc = mOut.acc[p];
                if (f.aov) mOut.aovs[p].template add<M>(mS, mN, f.stage, c, alpha, acc.alpha, t, f.settings.depthThreshold);
                if (acc.add(c, alpha, t, f.settings.earlyTermination, f.settings.depthThreshold)) {
                    skip[u] = 1;
                    ++mOpaque[size_t(row)];
                }
            }
        }
    }

    /// Projections (monomodal): the sample's value, where it holds data.
    void project(size_t p, const float* a, const int* ids, int u)
    {
        const ShearFrame& f = mF;
        if (!pipeline::projectionCounts(f.blend, a[f.dataChannel]) || !hasData(0, u)) return;
        ++mSampleCount;
        ++mOut.samples[p];
        pipeline::addToProjection(f.blend, f.projectedValue(a, 1.0f, ids), double(f.inputs[0].res->background),
                                  float(f.depthOf(position(u))), mOut.best[p], mOut.bestT[p], mOut.sum[p]);
    }

    const ShearFrame& mF;
    const std::vector<const Records::Leaf*>& mRowLeaves;  ///< the records' leaves by (b, c, a), see compositeSlices()
    Intermediate& mOut;
    int mLeavesA = 0, mLoB = 0, mLoC = 0, mDimsB = 0, mDimsC = 0;
    std::vector<const Records::Leaf*> mNoLeaves;  ///< a row outside the records' box (nulls, with the sentinels)
    int mShiftA = 0;                              ///< axis a's shift in a leaf's voxel offset
    size_t mStride = 1;                           ///< floats per voxel record
    const float* mEmpty = nullptr;                ///< the record of empty space
    std::vector<Row> mRows;                       ///< the block's rows on the current slice
    std::vector<Row> mNextRows;                   ///< and on the next, between slices
    const Row* mRow0 = nullptr;                   ///< the pair the current scanline reads
    const Row* mRow1 = nullptr;
    const Row* mRow2 = nullptr;                   ///< and on the next slice
    const Row* mRow3 = nullptr;
    float mWc = 0.0f;                             ///< the next slice's weight (0 on a slice)
    const size_t mN;
    const pipeline::ResolvedInput* mInputs[kMaxInputs];
    std::vector<float> mColA, mColB, mSample;
    std::vector<std::uint64_t> mVisible;
    size_t mWords = 1;
    std::vector<int> mSkip, mOpaque;
    openvdb::Vec3s mToEye;
    openvdb::Vec3d mQ0[kMaxInputs], mQu[kMaxInputs], mQv[kMaxInputs], mQk[kMaxInputs];
    openvdb::Vec3d mRowW, mRowQ[kMaxInputs];  ///< the current row's bases (setRowBase())
    bool mAnyClip = false;
    pipeline::InputReadings mR;
    pipeline::SampleInputs mS;
    std::uint64_t mSampleCount = 0;
};

} // namespace

std::uint64_t compositeSlices(const ShearFrame& f, bool threaded, Intermediate& out, const ProgressFn& progress)
{
    const size_t pixels = size_t(f.width) * size_t(f.height);
    const bool project = f.blend != BlendMode::Composite;
    out.acc.assign(pixels, pipeline::FrontToBack());
    out.samples.assign(pixels, 0);
    if (f.aov) {
        out.aovs.resize(pixels);
        for (pipeline::InputAovs& a : out.aovs) a.reset(f.inputs.size());
    }
    if (project) {
        out.best.assign(pixels, f.blend == BlendMode::Maximum ? -HUGE_VAL : HUGE_VAL);
        out.sum.assign(pixels, 0.0);
        out.bestT.assign(pixels, std::numeric_limits<float>::infinity());
    }
    // The records' leaves ordered by (b, c, a): a row's leaves side by side, between two
    // nulls (the voxels a pixel reads just outside the box).
    const Records& rec = *f.records;
    const int da = rec.dims[f.axis[0]], db = rec.dims[f.axis[1]], dc = rec.dims[f.axis[2]];
    std::vector<const Records::Leaf*> rowLeaves(size_t(da + 2) * size_t(db) * size_t(dc), nullptr);
    for (int lb = 0; lb < db; ++lb) {
        for (int lc = 0; lc < dc; ++lc) {
            for (int la = 0; la < da; ++la) {
                openvdb::Coord c;
                c[f.axis[0]] = (rec.lo[f.axis[0]] + la) * 8;
                c[f.axis[1]] = (rec.lo[f.axis[1]] + lb) * 8;
                c[f.axis[2]] = (rec.lo[f.axis[2]] + lc) * 8;
                rowLeaves[(size_t(lb) * size_t(dc) + size_t(lc)) * size_t(da + 2) + size_t(la) + 1] = rec.leaf(c);
            }
        }
    }
    const int blocks = (f.height + kBlock - 1) / kBlock;
    std::atomic<std::uint64_t> samples{0};
    std::atomic<int> finished{0};
    std::mutex progressMutex;
    auto block = [&](int b) {
        SliceSweep sweep(f, rowLeaves, out);
        const int v0 = b * kBlock, v1 = std::min(f.height, v0 + kBlock);
        pipeline::dispatchModePath(f.mode, f.path, [&](auto mode, auto path) {
            if (project) sweep.template run<decltype(mode)::value, decltype(path)::value, true>(v0, v1);
            else sweep.template run<decltype(mode)::value, decltype(path)::value, false>(v0, v1);
        });
        samples += sweep.samples();
        const int n = ++finished;
        if (progress) {
            std::lock_guard<std::mutex> lock(progressMutex);
            progress(0.95 * double(n) / double(blocks));
        }
    };
    if (threaded) tbb::parallel_for(0, blocks, block);
    else for (int b = 0; b < blocks; ++b) block(b);
    return samples;
}

void warpImage(const ShearFrame& f, const Intermediate& in, bool threaded, Image& image)
{
    const int W = f.width, H = f.height;
    const bool project = f.blend != BlendMode::Composite;
    const size_t n = f.inputs.size();
    const pipeline::ResolvedInput& res0 = *f.inputs[0].res;
    // The projected value of intermediate pixel p (NaN where no sample had data).
    auto projected = [&](size_t p, int u, int v) -> double {
        if (in.samples[p] == 0) return std::numeric_limits<double>::quiet_NaN();
        if (f.blend != BlendMode::Average) return in.best[p];
        // Over every slice inside the field of view along the ray; the slices without data
        // hold the background, as in a radiograph.
        double total = double(in.samples[p]);
        if (res0.field != kWholeIndexSpace) {
            double lo = -HUGE_VAL, hi = HUGE_VAL;
            const double s[3] = {f.sa, f.sb, 0.0}, base[3] = {u + double(f.u0), v + double(f.v0), 0.0};
            for (int e = 0; e < 3; ++e) {
                const int ax = f.axis[e];
                const double fl = res0.field.min()[ax], fh = res0.field.max()[ax];
                if (e == 2) { lo = std::max(lo, fl); hi = std::min(hi, fh); continue; }
                if (std::abs(s[e]) < 1e-12) {
                    if (base[e] < fl || base[e] > fh) hi = -HUGE_VAL;
                    continue;
                }
                const double k0 = (fl - base[e]) / s[e], k1 = (fh - base[e]) / s[e];
                lo = std::max(lo, std::min(k0, k1));
                hi = std::min(hi, std::max(k0, k1));
            }
            if (hi >= lo) total = std::max(total, (std::floor(hi) - std::ceil(lo)) * f.subSlices + 1.0);
        }
        return double(res0.background) + in.sum[p] / total;
    };
    const double* m = f.unwarp;
    auto rowFn = [&](int y) {
        // The pixels of this row whose centre falls within a pixel of the intermediate image:
        // -1 < u < W and -1 < v < H, linear in x.
        const double py = y + 0.5;
        double lo = 0.0, hi = image.width() - 1.0;
        auto clip = [&](double at0, double slope, double below, double above) {
            if (std::abs(slope) < 1e-12) {
                if (at0 <= below || at0 >= above) hi = -1.0;
                return;
            }
            const double x0 = (below - at0) / slope - 0.5, x1 = (above - at0) / slope - 0.5;
            lo = std::max(lo, std::floor(std::min(x0, x1)));
            hi = std::min(hi, std::ceil(std::max(x0, x1)));
        };
        clip(m[0] + py * m[2], m[1], -1.0, double(W));
        clip(m[3] + py * m[5], m[4], -1.0, double(H));
        for (int x = int(lo); x <= int(hi); ++x) {
            const double px = x + 0.5;
            const double u = m[0] + px * m[1] + py * m[2];
            const double v = m[3] + px * m[4] + py * m[5];
            const int iu = int(std::floor(u)), iv = int(std::floor(v));
            if (iu < -1 || iv < -1 || iu >= W || iv >= H) continue;
            const float fu = float(u - iu), fv = float(v - iv);
            const int nu = std::lround(u) , nv = std::lround(v);
            const bool nearIn = nu >= 0 && nv >= 0 && nu < W && nv < H;
            const size_t nearest = nearIn ? size_t(nv) * size_t(W) + size_t(nu) : 0;
            // The four neighbours and their weights (outside the image: transparent).
            size_t at[4];
            float w[4];
            int count = 0;
            for (int c = 0; c < 4; ++c) {
                const int cu = iu + (c & 1), cv = iv + (c >> 1);
                if (cu < 0 || cv < 0 || cu >= W || cv >= H) continue;
                at[count] = size_t(cv) * size_t(W) + size_t(cu);
                w[count] = ((c & 1) ? fu : 1.0f - fu) * ((c >> 1) ? fv : 1.0f - fv);
                ++count;
            }
            if (project) {
                // Values are not additive: the mean of the neighbours holding one.
                double sum = 0.0, weight = 0.0;
                float t = std::numeric_limits<float>::infinity();
                for (int c = 0; c < count; ++c) {
                    const int cu = int(at[c] % size_t(W)), cv = int(at[c] / size_t(W));
                    const double value = projected(at[c], cu, cv);
                    if (std::isnan(value) || w[c] <= 0.0f) continue;
                    sum += double(w[c]) * value;
                    weight += double(w[c]);
                }
                if (weight <= 0.0) continue;
                const double value = sum / weight;
                if (nearIn && f.blend != BlendMode::Average) t = in.bestT[nearest];
                image.depth(x, y) = t;
                pipeline::writeProjection(image, x, y, value, f.valueLo, f.valueHi);
                continue;
            }
            openvdb::Vec4s rgba(0.0f);
            for (int c = 0; c < count; ++c) rgba += w[c] * in.acc[at[c]].rgba();
            if (rgba[3] <= 0.0f) continue;
            image.rgba(x, y) = rgba;
            if (nearIn) image.depth(x, y) = in.acc[nearest].depth;
            if (f.aov) {
                for (size_t i = 0; i < n; ++i) {
                    Image::Layer& layer = image.layers()[i];
                    const size_t q = layer.index(x, y, image.width());
                    openvdb::Vec4s lr(0.0f);
                    float lw = 0.0f;
                    for (int c = 0; c < count; ++c) {
                        const pipeline::InputAovs& a = in.aovs[at[c]];
                        lr += w[c] * a.rgba[i];
                        lw += w[c] * (a.total > 0.0f ? a.weight[i] / a.total : 0.0f);
                    }
                    layer.rgba[q] = lr;
                    layer.weight[q] = lw;
                    if (nearIn) layer.depth[q] = in.aovs[nearest].depth[i];
                }
            }
        }
    };
    if (threaded) tbb::parallel_for(0, image.height(), rowFn);
    else for (int y = 0; y < image.height(); ++y) rowFn(y);
}

} // namespace sparse::shearwarp::detail
