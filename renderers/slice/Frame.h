/// @file slice/Frame.h
/// @brief The slicing renderer's per-frame constants: the bricks (9^3 voxel records of a
/// reference leaf), the views (the eye's pixels, the light buffer's texels) and how a plane
/// maps their pixels to world points, and what compositing keeps per pixel. Slicer.cc
/// prepares frames, builds and evicts bricks and orders the work; Planes.cc rasterises each
/// brick's planes into tiles, samples them through the shared pipeline and resolves the image.
#pragma once

#include <sparse/Camera.h>
#include <sparse/Image.h>
#include <sparse/pipeline/Channels.h>
#include <sparse/pipeline/Composite.h>

#include <openvdb/openvdb.h>

#include <cstdint>
#include <vector>

namespace sparse::slice::detail {

constexpr int kSide = 9;              ///< voxels per brick edge: a leaf and the next voxel
constexpr int kBrickVoxels = kSide * kSide * kSide;
constexpr int kTile = 32;             ///< pixels per tile edge (threads take tiles)

/// @brief One brick: the voxels (x, y, z) in [0, 9)^3 of a reference leaf's origin, each
/// @c stride floats at ((x * 9 + y) * 9 + z) * stride (the channels relative to their
/// backgrounds, then the ids), and its cells (x * 64 + y * 8 + z: the trilinear cell of
/// corner (x, y, z)) where some input can be visible (projections: where some corner has data).
struct Brick
{
    std::vector<float> data;  ///< empty: not resident
    openvdb::util::NodeMask<3> cells;
    std::uint64_t used = 0;   ///< the batch that last read it (least recently used goes first)
    bool resident() const { return !data.empty(); }
};

/// @brief A plane seen from a view: the world point where pixel (x, y)'s ray meets it is
/// (p0 + x px + y py) / (w0 + x wx + y wy) (the denominator 1 but for a perspective view of
/// a plane that is not normal to the view).
struct PlaneMap
{
    openvdb::Vec3d p0, px, py;
    double w0 = 1.0, wx = 0.0, wy = 0.0;
};

/// @brief Pixels and their rays: the eye's camera, or the light buffer (parallel rays along
/// the light). Pixel (x, y)'s ray starts at o0 + x ox + y oy (perspective: the eye) along
/// r0 + x rx + y ry (orthographic: r0, a unit vector; perspective: forward component 1).
struct View
{
    int width = 0, height = 0;
    bool perspective = false;
    openvdb::Vec3d o0, ox, oy, r0, rx, ry;

    openvdb::Vec3d origin(int x, int y) const { return o0 + double(x) * ox + double(y) * oy; }
    openvdb::Vec3d direction(int x, int y) const { return r0 + double(x) * rx + double(y) * ry; }

    /// The plane n.p = s seen from this view (perspective: the points behind the eye have a
    /// denominator <= 0).
    PlaneMap plane(const openvdb::Vec3d& n, double s) const
    {
        PlaneMap m;
        if (!perspective) {
            const double nd = n.dot(r0);
            m.p0 = o0 + r0 * ((s - n.dot(o0)) / nd);
            m.px = ox - r0 * (n.dot(ox) / nd);
            m.py = oy - r0 * (n.dot(oy) / nd);
            return m;
        }
        const double c = s - n.dot(o0);  // the eye's distance to the plane along n
        m.p0 = o0 * n.dot(r0) + r0 * c;
        m.px = o0 * n.dot(rx) + rx * c;
        m.py = o0 * n.dot(ry) + ry * c;
        m.w0 = n.dot(r0);
        m.wx = n.dot(rx);
        m.wy = n.dot(ry);
        if (c < 0.0) {  // the denominator positive exactly where the point is in front of the eye
            m.p0 = -m.p0;
            m.px = -m.px;
            m.py = -m.py;
            m.w0 = -m.w0;
            m.wx = -m.wx;
            m.wy = -m.wy;
        }
        return m;
    }
};

/// A brick's pixels in a view (inclusive; empty where x0 > x1).
struct PixelBox
{
    int x0 = 0, y0 = 0, x1 = -1, y1 = -1;
};

/// One piece of work: brick @c brick's planes from k0 to k1 (either way: the order they go in).
struct Item
{
    std::uint32_t brick = 0;
    int k0 = 0, k1 = -1;
};

/// Everything a frame reads.
struct SliceFrame : pipeline::LatticeFrame
{
    openvdb::Mat4d worldToIndex, indexToWorld;  ///< the reference lattice's
    const std::vector<openvdb::Coord>* origins = nullptr;  ///< the bricks' leaf origins
    const std::vector<Brick>* bricks = nullptr;
    int stride = 0;                ///< floats per voxel record

