/// @file raycast/Raycaster.h
/// @brief The raycasting renderer.
#pragma once

#include <sparse/Renderer.h>
#include <sparse/pipeline/Clip.h>

#include <memory>
#include <string>
#include <vector>

namespace sparse::raycast {

namespace detail {
struct FusedFrame;
struct Frame;
struct Spans;
}

/// @brief Raycaster: per pixel a world-space ray, transformed into the modality's index space
/// and clipped to the leaves worth sampling with openvdb::tools::VolumeRayIntersector
/// (hierarchical DDA); uniform world-space steps inside the spans on a lattice fixed to the
/// eye (no seams between spans); front-to-back composition with opacity corrected for the
/// step length and early ray termination; or maximum, minimum and average intensity
/// projection. Image tiles of 16x16 pixels render in parallel; each pixel depends only on its
/// ray, so threaded and serial renders are identical bit for bit.
///
/// Speed: scalar samples come from padded, quantised bricks of (gradient, value), so no
/// trilinear cell straddles leaves; cells that cannot reach the transfer function's first
/// opaque value are skipped; a leaf-level proximity cloud lets a ray leap to the first leaf
/// it can meet before the intersector starts; and spans are marched in growing windows so
/// that early termination does not pay for marching a whole span.
///
/// A scene with a fusion block renders its inputs fused (sparse::FusionMode): each input's
/// ray in its own index space with its own intersector, the union of their spans sampled on
/// one world lattice, each input sampled there without resampling. Every sample is resolved,
/// classified, fused, shaded and composited by the shared pipeline (sparse/pipeline/); the
/// raycaster only decides where the samples are. A colour modality is read from bricks of
/// the channel its transfer function reads and bricks of its RGB in the same layout.
///
/// The intermediate pipeline ("pipeline": "intermediate"): pf renders the fused property
/// grid; cf reads the pre-shaded RGBA models. With a model cache (a RenderSession's), pgf,
/// mf, sf and cf also keep a ray record: the fusion stage's inputs at every sample of every
/// ray of the camera (pgf, mf: each input's transfer-function entry and gradient; sf, cf:
/// each input's shaded colour and opacity), in 16-bit channels. The second render of the
/// same rays makes it (so a camera orbit never pays for one) and every later render that
/// changes only the weights replays it: the samples are fused, shaded where the mode shades
/// after the fusion, and composited, with no marching or interpolation. Rays are recorded
/// past termination; one that the new weights let see deeper marches on from the record's
/// end.
/// The raycaster classifies after interpolation, so it reads no pre-classified grids: the
/// ray record holds the classification per sample instead, at the full pipeline's quality.
///
/// Registered as "raycast" (sparse::makeRenderer()). It takes no renderer-specific options.
///
/// Between renders of the same grid it keeps the bricks and the intersector (rebuilt when
/// the transfer function's first opaque value changes). Not thread-safe: one render at a
/// time per instance.
class Raycaster : public Renderer
{
public:
    Raycaster();
    ~Raycaster() override;
    std::string name() const override { return "raycast"; }
    /// pf: the fused property; cf: the pre-shaded models; pgf, mf, sf: none (the ray record
    /// is the raycaster's own).
    ModelNeeds modelNeeds(FusionMode mode) const override;

protected:
    Image renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                      const ProgressFn& progress) override;

private:
    Image renderMonomodal(const Study& study, const Scene& scene, RenderStats* stats, const ProgressFn& progress);
    Image renderFused(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                      const ProgressFn& progress);
    /// Resolve and prepare the inputs of @a spec into @a fusedFrame; the union of their spans (null:
    /// nothing can be visible) and in @a finest the step's voxel.
    const detail::Spans* prepareInputs(const Study& study, const FusionSpec& spec, const pipeline::Clipping& clip,
                                       const IntermediateModels* models, const Classifier* fused,
                                       detail::FusedFrame& fusedFrame, double& finest);
    /// Render the fused frame through the ray record of @a rayKey in @a cache (made by the
    /// second render of the same rays, replayed by the later ones).
    void renderRecorded(const detail::FusedFrame& fusedFrame, const detail::Frame& frame, const std::string& rayKey,
                        std::vector<std::shared_ptr<const void>> keyed, ModelCache& cache, Image& image,
                        RenderStats& stats, const ProgressFn& progress);
    struct Prepared;
    std::unique_ptr<Prepared> mPrepared;
};

} // namespace sparse::raycast
