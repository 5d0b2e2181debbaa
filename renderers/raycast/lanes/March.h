/// @file raycast/lanes/March.h
/// @brief The monomodal sample loop in SIMD lanes: consecutive samples of one ray inside one
/// brick, reconstructed, classified by a 1D transfer function and shaded W at a time (4 with
/// SSE2, 8 with AVX2, 16 with AVX-512), by the pipeline's own templates
/// (pipeline/ShadingLanes.h) on wider lane types. The caller composites the results in order,
/// so early termination and leaping stay exact per ray.
///
/// Everything here is plain structs over raw brick memory and tables: the kernels are built
/// once per instruction set (March.cc under three sets of flags) and include no OpenVDB,
/// TBB or standard-library template that the baseline build also instantiates, so that the
/// linker can never pick an AVX copy of an inline function for baseline code.
#pragma once

#include <sparse/pipeline/ShadingLanes.h>

#include <cstdint>

namespace sparse::raycast::lanes {

constexpr int kMaxLanes = 16;

/// Floats per Material (alpha, emission xyz, ka, kd, ks, shininess, ambient, diffuse and
/// specular xyz), in Material's order.
constexpr int kMaterialFloats = 17;

/// One light as ShadingLights::Entry holds it.
struct Light
{
    bool point = false;
    float vector[3] = {0, 0, 0};    ///< towards a directional light, or a point light's position
    float radiance[3] = {0, 0, 0};  ///< colour x intensity
};

/// The lights as pipeline::shadeLanes() reads them.
struct Lights
{
    struct Range
    {
        const Light* first = nullptr;
        const Light* last = nullptr;
        const Light* begin() const { return first; }
        const Light* end() const { return last; }
    };
    float ambient[3] = {1, 1, 1};
    Range lights;
};

/// Per frame: the transfer function's table, its step opacities, the bricks' dequantisation
/// and the shading.
struct Tables
{
    const float* stepAlpha = nullptr;  ///< per table entry (Frame::stepAlpha)
    const float* materials = nullptr;  ///< the table's Materials, kMaterialFloats each
    /// Bit f: field f has the same value in every entry (read once, not gathered per lane).
    unsigned uniform = 0;
    float tfLo = 0, tfScale = 0;       ///< TransferFunction1D::tableIndex()
    int tfLast = 0;                    ///< the last table index
    float scale[4] = {1, 1, 1, 1}, offset[4] = {0, 0, 0, 0};  ///< (gradient, value) per unit
    bool shade = false;                ///< surface-and-volume shading
    pipeline::SurfaceRamp ramp;
    Lights lights;
};

/// One ray, in the bricks' index space (eye, dir: the index ray's, as floats) and in world
/// space (origin, worldDir: for point lights).
struct Ray
{
    float eye[3], dir[3];
    float toEye[3];            ///< unit, world space
    double step;               ///< lattice spacing in ray parameter
    double clipLo, clipHi;     ///< samples are kept in [clipLo, clipHi]
    bool pointLights;
    double origin[3], worldDir[3];
};

/// The brick the ray is in: its 9^3 voxels of (gradient xyz, value) int16 and its visible
/// cells (512 bits, cell (x, y, z) at bit 64 x + 8 y + z).
struct Brick
{
    const std::int16_t* voxels;
    const std::uint32_t* visible;
    int leaf[3];  ///< the leaf's origin / 8
};

/// What one call produced, lane by lane.
struct Batch
{
    alignas(64) float alpha[kMaxLanes];  ///< step opacity; 0: nothing to composite
    alignas(64) float t[kMaxLanes];      ///< ray parameter
    alignas(64) float rgb[3][kMaxLanes]; ///< shaded colour (emission without shading)
    int taken = 0;    ///< lattice points consumed (k, k + 1, ...): up to the brick's end or t1
    unsigned sampled = 0;  ///< bit i: lane i was a sample (in a visible cell, kept by the clip)
};

/// @brief Sample lattice points k, k + 1, ... (at most the kernel's lanes) while they lie at
/// or before @a t1 and in @a brick; lane i of @a out is lattice point k + i.
using MarchFn = void (*)(const Tables& tables, const Ray& ray, const Brick& brick, double k, double t1, Batch& out);

struct Kernel
{
    const char* isa;  ///< "sse2", "avx2" or "avx512"
    int lanes;
    MarchFn march;
};

/// @brief The kernel for this process, picked once: AVX2 where the CPU runs it, else null
/// (the scalar sample loop); or the one SPARSE_ISA names (sse2, avx2, avx512; "scalar": null).
/// @throw ValueError for an unknown SPARSE_ISA or one this CPU cannot run.
const Kernel* kernel();

/// The kernels, by instruction set (each built with its own flags).
void marchSse2(const Tables&, const Ray&, const Brick&, double, double, Batch&);
void marchAvx2(const Tables&, const Ray&, const Brick&, double, double, Batch&);
void marchAvx512(const Tables&, const Ray&, const Brick&, double, double, Batch&);

} // namespace sparse::raycast::lanes
