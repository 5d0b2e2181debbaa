#include <sparse/RenderSession.h>

#include <sparse/Exceptions.h>
#include <sparse/Gradient.h>
#include <sparse/pipeline/Inputs.h>

#include <algorithm>
#include <sstream>

namespace sparse {

namespace {

std::string hex(std::uint64_t v)
{
    std::ostringstream os;
    os << std::hex << v;
    return os.str();
}

/// A modality's part of a key: its name and grid (the session's study does not change).
std::string dataKey(const Modality& m)
{
    std::ostringstream os;
    os << m.name() << "@" << static_cast<const void*>(m.grid().get());
    return os.str();
}

template<typename GridT>
size_t gridBytes(const GridT& g) { return size_t(g.memUsage()); }

} // namespace

RenderSession::RenderSession(Study study, Scene scene, std::unique_ptr<Renderer> renderer, size_t cacheBudgetBytes)
    : mStudy(std::move(study)), mScene(std::move(scene)), mRenderer(std::move(renderer)), mCache(cacheBudgetBytes)
{
    if (!mRenderer) throw ValueError("RenderSession: expected a renderer, got none");
}

void RenderSession::setLighting(const Lighting& lighting, std::vector<bool> inCameraFrame)
{
    if (inCameraFrame.empty()) inCameraFrame.assign(lighting.lights.size(), false);
    if (inCameraFrame.size() != lighting.lights.size()) {
        throw ValueError("setLighting: expected " + std::to_string(lighting.lights.size()) +
                         " camera-frame flags (one per light), got " + std::to_string(inCameraFrame.size()));
    }
    mScene.lighting = lighting;
    mScene.lightInCameraFrame = std::move(inCameraFrame);
}

void RenderSession::setTransferFunction(size_t input, const ClassificationSpec& classification)
{
    if (!mScene.fusion) {
        if (input != 0) throw KeyError("setTransferFunction: the scene renders one modality; expected input 0, got " + std::to_string(input));
        mScene.classification = classification;
        return;
    }
    if (input >= mScene.fusion->inputs.size()) {
        throw KeyError("setTransferFunction: the fusion has " + std::to_string(mScene.fusion->inputs.size()) +
                       " inputs; got input " + std::to_string(input));
    }
    mScene.fusion->inputs[input].classification = classification;
}

void RenderSession::setFusionMode(FusionMode mode)
{
    if (!mScene.fusion) throw ValueError("setFusionMode: the scene has no fusion block");
    mScene.fusion->mode = mode;
}

void RenderSession::setWeights(const WeightFunction& weights)
{
    if (!mScene.fusion) throw ValueError("setWeights: the scene has no fusion block");
    weights.validate(mScene.fusion->inputs.size(), mScene.fusion->mode, "weights");
    mScene.fusion->weights = weights;
}

namespace {

std::shared_ptr<const openvdb::Vec3SGrid> gradientModel(ModelCache& cache, const Modality& m)
{
    return cache.get<openvdb::Vec3SGrid>("gradient/" + dataKey(m),
        [&]() -> std::shared_ptr<const openvdb::Vec3SGrid> {
            if (m.voxelClass() == VoxelClass::Label) return worldGradient(*m.gridAs<openvdb::Int32Grid>());
            return worldGradient(*m.gridAs<openvdb::FloatGrid>());
        },
        gridBytes<openvdb::Vec3SGrid>);
}

std::shared_ptr<const MaterialGrids> materialModel(ModelCache& cache, const Modality& m, const Classifier& cls)
{
    // A 2D function reads the gradient: look it up first, outside the build.
    std::shared_ptr<const openvdb::Vec3SGrid> g;
    if (cls.kind == Classifier::Kind::Function2D) g = gradientModel(cache, m);
    return cache.get<MaterialGrids>("materials/" + dataKey(m) + "/tf=" + hex(fingerprint(cls)),
        [&]() -> std::shared_ptr<const MaterialGrids> {
            if (m.voxelClass() == VoxelClass::Label) {
                return std::make_shared<MaterialGrids>(preclassify(*m.gridAs<openvdb::Int32Grid>(), cls));
            }
            return std::make_shared<MaterialGrids>(preclassify(*m.gridAs<openvdb::FloatGrid>(), cls, g.get()));
        },
        [](const MaterialGrids& mg) { return mg.memUsage(); });
}

} // namespace

IntermediateModels buildIntermediateModels(const Study& study, const Scene& scene, ModelCache& cache, bool preshadeSpecular,
                                           const std::optional<ModelNeeds>& needs)
{
    if (!scene.fusion) throw ValueError("models: the scene has no fusion block; intermediate models serve fused renders");
    const FusionSpec& spec = *scene.fusion;
    const ModelNeeds need = needs ? *needs : ModelNeeds::forMode(spec.mode);
    IntermediateModels out;
    const size_t n = spec.inputs.size();
    std::vector<const Modality*> mods;
    for (const FusionInput& in : spec.inputs) {
        const Modality& m = study.at(in.modality);
        if (m.voxelClass() == VoxelClass::Colour) {
            throw ValueError("models: modality '" + m.name() + "' is a colour grid; expected scalars or labels");
        }
        mods.push_back(&m);
    }
    if (need.fusedProperty) {
        // The fused property on the finest input's grid, keyed by the data, the windows and
        // the weights (gradients join the key's data when the weights read them).
        auto finestVoxel = [](const Modality& m) {
            const openvdb::Vec3d vs = m.grid()->voxelSize();
            return std::min(vs.x(), std::min(vs.y(), vs.z()));
        };
        const Modality* finest = mods[0];
        std::ostringstream key;
        key << "fused";
        std::vector<FusionGrid> grids;
        for (size_t i = 0; i < n; ++i) {
            if (finestVoxel(*mods[i]) < finestVoxel(*finest)) finest = mods[i];
            const auto [lo, hi] = mods[i]->voxelClass() == VoxelClass::Label ? std::pair<double, double>(0.0, 1.0)
                                                                              : fusionWindow(spec.inputs[i], *mods[i]);
            key << "/" << dataKey(*mods[i]) << "[" << lo << "," << hi << "]";
            grids.push_back(FusionGrid{mods[i]->grid(), lo, hi});
        }
        key << "/beta=" << hex(fingerprint(spec.weights)) << "/on=" << dataKey(*finest);
        std::vector<openvdb::Vec3SGrid::ConstPtr> grads;
        if (spec.weights.usesGradients()) {
            for (const Modality* m : mods) grads.push_back(gradientModel(cache, *m));
        }
        out.fusedProperty = cache.get<openvdb::FloatGrid>(key.str(),
            [&]() -> std::shared_ptr<const openvdb::FloatGrid> {
                return fuseProperties(grids, spec.weights, finest->grid()->transform(), grads);
            },
            gridBytes<openvdb::FloatGrid>);
    }
    // Pre-shading reads the materials and gradients.
    const bool shaded = need.shaded, materials = need.materials || shaded, gradients = need.gradients || shaded;
    if (!materials && !gradients) return out;
    const Camera camera = resolveCamera(scene, study);
    const Lighting lights = resolveLighting(scene, camera);
    for (size_t i = 0; i < n; ++i) {
        const Modality& m = *mods[i];
        const Classifier cls = pipeline::inputClassifier(spec, i, m);
        if (gradients) out.gradients.push_back(gradientModel(cache, m));
        if (materials) out.materials.push_back(materialModel(cache, m, cls));
        if (!shaded) continue;
        PreshadeOptions opt;
        opt.shading = scene.shading;
        // The scene's surface thresholds are on the common scale (windows mapped to [0, 1]);
        // the model is in the modality's own units.
        double scale = 1.0;
        if (m.voxelClass() != VoxelClass::Label) {
            const auto [lo, hi] = fusionWindow(spec.inputs[i], m);
            scale = hi - lo;
        }
        opt.surfaceLo = float(scene.surfaceLo * scale);
        opt.surfaceHi = float(scene.surfaceHi * scale);
        std::string key = "shaded/" + dataKey(m) + "/tf=" + hex(fingerprint(cls)) + "/lights=" + hex(fingerprint(lights)) +
                          "/shading=" + std::to_string(int(opt.shading)) + "/surface=" + std::to_string(opt.surfaceLo) +
                          "," + std::to_string(opt.surfaceHi);
        if (preshadeSpecular) {
            opt.camera = &camera;
            key += "/camera=" + hex(fingerprint(camera));
        }
        const auto& mats = out.materials.back();
        const auto& grad = out.gradients.back();
        out.shaded.push_back(cache.get<Vec4SGrid>(key,
            [&]() -> std::shared_ptr<const Vec4SGrid> { return preshade(*mats, *grad, lights, opt); },
            gridBytes<Vec4SGrid>));
    }
    return out;
}

IntermediateModels RenderSession::models()
{
    mScene.validate();
    mCache.takeEvents();
    IntermediateModels out = buildIntermediateModels(mStudy, mScene, mCache, mPreshadeSpecular,
                                                     mRenderer->modelNeeds(mScene.fusion ? mScene.fusion->mode : FusionMode::Image));
    mEvents = mCache.takeEvents();
    return out;
}

Image RenderSession::render(RenderStats* stats, const ProgressFn& progress)
{
    mEvents.clear();
    mCache.takeEvents();
    checkRenderMemory(mStudy, mScene);  // before any model is built
    RenderContext context;
    if (mScene.fusion && mScene.pipeline == Scene::Pipeline::Intermediate) {
        context.models = std::make_shared<const IntermediateModels>(models());
    }
    // The renderer's own models (the raycaster's ray records) live in the same cache.
    context.cache = &mCache;
    context.store = mStore;
    Image image = mRenderer->render(mStudy, mScene, context, stats, progress);
    for (ModelCache::Event& e : mCache.takeEvents()) mEvents.push_back(std::move(e));
    return image;
}

} // namespace sparse
