/// @file Renderer.h
/// @brief The interface every renderer implements (a study and a scene in, an image out) and
/// the registry that names them: sparse::makeRenderer("raycast").
#pragma once

#include <sparse/Image.h>
#include <sparse/Models.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace sparse {

class ModelCache;
class ModelStore;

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

/// Seconds from @a since to now (a renderer's RenderStats times).
inline double secondsSince(std::chrono::steady_clock::time_point since)
{
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

/// Called with the finished fraction in [0, 1]; may be called from worker threads, one call
/// at a time.
using ProgressFn = std::function<void(double)>;

/// @brief What a render is handed besides the study and the scene.
struct RenderContext
{
    /// The intermediate pipeline: the grid models modelNeeds() names for the scene's
    /// fusion mode, built by the caller (a RenderSession finds them in its cache).
    std::shared_ptr<const IntermediateModels> models;
    /// A cache in which the renderer may keep models of its own (view-dependent ones, keyed
    /// by the renderer) between renders; null: none.
    ModelCache* cache = nullptr;
    /// A persistent store in which the renderer may find and keep its per-grid preparation
    /// (the raycaster's bricks) between processes; null: none.
    ModelStore* store = nullptr;
};

/// @brief A rendering algorithm: a traversal (where samples are) and a compositor (in which
/// order they combine); everything a sample is comes from the shared pipeline
/// (sparse/pipeline/). Virtual per frame; the per-sample loop inside is compiled per mode,
/// never a virtual call per sample. A renderer may keep per-modality preparation between
/// renders of the same study (a camera orbit reuses it). Not thread-safe: one render at a
/// time per instance.
class Renderer
{
public:
    virtual ~Renderer() = default;
    /// The name it is registered under.
    virtual std::string name() const = 0;

    /// @brief Render @a scene of @a study. In the intermediate pipeline the models it needs
    /// are built for this render alone (a RenderSession keeps them between renders).
    /// @throw sparse::Exception for a scene the study cannot satisfy, or renderer options
    /// this renderer does not take.
    Image render(const Study& study, const Scene& scene, RenderStats* stats = nullptr, const ProgressFn& progress = {});
    /// @brief Render with what @a context hands over (models from a cache).
    Image render(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats = nullptr,
                 const ProgressFn& progress = {});

    /// @brief The grid models this renderer reads for @a mode in the intermediate pipeline
    /// (default: DESIGN.md section 5's table).
    virtual ModelNeeds modelNeeds(FusionMode mode) const { return ModelNeeds::forMode(mode); }

    /// Whether it renders perspective cameras (else render() refuses them: parallel only).
    virtual bool perspective() const { return true; }

    /// Render serially (no TBB), for tests of determinism; the image does not change.
    void setThreaded(bool threaded) { mThreaded = threaded; }
    bool threaded() const { return mThreaded; }

protected:
    /// @brief Read the renderer-specific fields of the scene's renderer block; the default
    /// takes none. Called before every render. @throw FormatError or ValueError naming the field.
    virtual void configure(const RendererOptions& options) { options.expectOnly({}, name()); }
    /// @brief The render itself: the scene is valid and configure() has accepted its options.
    virtual Image renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                              const ProgressFn& progress) = 0;
    /// @brief renderDerivedScene() through this renderer's own renderScene(): the image where
    /// @a scene is image-level fusion or pf's intermediate pipeline, else none.
    std::optional<Image> renderDerived(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                                       const ProgressFn& progress);

private:
    bool mThreaded = true;
};

/// @brief @throw ResourceError when rendering @a scene's modalities of @a study (their
/// active voxels, active tiles counted voxel by voxel, with their gradients) and its image
/// would not fit the memory budget (Resources.h). Renderer::render and RenderSession call it.
void checkRenderMemory(const Study& study, const Scene& scene);

/// @brief For renderers without the raycaster's own features: @throw ValueError naming
/// @a renderer and the first surface @a scene draws (level-set modalities), or its
/// pre-integration (RenderSettings::preintegration: segments between a ray's samples).
void refuseRaycasterOnly(const Study& study, const Scene& scene, const std::string& renderer);

/// @brief Image-level intermixing (FusionMode::Image), the same for every renderer: each input
/// of @a scene's fusion rendered alone by @a renderAlone (a monomodal scene; its stats),
/// the premultiplied images blended by the constant weights, per-input layers added when the
/// scene asks for them. @throw ValueError for weights that are not constant.
Image renderImageFusion(const Study& study, const Scene& scene, RenderStats* stats, const ProgressFn& progress,
                        const std::function<Image(const Scene&, RenderStats*)>& renderAlone);

/// @brief The intermediate pipeline of property fusion as a monomodal render: the fused
/// property grid @a fused as the one modality of @a study (out), rendered by @a scene (out)
/// with the fused transfer function under the camera @a original gives the original study.
/// @throw ValueError for per-input outputs or per-input cutaways, which the fused grid
/// cannot have (@a renderer names who refuses).
void fusedPropertyScene(const Study& original, const Scene& originalScene, std::shared_ptr<const openvdb::FloatGrid> fused,
                        const std::string& renderer, Study& study, Scene& scene);

/// The way a renderer renders a scene, for renderDerivedScene().
using SceneRenderFn = std::function<Image(const Study&, const Scene&, const RenderContext&, RenderStats*, const ProgressFn&)>;

/// @brief The scenes an object-order renderer renders as other scenes: image-level fusion
/// (each input alone through @a render, blended) and the intermediate pipeline of pf (the
/// fused property grid as one modality). The image where @a scene is one of them, else none.
/// @throw ValueError for pf's intermediate pipeline without the fused grid in @a context
/// (@a renderer names who asks).
std::optional<Image> renderDerivedScene(const Study& study, const Scene& scene, const RenderContext& context,
                                        RenderStats* stats, const ProgressFn& progress, const std::string& renderer,
                                        const SceneRenderFn& render);

/// @brief The monomodal render of @a scene (its modality of @a study, its classification) as
/// a material fusion of one input with weight 1: how the object-order renderers run it
/// through the fused per-sample pipeline.
FusionSpec monomodalFusion(const Scene& scene, const Study& study);

/// Makes a new renderer.
using RendererFactory = std::function<std::unique_ptr<Renderer>()>;

/// @brief Register @a factory under @a name (renderer libraries do so when they load);
/// returns true, so that it can initialise a static. A second registration of a name
/// replaces the first.
bool registerRenderer(const std::string& name, RendererFactory factory);

/// @brief A new renderer of the registered name @a name.
/// @throw KeyError naming the registered renderers for an unknown name.
std::unique_ptr<Renderer> makeRenderer(const std::string& name);

/// The registered names, sorted.
std::vector<std::string> registeredRenderers();

} // namespace sparse
