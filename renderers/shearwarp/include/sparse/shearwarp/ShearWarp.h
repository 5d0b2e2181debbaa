/// @file shearwarp/ShearWarp.h
/// @brief The shear-warp renderer (Lacroute and Levoy 1994) over the VDB tree, for n
/// modalities at once: a shear along the principal axis, sheared slices composited front to
/// back into an intermediate image, and a 2D warp into the final image.
#pragma once

#include <sparse/Renderer.h>

#include <memory>
#include <string>

namespace sparse::shearwarp {

/// @brief ShearWarp (registered as "shearwarp"; DESIGN.md section 6). Parallel projection.
///
/// Lattice: the voxels of a reference grid (the finest visible input, or the one the
/// renderer block names with "reference"). Every input is read at its voxel centres,
/// exactly where it shares the lattice, else trilinearly through its own transform
/// (on-the-fly alignment; sparse_bench alignment measures what it costs), into one record
/// per voxel (pipeline/Channels.h): values and gradients (post-classification), or the
/// session's pre-classified materials (mf, sf) or pre-shaded colours (cf). Only the voxels
/// of the leaves within one voxel of a voxel where some input can be visible are kept: the
/// VDB tree's active tiles and leaves, the inputs' visibility criteria (the raycaster's) and
/// the pre-classified opacities decide together. One copy serves all three principal axes
/// and every view.
///
/// Shear: the principal axis is the reference index axis most parallel to the view; slice k
/// of the lattice is translated by k (sa, sb) in the intermediate image (one pixel per voxel)
/// and resampled bilinearly with one pair of weights per slice. A voxel row pair is read only
/// where the records' visibility masks (per leaf, 512 bits) hold a visible voxel, and a
/// pixel only while it is not opaque (a run/offset image with path compression). Each
/// sample is classified, fused, shaded and composited by the shared pipeline, its opacity
/// corrected for the world distance between slices along the ray.
///
/// Warp: the intermediate image is an affine image of the final one; each final pixel is
/// the bilinear mix of the four intermediate pixels around its centre (premultiplied colour
/// and per-input outputs; depth and projected values from the nearest).
///
/// Threads take blocks of intermediate scanlines, each through every slice: the output is
/// the same threaded and serial, bit for bit.
class ShearWarp : public Renderer
{
public:
    ShearWarp();
    ~ShearWarp() override;
    std::string name() const override { return "shearwarp"; }
    bool perspective() const override { return false; }

    /// @brief Bytes held between renders by the traversal (voxel masks, leaf lists, the leaf
    /// table) and by the voxel records (every input's channels on the reference lattice).
    struct Memory
    {
        size_t traversal = 0, records = 0;
    };
    Memory memory() const;

protected:
    void configure(const RendererOptions& options) override;
    Image renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                      const ProgressFn& progress) override;

private:
    struct Prepared;
    std::unique_ptr<Prepared> mPrepared;
    std::string mReference;       ///< empty: the finest visible input
    bool mPostClassify = false;   ///< intermediate MF, SF, CF: read values, not models
};

} // namespace sparse::shearwarp
