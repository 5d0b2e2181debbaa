/// @file raycast/Frame.h
/// @brief The raycaster's per-frame constants, what one ray produces, and the parallel loop
/// over the image's tiles that every march runs in.
#pragma once

#include <sparse/Camera.h>
#include <sparse/PreIntegration.h>
#include <sparse/Image.h>
#include <sparse/Renderer.h>
#include <sparse/Scene.h>
#include <sparse/pipeline/Clip.h>
#include <sparse/pipeline/Composite.h>
#include <sparse/pipeline/Jitter.h>
#include <sparse/pipeline/Sample.h>

#include <tbb/blocked_range2d.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <vector>

namespace sparse::raycast::detail {

/// Image tiles rendered as one task (pixels).
constexpr int kTile = 16;
/// Blocks of pixels culled together when no span leaf projects onto them (tilesReaching()).
constexpr int kBlock = 4;

/// Per-frame constants of the sample loops.
struct Frame
{
    Camera camera;
    RenderSettings settings;
    double step = 0.5;      ///< world step (mm)
    double window = 32.0;   ///< first span window (mm; SpanWindows, 32 voxels measured best)
    pipeline::StageFrame stage;  ///< shading, step opacity, the fused property's function
    float valueLo = 0, valueHi = 1;  ///< window for the grey of projections
    /// Monomodal 1D transfer functions: each table entry's opacity corrected for the step.
    std::vector<float> stepAlpha;
    /// Monomodal 1D transfer functions with pre-integration: the function over segments of
    /// this step (null: classify samples).
    std::shared_ptr<const PreIntegratedFunction> preintegrated;
    pipeline::Clipping clip;  ///< monomodal: the scene's cutaway (fused inputs carry their own)

    /// @brief How far (mm) before the eye the lattice of pixel (@a x, @a y)'s ray starts:
    /// its offset (pipeline/Jitter.h) in steps, 0 without jitter. A pixel marches the ray
    /// from eye - shift * dir, so that its samples sit at k * step - shift from the eye.
    double shift(int x, int y) const { return settings.jitter ? step * pipeline::rayOffset(x, y) : 0.0; }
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

/// @a r with its depth, a parameter of the ray moved back by @a shift (Frame::shift()),
/// measured from the eye again.
inline RayResult unshifted(RayResult r, double shift)
{
    r.depth -= float(shift);
    return r;
}

/// Add a sample of colour @a c and step opacity @a a at ray parameter @a t to @a acc; true
/// once the ray may stop.
SPARSE_INLINE bool addSample(pipeline::FrontToBack& acc, const openvdb::Vec3s& c, float a, double t, const Frame& frame)
{
    return acc.add(c, a, float(t), frame.settings.earlyTermination, frame.settings.depthThreshold);
}

/// @a r with the colour, opacity and depth that @a acc composited.
inline RayResult finished(const pipeline::FrontToBack& acc, RayResult r)
{
    r.rgba = acc.rgba();
    r.depth = acc.depth;
    return r;
}

/// @brief Render every pixel of @a image: @a pixel(TaskT&, x, y) returns its RayResult, with
/// one TaskT per thread from @a makeTask, kept across its tiles (caches stay warm; pixels do
/// not depend on them, so the image does not depend on the schedule). Blocks of kBlock^2
/// pixels that @a live (tilesReaching(); empty: all) marks 0 keep the image's empty pixels,
/// their rays unmarched.
template<typename TaskT, typename MakeFn, typename PixelFn>
void renderTiles(Image& image, bool threaded, RenderStats& stats, const ProgressFn& progress, const MakeFn& makeTask,
                 const PixelFn& pixel, const std::vector<std::uint8_t>& live = {})
{
    const int w = image.width(), h = image.height();
    const int tilesX = (w + kTile - 1) / kTile, tilesY = (h + kTile - 1) / kTile;
    std::atomic<std::uint64_t> samples{0}, replayed{0}, hits{0};
    std::atomic<int> done{0};
    std::mutex progressMutex;
    tbb::enumerable_thread_specific<std::unique_ptr<TaskT>> states;
    const int blocksX = (w + kBlock - 1) / kBlock;
    auto tile = [&](int tx, int ty) {
        auto& state = states.local();
        if (!state) state = makeTask();
        std::uint64_t localSamples = 0, localReplayed = 0, localHits = 0;
        for (int y = ty * kTile; y < std::min(h, (ty + 1) * kTile); ++y) {
            for (int x = tx * kTile; x < std::min(w, (tx + 1) * kTile); ++x) {
                const bool culled = !live.empty() && !live[size_t(y / kBlock) * size_t(blocksX) + size_t(x / kBlock)];
                const RayResult r = culled ? RayResult{} : pixel(*state, x, y);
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

} // namespace sparse::raycast::detail
