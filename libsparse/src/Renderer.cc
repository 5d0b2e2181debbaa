#include <sparse/Renderer.h>
#include <sparse/Resources.h>

#include <sparse/Exceptions.h>
#include <sparse/ModelCache.h>
#include <sparse/RenderSession.h>
#include <sparse/pipeline/Composite.h>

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

Image renderImageFusion(const Study& study, const Scene& scene, RenderStats* statsOut, const ProgressFn& progress,
                        const std::function<Image(const Scene&, RenderStats*)>& renderAlone)
{
    const FusionSpec& spec = *scene.fusion;
    if (spec.weights.kind != WeightFunction::Kind::Constant) {
        throw ValueError("fusion.weights: image-level intermixing takes constant weights only");
    }
    RenderStats stats;
    const size_t n = spec.inputs.size();
    Image out(scene.width, scene.height);
    for (size_t i = 0; i < n; ++i) {
        Scene one = scene;
        one.fusion.reset();
        one.aov = false;
        one.modality = spec.inputs[i].modality;
        one.classification = spec.inputs[i].classification;
        const float b = spec.weights.constant.empty() ? 1.0f / float(n) : spec.weights.constant[i];
        RenderStats s1;
        study.at(one.modality);  // KeyError names what is missing
        const Image alone = renderAlone(one, &s1);
        pipeline::blendImage(out, alone, b);
        if (scene.aov) pipeline::addImageLayer(out, one.modality, alone, b);
        stats.setupSeconds += s1.setupSeconds;
        stats.renderSeconds += s1.renderSeconds;
        stats.samples += s1.samples;
        stats.rays += s1.rays;
        stats.raysHit = std::max(stats.raysHit, s1.raysHit);
        if (progress) progress(double(i + 1) / double(n));
    }
    if (statsOut) *statsOut = stats;
    return out;
}

void fusedPropertyScene(const Study& original, const Scene& originalScene, std::shared_ptr<const openvdb::FloatGrid> fused,
                        const std::string& renderer, Study& study, Scene& scene)
{
    const FusionSpec& spec = *originalScene.fusion;
    if (originalScene.aov) {
        throw ValueError(renderer + ": the intermediate pipeline of pf renders the fused property grid, which has no "
                         "per-input outputs (aov); render them with the full pipeline");
    }
    for (const FusionInput& in : spec.inputs) {
        if (!in.clip.empty()) {
            throw ValueError(renderer + ": the intermediate pipeline of pf renders the fused property grid, which cannot "
                             "cut one input away ('" + in.modality + "' has a clip); use the scene's clip or the full pipeline");
        }
    }
    Modality m(std::const_pointer_cast<openvdb::FloatGrid>(fused));
    m.setValueRange(0.0, 1.0);
    study = Study();
    study.add(m);
    scene = originalScene;
    scene.fusion.reset();
    scene.pipeline = Scene::Pipeline::Full;
    scene.modality = m.name();
    scene.classification = spec.fused;
    if (!spec.fusedGiven) {
        scene.classification = ClassificationSpec{};
        scene.classification.preset = "grey";
    }
    const Camera cam = resolveCamera(originalScene, original);
    scene.camera.eye = cam.eye();
    scene.camera.target = cam.eye() + cam.forward();
    scene.camera.up = cam.up();
    scene.camera.view.clear();
    if (cam.projection() == Camera::Projection::Orthographic) scene.camera.orthoHeight = cam.orthoHeight();
}

void refuseRaycasterOnly(const Study& study, const Scene& scene, const std::string& renderer)
{
    if (scene.settings.preintegration) {
        throw ValueError(renderer + ": renderer.preintegration: pre-integrated classification needs the segments between "
                         "a ray's samples, which this renderer does not have: expected false; use renderer raycast");
    }
    if (!drawsSurfaces(scene, study)) return;
    std::string name = sceneModality(scene, study).name();
    if (scene.fusion) {
        for (const FusionInput& in : scene.fusion->inputs) {
            if (study.at(in.modality).isSurface()) {
                name = in.modality;
                break;
            }
        }
    }
    throw ValueError(renderer + ": modality '" + name + "' is a surface (a level set), which this renderer cannot draw yet:"
                     " expected volumes only; render surfaces with renderer raycast");
}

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
    if (!perspective() && !scene.camera.orthographic) {
        throw ValueError("scene: camera.projection: renderer '" + name() +
                         "' renders parallel projections only: expected \"orthographic\", got \"perspective\"");
    }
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

std::optional<Image> renderDerivedScene(const Study& study, const Scene& scene, const RenderContext& context,
                                        RenderStats* stats, const ProgressFn& progress, const std::string& renderer,
                                        const SceneRenderFn& render)
{
    if (!scene.fusion) return std::nullopt;
    if (scene.fusion->mode == FusionMode::Image) {
        return renderImageFusion(study, scene, stats, progress,
                                 [&](const Scene& one, RenderStats* s) { return render(study, one, context, s, {}); });
    }
    if (scene.pipeline == Scene::Pipeline::Intermediate && scene.fusion->mode == FusionMode::Property) {
        if (!context.models || !context.models->fusedProperty) {
            throw ValueError(renderer + ": the intermediate pipeline of pf reads the fused property model; expected it in "
                             "the render context, got none");
        }
        Study one;
        Scene s;
        fusedPropertyScene(study, scene, context.models->fusedProperty, renderer, one, s);
        return render(one, s, {}, stats, progress);
    }
    return std::nullopt;
}

FusionSpec monomodalFusion(const Scene& scene, const Study& study)
{
    FusionSpec f;
    f.mode = FusionMode::Material;
    FusionInput in;
    in.modality = sceneModality(scene, study).name();
    in.classification = scene.classification;
    f.inputs = {in};
    f.weights.constant = {1.0f};
    return f;
}

std::optional<Image> Renderer::renderDerived(const Study& study, const Scene& scene, const RenderContext& context,
                                             RenderStats* stats, const ProgressFn& progress)
{
    return renderDerivedScene(study, scene, context, stats, progress, name(),
                              [this](const Study& st, const Scene& sc, const RenderContext& c, RenderStats* s, const ProgressFn& p) {
                                  return renderScene(st, sc, c, s, p);
                              });
}

} // namespace sparse
