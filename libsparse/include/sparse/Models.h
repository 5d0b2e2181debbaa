/// @file Models.h
/// @brief Intermediate models (DESIGN.md section 5): grids built once, leaf-parallel over a
/// modality's leaves, that let a render skip the stages before them when only later
/// parameters change.
///
/// | model | built by | depends on |
/// |---|---|---|
/// | world gradient | worldGradient() (Gradient.h) | data |
/// | pre-classified materials | preclassify() | data, transfer function |
/// | pre-shaded RGBA | preshade() | data, transfer function, lights (camera if specular) |
/// | fused property | fuseProperties() | data, windows, weights |
/// | a colour modality's channel (what its transfer function reads) | colourChannel() | data |
///
/// Every builder follows the openvdb::tools conventions: the source grids are read only,
/// the result is a new grid (or grids) in the source's transform, the work runs through
/// tree::LeafManager when @a threaded (the result does not depend on it), and an
/// @a interrupter, when given, is polled once per leaf and stops the build with
/// sparse::InterruptedError.
#pragma once

#include <sparse/Camera.h>
#include <sparse/Classifier.h>
#include <sparse/Fusion.h>
#include <sparse/Lighting.h>

#include <openvdb/openvdb.h>
#include <openvdb/util/NullInterrupter.h>

#include <memory>
#include <vector>

namespace sparse {

/// Grids of four floats (RGBA, material parts): OpenVDB has the value type but names no grid.
using Vec4STree = openvdb::tree::Tree4<openvdb::Vec4s, 5, 4, 3>::Type;
using Vec4SGrid = openvdb::Grid<Vec4STree>;

/// @brief A modality's materials, voxel by voxel, as its transfer function classifies the
/// voxel's value (classification before interpolation). Grids with the source's transform
/// and leaves; every voxel of each leaf holds a value (background: the background's
/// material), so trilinear interpolation is defined wherever the data's is. What sparse's
/// classifiers vary is stored; the ambient colour equals the diffuse one and the specular
/// colour is white, as in every material they build.
struct MaterialGrids
{
    Vec4SGrid::Ptr colourAlpha;  ///< ambient = diffuse colour (RGB), opacity
    Vec4SGrid::Ptr emission;     ///< emission (RGB), shininess
    openvdb::Vec3SGrid::Ptr phong;        ///< k_a, k_d, k_s

