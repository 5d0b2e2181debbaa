#include <sparse/Renderer.h>
#include <sparse/Resources.h>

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

void checkRenderMemory(const Study& study, const Scene& scene)
{
    // Unknown names are left to the renderer, which reports them.
    std::vector<const Modality*> used;
    if (scene.fusion) {
        for (const FusionInput& in : scene.fusion->inputs) used.push_back(study.find(in.modality));
    } else if (!study.empty()) {
        used.push_back(scene.modality.empty() ? &study[0] : study.find(scene.modality));
    }
    used.erase(std::remove(used.begin(), used.end(), nullptr), used.end());
    std::uint64_t bytes = Image::memoryBytes(scene.width, scene.height);
    std::uint64_t voxels = 0;
    std::string names;
    for (const Modality* m : used) {
        const std::uint64_t valueBytes = m->voxelClass() == VoxelClass::Colour ? 12 : 4;
        // Each active voxel (active tiles count every voxel they cover) is read into a
        // renderer's bricks and, for shading and the models, a gradient.
        bytes = saturatingAdd(bytes, saturatingMul(m->activeVoxelCount(), 2 * valueBytes + 12));
        voxels += m->activeVoxelCount();
        names += (names.empty() ? "" : ", ") + m->name();
    }
    checkMemory("rendering " + names + " (" + std::to_string(voxels) + " active voxels) at " + std::to_string(scene.width)
                    + "x" + std::to_string(scene.height),
                bytes);
}

Image Renderer::render(const Study& study, const Scene& scene, RenderStats* stats, const ProgressFn& progress)
{
    scene.validate();
    checkRenderMemory(study, scene);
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
    checkRenderMemory(study, scene);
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
