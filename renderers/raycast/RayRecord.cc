#include "RayRecord.h"

#include <sparse/pipeline/Classify.h>
#include <sparse/pipeline/Fuse.h>

namespace sparse::raycast::detail {

RayRecord::RayRecord(const FusedFrame& fusedFrame, int w, int h)
    : inputs(fusedFrame.inputs.size()), extra(fusedFrame.recordValues), width(w), tilesX((w + kTile - 1) / kTile),
      rays(size_t(w) * size_t(h)), tiles(size_t(tilesX) * size_t((h + kTile - 1) / kTile)),
      gradientStep(inputs, 1.0f), labelIds(inputs)
{
    for (size_t i = 0; i < inputs; ++i) {
        const FusedInput& in = fusedFrame.inputs[i];
        if (!in.readable) continue;
        gradientStep[i] = in.volume->bricks->gradientStep() * in.resolved.invRange;
        if (in.resolved.label) labelIds[i] = in.volume->bricks->labels();
    }
}

void RayRecord::shrink()
{
    for (Tile& t : tiles) {
        t.t.shrink_to_fit();
        t.stage.shrink_to_fit();
        t.extra.shrink_to_fit();
    }
}

size_t RayRecord::memUsage() const
{
    size_t bytes = sizeof(*this) + rays.capacity() * sizeof(Ray) + tiles.capacity() * sizeof(Tile);
    for (const Tile& t : tiles) {
        bytes += t.t.capacity() * sizeof(float) + t.stage.capacity() * sizeof(Channels) + t.extra.capacity() * sizeof(Extra);
    }
    for (const auto& ids : labelIds) bytes += ids.capacity() * sizeof(int);
    return bytes;
}

namespace {

/// @brief Re-fusion of one recorded ray in mode @a M: its recorded samples fused under the
/// frame's weights (@a constantBeta, or evaluated per sample where null) into @a acc and
/// @a r; true once the ray terminates.
template<FusionMode M>
bool replayRecord(const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray, const FusedFrame& fusedFrame,
                  const Frame& frame, const openvdb::Vec3d& origin, const openvdb::Vec3d& worldDir, const float* constantBeta,
                  pipeline::FrontToBack& acc, RayResult& r)
{
    const size_t n = rec.inputs;
    const openvdb::Vec3s toEye = -openvdb::Vec3s(worldDir);
    pipeline::SampleInputs s;
    pipeline::InputReadings read;  // gradient magnitudes and ids: read only where the record has them
    std::fill(read.gm, read.gm + n, 0.0f);
    std::fill(read.ids, read.ids + n, 0);
    std::fill(s.u, s.u + n, 0.0f);
    // pgf with a joint function: each sample's material from its recorded joint point.
    const JointFunction* joint = M == FusionMode::PropertyGradient ? frame.stage.joint.get() : nullptr;
    const pipeline::ResolvedInput* inputs[kMaxInputs];
    for (size_t i = 0; i < n; ++i) inputs[i] = &fusedFrame.inputs[i].resolved;
    if (constantBeta) std::copy(constantBeta, constantBeta + n, s.beta);
    for (std::uint32_t j = ray.begin; j < ray.begin + ray.count; ++j) {
        const RayRecord::Channels* ch = &tile.stage[size_t(j) * n];
        for (size_t i = 0; i < n; ++i) {
            if constexpr (M == FusionMode::PropertyGradient || M == FusionMode::Material) {
                const pipeline::ResolvedInput& in = fusedFrame.inputs[i].resolved;
                if (ch[i][0] == RayRecord::kNoData) {
                    s.mats[i] = &pipeline::noDataMaterial();
                } else if (in.label) {
                    s.mats[i] = &in.cls.labels.classify(rec.labelIds[i][ch[i][0]]);
                } else {
                    s.mats[i] = &in.cls.tf1.tableEntry(ch[i][0]);
                }
                const float step = rec.gradientStep[i];
                s.g[i] = openvdb::Vec3s(RayRecord::fromSnorm(ch[i][1], step), RayRecord::fromSnorm(ch[i][2], step),
                                        RayRecord::fromSnorm(ch[i][3], step));
                s.alphas[i] = s.mats[i]->alpha;
            } else {
                s.shaded[i] = openvdb::Vec3s(RayRecord::fromUnorm(ch[i][0], RayRecord::kColourMax),
                                             RayRecord::fromUnorm(ch[i][1], RayRecord::kColourMax),
                                             RayRecord::fromUnorm(ch[i][2], RayRecord::kColourMax));
                s.alphas[i] = RayRecord::fromUnorm(ch[i][3], 1.0f);
            }
        }
        if (rec.extra && (!constantBeta || joint)) {
            const RayRecord::Extra* e = &tile.extra[size_t(j) * n];
            for (size_t i = 0; i < n; ++i) {
                s.u[i] = e[i].u;
                read.gm[i] = e[i].gm;
                read.ids[i] = e[i].id;
            }
        }
        if (joint) {
            for (size_t i = 0; i < n; ++i) read.absent[i] = ch[i][0] == RayRecord::kNoData;
            pipeline::classifyJoint(*joint, inputs, read, s);
        }
        if (!constantBeta) fusedFrame.weights.evaluate(s.u, read.gm, read.ids, s.alphas, s.beta, n);
        ++r.samples;
        const double t = tile.t[j];
        openvdb::Vec3s c;
        float a;
        if (!pipeline::fuseSample<M>(s, n, frame.stage, toEye, frame.stage.position(origin, t, worldDir), c, a)) continue;
        if (addSample(acc, c, a, t, frame)) return true;
    }
    return false;
}

} // namespace

Replayer::Replayer(const RayRecord& record, const FusedFrame& fusedFrame, const Frame& frame)
    : mRecord(record), mFused(fusedFrame), mFrame(frame)
{
    const size_t n = fusedFrame.inputs.size();
    if (fusedFrame.weights.kind == WeightFunction::Kind::Constant) {
        mConstantBeta.resize(n);
        fusedFrame.weights.evaluate(nullptr, nullptr, nullptr, nullptr, mConstantBeta.data(), n);
    }
#if defined(__SSE2__)
    if (!mConstantBeta.empty() && !frame.stage.joint &&
        (fusedFrame.mode == FusionMode::PropertyGradient || fusedFrame.mode == FusionMode::Material)) {
        mPacked = packTables(fusedFrame, record, mConstantBeta.data());
    }
#endif
}

bool Replayer::replay(int x, int y, const openvdb::Vec3d& o, const openvdb::Vec3d& d, pipeline::FrontToBack& acc,
                      RayResult& r) const
{
    const RayRecord::Ray& ray = mRecord.ray(x, y);
    const RayRecord::Tile& tile = mRecord.tile(x, y);
    const float* beta = mConstantBeta.empty() ? nullptr : mConstantBeta.data();
#if defined(__SSE2__)
    // Constant weights: the packed re-fusions, vectorised (replayRecord() up to rounding).
    if (mPacked) return replayPacked(mRecord, tile, ray, mFrame, o, d, *mPacked, acc, r);
    if (beta && (mFused.mode == FusionMode::Shading || mFused.mode == FusionMode::Colour)) {
        return replayPackedShaded(mFused.mode == FusionMode::Colour, mRecord, tile, ray, mFrame, beta, acc, r);
    }
#endif
    switch (mFused.mode) {
    case FusionMode::PropertyGradient:
        // With a joint function, one material per sample; otherwise fused as mf is
        // (equation 5 mixes the materials too).
        if (mFrame.stage.joint) return replayRecord<FusionMode::PropertyGradient>(mRecord, tile, ray, mFused, mFrame, o, d, beta, acc, r);
        [[fallthrough]];
    case FusionMode::Material:
        return replayRecord<FusionMode::Material>(mRecord, tile, ray, mFused, mFrame, o, d, beta, acc, r);
    case FusionMode::Shading: return replayRecord<FusionMode::Shading>(mRecord, tile, ray, mFused, mFrame, o, d, beta, acc, r);
    default: return replayRecord<FusionMode::Colour>(mRecord, tile, ray, mFused, mFrame, o, d, beta, acc, r);
    }
}

} // namespace sparse::raycast::detail
