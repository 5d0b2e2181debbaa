#include "FusedMarch.h"

#include "RayRecord.h"

#include <sparse/pipeline/Classify.h>
#include <sparse/pipeline/Fuse.h>
#include <sparse/pipeline/Surface.h>

#include <cmath>

namespace sparse::raycast::detail {

namespace {

/// Per-task state of a fused render: the union's intersector, and per readable input a brick
/// cursor; and the tile a recording render writes.
struct FusedTask
{
    Intersector inter;
    std::vector<std::optional<BrickCursor>> cursors;
    std::vector<std::optional<openvdb::FloatGrid::ConstAccessor>> distances;  ///< per surface
    RayT ray;                    ///< this pixel's ray in the union's index space
    double shift = 0.0;          ///< its lattice's offset (Frame::shift())
    openvdb::Vec3d origin;       ///< and its world origin, moved back by that
    double start = 0.0;          ///< where it may start marching
    std::vector<RayT> rays;      ///< and in each input's
    pipeline::RayClip clips[kMaxInputs];  ///< the pixel's ray through each input's cutaway
    double clipHi = HUGE_VAL;             ///< no input keeps a sample past this
    RayRecord* record = nullptr;       ///< recording renders: the record,
    RayRecord::Tile* tile = nullptr;   ///< the pixel's tile
    double kNext = -1.0;               ///< and where its ray's record stops
    pipeline::InputAovs aovs;          ///< the pixel's per-input outputs (FusedFrame::aov)
    explicit FusedTask(const FusedFrame& fusedFrame)
        : inter(*fusedFrame.spans->intersector), cursors(fusedFrame.inputs.size()), distances(fusedFrame.inputs.size()),
          rays(fusedFrame.inputs.size())
    {
        for (size_t i = 0; i < fusedFrame.inputs.size(); ++i) {
            const FusedInput& in = fusedFrame.inputs[i];
            if (in.readable) cursors[i].emplace(*in.volume->bricks, in.volume->visible, in.volume->dataField);
            if (in.distances) distances[i].emplace(in.distances->getConstAccessor());
        }
    }
};

/// @brief Front-to-back composition of one ray through all inputs, fused in mode @a M.
/// @a Preshaded: cf from pre-shaded models. @a Record: also write the ray's fusion inputs to
/// the task's record tile (every input classified and shaded, whatever its weight), past
/// termination. One per ray; run() marches it.
template<FusionMode M, bool Preshaded, bool Record>
class FusedRay
{
public:
    FusedRay(FusedTask& task, const FusedFrame& fusedFrame, const Frame& frame, const openvdb::Vec3d& worldDir)
        : mTask(task), mFused(fusedFrame), mFrame(frame), mStage(frame.stage), mDir(worldDir), mToEye(-openvdb::Vec3s(worldDir)),
          mCount(fusedFrame.inputs.size())
    {
        for (size_t i = 0; i < mCount; ++i) {
            mInputs[i] = &fusedFrame.inputs[i].resolved;
            mRead.absent[i] = !fusedFrame.inputs[i].readable;  // an empty modality has no data anywhere
            setEmpty(i);
            mStates[i] = CellState::kNoLeaf;
            mDistanceK[i] = -HUGE_VAL;
            mDistance[i] = 0.0f;
            mDistanceKnown[i] = false;
            mLastK[i] = -HUGE_VAL;
            mLastOn[i] = false;
            mSegments = mSegments || fusedFrame.inputs[i].resolved.preintegrate;
            if (!fusedFrame.inputs[i].readable) continue;
            // A surface has no matter between its crossings: no sample reads it (its
            // distance, for the weights, comes from crossings()).
            if (fusedFrame.inputs[i].resolved.surface) mSurfaces[mSurfaceCount++] = i;
            else mLive[mLiveCount++] = i;
            mEyes[i] = openvdb::Vec3s(task.rays[i].eye());
            mDirs[i] = openvdb::Vec3s(task.rays[i].dir());
        }
    }

