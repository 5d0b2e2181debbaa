#include <sparse/Renderer.h>

#include <sparse/Exceptions.h>
#include <sparse/ModelCache.h>
#include <sparse/RenderSession.h>

#include <algorithm>
#include <map>
#include <mutex>

namespace sparse {

namespace {

struct Registry
{
    std::mutex mutex;
    std::map<std::string, RendererFactory> factories;
};

/// Constructed on first use, so that registrations from other libraries' static
/// initialisers find it whatever the order of initialisation.
Registry& registry()
{
    static Registry r;
    return r;
}

} // namespace

Image Renderer::render(const Study& study, const Scene& scene, RenderStats* stats, const ProgressFn& progress)
{
    RenderContext context;
    if (scene.fusion && scene.pipeline == Scene::Pipeline::Intermediate) {
        scene.validate();
        const ModelNeeds needs = modelNeeds(scene.fusion->mode);
        if (needs.gradients || needs.materials || needs.shaded || needs.fusedProperty) {
            // No session: the models of this render alone.
            ModelCache scratch;
            context.models = std::make_shared<const IntermediateModels>(
                buildIntermediateModels(study, scene, scratch, true, needs));
        }
    }
    return render(study, scene, context, stats, progress);
}

Image Renderer::render(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                       const ProgressFn& progress)
{
    scene.validate();
    if (scene.renderer != name()) {
        throw ValueError("scene: renderer.name is '" + scene.renderer + "', but this renderer is '" + name() + "'");
    }
    configure(scene.rendererOptions);
    return renderScene(study, scene, context, stats, progress);
}

bool registerRenderer(const std::string& name, RendererFactory factory)
{
    Registry& r = registry();
    std::lock_guard<std::mutex> lock(r.mutex);
    r.factories[name] = std::move(factory);
    return true;
}

std::vector<std::string> registeredRenderers()
{
    Registry& r = registry();
    std::lock_guard<std::mutex> lock(r.mutex);
    std::vector<std::string> out;
    for (const auto& kv : r.factories) out.push_back(kv.first);
    return out;
}

std::unique_ptr<Renderer> makeRenderer(const std::string& name)
{
    RendererFactory factory;
    {
        Registry& r = registry();
        std::lock_guard<std::mutex> lock(r.mutex);
        const auto it = r.factories.find(name);
        if (it != r.factories.end()) factory = it->second;
    }
    if (!factory) {
        std::string list;
        for (const std::string& n : registeredRenderers()) list += (list.empty() ? "" : ", ") + n;
        throw KeyError("renderer '" + name + "' is not registered: expected one of " + (list.empty() ? "(none)" : list));
    }
    return factory();
}

} // namespace sparse
