/// @file slice/Slicer.h
/// @brief The slicing renderer (3D-texture mapping, the paper's fourth renderer): planes
/// evenly spaced at the scene's step cut the study's bricks, each plane sampled like a
/// texture (trilinear within a brick) and composited back to front, for n modalities at
/// once in every fusion mode, with a brick-memory budget and half-angle shadows.
#pragma once

#include <sparse/Renderer.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace sparse::slice {

/// @brief Slicer (registered as "slice"; DESIGN.md section 6). Orthographic and perspective.
///
/// Bricks: the leaves of a reference lattice (the finest visible input, or the one the
/// renderer block names with "reference") within one voxel of a voxel where some input can
/// be visible, found from every input's active leaves and tiles and its visibility criteria
/// (pipeline/Channels.h, as the shear-warp finds them). A brick holds the leaf's 8^3 voxels
/// and the next voxel along each axis (9^3: a texture's border), every input's channels
/// per voxel: values and gradients (post-classification) or the session's pre-classified
/// materials (mf, sf) or pre-shaded colours (cf, the paper's path), and which of its 512
/// cells can be visible. Planes cut only the bricks that hold such cells and lie in the
/// view; a sample is the trilinear mix of its cell's 8 corners, classified, fused, shaded
/// and composited by the shared pipeline (post-classification in every mode but cf from the
/// models), its opacity corrected for the plane spacing along its ray.
///
/// Order: "back-to-front" (default; the over operator) or "front-to-back" (with early
/// termination). Bricks are taken in a visibility order (the Manhattan distance from the
/// eye's brick, which grows along every ray), each brick's planes in depth order, so every
/// pixel composites its samples in depth order whatever the brick order between pixels.
///
/// Budget ("brickBudgetMB"; 0, the default: half the process's memory budget): bricks are
/// built ("uploaded") when a batch first needs them and kept between frames up to the
/// budget, the least recently used evicted.
/// Bricks go in batches of consecutive bricks in visibility order that fit the budget, so a
/// budget below the study renders the same image, rebuilding bricks each frame.
///
/// Shadows ("shadows": true): half-angle slicing (Kniss, Premoze, Hansen and Ebert 2002) for
/// the scene's first directional light. Planes are normal to the half vector between the
/// view and the light (or its reverse), taken in the light's order; each plane is lit by a
/// light buffer (the transmittance from the light, on a grid of the finest voxel size seen
/// along the light) and then attenuates it by its own opacity. The eye composites front to
/// back where the light comes from behind the viewer, else back to front.
///
/// Threads take tiles of the image (and of the light buffer): the output is the same
/// threaded and serial, bit for bit.
class Slicer : public Renderer
{
public:
    Slicer();
    ~Slicer() override;
    std::string name() const override { return "slice"; }

    /// What the last frame did with the bricks.
    struct BrickStats
    {
        size_t bricks = 0;        ///< bricks the frame's planes cut
        size_t resident = 0;      ///< kept after the frame
        size_t uploaded = 0;      ///< built during the frame
        size_t evicted = 0;       ///< dropped during the frame to fit the budget
        size_t brickBytes = 0;    ///< bytes of one brick
        size_t residentBytes = 0; ///< bytes kept after the frame
        size_t budgetBytes = 0;   ///< the budget the frame ran under
        size_t batches = 0;       ///< batches the bricks went in (1 where the budget holds them)
        int planes = 0;           ///< planes the frame took
    };
    const BrickStats& brickStats() const;

protected:
    void configure(const RendererOptions& options) override;
    Image renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                      const ProgressFn& progress) override;

private:
    struct Prepared;
    std::unique_ptr<Prepared> mPrepared;
    std::string mReference;      ///< empty: the finest visible input
    bool mPostClassify = false;  ///< intermediate MF, SF, CF: read values, not models
    bool mFrontToBack = false;
    bool mShadows = false;
    size_t mBudgetBytes = 0;     ///< 0: half the memory budget
};

} // namespace sparse::slice
