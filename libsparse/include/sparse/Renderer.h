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

/// What one render cost.
struct RenderStats
{
    double setupSeconds = 0.0;  ///< per-modality preparation (intersectors, gradient grids)
    double renderSeconds = 0.0; ///< the image itself
    std::uint64_t rays = 0;     ///< rays cast (one per pixel)
    std::uint64_t raysHit = 0;  ///< rays that met an active span
    std::uint64_t samples = 0;  ///< samples taken inside active spans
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

protected:
    std::shared_ptr<const IntermediateModels> mModels;
};

} // namespace sparse