    View eye;
    /// Plane k is normal . p = planeOffset + k spacing.
    openvdb::Vec3d normal;
    double planeOffset = 0.0, spacing = 1.0;
    std::vector<PixelBox> eyeBoxes, lightBoxes;  ///< per brick: its pixels in each view
    std::vector<std::uint32_t> wholeInField;     ///< per brick: bit i where input i has data in all of it
    bool frontToBack = false;      ///< the eye composites front to back (else back to front)
    bool project = false;          ///< MIP, MinIP, average
    double step = 1.0;             ///< the step along the central ray (mm)

    std::vector<openvdb::Vec3s> toEye;  ///< per pixel (perspective), else one
    std::vector<float> stretch;         ///< per pixel: the spacing along its ray / step (perspective)
    pipeline::StretchOpacity stretchOpacity;

    // Shadows: the light buffer holds the transmittance from the light per texel.
    bool shadows = false;
    size_t shadowLight = 0;        ///< its entry in stage.lights
    View light;

    /// The depth of world point @a p on pixel @a pix's ray (the ray parameter of a unit
    /// direction: the distance from the eye, orthographic: from the image plane).
    double depthOf(const openvdb::Vec3d& p, size_t pix) const
    {
        const openvdb::Vec3s& e = toEyeAt(pix);
        return -(p - eye.o0).dot(openvdb::Vec3d(e.x(), e.y(), e.z()));
    }
    const openvdb::Vec3s& toEyeAt(size_t pix) const { return toEye.size() == 1 ? toEye[0] : toEye[pix]; }
};

/// @brief What compositing keeps per pixel of the eye, and the traces that back-to-front
/// compositing resolves its depths from (per tile: pixel, depth, opacity, each input's own
/// step opacity with per-input outputs).
struct Accumulation
{
    std::vector<pipeline::FrontToBack> front;  ///< front to back
    std::vector<pipeline::BackToFront> back;   ///< back to front
    std::vector<pipeline::InputAovs> aovs;
    std::vector<double> best, sum;             ///< projections
    std::vector<float> bestT;
    std::vector<std::uint32_t> samples;
    std::vector<std::uint8_t> done;            ///< front to back: opaque
    std::vector<std::vector<float>> traces;    ///< per tile (back to front): pixel in the tile, depth, opacity, own steps
    int tilesX = 0, tilesY = 0;
};

/// Sized and cleared for frame @a f.
void resetAccumulation(const SliceFrame& f, Accumulation& acc);

/// @brief Composite the items of every eye tile (@a bins: per tile, in the frame's order)
/// into @a acc, tiles in parallel (@a threaded); @a lightBuffer: the light's transmittance
/// (shadows). Returns the samples composited.
std::uint64_t compositeItems(const SliceFrame& f, const std::vector<std::vector<Item>>& bins, const std::vector<float>* lightBuffer,
                             bool threaded, Accumulation& acc);

/// @brief Attenuate @a lightBuffer by the opacity of the items of every light tile (@a bins),
/// tiles in parallel.
void attenuateLight(const SliceFrame& f, const std::vector<std::vector<Item>>& bins, bool threaded, std::vector<float>& lightBuffer);

/// @brief Write @a acc into @a image: colour, depth (back to front: from the traces), the
/// per-input outputs, the projections.
void resolveImage(const SliceFrame& f, Accumulation& acc, bool threaded, Image& image);

} // namespace sparse::slice::detail