    /// March from lattice index @a kFrom with what the ray gathered before in @a acc and @a r.
    RayResult run(pipeline::FrontToBack acc, RayResult r, double kFrom)
    {
        SpanWindows spans(mTask.inter, mTask.ray, mTask.start, mFrame.window);
        // A recording render keeps the image's result at termination and records on.
        RayResult image;
        bool imageDone = false;
        const float recordStop = 1.0f - (1.0f - mFrame.settings.earlyTermination) / RayRecord::kMargin;
        // pf, pgf and mf without records or per-input outputs shade four samples at a time:
        // each sample's opacity is composited when it is taken (the ray stops where it
        // always did), its colour once its batch is shaded.
        constexpr bool kBatchable = !Record && pipeline::fusesMaterial(M);
        const bool batch = kBatchable && !mFused.aov && mStage.shade;
        pipeline::BatchedFrontToBack batched(acc, mStage, mToEye);
        double t0, t1, k = kFrom;
        // Surfaces: the crossings between lattice points k - 1 and k composite before
        // sample k; true once the ray is done.
        auto crossed = [&](double kk) {
            if constexpr (Record) {
                return false;  // rays through surfaces are not recorded
            } else {
                if (mSurfaceCount == 0 || !crossings(kk, acc, r)) return false;
                batched.flush();
                return true;
            }
        };
        while (spans.next(t0, t1)) {
            if (t0 > mTask.clipHi) break;  // past what every input's cutaway keeps
            // With pre-integration a span's last sample that shows something closes its
            // segment at the next lattice point, past the span.
            for (k = std::max(k, std::ceil(t0 / mFrame.step)); k * mFrame.step <= t1 || closes(k); k += 1.0) {
                const double t = k * mFrame.step;
                if (crossed(k)) return finished(acc, r);
                mK = k;
                if (!gather(t)) continue;
                ++r.samples;
                const openvdb::Vec3s pw = mStage.position(mTask.origin, t, mDir);
                classifyAndWeigh(pw);
                // A sample where no input has opacity is transparent under any weights: it
                // is not recorded.
                if constexpr (Record && M != FusionMode::Property) {
                    // (With a joint function the sample's one material decides.)
                    if (mSample.joint ? mSample.joint->alpha > 0.0f
                                      : std::any_of(mSample.alphas, mSample.alphas + mCount, [](float a) { return a > 0.0f; })) {
                        mTask.record->recordSample<M>(*mTask.tile, mFused, t, mSample, mRead.values, mRead.gm, mRead.ids, mRead.absent);
                    }
                }
                float a = 0.0f;
                if constexpr (kBatchable) {
                    if (batch) {
                        Material m;
                        openvdb::Vec3s g;
                        if (!pipeline::fuseMaterial<M>(mSample, mCount, mStage, m, g, a)) continue;
                        if (batched.add(m, g, pw, a, float(t), mFrame.settings.earlyTermination, mFrame.settings.depthThreshold)) {
                            return finished(acc, r);
                        }
                        continue;
                    }
                }
                openvdb::Vec3s c(0.0f);
                if (!pipeline::fuseSample<M>(mSample, mCount, mStage, mToEye, pw, c, a)) continue;
                if (mFused.aov) {
                    mTask.aovs.template add<M>(mSample, mCount, mStage, c, a, acc.alpha, float(t), mFrame.settings.depthThreshold);
                }
                if (!addSample(acc, c, a, t, mFrame)) continue;
                if constexpr (!Record) return finished(acc, r);
                if (!imageDone) {
                    image = finished(acc, r);
                    imageDone = true;
                }
                if (acc.alpha >= recordStop) {
                    mTask.kNext = k + 1.0;
                    image.samples = r.samples;
                    return image;
                }
            }
            // A crossing in the span's last half-step lies before the first lattice point past it.
            if (crossed(k)) return finished(acc, r);
        }
        if constexpr (Record) {
            mTask.kNext = -1.0;
            if (imageDone) {
                image.samples = r.samples;
                return image;
            }
        }
        batched.flush();
        return finished(acc, r);
    }

private:
    /// What input @a i reads in its inactive region (its background) or, where it has no
    /// data at all (mRead.absent: outside its field of view, cut away, or an empty modality),
    /// the empty sample; inputs never readable keep it throughout.
    SPARSE_INLINE void setEmpty(size_t i)
    {
        const FusedInput& input = mFused.inputs[i];
        const pipeline::ResolvedInput& res = input.resolved;
        mRead.ids[i] = res.labelBackground;
        mSample.g[i] = openvdb::Vec3s(0.0f);
        mRead.gm[i] = 0.0f;
        mRead.values[i] = res.background;
        mSample.u[i] = res.uEmpty;
        mSample.shaded[i] = mRead.absent[i] ? openvdb::Vec3s(0.0f) : input.shadedEmpty;
        mSample.alphas[i] = mRead.absent[i] ? 0.0f : input.shadedEmptyAlpha;
        mRead.rgb[i] = openvdb::Vec3s(0.0f);
        mRead.segment[i] = false;
    }

