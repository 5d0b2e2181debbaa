#include "Monomodal.h"
#include "lanes/Setup.h"

#include <sparse/Sampling.h>
#include <sparse/pipeline/Inputs.h>
#include <sparse/pipeline/Shading.h>

#include <cmath>
#include <type_traits>

namespace sparse::raycast::detail {

namespace {

/// Per-task state: intersector copy (shares the master's tree) and cached readers. Cells
/// are read from the bricks; invisible cells are skipped.
template<typename GridT>
struct TaskState
{
    Intersector inter;
    LeafCachedSampler<typename GridT::TreeType> sampler;  ///< exact values, for projections
    BrickCursor cursor;
    const Bricks* colour;  ///< colour modalities: the RGB bricks
    pipeline::RayClip clip;  ///< the current ray's cutaway
    openvdb::Vec3d origin;   ///< and its world origin (Frame::shift())
    /// Pre-integration: the lattice point last read along the ray, and its (gradient, value)
    /// or id.
    double lastK = -HUGE_VAL;
    /// Whether that point's cell or segment showed something (else it only closed a segment).
    bool lastOn = false;
    openvdb::Vec4s last{0.0f};
    int lastId = 0;
    const typename GridT::ValueType empty;  ///< the value where there are no bricks
    TaskState(const Volume<GridT>& v, const Bricks* rgb)
        : inter(*v.spans.intersector), sampler(v.grid->tree()), cursor(*v.bricks, v.visible), colour(rgb),
          empty(v.grid->background()) {}

    /// @brief The (gradient, value) and, with @a id, the label at lattice point @a k - 1
    /// before the sample at @a k in cell @a current, at index position @a position: the
    /// ones last read if they were that point's, else read there (BrickCursor::peek()).
    SPARSE_INLINE openvdb::Vec4s before(double k, const openvdb::Vec3s& position, const openvdb::Coord& current,
                                        int* id = nullptr)
    {
        if (lastK == k - 1.0) {
            if (id) *id = lastId;
            return last;
        }
        return cursor.peek(Cell(position), current, openvdb::Vec4s(0.0f, 0.0f, 0.0f, float(empty)), id, int(empty));
    }

    /// The colour in the cell of the last cursor state (colour modalities).
    openvdb::Vec3s rgb(const Cell& cell) const
    {
        const openvdb::Vec4s c = colour->trilinear(colour->brick(cursor.index()), cell.c.x() & 7, cell.c.y() & 7,
                                                   cell.c.z() & 7, cell.fx, cell.fy, cell.fz);
        return openvdb::Vec3s(c[0], c[1], c[2]);
    }

    /// Whether to skip the sample at @a t in the cell @a c (leaping over an absent brick).
    SPARSE_INLINE bool skip(const RayT& ray, double t, const openvdb::Coord& c, double step, double& k)
    {
        if (!clip.empty() && !clip.keeps(t)) return true;
        const CellState st = cursor.state(c);
        if (st == CellState::kOn) return false;
        if (st == CellState::kNoLeaf) leapBlock(ray, cursor.origin(), step, k);
        return true;
    }
};

/// Tf1 with the sample's colour as its emission (colour modalities): Colour.
enum class ClassKind { Tf1, Tf2, Labels, Colour };

/// @brief What the lane kernel (lanes/March.h) reads of a frame: scalar grids classified by a
/// 1D transfer function without pre-integration. Absent (kernel null) for anything else, or
/// with SPARSE_ISA=scalar.
struct LaneFrame
{
    const lanes::Kernel* kernel = nullptr;
    lanes::Tables tables;
    std::vector<lanes::Light> lights;

