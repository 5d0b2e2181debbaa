/// @file Scene.h
/// @brief Scene descriptions (JSON): what to render and how. Every field has a default; an
/// unknown field is an error naming it.
#pragma once

#include <sparse/Camera.h>
#include <sparse/Classifier.h>
#include <sparse/Fusion.h>
#include <sparse/JointFunction.h>
#include <sparse/Lighting.h>
#include <sparse/TransferFunction.h>
#include <sparse/pipeline/Clip.h>

#include <cmath>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace sparse {

class Study;
class Modality;

/// How samples along a ray combine into a pixel.
enum class BlendMode { Composite, Maximum, Minimum, Average };

/// The camera as the scene gives it; resolved against the study by resolveCamera().
struct CameraSpec
{
    std::string view;  ///< named view; empty: orbit
    double azimuth = 30.0, elevation = 15.0;
    double distance = 0.0;  ///< 0: fit the study
    std::optional<openvdb::Vec3d> eye, target, up;
    bool orthographic = false;
    double fov = 30.0;
    double orthoHeight = 0.0;  ///< 0: fit the study
    /// What a zero distance or height fits in view, with a margin of kFitMargin: the world
    /// box of the cells visible under the scene's transfer functions, or the study's box.
    enum class Fit { Visible, Study };
    Fit fit = Fit::Visible;
    /// The fitted box's margin, as a fraction of the image's width and height on each side.
    static constexpr double kFitMargin = 0.05;
};

/// @brief The material of a surface (a level-set modality) where a ray crosses it: colour,
/// ka, kd, ks, shininess and ke as a transfer function's point (materialOf()), and alpha,
/// the opacity of one crossing (a surface has no thickness: it is not corrected for the step).
ControlPoint defaultSurfaceMaterial();

/// @brief One modality of a fusion: its value window (mapped to [0, 1], the common scale
/// of property fusion and of the weight rules; default: the modality's value range) and its
/// own transfer function.
struct FusionInput
{
    std::string modality;
    bool windowGiven = false;
    double windowLo = 0.0, windowHi = 1.0;
    ClassificationSpec classification;
    pipeline::Clipping clip;  ///< its own cutaway (with the scene's)
    /// A surface input: the material of its crossings (it takes no transfer function).
    ControlPoint surface = defaultSurfaceMaterial();
};

/// @brief A fused render of 1 to kMaxInputs modalities (see FusionMode).
struct FusionSpec
{
    FusionMode mode = FusionMode::Material;
    std::vector<FusionInput> inputs;
    WeightFunction weights;  ///< default: uniform constant weights
    /// Property fusion: the transfer function of the fused property, on [0, 1]; default
    /// the "grey" preset.
    ClassificationSpec fused;
    bool fusedGiven = false;
    /// P&GF: one joint transfer function over the inputs (equation (5)) in place of each
    /// input's own; the weights then only fuse the gradient.
    std::optional<JointFunction> joint;
};

/// @brief The settings every renderer reads from the scene's @c renderer block: where
/// samples lie along the view, how they compose and when composition stops.
struct RenderSettings
{
    double step = 0.5;             ///< in units of the finest voxel size of the rendered modalities
    float earlyTermination = 0.98f; ///< stop a ray (or a pixel) once its opacity reaches this
    float opacityUnitMm = 1.0f;    ///< length (mm) over which a TF opacity applies
    float depthThreshold = 0.5f;   ///< opacity at which the depth (Z) is recorded
    BlendMode blend = BlendMode::Composite;
    /// Ray renderers: start each ray's samples at its pixel's fixed offset in [0, 1) steps
    /// (pipeline/Jitter.h), so that the lattice shows no wood-grain rings.
    bool jitter = true;
    /// Pre-integrated classification (PreIntegration.h): 1D functions and labels classify
    /// the segment between two samples, not the sample alone.
    bool preintegration = false;
    /// @throw ValueError for out-of-range values.
    void validate() const;
};

/// @brief The renderer-specific part of the scene's @c renderer block: every field besides
/// the name and the RenderSettings, kept for the renderer to parse (Renderer::configure()).
/// Values are held as JSON text; the accessors check their type and range and name the
/// field in errors ("scene.json: renderer.kernel: expected a number, got a string").
class RendererOptions
{
public:
    RendererOptions() = default;
    /// @a where names the block in errors (the scene file and "renderer").
    explicit RendererOptions(std::string where) : mWhere(std::move(where)) {}

    /// Set @a key to the JSON text @a json. @throw FormatError if it is not valid JSON.
    void set(const std::string& key, const std::string& json);
    bool has(const std::string& key) const { return mValues.count(key) != 0; }