    /// Read every input at lattice point mK, ray parameter @a t; false where no input can be
    /// visible there.
    SPARSE_INLINE bool gather(double t)
    {
        mOnLattice = true;
        // First the cells alone: most lattice points inside the union of spans lie in no
        // input's visible cells and need no interpolation.
        return locate(t) && readLocated();
    }

    /// Find every input's cell at ray parameter @a t, and whether it has data there; whether
    /// any of them is a visible one.
    SPARSE_INLINE bool locate(double t)
    {
        bool anyOn = false;
        for (size_t j = 0; j < mLiveCount; ++j) {
            const size_t i = mLive[j];
            mCells[i] = Cell(mEyes[i] + mDirs[i] * float(t));
            BrickCursor& cursor = *mTask.cursors[i];
            const CellState state = cursor.state(mCells[i].c);
            // No data: cut away, or outside the field of view, which only a cell of a brick
            // on its border, or of none, can be.
            const pipeline::RayClip& clip = mTask.clips[i];
            mRead.absent[i] = (!cursor.brickInField() && !mFused.inputs[i].resolved.cellInField(mCells[i].c)) ||
                              (!clip.empty() && !clip.keeps(t));
            mStates[i] = mRead.absent[i] ? CellState::kOff : state;
            anyOn = anyOn || mStates[i] == CellState::kOn ||
                    (mSegments && mOnLattice && state == CellState::kOff && closes(i, mK));
        }
        return anyOn;
    }

    /// Read every input in the cells locate() found; whether any makes the sample visible.
    SPARSE_INLINE bool readLocated()
    {
        bool anyVisible = false;
        for (size_t j = 0; j < mLiveCount; ++j) {
            const size_t i = mLive[j];
            if (mRead.absent[i] || mStates[i] == CellState::kNoLeaf) {
                setEmpty(i);
                continue;
            }
            anyVisible = read(i, mStates[i] == CellState::kOn) || anyVisible;
        }
        return anyVisible;
    }

    /// Read input @a i in its current cell (@a on: a visible one); whether it makes the
    /// sample visible.
    SPARSE_INLINE bool read(size_t i, bool on)
    {
        const FusedInput& input = mFused.inputs[i];
        const pipeline::ResolvedInput& res = input.resolved;
        const Cell& cell = mCells[i];
        const BrickCursor& cursor = *mTask.cursors[i];
        if constexpr (Preshaded) {
            // Colour and opacity interpolated from the pre-shaded voxels (the brick of the
            // same index); the value only where the weights read it.
            const Bricks& sb = *input.shaded;
            const openvdb::Vec4s c = sb.trilinear(sb.brick(cursor.index()), cell.c.x() & 7, cell.c.y() & 7,
                                                  cell.c.z() & 7, cell.fx, cell.fy, cell.fz);
            mSample.shaded[i] = openvdb::Vec3s(c[0], c[1], c[2]);
            mSample.alphas[i] = mStage.stepOpacity(c[3]);
            if (!mFused.weightsReadValues) return on;
        }
        bool visible = on;
        const openvdb::Vec4s vg = cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
        mSample.g[i] = openvdb::Vec3s(vg[0], vg[1], vg[2]) * res.invRange;
        if (res.label) {
            const int id = cursor.nearestLabel(cell.c, cell.fx, cell.fy, cell.fz);
            mRead.ids[i] = id;
            mSample.u[i] = id != res.labelBackground ? 1.0f : 0.0f;
            const bool matter = res.preintegrate && mOnLattice && readFront(i, vg, id, on);
            if constexpr (!Preshaded) {
                // With pre-integration the segment shows either end's label.
                visible = matter || (on && (M == FusionMode::Property || res.cls.labels.classify(id).alpha > 0.0f));
            }
        } else {
            mRead.values[i] = vg[3];
            mSample.u[i] = (vg[3] - res.lo) * res.invRange;
            if (res.preintegrate && mOnLattice) visible = readFront(i, vg, 0, on) || visible;
            if (input.colour) {
                const Bricks& cb = *input.colour;
                const openvdb::Vec4s c = cb.trilinear(cb.brick(cursor.index()), cell.c.x() & 7, cell.c.y() & 7,
                                                      cell.c.z() & 7, cell.fx, cell.fy, cell.fz);
                mRead.rgb[i] = openvdb::Vec3s(c[0], c[1], c[2]);
            }
        }
        if (res.needGradientMagnitude) mRead.gm[i] = mSample.g[i].length();
        return visible;
    }