    /// The material at voxel @a ijk.
    Material material(const openvdb::Coord& ijk) const;
    /// Bytes held by the three grids.
    size_t memUsage() const;
};

/// @brief The material whose stored parts (MaterialGrids' channels) are @a colourAlpha,
/// @a emission and @a phong: a voxel of the grids, or their interpolation at a sample.
inline Material materialFromChannels(const openvdb::Vec4s& colourAlpha, const openvdb::Vec4s& emission,
                                     const openvdb::Vec3s& phong)
{
    Material m;
    m.alpha = colourAlpha[3];
    m.ambient = m.diffuse = openvdb::Vec3s(colourAlpha[0], colourAlpha[1], colourAlpha[2]);
    m.specular = openvdb::Vec3s(1.0f);
    m.emission = openvdb::Vec3s(emission[0], emission[1], emission[2]);
    m.shininess = emission[3];
    m.ka = phong[0];
    m.kd = phong[1];
    m.ks = phong[2];
    return m;
}

/// @brief Pre-classify a scalar modality: per voxel the material @a classifier gives its
/// value (and, for a 2D function, the magnitude of @a gradient, which must then be given;
/// same index space as @a grid).
/// @throw ValueError for a label classifier or a 2D function without a gradient.
MaterialGrids preclassify(const openvdb::FloatGrid& grid, const Classifier& classifier,
                          const openvdb::Vec3SGrid* gradient = nullptr, bool threaded = true,
                          openvdb::util::NullInterrupter* interrupter = nullptr);

/// @brief Pre-classify a label modality: per voxel the material of its id.
/// @throw ValueError for a classifier that is not a label table.
MaterialGrids preclassify(const openvdb::Int32Grid& grid, const Classifier& classifier, bool threaded = true,
                          openvdb::util::NullInterrupter* interrupter = nullptr);

/// @brief The intermediate models a fusion mode reads (DESIGN.md section 5), per input in
/// the fusion's order; empty where the mode needs none.
struct IntermediateModels
{
    std::vector<std::shared_ptr<const openvdb::Vec3SGrid>> gradients;  ///< P&GF, MF, SF, CF
    std::vector<std::shared_ptr<const MaterialGrids>> materials;        ///< MF, SF, CF
    std::vector<std::shared_ptr<const Vec4SGrid>> shaded;      ///< CF
    /// PF (a renderer takes its gradient from it, as from any scalar grid).
    std::shared_ptr<const openvdb::FloatGrid> fusedProperty;
};

/// @brief Which grid models a renderer reads in the intermediate pipeline (those a model
/// needs to be built are built with it: materials and gradients for pre-shaded colours).
struct ModelNeeds
{
    bool gradients = false, materials = false, shaded = false, fusedProperty = false;
    /// DESIGN.md section 5's table: what serves each mode.
    static ModelNeeds forMode(FusionMode mode);
};

/// How preshade() shades.
struct PreshadeOptions
{
    ShadingModel shading = ShadingModel::SurfaceAndVolume;
    /// Gradient magnitudes (absolute, per mm) between which the surface term fades in.
    float surfaceLo = 0.0f, surfaceHi = 1.0f;
    /// With a camera, each voxel is shaded as the raycaster shades it seen from there:
    /// the side facing the eye lit, Phong specular included; the model then depends on the
    /// camera. Without one, the view-independent part only: two-sided Lambert diffuse plus
    /// ambient, no specular.
    const Camera* camera = nullptr;
};

/// @brief Pre-shade a modality: per voxel RGBA = (colour of equation (3) for the voxel's
/// material and normal under @a lights, opacity). @a materials from preclassify();
/// @a gradient the modality's world gradient (same index space; worldGradient()).
Vec4SGrid::Ptr preshade(const MaterialGrids& materials, const openvdb::Vec3SGrid& gradient,
                                 const Lighting& lights, const PreshadeOptions& options = {},
                                 bool threaded = true, openvdb::util::NullInterrupter* interrupter = nullptr);

/// @brief The scalar a transfer function reads of a colour grid (colourScalar(): its
/// luminance or one channel), voxel by voxel. Topology and transform of @a grid (active tiles
/// stay tiles); background: the background's scalar.
openvdb::FloatGrid::Ptr colourChannel(const openvdb::Vec3SGrid& grid, ColourChannel channel, bool threaded = true,
                                      openvdb::util::NullInterrupter* interrupter = nullptr);

/// @brief One input of fuseProperties(): a scalar (FloatGrid) or label (Int32Grid) grid and
/// its value window [lo, hi], mapped to [0, 1] (labels: 1 inside a label, 0 outside; the
/// window is not read).
struct FusionGrid
{
    openvdb::GridBase::ConstPtr grid;
    double lo = 0.0, hi = 1.0;
};

/// @brief Property fusion's fused property (paper, equation 4): p = sum of beta_i u_i, each
/// input's value windowed to [0, 1], sampled at the voxel centres of @a target (trilinear;
/// labels nearest) through each grid's own transform, over the leaves that the inputs'
/// active voxels reach. Topology: the union of those leaves; voxels where some input is
/// active are active.
/// @param gradients the inputs' world gradients, needed only when @a weights read
/// gradient magnitudes (one per input; null entries for labels allowed).
/// @throw ValueError for no or too many inputs, a grid that is neither scalar nor label, an
/// empty window, weights that read materials (opacity), or gradient-reading weights
/// without gradients.
openvdb::FloatGrid::Ptr fuseProperties(const std::vector<FusionGrid>& inputs, const WeightFunction& weights,
                                       const openvdb::math::Transform& target,
                                       const std::vector<openvdb::Vec3SGrid::ConstPtr>& gradients = {},
                                       bool threaded = true, openvdb::util::NullInterrupter* interrupter = nullptr);

} // namespace sparse
