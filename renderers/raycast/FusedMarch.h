/// @file raycast/FusedMarch.h
/// @brief The march of several modalities fused (DESIGN.md section 4): per pixel one ray
/// through the union of the inputs' spans, each input sampled in its own index space, each
/// sample fused by the shared pipeline (sparse/pipeline/Fuse.h).
#pragma once

#include "Frame.h"
#include "Volume.h"

#include <sparse/Fusion.h>
#include <sparse/pipeline/Inputs.h>

#include <optional>
#include <vector>

namespace sparse::raycast::detail {

struct RayRecord;

/// One input of a fused render: the pipeline's resolved input and what the raycaster reads
/// of it.
struct FusedInput
{
    pipeline::ResolvedInput resolved;
    const VolumeBase* volume = nullptr;
    bool readable = false;  ///< has bricks (an empty modality has none)
    bool visible = false;   ///< has cells where it can be visible, and so spans
    const Bricks* colour = nullptr;      ///< colour modalities: the RGB, same brick indices as volume's
    const Bricks* shaded = nullptr;      ///< pre-shaded RGBA, same brick indices as volume's
    openvdb::Vec3s shadedEmpty{0.0f};    ///< its colour and step opacity where it has no data
    float shadedEmptyAlpha = 0.0f;
    /// Surfaces: the level set, whose tiles hold the distance's sign beyond the bricks.
    const openvdb::FloatGrid* distances = nullptr;
};

/// What a fused frame adds to the Frame.
struct FusedFrame
{
    FusionMode mode = FusionMode::Material;
    std::vector<FusedInput> inputs;
    const Spans* spans = nullptr;     ///< the union of the inputs' spans
    WeightFunction weights;
    bool preshaded = false;         ///< cf from pre-shaded models (the intermediate pipeline)
    bool weightsReadValues = false;  ///< rules or tables: the inputs' values are needed
    bool recordValues = false;       ///< a ray record keeps the inputs' values (the weights or a joint function read them)
    bool aov = false;  ///< fill the image's per-input layers (one per input, in order)
    /// The pre-integrated functions the inputs' ResolvedInput::preintegrated point to.
    std::vector<std::shared_ptr<const PreIntegratedFunction>> preintegrated;
};

/// @brief Render all pixels of a fused frame; into @a record (which it fills) or from
/// @a replay (a record of the same rays), when given.
void renderFusedImage(const FusedFrame& fusedFrame, const Frame& frame, bool threaded, Image& image, RenderStats& stats,
                      const ProgressFn& progress, RayRecord* record = nullptr, const RayRecord* replay = nullptr);

} // namespace sparse::raycast::detail
