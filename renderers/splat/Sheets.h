/// @file splat/Sheets.h
/// @brief The splatter's per-frame constants: the reference lattice, the inputs as channels
/// of a voxel record, the EWA footprint of the lattice's kernel per sheet, and the leaves to
/// splat. Records.cc builds the footprints, the mask of voxels to splat and the voxel
/// records; Sheets.cc sweeps the sheets of every image tile (renderSheets()).
#pragma once

#include <sparse/Camera.h>
#include <sparse/Image.h>
#include <sparse/Models.h>
#include <sparse/Renderer.h>
#include <sparse/Scene.h>
#include <sparse/pipeline/Channels.h>
#include <sparse/pipeline/Clip.h>
#include <sparse/pipeline/Inputs.h>
#include <sparse/pipeline/Sample.h>

#include <openvdb/openvdb.h>

#include <array>
#include <atomic>
#include <cmath>
#include <memory>
#include <vector>

namespace sparse::splat::detail {

using pipeline::apply;
using pipeline::channelCount;
using pipeline::indexToWorldOf;
using Source = pipeline::ChannelSource;
using SplatInput = pipeline::ChannelInput;
using Path = pipeline::ChannelPath;

/// Kernel cut-off: 3 standard deviations (97 % of the Gaussian's weight; the weights are
/// normalised by their sum, so what the cut drops costs no brightness).
constexpr double kCut = 3.0;

/// @brief The kernel table: exp(-r^2 / 2) for r^2 in [0, kCut^2], zero past it (one lookup
/// per pixel; 4096 entries, within 1e-3 of the exponential). The footprints' amplitudes
/// normalise it (SheetFootprint::amp: a kernel integrates to one voxel).
class KernelTable
{
public:
    static constexpr int kSize = 4096;
    KernelTable()
    {
        const double r2max = kCut * kCut;
        mScale = float(kSize / r2max);
        for (int i = 0; i < kSize; ++i) mTable[size_t(i)] = float(std::exp(-0.5 * (i + 0.5) / mScale));
        mTable[kSize] = 0.0f;
    }
    /// exp(-r2 / 2) for 0 <= r2 < kCut^2, 0 past the cut.
    float cut(float r2) const { return mTable[size_t(std::min(float(kSize), std::max(0.0f, r2) * mScale))]; }

private:
    float mScale = 1.0f;
    std::array<float, kSize + 1> mTable{};
};

/// @brief The reference lattice's kernel seen by the camera: the voxel Gaussian of standard
/// deviation sigma (index units) as a covariance in camera space (x right, y up, z forward,
/// mm), and its slices by planes of constant z: per mm of depth offset the centre shifts by
/// (mx, my), the slice's covariance is the Schur complement (cxx, cxy, cyy), and its weight
/// falls as exp(-dz^2 / (2 szz)).
struct LatticeKernel
{
    double sigma = 0.5;
    double szz = 1.0, mx = 0.0, my = 0.0, cxx = 1.0, cxy = 0.0, cyy = 1.0;
    double zReach = 1.0;   ///< kCut sqrt(szz): the depth a kernel reaches either side
    double peak = 1.0;     ///< (2 pi sigma^2)^(-3/2): the Gaussian's peak in index units

    /// @param indexToWorld the lattice's linear part (columns: the index axes in world mm).
    LatticeKernel(const openvdb::Mat3d& indexToWorld, const Camera& camera, double sigma);
    LatticeKernel() = default;
};

/// @brief One sheet's footprint (pixels): the slice of the kernel at the sheet's depth scaled
/// by the projection, convolved with the low-pass. w(d) = amp exp(-z2 / 2) exp(-q(d) / 2), d the
/// pixel offset from the shifted centre, z2 = dz^2 / szz; cut where z2 + q(d) > kCut^2.
struct SheetFootprint
{
    double z = 0.0;           ///< camera depth (mm)
    double scale = 1.0;       ///< pixels per mm on the sheet
    float qxx = 1, qxy = 0, qyy = 1;   ///< conic of the low-passed footprint
    float ixx = 1, iyy = 1;            ///< its inverse's diagonal
    float sx = 1, sy = 1;              ///< their square roots (bounding box at radius r: r sx, r sy)
    float rxx = 1, rxy = 0, ryy = 1;   ///< conic of the raw kernel: index distance^2 / sigma^2
    float amp = 1.0f;

