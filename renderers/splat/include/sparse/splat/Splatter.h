/// @file splat/Splatter.h
/// @brief The splatting renderer: object order over the active voxels, EWA footprints
/// accumulated into image-aligned sheet buffers composited front to back.
#pragma once

#include <sparse/Renderer.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace sparse::splat {

/// @brief Splatter (registered as "splat"; DESIGN.md section 6).
///
/// Traversal: the leaves of a reference grid (the finest visible input, or the one the
/// renderer block names with "reference"). Every input's leaves whose cells can be visible
/// (ResolvedInput::visibleFrom, labelVisible, field of view, cutaways: the raycaster's
/// criteria) are mapped into its index space; there, a voxel is splatted when some input can
/// be visible within twice the kernel's reach of it (the reconstruction is a convex
/// combination of the voxels within its reach, so nothing else can make a sample visible).
/// Every other input is sampled at the reference voxel centres through its own transform
/// (trilinear; labels nearest): on-the-fly alignment, no resampled copy kept
/// (pipeline::alignmentError() measures what it costs).
///
/// Footprints: each voxel is a 3D Gaussian of standard deviation "kernel" voxels (index
/// space, so anisotropic and rotated grids get the right ellipsoid), cut at 3 standard
/// deviations. Sheets are planes of constant camera depth, one per step; a sheet takes the
/// exact slice of each kernel, projected (orthographic or perspective: within a plane of
/// constant depth the projection is a uniform scale), convolved on screen with a Gaussian
/// low-pass of "lowpass" pixels (EWA), read through one table of exp(-r^2/2). Each sheet
/// pixel is divided by its weights' sum, and every voxel near a visible one is splatted,
/// data or not, so the reconstruction is a partition of unity: constants come out exact and
/// nothing ripples at the voxel frequency.
///
/// Classification: post-classified (every mode, and the monomodal render): values,
/// gradients, colours and labels (nearest voxel) are splatted into the sheet, then each sheet
/// pixel is classified, fused and shaded by the shared pipeline (sparse/pipeline/). In the
/// intermediate pipeline MF and SF splat the pre-classified materials and CF the pre-shaded
/// RGBA of the session's models ("classification": "post" keeps post-classification for
/// quality); PF renders the fused property grid.
///
/// Composition: sheets front to back with early termination and, in perspective, each
/// pixel's opacity corrected for the length of its ray between sheets; a voxel whose
/// footprint falls only on opaque pixels is not splatted, and a leaf whose screen box is
/// opaque is not read. The image is rendered in tiles of "tile" pixels (8 to 64) in parallel;
/// each tile sweeps its own sheets in image pixel coordinates, so threaded and serial renders,
/// and renders in any tile size, are identical bit for bit.
class Splatter : public Renderer
{
public:
    Splatter();
    ~Splatter() override;
    std::string name() const override { return "splat"; }

protected:
    void configure(const RendererOptions& options) override;
    Image renderScene(const Study& study, const Scene& scene, const RenderContext& context, RenderStats* stats,
                      const ProgressFn& progress) override;

private:
    struct Prepared;
    std::unique_ptr<Prepared> mPrepared;
    std::string mReference;       ///< empty: the finest visible input
    double mKernel = 0.4;         ///< standard deviation of the reconstruction kernel (voxels)
    double mLowpass = 0.3;        ///< standard deviation of the screen low-pass (pixels)
    bool mPostClassify = false;   ///< intermediate MF, SF, CF: splat values, not models
    int mTile = 64;               ///< tile size (pixels)
};

} // namespace sparse::splat