    /// Pre-integration: whether input @a i's segment from lattice point @a k - 1 ends at
    /// @a k whatever its cell shows (its front sample showed something).
    SPARSE_INLINE bool closes(size_t i, double k) const
    {
        return mFused.inputs[i].resolved.preintegrate && mLastK[i] == k - 1.0 && mLastOn[i];
    }
    /// Whether any input's segment ends at lattice point @a k (closes()).
    bool closes(double k) const
    {
        if (!mSegments) return false;
        for (size_t j = 0; j < mLiveCount; ++j) if (closes(mLive[j], k)) return true;
        return false;
    }

    /// @brief Pre-integration: input @a i's front sample, at lattice point mK - 1 (the last
    /// one read if it was that one, else read there), into mRead; its current (gradient,
    /// value) @a vg and id @a id kept for the next segment (@a on: in a visible cell). The
    /// segment's normal is the mean of its ends' gradients. Whether the segment has matter.
    SPARSE_INLINE bool readFront(size_t i, const openvdb::Vec4s& vg, int id, bool on)
    {
        const pipeline::ResolvedInput& res = mFused.inputs[i].resolved;
        openvdb::Vec4s front = mLast[i];
        int frontId = mLastId[i];
        if (mLastK[i] != mK - 1.0) {
            front = mTask.cursors[i]->peek(Cell(mEyes[i] + mDirs[i] * float((mK - 1.0) * mFrame.step)), mCells[i].c,
                                           openvdb::Vec4s(0.0f, 0.0f, 0.0f, res.background), res.label ? &frontId : nullptr,
                                           res.labelBackground);
        }
        mRead.segment[i] = true;
        mRead.frontValues[i] = front[3];
        mRead.frontIds[i] = frontId;
        mLastK[i] = mK;
        mLast[i] = vg;
        mLastId[i] = id;
        mSample.g[i] = 0.5f * (mSample.g[i] + openvdb::Vec3s(front[0], front[1], front[2]) * res.invRange);
        const bool matter = res.label ? res.cls.labels.classify(frontId).alpha > 0.0f || res.cls.labels.classify(id).alpha > 0.0f
                          : res.preintegrated->stepAlpha(res.preintegrated->bin(front[3]), res.preintegrated->bin(vg[3])) > 0.0f;
        mLastOn[i] = on || matter;
        return matter;
    }

    /// @brief Surface input @a i's signed distance at ray parameter @a t into @a d (and,
    /// with @a gradient, its world gradient); false where it has no bricks there (no
    /// crossing can be near: the narrow band and the bricks around it hold every one).
    /// Unless @a exact, in a cell the surface does not cross only its sign is right (the
    /// distance at the cell's origin, which has the sign of every point of the cell).
    SPARSE_INLINE bool distance(size_t i, double t, float& d, bool exact, openvdb::Vec3s* gradient = nullptr)
    {
        const Cell cell(mEyes[i] + mDirs[i] * float(t));
        BrickCursor& cursor = *mTask.cursors[i];
        const CellState state = cursor.state(cell.c);
        if (state == CellState::kNoLeaf) return false;
        if (state == CellState::kOff && !exact && !gradient) {
            d = cursor.originValue(cell.c);
            return true;
        }
        const openvdb::Vec4s vg = cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
        d = vg[3];
        if (gradient) *gradient = openvdb::Vec3s(vg[0], vg[1], vg[2]);
        return true;
    }

    /// Surface input @a i's value at ray parameter @a t for the weights: its distance @a d
    /// where it has bricks (@a known), else its tiles' (the band's value, with its sign).
    void setDistance(size_t i, double t, bool known, float d)
    {
        if (!known) {
            const Cell cell(mEyes[i] + mDirs[i] * float(t));
            d = mTask.distances[i]->getValue(cell.c);
        }
        const pipeline::ResolvedInput& res = mFused.inputs[i].resolved;
        mRead.values[i] = d;
        mSample.u[i] = (d - res.lo) * res.invRange;
    }

