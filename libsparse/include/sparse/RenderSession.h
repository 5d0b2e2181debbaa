/// @file RenderSession.h
/// @brief An interactive session: a study, a scene, a renderer and the cache of intermediate
/// models, with setters for what a user changes between renders.
#pragma once

#include <sparse/ModelCache.h>
#include <sparse/Models.h>
#include <sparse/Renderer.h>

#include <memory>
#include <optional>
#include <vector>

namespace sparse {

/// @brief The intermediate models the fused render of @a scene reads, found in @a cache or
/// built into it (RenderSession's key scheme: the data, the resolved transfer function, the
/// world-space lights, the camera when @a preshadeSpecular, the windows and the weights).
/// Grids are named by address in the keys: @a study must outlive the cache's use. Only the
/// models in @a needs are built (default: those DESIGN.md section 5 gives the mode).
/// @throw ValueError without a fusion in the scene.
IntermediateModels buildIntermediateModels(const Study& study, const Scene& scene, ModelCache& cache,
                                           bool preshadeSpecular = true,
                                           const std::optional<ModelNeeds>& needs = std::nullopt);

/// @brief Holds a study, a scene and a cache of intermediate models keyed by exactly what
/// each depends on: data (gradients), transfer function (materials), lights and, when the
/// pre-shaded models include the specular term, the camera (pre-shaded colours), and the
/// windows and weights (PF's fused property). A change rebuilds only what it invalidates; a
/// changed beta never rebuilds a per-modality model.
///
/// The session owns its copy of the study, so a model's key can name its grid by address.
class RenderSession
{
public:
    RenderSession(Study study, Scene scene, std::unique_ptr<Renderer> renderer,
                  size_t cacheBudgetBytes = std::numeric_limits<size_t>::max());

    const Study& study() const { return mStudy; }
    const Scene& scene() const { return mScene; }
    ModelCache& cache() { return mCache; }
    Renderer& renderer() { return *mRenderer; }

    void setScene(const Scene& scene) { mScene = scene; }
    void setCamera(const CameraSpec& camera) { mScene.camera = camera; }
    /// Lights, and which of them follow the camera (default: none).
    void setLighting(const Lighting& lighting, std::vector<bool> inCameraFrame = {});
    /// The transfer function of fusion input @a input (or, without a fusion, of the scene's
    /// modality: input 0). @throw KeyError for no such input.
    void setTransferFunction(size_t input, const ClassificationSpec& classification);
    /// @throw ValueError without a fusion in the scene.
    void setFusionMode(FusionMode mode);
    /// @throw ValueError without a fusion, or for weights invalid for it (naming the rule).
    void setWeights(const WeightFunction& weights);
    /// Whether CF's pre-shaded colours include the view-dependent terms (exact, but rebuilt
    /// when the camera moves) or only the view-independent ones (default: true).
    void setPreshadeSpecular(bool on) { mPreshadeSpecular = on; }
    /// A persistent store the renderer reads its per-grid preparation from, and keeps it in
    /// (null: none, the default). Not owned: it must outlive the session's renders.
    void setModelStore(ModelStore* store) { mStore = store; }

    /// @brief The grid models the renderer reads for the scene's fusion mode
    /// (Renderer::modelNeeds()), found in the cache or built now (lastEvents() says which).
    /// @throw ValueError without a fusion in the scene.
    IntermediateModels models();

    /// @brief Render the scene with the session's renderer (from the cached models when the
    /// scene asks for the intermediate pipeline; the renderer keeps its own models, such as
    /// the raycaster's ray records, in the same cache).
    Image render(RenderStats* stats = nullptr, const ProgressFn& progress = {});

    /// What the last models() or render() call found (hits) and built, with build times.
    const std::vector<ModelCache::Event>& lastEvents() const { return mEvents; }

private:
    Study mStudy;
    Scene mScene;
    std::unique_ptr<Renderer> mRenderer;
    ModelCache mCache;
    bool mPreshadeSpecular = true;
    ModelStore* mStore = nullptr;
    std::vector<ModelCache::Event> mEvents;
};

} // namespace sparse
