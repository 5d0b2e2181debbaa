/// @file Renderer.h
/// @brief The interface every renderer implements: a study and a scene in, an image out.
#pragma once

#include <sparse/Image.h>
#include <sparse/Models.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace sparse {

class ModelCache;

/// What one render cost.
struct RenderStats
{
    double setupSeconds = 0.0;  ///< per-modality preparation (intersectors, gradient grids)
    double renderSeconds = 0.0; ///< the image itself
    std::uint64_t rays = 0;     ///< rays cast (one per pixel)
    std::uint64_t raysHit = 0;  ///< rays that met an active span
    std::uint64_t samples = 0;  ///< samples taken inside active spans
    std::uint64_t replayed = 0; ///< of them, re-fused from a ray record (not marched)
};

/// Called with the finished fraction in [0, 1]; may be called from worker threads, one call
/// at a time.
using ProgressFn = std::function<void(double)>;

/// @brief A rendering algorithm. Virtual per frame; the per-sample loop inside is compiled per
/// mode, never a virtual call per sample. A renderer may keep per-modality preparation between
/// renders of the same study (a camera orbit reuses it).
class Renderer
{
public:
    virtual ~Renderer() = default;
    virtual std::string name() const = 0;
    /// @throw sparse::Exception for a scene the study cannot satisfy.
    virtual Image render(const Study& study, const Scene& scene, RenderStats* stats = nullptr,
                         const ProgressFn& progress = {}) = 0;
    /// @brief The intermediate models the next renders of a scene asking for the
    /// intermediate pipeline read (a RenderSession sets them from its cache); null: the
    /// renderer builds what it needs itself.
    virtual void setIntermediateModels(std::shared_ptr<const IntermediateModels> models) { mModels = std::move(models); }

    /// @brief The grid models this renderer reads for @a mode in the intermediate pipeline
    /// (default: DESIGN.md section 5's table).
    virtual ModelNeeds modelNeeds(FusionMode mode) const { return ModelNeeds::forMode(mode); }
    /// @brief A cache in which the renderer may keep models of its own (view-dependent ones,
    /// keyed by the renderer) between renders of the intermediate pipeline; null: none. A
    /// RenderSession sets its cache, so its budget and events cover them.
    void setModelCache(ModelCache* cache) { mCache = cache; }

protected:
    std::shared_ptr<const IntermediateModels> mModels;
    ModelCache* mCache = nullptr;
};

} // namespace sparse
