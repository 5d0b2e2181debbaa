/// @file shearwarp/Frame.h
/// @brief The shear-warp renderer's per-frame constants: the reference lattice's voxel
/// records (one copy of every input for all three principal axes), the factorisation of
/// the view into a shear along the principal axis and a 2D warp, and the intermediate image.
/// ShearWarp.cc prepares frames and builds the records; Slices.cc composites the sheared
/// slices into the intermediate image and warps it (compositeSlices(), warpImage()).
#pragma once

#include <sparse/Camera.h>
#include <sparse/Image.h>
#include <sparse/Renderer.h>
#include <sparse/Scene.h>
#include <sparse/pipeline/Channels.h>
#include <sparse/pipeline/Composite.h>

#include <openvdb/openvdb.h>

#include <cstddef>
#include <cstdint>
#include <vector>

namespace sparse::shearwarp::detail {

/// @brief The voxels of the reference lattice's mask leaves as channel records: per leaf, 512
/// voxels in leaf order (x * 64 + y * 8 + z), each @c stride floats (the channels, unpadded,
/// relative to their backgrounds, then the ids), and which voxels can be visible. A dense
/// table over the leaves' bounding box finds a leaf in one index; a voxel outside every
/// leaf reads the empty record. Built once for a study, its functions and models; every view
/// and all three principal axes read it (the classic algorithm keeps three run-length-encoded
/// copies per modality).
struct Records
{
    struct Leaf
    {
        openvdb::util::NodeMask<3> visible;  ///< voxels where some input can be visible (projections: with data)
        std::vector<float> data;
    };
    int stride = 4;
    openvdb::Coord lo{0}, dims{0};    ///< the table's box, in leaves
    std::vector<std::int32_t> table;  ///< per leaf of the box: its index in leaves, or -1
    std::vector<Leaf> leaves;
    std::vector<float> empty;         ///< one voxel of empty space (zero channels, background ids)

    /// The table slot of the leaf holding voxel @a c (reference index space), or -1 outside the box.
    std::ptrdiff_t slot(const openvdb::Coord& c) const
    {
        const int x = (c.x() >> 3) - lo.x(), y = (c.y() >> 3) - lo.y(), z = (c.z() >> 3) - lo.z();
        if (unsigned(x) >= unsigned(dims.x()) || unsigned(y) >= unsigned(dims.y()) || unsigned(z) >= unsigned(dims.z())) return -1;
        return std::ptrdiff_t((size_t(x) * size_t(dims.y()) + size_t(y)) * size_t(dims.z()) + size_t(z));
    }
    /// The leaf holding voxel @a c, or null.
    const Leaf* leaf(const openvdb::Coord& c) const
    {
        const std::ptrdiff_t s = slot(c);
        const std::int32_t i = s < 0 ? -1 : table[size_t(s)];
        return i < 0 ? nullptr : &leaves[size_t(i)];
    }
    /// Bytes of the voxels' channels (one copy of every input).
    size_t recordBytes() const
    {
        size_t n = 0;
        for (const Leaf& l : leaves) n += l.data.capacity() * sizeof(float);
        return n;
    }
    /// Bytes of what finds them: the table, the visibility masks, the empty record.
    size_t indexBytes() const
    {
        return sizeof(*this) + table.capacity() * sizeof(std::int32_t) + leaves.size() * (sizeof(Leaf)) +
               empty.capacity() * sizeof(float);
    }
};

/// Everything a frame reads: the inputs as channels, the shear, the warp.
struct ShearFrame : pipeline::LatticeFrame
{
    const Records* records = nullptr;

    /// @brief The factorisation. The principal axis c is the reference index axis most
    /// parallel to the view; a and b are the other two ((c + 1) % 3, (c + 2) % 3). The sample
    /// of intermediate pixel (u, v) on slice k lies at index a = u + u0 + k sa, b = v + v0 + k sb.
    int axis[3] = {0, 1, 2};      ///< a, b, c
    double sa = 0.0, sb = 0.0;    ///< the shear per slice
    int u0 = 0, v0 = 0;           ///< the intermediate image's origin (index units)
    int width = 0, height = 0;    ///< its size
    int k0 = 0, k1 = 0, kStep = 1;  ///< slices front to back: k0, k0 + kStep, ..., k1
    /// Samples per slice interval along a ray: on slice k, then at k + j / subSlices toward
    /// the next (j = 1 .. subSlices - 1), so that they lie no more than the scene's step apart.
    int subSlices = 1;
    int aLo = 0, aHi = -1;        ///< the records' voxel range along a
    int bLo = 0, bHi = -1;        ///< and along b
    /// World position of sample (u, v) on slice k: w0 + u wu + v wv + k wk.
    openvdb::Vec3d w0, wu, wv, wk;
    double dz = 1.0;              ///< world distance between slices along a ray (mm; between samples: dz / subSlices)
    /// The warp: image point (pixels, centres at +0.5) of intermediate pixel (u, v) is
    /// (x0 + u xu + v xv, y0 + u yu + v yv); inverse likewise.
    double warp[6] = {0, 1, 0, 0, 0, 1}, unwarp[6] = {0, 1, 0, 0, 0, 1};

    /// Camera depth of a world point.
    double depthOf(const openvdb::Vec3d& w) const { return (w - camera.eye()).dot(camera.forward()); }
};

/// @brief What compositing leaves per intermediate pixel.
struct Intermediate
{
    std::vector<pipeline::FrontToBack> acc;
    std::vector<pipeline::InputAovs> aovs;    ///< per-input outputs (aov)
    std::vector<double> best, sum;            ///< projections
    std::vector<float> bestT;
    std::vector<std::uint32_t> samples;       ///< samples composited (projections: taken)
};

/// @brief Composite every slice front to back into @a out (sized by the frame), in blocks of
/// intermediate scanlines in parallel (@a threaded); deterministic. Returns the samples taken.
std::uint64_t compositeSlices(const ShearFrame& frame, bool threaded, Intermediate& out, const ProgressFn& progress);

/// @brief Warp @a in into @a image (bilinear on premultiplied colour and the per-input
/// outputs; depth and projected values from the nearest intermediate pixel with any).
void warpImage(const ShearFrame& frame, const Intermediate& in, bool threaded, Image& image);

} // namespace sparse::shearwarp::detail
