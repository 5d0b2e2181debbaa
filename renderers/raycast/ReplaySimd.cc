// Packed re-fusion from a ray record under constant weights (without SSE2, replayRecord()
// serves). The shading is the pipeline's (pipeline/Shading.h) on four lanes, one sample a
// lane, and sf's and cf's mixes are the pipeline's (pipeline/Fuse.h) on the four channels of
// a sample, so it computes what the scalar re-fusion computes.
#include "RayRecord.h"

#if defined(__SSE2__)

#include <sparse/pipeline/Fuse.h>
#include <sparse/pipeline/Lanes.h>
#include <sparse/pipeline/Shading.h>

#include <xmmintrin.h>

namespace sparse::raycast::detail {

using pipeline::Float4;

/// A material as five groups of four floats, scaled by an input's constant weight, so that
/// material fusion's sum is five vector additions per input and shading reads colours whole:
/// (emission, alpha), (ambient colour, k_a), (diffuse colour, k_d), (specular colour, k_s),
/// (shininess, 0, 0, 0).
struct alignas(16) PackedMaterial
{
    float v[20];
    PackedMaterial() = default;
    PackedMaterial(const Material& m, float w)
    {
        const float in[20] = {m.emission[0], m.emission[1], m.emission[2], m.alpha,
                              m.ambient[0], m.ambient[1], m.ambient[2], m.ka,
                              m.diffuse[0], m.diffuse[1], m.diffuse[2], m.kd,
                              m.specular[0], m.specular[1], m.specular[2], m.ks,
                              m.shininess, 0.0f, 0.0f, 0.0f};
        for (int c = 0; c < 20; ++c) v[c] = w * in[c];
    }
};

/// Per input with a weight, its materials by record index (pgf and mf under constant weights;
/// labels: by id index, the background last), each scaled by the weight.
struct PackedTables
{
    struct Input
    {
        size_t index = 0;            ///< of the input
        const PackedMaterial* table = nullptr;
        size_t last = 0;             ///< the table's last entry: no data
        /// (0, s, s, s) with s the weight times the record's gradient step: the record's
        /// channels (table index, gradient) to the weighted gradient in lanes 1 to 3.
        __m128 gradientScale = _mm_setzero_ps();
    };
    std::vector<Input> inputs;  ///< those with a weight
    std::vector<std::vector<PackedMaterial>> tables;
};

std::shared_ptr<const PackedTables> packTables(const FusedFrame& fusedFrame, const RayRecord& rec, const float* beta)
{
    auto out = std::make_shared<PackedTables>();
    for (size_t i = 0; i < fusedFrame.inputs.size(); ++i) {
        if (beta[i] <= 0.0f) continue;
        const pipeline::ResolvedInput& in = fusedFrame.inputs[i].resolved;
        const std::vector<int>& ids = rec.labelIds[i];
        // The entries by record index, then the empty material of RayRecord::kNoData (the
        // index clamps to it).
        const size_t entries = in.label ? ids.size() : size_t(TransferFunction1D::kTableSize), count = entries + 1;
        std::vector<PackedMaterial> table(count);
        for (size_t e = 0; e < count; ++e) {
            const Material& m = e == entries ? pipeline::noDataMaterial()
                              : !in.label ? in.cls.tf1.tableEntry(int(e)) : in.cls.labels.classify(ids[e]);
            table[e] = PackedMaterial(m, beta[i]);
        }
        out->tables.push_back(std::move(table));
        const float scale = beta[i] * rec.gradientStep[i];
        out->inputs.push_back(PackedTables::Input{i, out->tables.back().data(), count - 1, _mm_setr_ps(0.0f, scale, scale, scale)});
    }
    return out;
}

bool replayPacked(const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray, const Frame& frame,
                  const openvdb::Vec3d& origin, const openvdb::Vec3d& worldDir, const PackedTables& packed,
                  pipeline::FrontToBack& acc, RayResult& r)
{
    const size_t n = rec.inputs, live = packed.inputs.size();
    const pipeline::StageFrame& stage = frame.stage;
    const openvdb::Vec3s eyeDir = -openvdb::Vec3s(worldDir);
    const pipeline::Vec3L<Float4> toEye{{Float4(eyeDir[0]), Float4(eyeDir[1]), Float4(eyeDir[2])}};
    const __m128 zero = _mm_setzero_ps();
    const std::uint32_t end = ray.begin + ray.count;
    for (std::uint32_t j0 = ray.begin; j0 < end; j0 += 4) {
        const std::uint32_t m = std::min<std::uint32_t>(4, end - j0);
        // mat[group][sample]: (emission, alpha), (ambient colour, k_a), (diffuse colour, k_d),
        // (specular colour, k_s), (shininess, 0, 0, 0); grad[sample]: (0, gradient).
        __m128 mat[5][4], grad[4];
        for (std::uint32_t q = 0; q < 4; ++q) {
            __m128 s0 = zero, s1 = zero, s2 = zero, s3 = zero, s4 = zero, g = zero;
            const RayRecord::Channels* ch = q < m ? &tile.stage[size_t(j0 + q) * n] : nullptr;
            for (size_t l = 0; ch && l < live; ++l) {
                const PackedTables::Input& in = packed.inputs[l];
                const RayRecord::Channels& c = ch[in.index];
                const float* v = in.table[std::min(size_t(c[0]), in.last)].v;
                s0 = _mm_add_ps(s0, _mm_load_ps(v));
                s1 = _mm_add_ps(s1, _mm_load_ps(v + 4));
                s2 = _mm_add_ps(s2, _mm_load_ps(v + 8));
                s3 = _mm_add_ps(s3, _mm_load_ps(v + 12));
                s4 = _mm_add_ps(s4, _mm_load_ps(v + 16));
                // The four 16-bit channels sign-extended to 32 bits (the scale zeroes the index's lane).
                const __m128i raw = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(c.data()));
                const __m128 qs = _mm_cvtepi32_ps(_mm_srai_epi32(_mm_unpacklo_epi16(raw, raw), 16));
                g = _mm_add_ps(g, _mm_mul_ps(in.gradientScale, qs));
            }
            mat[0][q] = s0;
            mat[1][q] = s1;
            mat[2][q] = s2;
            mat[3][q] = s3;
            mat[4][q] = s4;
            grad[q] = g;
        }
        // One sample per lane: mat[group][channel], grad[1 + axis].
        for (auto& group : mat) _MM_TRANSPOSE4_PS(group[0], group[1], group[2], group[3]);
        _MM_TRANSPOSE4_PS(grad[0], grad[1], grad[2], grad[3]);
        pipeline::MaterialLanes<Float4> fused;
        fused.alpha = mat[0][3];
        fused.ka = mat[1][3];
        fused.kd = mat[2][3];
        fused.ks = mat[3][3];
        fused.shininess = mat[4][0];
        for (int k = 0; k < 3; ++k) {
            fused.emission[k] = mat[0][k];
            fused.ambient[k] = mat[1][k];
            fused.diffuse[k] = mat[2][k];
            fused.specular[k] = mat[3][k];
        }
        const pipeline::Vec3L<Float4> g{{grad[1], grad[2], grad[3]}};
        pipeline::Vec3L<Float4> position{{Float4(0.0f), Float4(0.0f), Float4(0.0f)}};
        if (stage.lights.anyPoint) {
            alignas(16) float p[3][4] = {};
            for (std::uint32_t q = 0; q < m; ++q) {
                const openvdb::Vec3s x = stage.position(origin, double(tile.t[j0 + q]), worldDir);
                for (int k = 0; k < 3; ++k) p[k][q] = x[k];
            }
            for (int k = 0; k < 3; ++k) position[k] = Float4::load(p[k]);
        }
        // Equation (3) on the fused materials, as fuseSample() shades them.
        const pipeline::Vec3L<Float4> c =
            pipeline::shadeSample<Float4>(fused, g, stage.shade, stage.ramp, stage.lights, toEye, position);
        alignas(16) float colour[3][4], alphas[4];
        for (int k = 0; k < 3; ++k) c[k].store(colour[k]);
        fused.alpha.store(alphas);
        for (std::uint32_t q = 0; q < m; ++q) {
            ++r.samples;
            const float a = stage.stepOpacity(alphas[q]);
            if (a <= 0.0f) continue;
            if (addSample(acc, openvdb::Vec3s(colour[0][q], colour[1][q], colour[2][q]), a, tile.t[j0 + q], frame)) return true;
        }
    }
    return false;
}