    /// @brief Composite, in depth order, every surface crossing between lattice points
    /// @a k - 1 and @a k (each interval once; pipeline/Surface.h); true once the ray may stop.
    bool crossings(double k, pipeline::FrontToBack& acc, RayResult& r)
    {
        if (k <= mCheckedK) return false;
        struct Hit { double t; size_t input; };
        Hit hits[kMaxInputs];
        size_t count = 0;
        for (size_t j = 0; j < mSurfaceCount; ++j) {
            const size_t i = mSurfaces[j];
            // The distance at k - 1: kept from the interval before, else read.
            float before = mDistance[i], after = 0.0f;
            const bool exact = mFused.weightsReadValues;  // the weights read the distance itself
            const bool known = mDistanceK[i] == k - 1.0 ? mDistanceKnown[i] : distance(i, (k - 1.0) * mFrame.step, before, exact);
            mDistanceKnown[i] = distance(i, k * mFrame.step, after, exact);
            mDistanceK[i] = k;
            mDistance[i] = after;
            if (exact) setDistance(i, k * mFrame.step, mDistanceKnown[i], after);
            if (!known || !mDistanceKnown[i] || !pipeline::crosses(before, after)) continue;
            // The bracket's ends exactly, then its root.
            const double ta = (k - 1.0) * mFrame.step, tb = k * mFrame.step;
            distance(i, ta, before, true);
            distance(i, tb, after, true);
            const double tc = pipeline::findCrossing([&](double t) {
                float d = 0.0f;
                return distance(i, t, d, true) ? d : after;
            }, ta, before, tb, after, 1e-4 * mFrame.step);
            hits[count++] = Hit{tc, i};
        }
        mCheckedK = k;
        if (count == 0) return false;
        for (size_t h = 1; h < count; ++h) {  // in depth order (a few at most)
            for (size_t j = h; j > 0 && hits[j].t < hits[j - 1].t; --j) std::swap(hits[j], hits[j - 1]);
        }
        for (size_t h = 0; h < count; ++h) {
            const size_t i = hits[h].input;
            const double tc = hits[h].t;
            // Cut away, or outside its field of view.
            const pipeline::ResolvedInput& res = mFused.inputs[i].resolved;
            const pipeline::RayClip& clip = mTask.clips[i];
            if ((!clip.empty() && !clip.keeps(tc)) || !res.cellInField(Cell(mEyes[i] + mDirs[i] * float(tc)).c)) continue;
            float d = 0.0f;
            openvdb::Vec3s g(0.0f);
            distance(i, tc, d, true, &g);
            // The weights where the surface is crossed: every input read there when they
            // read values (a rule on a distance or a value), else any reading does.
            if (mFused.weightsReadValues) {
                mOnLattice = false;  // no segment ends here
                locate(tc);
                readLocated();
                surfaceDistancesAt(tc);
            }
            float beta = 1.0f;  // opacity weights: the crossing is the only matter there
            if (mFused.weights.kind != WeightFunction::Kind::Opacity) {
                mFused.weights.evaluate(mSample.u, mRead.gm, mRead.ids, mSample.alphas, mSample.beta, mCount);
                beta = mSample.beta[i];
            }
            const openvdb::Vec3s pw = mStage.position(mTask.origin, tc, mDir);
            openvdb::Vec3s c(0.0f);
            float a = 0.0f;
            pipeline::shadeCrossing(mFused.inputs[i].resolved, g, beta, mStage, mToEye, pw, c, a);
            if (a <= 0.0f) continue;
            ++r.samples;
            if (mFused.aov) {
                mTask.aovs.addCrossing(i, c, a, mFused.inputs[i].resolved.surfaceMaterial.alpha, acc.alpha, float(tc),
                                       mFrame.settings.depthThreshold);
            }
            if (addSample(acc, c, a, tc, mFrame)) return true;
        }
        if (mFused.weightsReadValues) surfaceDistancesAt(k * mFrame.step);  // sample k's again
        return false;
    }

    /// Every surface's distance at ray parameter @a t, for the weights.
    void surfaceDistancesAt(double t)
    {
        for (size_t j = 0; j < mSurfaceCount; ++j) {
            float d = 0.0f;
            const bool known = distance(mSurfaces[j], t, d, true);
            setDistance(mSurfaces[j], t, known, d);
        }
    }