    LaneFrame(const Bricks& bricks, const Classifier& cls, const Frame& frame)
    {
        static_assert(sizeof(Material) == lanes::kMaterialFloats * sizeof(float), "Material is not 17 floats");
        if (cls.kind != Classifier::Kind::Function1D || frame.preintegrated) return;
        kernel = lanes::kernel();
        tables.stepAlpha = frame.stepAlpha.data();
        tables.materials = &cls.tf1.tableEntry(0).alpha;
        // Presets vary the colour along the table and keep the Phong terms: those are read once.
        tables.uniform = (1u << lanes::kMaterialFloats) - 1u;
        for (int i = 1; i < TransferFunction1D::kTableSize; ++i) {
            for (int f = 0; f < lanes::kMaterialFloats; ++f) {
                if (tables.materials[i * lanes::kMaterialFloats + f] != tables.materials[f]) tables.uniform &= ~(1u << f);
            }
        }
        tables.tfLo = cls.tf1.tableLo();
        tables.tfScale = cls.tf1.tableScale();
        tables.tfLast = TransferFunction1D::kTableSize - 1;
        for (int c = 0; c < 4; ++c) {
            tables.scale[c] = bricks.scales()[c];
            tables.offset[c] = bricks.offsets()[c];
        }
        const pipeline::StageFrame& stage = frame.stage;
        tables.shade = stage.shade;
        tables.ramp = stage.ramp;
        lanes::setLights(stage.lights, lights, tables.lights);
    }
    LaneFrame(const LaneFrame&) = delete;
};

/// Front-to-back composition of one ray, equation (2). Templated on the classification and
/// shading so the sample loop has no per-sample dispatch. With @a lanes (Tf1 only) the
/// samples of a brick go through the lane kernel, composited here in order.
template<typename GridT, ClassKind K, bool Shade>
RayResult composite(TaskState<GridT>& task, const Classifier& cls, const Frame& frame, const RayT& ray, double start,
                    const openvdb::Vec3d& worldDir, const LaneFrame* lanes)
{
    RayResult r;
    pipeline::FrontToBack acc;
    task.lastK = -HUGE_VAL;
    const pipeline::StageFrame& stage = frame.stage;
    const float stepOverUnit = stage.stepOpacity.stepOverReference();
    const openvdb::Vec3s toEye = -openvdb::Vec3s(worldDir);
    const openvdb::Vec3s eye(ray.eye()), dir(ray.dir());
    SpanWindows spans(task.inter, ray, start, frame.window);
    // Shaded four samples at a time (the ray still stops where it would one by one).
    pipeline::BatchedFrontToBack batched(acc, stage, toEye);
    double t0, t1, k = -HUGE_VAL;
    const bool segments = frame.preintegrated || (K == ClassKind::Labels && frame.settings.preintegration);
    // The lane kernel keeps samples in one interval of the ray: cutaways that keep the
    // inside of their regions (an inverted region leaves this ray to the scalar loop).
    const lanes::Kernel* kernel = nullptr;
    lanes::Ray laneRay;
    if constexpr (K == ClassKind::Tf1) {
        kernel = lanes ? lanes->kernel : nullptr;
        for (int i = 0; i < task.clip.count; ++i) {
            if (task.clip.invert[i]) kernel = nullptr;
        }
        if (kernel) {
            for (int a = 0; a < 3; ++a) {
                laneRay.eye[a] = eye[a];
                laneRay.dir[a] = dir[a];
                laneRay.toEye[a] = toEye[a];
                laneRay.origin[a] = task.origin[a];
                laneRay.worldDir[a] = worldDir[a];
            }
            laneRay.step = frame.step;
            laneRay.clipLo = task.clip.lo;
            laneRay.clipHi = task.clip.hi;
            laneRay.pointLights = stage.lights.anyPoint;
        }
    }
    while (spans.next(t0, t1)) {
        if (t0 > task.clip.hi) break;  // past what the cutaway keeps
        // Samples sit on a lattice fixed to the ray origin, so spans never shift them; k
        // carries over so that a lattice point on a window's end is not taken twice.
        // With pre-integration a span's last sample that shows something closes its segment
        // at the next lattice point, past the span.
        for (k = std::max(k, std::ceil(t0 / frame.step));
             k * frame.step <= t1 || (segments && task.lastOn && task.lastK == k - 1.0); k += 1.0) {
            const double t = k * frame.step;
            const Cell cell(eye + dir * float(t));
            // Pre-integration: the segment from a sample read ends here even where the
            // cells show nothing (it leaves the values they show).
            bool inBrick = true;
            const bool closing = segments && task.lastK == k - 1.0 && task.lastOn;
            if (closing) {
                if (!task.clip.empty() && !task.clip.keeps(t)) continue;
                const CellState state = task.cursor.state(cell.c);
                inBrick = state != CellState::kNoLeaf;
                task.lastOn = state == CellState::kOn;
            } else if (task.skip(ray, t, cell.c, frame.step, k)) {
                continue;
            } else {
                task.lastOn = true;
            }
            if (kernel) {
                // This sample and those after it in its brick, W at a time.
                const Bricks::Brick& b = task.cursor.brick();
                const lanes::Brick brick{b.voxels[0].data(), reinterpret_cast<const std::uint32_t*>(&task.cursor.visible()),
                                         {b.origin.x() >> 3, b.origin.y() >> 3, b.origin.z() >> 3}};
                lanes::Batch out;
                kernel->march(lanes->tables, laneRay, brick, k, t1, out);
                for (int i = 0; i < out.taken; ++i) {
                    if (!((out.sampled >> i) & 1u)) continue;
                    ++r.samples;
                    if (out.alpha[i] <= 0.0f) continue;
                    const openvdb::Vec3s c(out.rgb[0][i], out.rgb[1][i], out.rgb[2][i]);
                    if (acc.add(c, out.alpha[i], out.t[i], frame.settings.earlyTermination, frame.settings.depthThreshold)) {
                        return finished(acc, r);
                    }
                }
                // (Lane 0 is this sample, in this brick and span: taken is at least 1.)
                if (out.taken > 0) {
                    k += double(out.taken - 1);
                    continue;
                }
            }
            ++r.samples;
            const Material* mat = nullptr;
            Material mat2;
            float a = 0.0f;
            openvdb::Vec3s g(0.0f);
            if constexpr (K == ClassKind::Labels) {
                const int id = inBrick ? task.cursor.nearestLabel(cell.c, cell.fx, cell.fy, cell.fz) : int(task.empty);
                mat = &cls.labels.classify(id);
                if (frame.settings.preintegration) {
                    // Between two labels the segment is half each one's.
                    int front = 0;
                    task.before(k, eye + dir * float(t - frame.step), cell.c, &front);
                    task.lastK = k;
                    task.lastId = id;
                    if (front != id) {
                        mat2 = labelSegment(cls.labels.classify(front), *mat);
                        mat = &mat2;
                    }
                    if (mat->alpha > 0.0f) task.lastOn = true;  // as for functions
                }
                if (mat->alpha <= 0.0f) continue;
                a = pipeline::correctOpacity(mat->alpha, stepOverUnit);
                if constexpr (Shade) {
                    if (inBrick) {
                        const openvdb::Vec4s vg = task.cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
                        g = openvdb::Vec3s(vg[0], vg[1], vg[2]);
                    }
                }
            } else if constexpr (K == ClassKind::Tf1 || K == ClassKind::Colour) {
                const openvdb::Vec4s front =
                    frame.preintegrated ? task.before(k, eye + dir * float(t - frame.step), cell.c) : openvdb::Vec4s(0.0f);
                const openvdb::Vec4s vg = inBrick ? task.cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz)
                                                  : openvdb::Vec4s(0.0f, 0.0f, 0.0f, float(task.empty));
                if constexpr (Shade) g = openvdb::Vec3s(vg[0], vg[1], vg[2]);
                if (const PreIntegratedFunction* pre = frame.preintegrated.get()) {
                    task.lastK = k;
                    task.last = vg;
                    // The segment's normal: the mean of its ends' gradients.
                    if constexpr (Shade) g = 0.5f * (g + openvdb::Vec3s(front[0], front[1], front[2]));
                    const int f = pre->bin(front[3]), b = pre->bin(vg[3]);
                    a = pre->stepAlpha(f, b);
                    if (a <= 0.0f) continue;
                    task.lastOn = true;  // a segment with matter: the next one may have some too
                    mat = &pre->material(f, b);
                } else {
                    const int index = cls.tf1.tableIndex(vg[3]);
                    a = frame.stepAlpha[size_t(index)];
                    if (a <= 0.0f) continue;  // empty: no shading
                    mat = &cls.tf1.tableEntry(index);
                }
                if constexpr (K == ClassKind::Colour) {
                    mat2 = pipeline::colourMaterial(*mat, inBrick ? task.rgb(cell) : openvdb::Vec3s(0.0f));
                    mat = &mat2;
                }
            } else {
                const openvdb::Vec4s vg = task.cursor.trilinear(cell.c, cell.fx, cell.fy, cell.fz);
                g = openvdb::Vec3s(vg[0], vg[1], vg[2]);
                mat2 = cls.tf2.classify(vg[3], g.length());
                if (mat2.alpha <= 0.0f) continue;
                mat = &mat2;
                a = pipeline::correctOpacity(mat2.alpha, stepOverUnit);
            }
            if constexpr (Shade) {
                if (batched.add(*mat, g, stage.position(task.origin, t, worldDir), a, float(t),
                                frame.settings.earlyTermination, frame.settings.depthThreshold)) {
                    return finished(acc, r);
                }
            } else {
                if (addSample(acc, mat->emission, a, t, frame)) return finished(acc, r);
            }
        }
    }
    if constexpr (Shade) batched.flush();
    return finished(acc, r);
}

/// Maximum, minimum or average intensity projection of one ray. The projected value goes to
/// the image's value channel, and as grey (windowed on the value range) to RGB.
template<typename GridT, BlendMode B>
RayResult project(TaskState<GridT>& task, const Volume<GridT>& vol, const Frame& frame, const RayT& ray, double start)
{
    RayResult r;
    RayT spans = ray;
    spans.setMinTime(start);
    if (!task.inter.setIndexRay(spans)) return r;
    // The average runs over the whole length inside the field of view: skipped empty space
    // counts as background, as in a radiograph.
    double fovT0 = -HUGE_VAL, fovT1 = HUGE_VAL;
    if constexpr (B == BlendMode::Average) {
        RayT fov = ray;
        const openvdb::BBoxd box(vol.field.min().asVec3d() - openvdb::Vec3d(0.5),
                                 vol.field.max().asVec3d() + openvdb::Vec3d(0.5));
        if (!fov.clip(box)) return r;
        fovT0 = std::max(fov.t0(), task.clip.lo);
        fovT1 = std::min(fov.t1(), task.clip.hi);
    }
    double best = B == BlendMode::Maximum ? -HUGE_VAL : HUGE_VAL, sum = 0.0, bestT = 0.0;
    double t0, t1;
    while (task.inter.march(t0, t1)) {
        t0 = std::max(t0, fovT0);
        t1 = std::min(t1, fovT1);
        for (double k = std::ceil(t0 / frame.step); k * frame.step <= t1; k += 1.0) {
            const double t = k * frame.step;
            const openvdb::Vec3d p = ray(t);
            const Cell cell{openvdb::Vec3s(p)};
            if (task.skip(ray, t, cell.c, frame.step, k)) continue;
            // The minimum of empty space is the background: look inside the data only.
            if (B == BlendMode::Minimum && !task.sampler.cellActive(p)) continue;
            const double v = double(task.sampler.trilinear(cell.c, cell.fx, cell.fy, cell.fz));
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
                                      std::floor(fovT1 / frame.step) - std::ceil(fovT0 / frame.step) + 1.0);
        value = (sum + (total - double(r.samples)) * double(vol.grid->background())) / total;
    } else {
        r.depth = float(bestT);
    }
    const float grey = std::min(1.0f, std::max(0.0f, (float(value) - frame.valueLo) / (frame.valueHi - frame.valueLo)));
    r.rgba = openvdb::Vec4s(grey, grey, grey, 1.0f);
    r.value = float(value);
    return r;
}

/// Render all pixels with @a rayFn (RayResult(TaskState&, const RayT&, double start, const Vec3d& dir)):
/// the index ray from the eye and where its first leaf can be.
template<typename GridT, typename RayFn>
void renderImage(const Volume<GridT>& vol, const Bricks* colour, const Frame& frame, bool threaded, Image& image,
                 RenderStats& stats, const ProgressFn& progress, const RayFn& rayFn)
{
    renderTiles<TaskState<GridT>>(image, threaded, stats, progress,
        [&] { return std::make_unique<TaskState<GridT>>(vol, colour); },
        [&](TaskState<GridT>& task, int x, int y) {
            openvdb::Vec3d o, d;
            frame.camera.ray(x + 0.5, y + 0.5, o, d);
            const double shift = frame.shift(x, y);
            o -= shift * d;
            task.clip = pipeline::RayClip(frame.clip, o, d);
            if (task.clip.lo > task.clip.hi) return RayResult{};
            const RayT ray = vol.spans.indexRay(o, d);
            const double start = vol.spans.start(ray);
            if (start < 0.0) return RayResult{};
            task.origin = o;
            return unshifted(rayFn(task, ray, std::max(start, task.clip.lo), d), shift);
        },
        vol.spans.mask ? tilesReaching(*vol.spans.mask, vol.indexToWorld, frame.camera, kBlock) : std::vector<std::uint8_t>());
}

} // namespace

