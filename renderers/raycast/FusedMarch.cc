#include "FusedMarch.h"

#include "RayRecord.h"

#include <sparse/pipeline/Fuse.h>

#include <cmath>

namespace sparse::raycast::detail {

namespace {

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

/// What the march knows of each input at the current sample besides the stage's record.
struct InputSamples
{
    float values[kMaxInputs], gm[kMaxInputs];
    int ids[kMaxInputs];
    Material store[kMaxInputs];  ///< 2D transfer functions classify into these
};

/// @brief Front-to-back composition of one ray through all inputs, fused in mode @a M, from
/// lattice index @a kFrom with what the ray gathered before in @a acc and @a r. @a Preshaded:
/// cf from pre-shaded models. @a Record: also write the ray's fusion inputs to the task's
/// record tile (every input classified and shaded, whatever its weight), past termination.
template<FusionMode M, bool Preshaded = false, bool Record = false>
RayResult fusedComposite(FusedTask& ts, const FusedFrame& ff, const Frame& f, const openvdb::Vec3d& worldDir,
                         pipeline::FrontToBack acc = {}, RayResult r = {}, double kFrom = -HUGE_VAL)
{
    const std::vector<RayT>& rays = ts.rays;
    const size_t n = ff.inputs.size();
    const pipeline::StageFrame& stage = f.stage;
    SpanWindows spans(ts.inter, ts.ray, ts.start, f.window);
    const openvdb::Vec3s toEye = -openvdb::Vec3s(worldDir);
    InputSamples in;
    openvdb::Vec3s eyes[kMaxInputs], dirs[kMaxInputs];
    Cell cells[kMaxInputs];
    CellState states[kMaxInputs];
    pipeline::SampleInputs s;
    // What input i reads where it has no data; inputs without data keep it throughout.
    auto setEmpty = [&](size_t i) {
        const FusedInput& input = ff.inputs[i];
        const pipeline::ResolvedInput& res = input.resolved;
        in.ids[i] = res.labelBackground;
        s.g[i] = openvdb::Vec3s(0.0f);
        in.gm[i] = 0.0f;
        in.values[i] = res.background;
        s.u[i] = res.uEmpty;
        s.shaded[i] = input.shadedEmpty;
        s.alphas[i] = input.shadedEmptyAlpha;
    };
    size_t live[kMaxInputs], nLive = 0;
    for (size_t i = 0; i < n; ++i) {
        setEmpty(i);
        states[i] = CellState::kNoLeaf;
        if (!ff.inputs[i].readable) continue;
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
                const FusedInput& input = ff.inputs[i];
                const pipeline::ResolvedInput& res = input.resolved;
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
                    const Bricks& sb = *input.shaded;
                    const openvdb::Vec4s c = sb.trilinear(sb.brick(cursor.index()), cell.c.x() & 7, cell.c.y() & 7,
                                                          cell.c.z() & 7, cell.fx, cell.fy, cell.fz);
                    s.shaded[i] = openvdb::Vec3s(c[0], c[1], c[2]);
                    s.alphas[i] = stage.stepOpacity(c[3]);
                    anyVisible = anyVisible || on;
                    if (!ff.weightsReadValues) continue;
                }
                const openvdb::Vec4s vg = cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
                s.g[i] = openvdb::Vec3s(vg[0], vg[1], vg[2]) * res.invRange;
                if (res.label) {
                    const int id = cursor.nearestLabel(cell.c, cell.fx, cell.fy, cell.fz);
                    in.ids[i] = id;
                    s.u[i] = id != res.labelBackground ? 1.0f : 0.0f;
                    if constexpr (!Preshaded) {
                        anyVisible = anyVisible ||
                            (on && (M == FusionMode::Property || res.cls.labels.classify(id).alpha > 0.0f));
                    }
                } else {
                    in.values[i] = vg[3];
                    s.u[i] = (vg[3] - res.lo) * res.invRange;
                    if constexpr (!Preshaded) anyVisible = anyVisible || on;
                }
                if (res.needGradientMagnitude) in.gm[i] = s.g[i].length();
            }
            if (!anyVisible) continue;
            ++r.samples;
            const openvdb::Vec3s pw = stage.position(f.camera.eye(), t, worldDir);
            // Materials (all modes but PF) from each input's own transfer function: only of the
            // inputs with a weight, unless the weights are derived from the materials or the
            // ray is recorded.
            auto classify = [&](size_t i) {
                s.mats[i] = ff.inputs[i].resolved.classify(in.values[i], in.gm[i], in.ids[i], in.store[i]);
                // Colour fusion mixes the step opacities of whole pipelines.
                s.alphas[i] = M == FusionMode::Colour ? stage.stepOpacity(s.mats[i]->alpha) : s.mats[i]->alpha;
            };
            if constexpr (M == FusionMode::Property || Preshaded) {
                ff.weights.evaluate(s.u, in.gm, in.ids, s.alphas, s.beta, n);
            } else if (Record || ff.weights.kind == WeightFunction::Kind::Opacity) {
                for (size_t i = 0; i < n; ++i) classify(i);
                ff.weights.evaluate(s.u, in.gm, in.ids, s.alphas, s.beta, n);
            } else {
                ff.weights.evaluate(s.u, in.gm, in.ids, s.alphas, s.beta, n);
                for (size_t i = 0; i < n; ++i) if (s.beta[i] > 0.0f) classify(i);
            }
            if constexpr ((M == FusionMode::Shading || M == FusionMode::Colour) && !Preshaded) {
                // Each input shaded with its own normal, equations (7) to (9).
                for (size_t i = 0; i < n; ++i) {
                    const bool used = (Record || s.beta[i] > 0.0f) && (M == FusionMode::Shading || s.alphas[i] > 0.0f);
                    s.shaded[i] = used ? pipeline::shadeSample<float>(*s.mats[i], s.g[i], stage.shade, stage.ramp,
                                                                      stage.lights, toEye, pw)
                                       : openvdb::Vec3s(0.0f);
                }
            }
            // A sample where no input has opacity is transparent under any weights: it is
            // not recorded.
            if constexpr (Record && M != FusionMode::Property) {
                if (std::any_of(s.alphas, s.alphas + n, [](float a) { return a > 0.0f; })) {
                    ts.record->recordSample<M>(*ts.tile, ff, t, s, in.values, in.gm, in.ids);
                }
            }
            float a = 0.0f;
            openvdb::Vec3s c(0.0f);
            if (!pipeline::fuseSample<M>(s, n, stage, toEye, pw, c, a)) continue;
            if (addSample(acc, c, a, t, f)) {
                if constexpr (!Record) return finished(acc, r);
                if (!imageDone) {
                    image = finished(acc, r);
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
    return finished(acc, r);
}

/// Record the ray of @a ts in mode @a mode (its fusion inputs into the task's record tile).
RayResult recordRay(FusedTask& ts, const FusedFrame& ff, const Frame& f, const openvdb::Vec3d& d)
{
    switch (ff.mode) {
    case FusionMode::PropertyGradient: return fusedComposite<FusionMode::PropertyGradient, false, true>(ts, ff, f, d);
    case FusionMode::Material: return fusedComposite<FusionMode::Material, false, true>(ts, ff, f, d);
    case FusionMode::Shading: return fusedComposite<FusionMode::Shading, false, true>(ts, ff, f, d);
    default:
        return ff.preshaded ? fusedComposite<FusionMode::Colour, true, true>(ts, ff, f, d)
                            : fusedComposite<FusionMode::Colour, false, true>(ts, ff, f, d);
    }
}

/// March the ray of @a ts fused in the frame's mode, from lattice index @a kFrom on with
/// what @a acc and @a r hold.
RayResult marchRay(FusedTask& ts, const FusedFrame& ff, const Frame& f, const openvdb::Vec3d& d,
                   const pipeline::FrontToBack& acc, const RayResult& r, double kFrom)
{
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
}

} // namespace

void renderFusedImage(const FusedFrame& ff, const Frame& f, bool threaded, Image& image, RenderStats& stats,
                      const ProgressFn& progress, RayRecord* record, const RayRecord* replay)
{
    const size_t n = ff.inputs.size();
    std::optional<Replayer> replayer;
    if (replay) replayer.emplace(*replay, ff, f);
    renderTiles<FusedTask>(image, threaded, stats, progress, [&] { return std::make_unique<FusedTask>(ff); },
        [&](FusedTask& ts, int x, int y) {
            // A recorded ray with no samples that is complete shows nothing.
            if (replay && replay->ray(x, y).count == 0 && replay->ray(x, y).kNext < 0.0) return RayResult{};
            openvdb::Vec3d o, d;
            f.camera.ray(x + 0.5, y + 0.5, o, d);
            pipeline::FrontToBack acc;
            RayResult r;
            double kFrom = -HUGE_VAL;
            if (replay) {
                const RayRecord::Ray& ray = replay->ray(x, y);
                const bool done = replayer->replay(x, y, d, acc, r);
                r.replayed = r.samples;
                if (done || ray.kNext < 0.0) return finished(acc, r);
                kFrom = ray.kNext;  // the new weights see deeper than the record: march on
            }
            ts.ray = ff.spans->indexRay(o, d);
            ts.start = ff.spans->start(ts.ray);
            if (ts.start < 0.0) return RayResult{};
            for (size_t i = 0; i < n; ++i) {
                if (ff.inputs[i].readable) ts.rays[i] = ff.inputs[i].volume->spans.indexRay(o, d);
            }
            if (!record) return marchRay(ts, ff, f, d, acc, r, kFrom);
            ts.record = record;
            ts.tile = &record->tile(x, y);
            RayRecord::Ray& ray = record->ray(x, y);
            ray.begin = std::uint32_t(ts.tile->t.size());
            const RayResult out = recordRay(ts, ff, f, d);
            ray.count = std::uint32_t(ts.tile->t.size()) - ray.begin;
            ray.kNext = ts.kNext;
            return out;
        });
}

} // namespace sparse::raycast::detail