    /// The weights and, for the modes that fuse after it, each input's classification and
    /// shading (at world position @a pw): the shared stage (pipeline/Classify.h), with every
    /// input classified where the ray is recorded or per-input outputs are made.
    SPARSE_INLINE void classifyAndWeigh(const openvdb::Vec3s& pw)
    {
        if constexpr (Preshaded) {
            mFused.weights.evaluate(mSample.u, mRead.gm, mRead.ids, mSample.alphas, mSample.beta, mCount);
        } else {
            pipeline::classifyAndWeigh<M>(mInputs, mCount, mFused.weights, mStage, Record || mFused.aov, mToEye, pw, mRead,
                                          mSample);
        }
    }

    FusedTask& mTask;
    const FusedFrame& mFused;
    const Frame& mFrame;
    const pipeline::StageFrame& mStage;
    const openvdb::Vec3d mDir;
    const openvdb::Vec3s mToEye;
    const size_t mCount;
    size_t mLive[kMaxInputs], mLiveCount = 0;  ///< the inputs with bricks
    size_t mSurfaces[kMaxInputs], mSurfaceCount = 0;  ///< of them, the surfaces
    /// Pre-integration: the lattice point being read (mOnLattice: gather() reads it, not a
    /// crossing), and per input the last one read, its (gradient, value) and id.
    bool mSegments = false;  ///< whether any input pre-integrates
    double mK = 0.0;
    bool mOnLattice = false;
    double mLastK[kMaxInputs];
    bool mLastOn[kMaxInputs];  ///< whether its cell or segment showed something there
    openvdb::Vec4s mLast[kMaxInputs];
    int mLastId[kMaxInputs];
    double mCheckedK = -HUGE_VAL;  ///< crossings() has composited every interval up to this lattice point
    /// Per surface, its distance at lattice point mDistanceK (mDistanceKnown: it has bricks there).
    double mDistanceK[kMaxInputs];
    float mDistance[kMaxInputs];
    bool mDistanceKnown[kMaxInputs];
    openvdb::Vec3s mEyes[kMaxInputs], mDirs[kMaxInputs];  ///< the ray in each input's index space
    Cell mCells[kMaxInputs];
    CellState mStates[kMaxInputs];
    const pipeline::ResolvedInput* mInputs[kMaxInputs];
    pipeline::SampleInputs mSample;
    pipeline::InputReadings mRead;  ///< values, ids, colours, absence (mRead.absent: no data at the current sample)
};

/// Front-to-back composition of the ray of @a task (see FusedRay).
template<FusionMode M, bool Preshaded = false, bool Record = false>
RayResult fusedComposite(FusedTask& task, const FusedFrame& fusedFrame, const Frame& frame, const openvdb::Vec3d& worldDir,
                         pipeline::FrontToBack acc = {}, RayResult r = {}, double kFrom = -HUGE_VAL)
{
    return FusedRay<M, Preshaded, Record>(task, fusedFrame, frame, worldDir).run(acc, r, kFrom);
}

/// Record the ray of @a task in mode @a mode (its fusion inputs into the task's record tile).
RayResult recordRay(FusedTask& task, const FusedFrame& fusedFrame, const Frame& frame, const openvdb::Vec3d& d)
{
    switch (fusedFrame.mode) {
    case FusionMode::PropertyGradient: return fusedComposite<FusionMode::PropertyGradient, false, true>(task, fusedFrame, frame, d);
    case FusionMode::Material: return fusedComposite<FusionMode::Material, false, true>(task, fusedFrame, frame, d);
    case FusionMode::Shading: return fusedComposite<FusionMode::Shading, false, true>(task, fusedFrame, frame, d);
    default:
        return fusedFrame.preshaded ? fusedComposite<FusionMode::Colour, true, true>(task, fusedFrame, frame, d)
                            : fusedComposite<FusionMode::Colour, false, true>(task, fusedFrame, frame, d);
    }
}

/// March the ray of @a task fused in the frame's mode, from lattice index @a kFrom on with
/// what @a acc and @a r hold.
RayResult marchRay(FusedTask& task, const FusedFrame& fusedFrame, const Frame& frame, const openvdb::Vec3d& d,
                   const pipeline::FrontToBack& acc, const RayResult& r, double kFrom)
{
    switch (fusedFrame.mode) {
    case FusionMode::Property: return fusedComposite<FusionMode::Property>(task, fusedFrame, frame, d, acc, r, kFrom);
    case FusionMode::PropertyGradient: return fusedComposite<FusionMode::PropertyGradient>(task, fusedFrame, frame, d, acc, r, kFrom);
    case FusionMode::Material: return fusedComposite<FusionMode::Material>(task, fusedFrame, frame, d, acc, r, kFrom);
    case FusionMode::Shading: return fusedComposite<FusionMode::Shading>(task, fusedFrame, frame, d, acc, r, kFrom);
    case FusionMode::Colour:
    case FusionMode::Image: break;
    }
    if (fusedFrame.preshaded) return fusedComposite<FusionMode::Colour, true>(task, fusedFrame, frame, d, acc, r, kFrom);
    return fusedComposite<FusionMode::Colour>(task, fusedFrame, frame, d, acc, r, kFrom);
}

} // namespace

void renderFusedImage(const FusedFrame& fusedFrame, const Frame& frame, bool threaded, Image& image, RenderStats& stats,
                      const ProgressFn& progress, RayRecord* record, const RayRecord* replay)
{
    const size_t n = fusedFrame.inputs.size();
    std::optional<Replayer> replayer;
    if (replay) replayer.emplace(*replay, fusedFrame, frame);
    auto pixel = [&](FusedTask& task, int x, int y) {
            // A recorded ray with no samples that is complete shows nothing.
            if (replay && replay->ray(x, y).count == 0 && replay->ray(x, y).kNext < 0.0) return RayResult{};
            openvdb::Vec3d o, d;
            frame.camera.ray(x + 0.5, y + 0.5, o, d);
            o -= task.shift * d;
            task.origin = o;
            pipeline::FrontToBack acc;
            RayResult r;
            double kFrom = -HUGE_VAL;
            if (replay) {
                const RayRecord::Ray& ray = replay->ray(x, y);
                const bool done = replayer->replay(x, y, o, d, acc, r);
                r.replayed = r.samples;
                if (done || ray.kNext < 0.0) return finished(acc, r);
                kFrom = ray.kNext;  // the new weights see deeper than the record: march on
            }
            // Where the inputs' cutaways keep anything along the ray.
            double clipLo = HUGE_VAL;
            task.clipHi = -HUGE_VAL;
            for (size_t i = 0; i < n; ++i) {
                task.clips[i] = pipeline::RayClip(fusedFrame.inputs[i].resolved.clips, o, d);
                if (task.clips[i].lo > task.clips[i].hi) continue;
                clipLo = std::min(clipLo, task.clips[i].lo);
                task.clipHi = std::max(task.clipHi, task.clips[i].hi);
            }
            if (clipLo > task.clipHi) return finished(acc, r);
            task.ray = fusedFrame.spans->indexRay(o, d);
            task.start = fusedFrame.spans->start(task.ray);
            if (task.start < 0.0) return RayResult{};
            task.start = std::max(task.start, clipLo);
            for (size_t i = 0; i < n; ++i) {
                if (fusedFrame.inputs[i].readable) task.rays[i] = fusedFrame.inputs[i].volume->spans.indexRay(o, d);
            }
            if (!record) return marchRay(task, fusedFrame, frame, d, acc, r, kFrom);
            task.record = record;
            task.tile = &record->tile(x, y);
            RayRecord::Ray& ray = record->ray(x, y);
            ray.begin = std::uint32_t(task.tile->t.size());
            const RayResult out = recordRay(task, fusedFrame, frame, d);
            ray.count = std::uint32_t(task.tile->t.size()) - ray.begin;
            ray.kNext = task.kNext;
            return out;
        };
    const bool aov = fusedFrame.aov && image.layers().size() == n;
    renderTiles<FusedTask>(image, threaded, stats, progress, [&] { return std::make_unique<FusedTask>(fusedFrame); },
        [&](FusedTask& task, int x, int y) {
            task.shift = frame.shift(x, y);
            if (!aov) return unshifted(pixel(task, x, y), task.shift);
            task.aovs.reset(n);
            const RayResult out = pixel(task, x, y);
            task.aovs.store(image, x, y, n, float(task.shift));
            return unshifted(out, task.shift);
        });
}

} // namespace sparse::raycast::detail
