/// @file Scene.h
/// @brief Scene descriptions (JSON): what to render and how. Every field has a default; an
/// unknown field is an error naming it.
#pragma once

#include <sparse/Camera.h>
#include <sparse/Fusion.h>
#include <sparse/Lighting.h>
#include <sparse/TransferFunction.h>

#include <optional>
#include <string>
#include <vector>

namespace sparse {

class Study;
class Modality;

/// How samples along a ray combine into a pixel.
enum class BlendMode { Composite, Maximum, Minimum, Average };

/// @brief A transfer function as the scene gives it: a preset, control points (in absolute
/// values or relative to the modality's value range), a 2D function, or a label table.
struct ClassificationSpec
{
    enum class Kind { Preset, Points, Function2D, Labels };
    Kind kind = Kind::Preset;
    std::string preset;  ///< empty: "ct-bone" for CT, "grey" for label-less others
    bool relative = false;
    std::vector<ControlPoint> points;
    std::vector<float> gradientLevels;
    std::vector<std::vector<ControlPoint>> levelPoints;
    LabelTable labels;
    bool labelsGiven = false;
};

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
};

/// @brief One modality of a fusion: its value window (mapped to [0, 1], the common scale
/// of property fusion and of the weight rules; default: the modality's value range) and its
/// own transfer function.
struct FusionInput
{
    std::string modality;
    bool windowGiven = false;
    double windowLo = 0.0, windowHi = 1.0;
    ClassificationSpec classification;
};

/// @brief A fused render of 1 to 8 modalities (see FusionMode).
struct FusionSpec
{
    FusionMode mode = FusionMode::Material;
    std::vector<FusionInput> inputs;
    WeightFunction weights;  ///< default: uniform constant weights
    /// Property fusion: the transfer function of the fused property, on [0, 1]; default
    /// the "grey" preset.
    ClassificationSpec fused;
    bool fusedGiven = false;
};

/// Settings of the raycaster.
struct RaycastSettings
{
    double step = 0.5;             ///< in units of the finest voxel size of the rendered modalities
    float earlyTermination = 0.98f; ///< stop a ray once its opacity reaches this
    float opacityUnitMm = 1.0f;    ///< length (mm) over which a TF opacity applies
    float depthThreshold = 0.5f;   ///< opacity at which the depth (Z) is recorded
    BlendMode blend = BlendMode::Composite;
    /// @throw ValueError for out-of-range values.
    void validate() const;
};

/// @brief A whole scene. Light directions flagged camera-relative are given in the camera
/// frame (x right, y up, z forward) and follow the camera.
struct Scene
{
    std::string modality;  ///< empty: the first modality of the study
    ClassificationSpec classification;
    ShadingModel shading = ShadingModel::SurfaceAndVolume;
    /// Gradient magnitudes (per mm, relative to the modality's value range) between which
    /// the surface term of equation (3) fades in.
    float surfaceLo = 0.01f, surfaceHi = 0.05f;
    Lighting lighting;
    std::vector<bool> lightInCameraFrame;  ///< one per light
    CameraSpec camera;
    int width = 512, height = 512;
    openvdb::Vec4s background{0.0f, 0.0f, 0.0f, 1.0f};  ///< straight RGBA
    std::string renderer = "raycast";
    RaycastSettings raycast;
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

/// @brief Parse a JSON scene; @a source names it in errors ("scene.json: camera.fov:
/// expected a number, got a string").
/// @throw FormatError for malformed JSON, unknown fields or wrong types; ValueError for
/// out-of-range values.
Scene parseScene(const std::string& text, const std::string& source);

/// @brief Read and parse a scene file. @throw IoError if it cannot be read.
Scene loadScene(const std::string& path);

/// @brief The modality the scene renders. @throw KeyError if the study has none of that name.
const Modality& sceneModality(const Scene& scene, const Study& study);

/// @brief The camera of @a scene for @a study: orbits and named views centre on the study's
/// world box, and a zero distance or orthographic height fits the box in view.
Camera resolveCamera(const Scene& scene, const Study& study);

/// @brief Lights in world space for @a camera (camera-relative directions rotated).
Lighting resolveLighting(const Scene& scene, const Camera& camera);

/// @brief Kinds of classification a modality resolves to.
struct Classifier
{
    enum class Kind { Function1D, Function2D, Labels };
    Kind kind = Kind::Function1D;
    TransferFunction1D tf1;
    TransferFunction2D tf2;
    LabelTable labels;
};

/// @brief Resolve the scene's transfer function for @a modality (presets and relative
/// points placed on its value range; label volumes default to a palette).
/// @throw ValueError if a label table is given for a scalar modality or the reverse.
Classifier resolveClassifier(const Scene& scene, const Modality& modality);
/// The same for a transfer function given apart (a fusion input's).
Classifier resolveClassifier(const ClassificationSpec& spec, const Modality& modality);

/// @brief The transfer function of property fusion's fused property, on [0, 1].
/// @throw ValueError for a label table.
Classifier resolveFusedClassifier(const FusionSpec& fusion);

/// @brief The window of fusion input @a input on @a modality: given, or its value range.
std::pair<double, double> fusionWindow(const FusionInput& input, const Modality& modality);

} // namespace sparse