bool replayPackedShaded(bool colour, const RayRecord& rec, const RayRecord::Tile& tile, const RayRecord::Ray& ray,
                        const Frame& frame, const float* beta, pipeline::FrontToBack& acc, RayResult& r)
{
    const size_t n = rec.inputs;
    size_t live[kMaxInputs], count = 0;
    for (size_t i = 0; i < n; ++i) {
        if (beta[i] > 0.0f) live[count++] = i;
    }
    // RayRecord::fromUnorm() on four lanes: shaded colour, opacity.
    const float colourUnit = RayRecord::kColourMax / 65535.0f;
    const __m128 unit = _mm_setr_ps(colourUnit, colourUnit, colourUnit, 1.0f / 65535.0f);
    const __m128 opacityLane = _mm_castsi128_ps(_mm_setr_epi32(0, 0, 0, -1));
    const __m128i zeroi = _mm_setzero_si128();
    for (std::uint32_t j = ray.begin; j < ray.begin + ray.count; ++j) {
        const RayRecord::Channels* ch = &tile.stage[size_t(j) * n];
        // The pipeline's mixes (pipeline/Fuse.h) on the four channels of one sample.
        Float4 sum(0.0f);
        for (size_t l = 0; l < count; ++l) {
            const size_t i = live[l];
            const __m128i raw = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(ch[i].data()));
            const __m128 v = _mm_mul_ps(_mm_cvtepi32_ps(_mm_unpacklo_epi16(raw, zeroi)), unit);
            if (!colour) {
                sum = pipeline::mixShading(sum, beta[i], Float4(v));
            } else {
                const float alpha = _mm_cvtss_f32(_mm_shuffle_ps(v, v, _MM_SHUFFLE(3, 3, 3, 3)));
                const __m128 one = _mm_or_ps(_mm_andnot_ps(opacityLane, v), _mm_and_ps(opacityLane, _mm_set1_ps(1.0f)));
                sum = pipeline::mixColour(sum, beta[i], alpha, Float4(one));
            }
        }
        ++r.samples;
        alignas(16) float x[4];
        sum.store(x);
        float a;
        openvdb::Vec3s c(x[0], x[1], x[2]);
        if (!colour) {
            a = frame.stage.stepOpacity(x[3]);
            if (a <= 0.0f) continue;
        } else {
            a = x[3];
            if (a <= 0.0f) continue;
            c = c / a;
        }
        if (addSample(acc, c, a, tile.t[j], frame)) return true;
    }
    return false;
}

} // namespace sparse::raycast::detail

#endif // __SSE2__
