/// @file raycast/RayRecord.h
/// @brief The ray record: the fusion stage's inputs along every ray of one camera, the
/// raycaster's intermediate model for re-fusion in pgf, mf, sf and cf (see Raycaster.h), and
/// its replay under new weights.
#pragma once

#include "FusedMarch.h"

#include <sparse/pipeline/Composite.h>
#include <sparse/pipeline/Sample.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

namespace sparse::raycast::detail {

/// @brief Per sample its ray parameter and, per input, four 16-bit channels: for pgf and mf
/// the transfer function's table index (labels: the index of the id among the bricks' ids)
/// and the gradient on the common scale; for sf the input's shaded colour and material
/// opacity; for cf its shaded colour and step opacity. Where the weights read values, also
/// each input's windowed value, gradient magnitude and id. A ray is recorded past the
/// image's early termination, until its transmittance is a twentieth of the termination's;
/// a re-fusion whose weights need more marches on from where the record stops.
struct RayRecord
{
    using Channels = std::array<std::uint16_t, 4>;
    struct Extra
    {
        float u, gm;
        int id;
    };
    struct Ray
    {
        std::uint32_t begin = 0, count = 0;  ///< samples in the ray's tile
        double kNext = -1.0;                 ///< lattice index to march on from; < 0: the ray is complete
    };
    struct Tile
    {
        std::vector<float> t;
        std::vector<Channels> stage;  ///< inputs per sample
        std::vector<Extra> extra;     ///< inputs per sample, where the weights or a joint function read values
    };
    static constexpr float kColourMax = 4.0f;  ///< shaded colours are clamped here
    static constexpr float kMargin = 20.0f;    ///< transmittance ratio recorded past termination
    static constexpr std::uint16_t kNoData = 0xffff;  ///< pgf, mf: the input has no data here

    size_t inputs = 0;
    bool extra = false;
    int width = 0, tilesX = 0;
    std::vector<Ray> rays;    ///< per pixel, row by row
    std::vector<Tile> tiles;  ///< per image tile, row by row
    std::vector<float> gradientStep;          ///< per input: gradient per channel unit (pgf, mf)
    std::vector<std::vector<int>> labelIds;   ///< per label input: its bricks' ids
    /// What the record's key names by address, held so that no other can take the address.
    std::vector<std::shared_ptr<const void>> keyed;

    RayRecord(const FusedFrame& fusedFrame, int w, int h);
    Tile& tile(int x, int y) { return tiles[size_t(y / kTile) * size_t(tilesX) + size_t(x / kTile)]; }
    const Tile& tile(int x, int y) const { return tiles[size_t(y / kTile) * size_t(tilesX) + size_t(x / kTile)]; }
    Ray& ray(int x, int y) { return rays[size_t(y) * size_t(width) + size_t(x)]; }
    const Ray& ray(int x, int y) const { return rays[size_t(y) * size_t(width) + size_t(x)]; }
    /// Drop the tiles' spare capacity (once the record is made).
    void shrink();
    size_t memUsage() const;

    static std::uint16_t unorm(float x, float max)
    {
        const float q = x / max;
        return std::uint16_t(q <= 0.0f ? 0.0f : q >= 1.0f ? 65535.0f : q * 65535.0f + 0.5f);
    }
    static float fromUnorm(std::uint16_t q, float max) { return float(q) * (max / 65535.0f); }
    static std::uint16_t snorm(float x, float step)
    {
        const float q = std::round(x / step);
        return std::uint16_t(std::int16_t(q <= -32767.0f ? -32767.0f : q >= 32767.0f ? 32767.0f : q));
    }
    static float fromSnorm(std::uint16_t q, float step) { return float(std::int16_t(q)) * step; }

    /// @brief Append sample @a t's fusion inputs to @a tile: @a s, and the inputs' values,
    /// windowed values, gradient magnitudes and ids, and whether each has no data there.
    template<FusionMode M>
    void recordSample(Tile& tile, const FusedFrame& fusedFrame, double t, const pipeline::SampleInputs& s, const float* values,
                      const float* gm, const int* ids, const bool* absent) const
    {
        const size_t n = fusedFrame.inputs.size();
        tile.t.push_back(float(t));
        for (size_t i = 0; i < n; ++i) {
            const pipeline::ResolvedInput& in = fusedFrame.inputs[i].resolved;
            Channels ch;
            if constexpr (M == FusionMode::PropertyGradient || M == FusionMode::Material) {
                if (absent[i]) {
                    ch[0] = kNoData;
                } else if (in.label) {
                    // Every id a brick holds is known; one that is not reads as no data.
                    const std::vector<int>& known = labelIds[i];
                    const auto it = std::lower_bound(known.begin(), known.end(), ids[i]);
                    ch[0] = it != known.end() && *it == ids[i] ? std::uint16_t(it - known.begin()) : kNoData;
                } else {
                    ch[0] = std::uint16_t(in.cls.tf1.tableIndex(values[i]));
                }
                for (int a = 0; a < 3; ++a) ch[size_t(a) + 1] = snorm(s.g[i][a], gradientStep[i]);
            } else {
                for (int a = 0; a < 3; ++a) ch[size_t(a)] = unorm(s.shaded[i][a], kColourMax);
                ch[3] = unorm(s.alphas[i], 1.0f);
            }
            tile.stage.push_back(ch);
            if (extra) tile.extra.push_back(Extra{s.u[i], gm[i], ids[i]});
        }
    }
};

struct PackedTables;

/// @brief Re-fusion from a ray record under a frame's weights: per ray, its recorded samples
/// fused, shaded where the mode shades after fusion, and composited, with no marching or
/// interpolation. Constant weights take the vectorised paths (ReplaySimd.cc) where there
/// are SSE2 lanes. Immutable once made; one per frame.
class Replayer
{
public:
    Replayer(const RayRecord& record, const FusedFrame& fusedFrame, const Frame& frame);

    /// @brief Fuse the recorded samples of pixel (@a x, @a y) (its ray from world @a origin in
    /// direction @a worldDir) into @a acc and @a r; true once the ray terminates.
    bool replay(int x, int y, const openvdb::Vec3d& origin, const openvdb::Vec3d& worldDir, pipeline::FrontToBack& acc,
                RayResult& r) const;

private:
    const RayRecord& mRecord;
    const FusedFrame& mFused;
    const Frame& mFrame;
    std::vector<float> mConstantBeta;  ///< constant weights; empty: evaluated per sample
    std::shared_ptr<const PackedTables> mPacked;  ///< pgf, mf under constant weights (SSE2)
};

#if defined(__SSE2__)
/// Per input with a weight, its materials by record index scaled by the weight (ReplaySimd.cc).
std::shared_ptr<const PackedTables> packTables(const FusedFrame& fusedFrame, const RayRecord& rec, const float* beta);
/// @brief pgf or mf re-fusion of one ray under constant weights, four samples at a time.
bool replayPacked(const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray, const Frame& frame,
                  const openvdb::Vec3d& origin, const openvdb::Vec3d& worldDir, const PackedTables& packed,
                  pipeline::FrontToBack& acc, RayResult& r);
/// @brief sf (@a colour false) or cf re-fusion of one ray under constant weights @a beta, each
/// input's channels decoded and weighted as one vector.
bool replayPackedShaded(bool colour, const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray,
                        const Frame& frame, const float* beta, pipeline::FrontToBack& acc, RayResult& r);
#endif

} // namespace sparse::raycast::detail
