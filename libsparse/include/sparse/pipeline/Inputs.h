/// @file pipeline/Inputs.h
/// @brief The inputs of a fusion resolved once per render: what every stage of the
/// per-sample pipeline reads of each input besides its samples. Renderers and the model
/// builders (fuseProperties()) resolve their inputs here and nowhere else.
#pragma once

#include <sparse/Classifier.h>
#include <sparse/PreIntegration.h>
#include <sparse/Fusion.h>
#include <sparse/Material.h>
#include <sparse/Modality.h>
#include <sparse/pipeline/Clip.h>
#include <sparse/pipeline/Lanes.h>

#include <openvdb/openvdb.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace sparse {
class Study;
struct FusionSpec;
}

namespace sparse::pipeline {

/// @brief Classification of a colour sample: the transfer function's material @a m (on the
/// colour's channel) with the colour @a rgb as its emission, ambient and diffuse colour. The
/// emission keeps the function's strength: it is @a rgb scaled by |E| / |O_d| of @a m (1 for
/// an emissive function, the ke of a surface one), so that volume shading shows the colour
/// itself and surface shading lights it.
inline Material colourMaterial(const Material& m, const openvdb::Vec3s& rgb)
{
    Material out = m;
    const float d = m.diffuse.length();
    const float gain = d > 0.0f ? std::min(1.0f, m.emission.length() / d) : 1.0f;
    out.emission = gain * rgb;
    out.ambient = out.diffuse = rgb;
    return out;
}

/// @brief One input of a fusion, resolved: its classification, its value window on the common
/// scale, what it reads where it has no data, and which of its cells can be visible.
struct ResolvedInput
{
    bool label = false;
    bool colour = false;                ///< an RGB grid: classified on cls.channel, coloured by its RGB
    Classifier cls;                     ///< its own transfer function (unused by pf)
    float lo = 0.0f, invRange = 1.0f;   ///< window: u = (v - lo) * invRange (labels: 0, 1)
    float background = 0.0f;            ///< the grid's background value (scalars; colours: its channel)
    float uEmpty = 0.0f;                ///< u where the input has no data (0 for labels)
    int labelBackground = 0;            ///< the grid's background id (labels)
    /// Scalars: cells worth sampling reach this value (-inf: every cell near data; +inf: none).
    double visibleFrom = -std::numeric_limits<double>::infinity();
    /// Labels: property fusion shows a label cell when its u (1 inside, 0 outside) reaches this.
    double labelVisibleFrom = std::numeric_limits<double>::quiet_NaN();
    bool needGradientMagnitude = false;  ///< for a 2D transfer function or the weights
    /// @brief The field of view in index space: the voxels scanned. Samples have data in the
    /// hull of their centres, the cells whose origin lies in [min, max - 1]; elsewhere the
    /// input has no data (no walls where the scan's border meets the background).
    openvdb::CoordBBox field = kWholeIndexSpace;
    Clipping clips;  ///< world space: where it is cut away it has no data
    /// @brief A surface (a level set): transparent between its crossings (cls classifies
    /// nothing; its value, the signed distance in mm, is still a property the weights read),
    /// drawn where the distance crosses zero with @c surfaceMaterial (see pipeline/Surface.h).
    bool surface = false;
    Material surfaceMaterial;
    /// @brief Pre-integrated classification (PreIntegration.h), where the renderer reads
    /// each sample's front value (InputReadings::segment): 1D functions classify the segment
    /// through @c preintegrated (owned by the renderer), labels by labelSegment().
    bool preintegrate = false;
    const PreIntegratedFunction* preintegrated = nullptr;

    /// Whether the trilinear cell with origin voxel @a c lies in the field of view (one
    /// unsigned compare per axis: the sample loops ask it per input and sample).
    SPARSE_INLINE bool cellInField(const openvdb::Coord& c) const
    {
        const openvdb::Coord& lo = field.min();
        const openvdb::Coord& hi = field.max();
        return unsigned(c.x() - lo.x()) < unsigned(hi.x() - lo.x()) && unsigned(c.y() - lo.y()) < unsigned(hi.y() - lo.y()) &&
               unsigned(c.z() - lo.z()) < unsigned(hi.z() - lo.z());
    }

    /// Whether a cell holding label @a id can be visible (labels).
    bool labelVisible(int id) const
    {
        if (!std::isnan(labelVisibleFrom)) return (id != labelBackground ? 1.0 : 0.0) >= labelVisibleFrom;
        return cls.labels.classify(id).alpha > 0.0f;
    }

    /// @brief Classification (stage iii) of one sample: value @a value (scalars; colours: the
    /// channel), gradient magnitude @a gm on the common scale, id @a id (labels), colour
    /// @a rgb (colours). A 2D function or a colour classifies into @a store, whose address
    /// is returned; the others return their table's entry.
    SPARSE_INLINE const Material* classify(float value, float gm, int id, const openvdb::Vec3s& rgb, Material& store) const
    {
        if (label) return &cls.labels.classify(id);
        if (cls.kind == Classifier::Kind::Function2D) {
            // The function's gradient axis is in the modality's own units.
            store = cls.tf2.classify(value, gm / invRange);
            if (colour) store = colourMaterial(store, rgb);
            return &store;
        }
        if (!colour) return &cls.tf1.classify(value);
        store = colourMaterial(cls.tf1.classify(value), rgb);
        return &store;
    }
};

/// @brief Resolve one input: @a grid (FloatGrid, Int32Grid or Vec3SGrid) seen through the window
/// [@a lo, @a hi] and classified by @a cls, for a fusion in @a mode. Property fusion
/// (@a fused: its transfer function on [0, 1]) samples the cells whose u reaches the fused
/// function's first opaque value, every other mode those its own function can see;
/// @a gradientWeights: the weights read gradient magnitudes.
/// @throw ValueError for a grid that holds neither scalars, labels nor colours, or an empty window.
ResolvedInput resolveInput(const openvdb::GridBase& grid, double lo, double hi, Classifier cls, FusionMode mode,
                           const Classifier* fused, bool gradientWeights);

/// @brief The transfer function of input @a i of @a fusion on its modality @a m: the input's
/// own, resolved; for a surface an empty one (no opacity, no colour: it shows only at its
/// crossings). Model builders and resolveInputs() take it from here.
/// @throw ValueError for a transfer function given to a surface.
Classifier inputClassifier(const FusionSpec& fusion, size_t i, const Modality& m);

/// @brief Resolve every input of @a fusion on @a study: each modality's grid, window
/// (fusionWindow()), transfer function, field of view and cutaways (@a sceneClip, the
/// scene's, then the input's own). @a fused as for resolveInput().
/// @throw KeyError for an unknown modality; ValueError for a window on a label input.
std::vector<ResolvedInput> resolveInputs(const Study& study, const FusionSpec& fusion, const Classifier* fused = nullptr,
                                         const Clipping& sceneClip = {});

/// A material with every component zero (the start of a material sum).
inline Material zeroMaterial()
{
    Material m;
    m.alpha = 0.0f;
    m.emission = m.ambient = m.diffuse = m.specular = openvdb::Vec3s(0.0f);
    m.ka = m.kd = m.ks = m.shininess = 0.0f;
    return m;
}

namespace detail {
inline const Material kNoDataMaterial = zeroMaterial();
} // namespace detail

/// @brief The empty material (every component zero): what an input reads where it has no
/// data, and a surface between its crossings. One object: a mix may skip it by address.
inline const Material& noDataMaterial() { return detail::kNoDataMaterial; }

} // namespace sparse::pipeline