    SheetFootprint(const LatticeKernel& k, double depth, double pixelsPerMm, double lowpassPx);
    SheetFootprint() = default;
};

/// A leaf of the reference lattice to splat, with its conservative screen box and depths.
struct SplatLeaf
{
    openvdb::Coord origin;
    float x0, y0, x1, y1;     ///< screen box (pixels) of its kernels
    float z0, z1;             ///< camera depth range of its voxel centres
};

/// A leaf's voxel records, built once per frame by the first tile that reads it.
struct LeafRecords
{
    std::atomic<int> state{0};   ///< 0: not built, 1: being built, 2: built
    std::vector<float> data;     ///< per voxel: camera x, y, z, ids (as floats), channels (0: weight 1)
};

/// Everything a frame's tiles read: the inputs as channels (channel 0 is the weight sum),
/// and the sweep's constants.
struct SplatFrame : pipeline::LatticeFrame
{
    openvdb::Mat4d refIndexToWorld, refWorldToIndex;
    LatticeKernel kernel;
    KernelTable table;
    double lowpass = 0.5;     ///< pixels
    double dz = 0.5;          ///< sheet spacing (mm)
    double opacityStretchMax = 1.0;  ///< perspective: the longest step between sheets / dz
    int tile = 64;            ///< tile size in pixels (at most 64: a tile row's opacity is one 64-bit mask)

    std::shared_ptr<const openvdb::BoolTree> mask;  ///< the voxels worth splatting (splatMask())
    std::vector<SplatLeaf> leaves;
    std::unique_ptr<LeafRecords[]> records;
    int recordStride = 7;     ///< floats per voxel record: camera x, y, z, ids, padded channels

    double focal = 1.0;       ///< pixels per mm at depth 1 mm (perspective) or anywhere (orthographic)
    void setCamera(const Camera& c);
    /// Pixels per mm at camera depth @a z.
    double pixelsPerMm(double z) const
    {
        return camera.projection() == Camera::Projection::Orthographic ? focal : focal / z;
    }
};

/// @brief A record of every composited sample of a frame's sheets (sf and cf from the models:
/// each input's shaded colour and opacity, and its value, gradient magnitude and id where
/// the weights read them), per pixel, to the recording's termination (RecordStop). A change
/// of the weights alone re-fuses from it: no traversal, no splatting.
struct SheetRecord
{
    /// The opacity a recording composites to: past early termination, so that other weights
    /// that see a little deeper still find their samples.
    static constexpr float kMargin = 20.0f;
    struct Tile
    {
        std::vector<std::uint32_t> begin;  ///< per pixel, and one past the last
        std::vector<float> data;           ///< per sample: t, then per input (shaded RGB, alpha[, u, gm, id])
        std::vector<std::uint8_t> open;    ///< per pixel: the recording stopped at its termination
    };
    int stride = 1;
    bool values = false;  ///< u, gm and id are kept (the weights read them)
    std::vector<Tile> tiles;
    std::vector<std::shared_ptr<const void>> keyed;  ///< what its key names by address
    size_t memUsage() const
    {
        size_t n = sizeof(*this);
        for (const Tile& t : tiles) n += t.begin.capacity() * 4 + t.data.capacity() * 4 + t.open.capacity();
        return n;
    }
};

/// @brief Render every tile of @a image: sheets front to back in each (see Splatter). With
/// @a record, also fill it (the image is then re-fused from it); with @a replay, re-fuse from
/// it instead of sweeping, and return false, leaving the image unfinished, where a pixel
/// would need samples past its record (the caller then sweeps).
bool renderSheets(const SplatFrame& frame, bool threaded, Image& image, RenderStats& stats, const ProgressFn& progress,
                  SheetRecord* record = nullptr, const SheetRecord* replay = nullptr);

/// @brief Build the records of leaf @a i of @a frame into @a out (camera position, channels
/// relative to their background, ids), skipping voxels where no input holds data and those
/// the frame's mask leaves out.
void buildLeafRecords(const SplatFrame& frame, size_t i, LeafRecords& out);

} // namespace sparse::splat::detail
