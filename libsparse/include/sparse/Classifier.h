/// @file Classifier.h
/// @brief Transfer functions as a scene gives them (ClassificationSpec) and resolved for one
/// grid's values (Classifier): the classification stage of the per-sample pipeline.
#pragma once

#include <sparse/Modality.h>
#include <sparse/TransferFunction.h>

#include <limits>
#include <string>
#include <vector>

namespace sparse {

/// @brief What a transfer function reads of a colour (RGB) modality: its luminance (Rec. 709
/// weights) or one channel. The colour itself becomes the sample's emission (see
/// pipeline::colourMaterial()).
enum class ColourChannel { Luminance, Red, Green, Blue };

/// Scene name: luminance, red, green, blue. @throw ValueError naming the accepted names.
ColourChannel parseColourChannel(const std::string& name);

/// The scalar a transfer function reads of the colour @a rgb.
inline float colourScalar(const openvdb::Vec3s& rgb, ColourChannel channel)
{
    switch (channel) {
    case ColourChannel::Red: return rgb[0];
    case ColourChannel::Green: return rgb[1];
    case ColourChannel::Blue: return rgb[2];
    case ColourChannel::Luminance: break;
    }
    return 0.2126f * rgb[0] + 0.7152f * rgb[1] + 0.0722f * rgb[2];
}

/// @brief A transfer function as the scene gives it: a preset, control points (in absolute
/// values or relative to the modality's value range), a 2D function, or a label table.
struct ClassificationSpec
{
    enum class Kind { Preset, Points, Function2D, Labels };
    Kind kind = Kind::Preset;
    std::string preset;  ///< empty: "ct-bone" for CT, "mr-skin" for MR, "grey" for others
    bool relative = false;
    std::vector<ControlPoint> points;
    std::vector<float> gradientLevels;
    std::vector<std::vector<ControlPoint>> levelPoints;
    LabelTable labels;
    bool labelsGiven = false;
    ColourChannel channel = ColourChannel::Luminance;  ///< colour modalities: what the function reads
};

/// @brief A transfer function resolved for one grid: a 1D or 2D function over its values
/// (and gradient magnitudes), or a label table. Immutable once built; safe to read from
/// several threads.
struct Classifier
{
    enum class Kind { Function1D, Function2D, Labels };
    Kind kind = Kind::Function1D;
    TransferFunction1D tf1;
    TransferFunction2D tf2;
    LabelTable labels;
    ColourChannel channel = ColourChannel::Luminance;  ///< colour modalities: what tf1 or tf2 reads
};

/// @brief What resolving a transfer function needs to know of the grid it classifies.
struct ClassifiedGrid
{
    std::string name;                   ///< for errors
    VoxelClass voxelClass = VoxelClass::Scalar;
    ModalityKind kind = ModalityKind::Other;  ///< picks the default preset
    double lo = 0.0, hi = 1.0;          ///< value range (relative points)
    /// Robust range (relative presets; see Modality::robustRange()); NaN: the value range.
    double robustLo = std::numeric_limits<double>::quiet_NaN(), robustHi = std::numeric_limits<double>::quiet_NaN();
};

/// @brief Resolve @a spec for a grid described by @a grid (presets and relative points
/// placed on its value range; label volumes default to a palette).
/// @throw ValueError if a label table is given for a scalar grid or the reverse, or for a
/// colour grid (no transfer function classifies RGB directly).
Classifier resolveClassifier(const ClassificationSpec& spec, const ClassifiedGrid& grid);

/// @brief The same for a modality (its name, voxel class, kind and value range). A colour
/// modality's function reads the spec's channel, whose range is the modality's value range.
Classifier resolveClassifier(const ClassificationSpec& spec, const Modality& modality);

} // namespace sparse