template<typename GridT>
void renderVolume(const Volume<GridT>& vol, const Classifier& cls, const Frame& frame, bool threaded, Image& image,
                  RenderStats& stats, const ProgressFn& progress, const Bricks* colour)
{
    auto run = [&](auto fn) { renderImage(vol, colour, frame, threaded, image, stats, progress, fn); };
    auto projection = [&](auto blend) {
        constexpr BlendMode B = decltype(blend)::value;
        run([&](TaskState<GridT>& task, const RayT& r, double t, const openvdb::Vec3d&) { return project<GridT, B>(task, vol, frame, r, t); });
    };
    switch (frame.settings.blend) {
    case BlendMode::Maximum: return projection(std::integral_constant<BlendMode, BlendMode::Maximum>{});
    case BlendMode::Minimum: return projection(std::integral_constant<BlendMode, BlendMode::Minimum>{});
    case BlendMode::Average: return projection(std::integral_constant<BlendMode, BlendMode::Average>{});
    case BlendMode::Composite: break;
    }
    const LaneFrame laneFrame(*vol.bricks, cls, frame);
    const LaneFrame* lanes = laneFrame.kernel ? &laneFrame : nullptr;
    auto compose = [&](auto kind, auto shade) {
        constexpr ClassKind K = decltype(kind)::value;
        constexpr bool S = decltype(shade)::value;
        run([&](TaskState<GridT>& task, const RayT& r, double t, const openvdb::Vec3d& d) {
            return composite<GridT, K, S>(task, cls, frame, r, t, d, lanes);
        });
    };
    using Shaded = std::true_type;
    using Unshaded = std::false_type;
    const bool shade = frame.stage.shade;
    if constexpr (std::is_same_v<GridT, openvdb::Int32Grid>) {
        using Labels = std::integral_constant<ClassKind, ClassKind::Labels>;
        return shade ? compose(Labels{}, Shaded{}) : compose(Labels{}, Unshaded{});
    } else {
        if (cls.kind == Classifier::Kind::Function2D) {
            using Tf2 = std::integral_constant<ClassKind, ClassKind::Tf2>;
            return shade ? compose(Tf2{}, Shaded{}) : compose(Tf2{}, Unshaded{});
        }
        if (colour) {
            using Colour = std::integral_constant<ClassKind, ClassKind::Colour>;
            return shade ? compose(Colour{}, Shaded{}) : compose(Colour{}, Unshaded{});
        }
        using Tf1 = std::integral_constant<ClassKind, ClassKind::Tf1>;
        return shade ? compose(Tf1{}, Shaded{}) : compose(Tf1{}, Unshaded{});
    }
}

template void renderVolume(const ScalarVolume&, const Classifier&, const Frame&, bool, Image&, RenderStats&, const ProgressFn&,
                           const Bricks*);
template void renderVolume(const LabelVolume&, const Classifier&, const Frame&, bool, Image&, RenderStats&, const ProgressFn&,
                           const Bricks*);

} // namespace sparse::raycast::detail