    /// The number at @a key (default @a fallback), in [@a lo, @a hi].
    /// @throw FormatError for a value that is not a number; ValueError out of range.
    double number(const std::string& key, double fallback, double lo = -HUGE_VAL, double hi = HUGE_VAL) const;
    /// @throw FormatError for a value that is not true or false.
    bool boolean(const std::string& key, bool fallback) const;
    /// The string at @a key, one of @a choices (none given: any).
    /// @throw FormatError for a value that is not a string; ValueError for another string.
    std::string string(const std::string& key, const std::string& fallback, const std::vector<std::string>& choices = {}) const;
    /// @brief Refuse every key not in @a known, naming the renderer and the fields it takes.
    /// @throw FormatError.
    void expectOnly(const std::vector<std::string>& known, const std::string& renderer) const;

private:
    std::string mWhere = "renderer";
    std::map<std::string, std::string> mValues;
};

/// @brief A whole scene. Light directions flagged camera-relative are given in the camera
/// frame (x right, y up, z forward) and follow the camera.
struct Scene
{
    std::string modality;  ///< empty: the first modality of the study
    ClassificationSpec classification;
    ControlPoint surface = defaultSurfaceMaterial();  ///< a surface modality: its material
    ShadingModel shading = ShadingModel::SurfaceAndVolume;
    /// Gradient magnitudes (per mm, relative to the modality's value range) between which
    /// the surface term of equation (3) fades in.
    float surfaceLo = 0.01f, surfaceHi = 0.05f;
    Lighting lighting;
    std::vector<bool> lightInCameraFrame;  ///< one per light
    CameraSpec camera;
    int width = 512, height = 512;
    openvdb::Vec4s background{0.0f, 0.0f, 0.0f, 1.0f};  ///< straight RGBA
    /// Fused renders: also each input's own RGBA contribution, first-hit depth and mean
    /// weight, as Image layers named by the input (see Image::layers()).
    bool aov = false;
    /// The cutaway of every modality rendered (a crop box and clip planes, world space).
    pipeline::Clipping clip;
    std::string renderer = "raycast";  ///< a name registered with makeRenderer()
    RenderSettings settings;           ///< what every renderer reads
    RendererOptions rendererOptions;   ///< what only the named renderer reads
    /// When set, the scene renders these modalities fused and @c modality and
    /// @c classification are not used.
    std::optional<FusionSpec> fusion;
    /// Fused renders: from the data (full) or from intermediate models (pre-shaded colours
    /// for cf; see Models.h), which classify before interpolating.
    enum class Pipeline { Full, Intermediate };
    Pipeline pipeline = Pipeline::Full;

    /// @throw ValueError for out-of-range values.
    void validate() const;
};

/// @brief The default scene (one camera-relative directional light from the upper left).
Scene defaultScene();

/// @brief @a scene with a surface modality rendered alone made a fusion of that one input in
/// mf (surfaces are drawn where the fused path finds their crossings; @throw ValueError unless renderer.blend is composite); any other scene as it is.
Scene surfacesAsFusion(const Scene& scene, const Study& study);

/// @brief Whether @a scene draws a surface modality (alone or as a fusion input).
bool drawsSurfaces(const Scene& scene, const Study& study);

/// @brief Parse a JSON scene; @a source names it in errors ("scene.json: camera.fov:
/// expected a number, got a string").
/// @throw FormatError for malformed JSON, unknown fields or wrong types; ValueError for
/// out-of-range values.
Scene parseScene(const std::string& text, const std::string& source);

/// @brief Read and parse a scene file. @throw IoError if it cannot be read.
Scene loadScene(const std::string& path);

/// @brief The modality the scene renders. @throw KeyError if the study has none of that name.
const Modality& sceneModality(const Scene& scene, const Study& study);

/// @brief The camera of @a scene for @a study: orbits and named views centre on the box the
/// camera fits (CameraSpec::fit), and a zero distance or orthographic height fits that box
/// in view with a margin of CameraSpec::kFitMargin of the image on every side.
Camera resolveCamera(const Scene& scene, const Study& study);

/// @brief The world box of the cells visible under the scene's transfer functions (of its
/// modality, or of every fusion input): the active voxels whose value can be visible,
/// inside each input's field of view; empty if none is. Cached per grid and function.
openvdb::BBoxd visibleWorldBBox(const Scene& scene, const Study& study);

/// @brief Lights in world space for @a camera (camera-relative directions rotated).
Lighting resolveLighting(const Scene& scene, const Camera& camera);

/// @brief Resolve the scene's transfer function for @a modality (presets and relative
/// points placed on its value range; label volumes default to a palette).
/// @throw ValueError if a label table is given for a scalar modality or the reverse.
Classifier resolveClassifier(const Scene& scene, const Modality& modality);

/// @brief The transfer function of property fusion's fused property, on [0, 1].
/// @throw ValueError for a label table.
Classifier resolveFusedClassifier(const FusionSpec& fusion);

/// @brief The window of fusion input @a input on @a modality: given, or its value range.
std::pair<double, double> fusionWindow(const FusionInput& input, const Modality& modality);

} // namespace sparse
