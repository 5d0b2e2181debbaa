/// @file sparse_bench/DenseGather.cc
/// @brief The AVX2 gather baseline of `sparse_bench sampler`: dense trilinear sampling as in
/// denseTrilinearRate(), eight consecutive samples of a ray at a time, each corner an AVX2
/// gather. Built with -mavx2 and holding no template or OpenVDB code (see lanes/March.h in
/// the raycaster for why); main.cc calls it only on a CPU with AVX2.
#include "DenseGather.h"

#include <immintrin.h>

namespace sparse::bench {

float denseGatherRay(const float* dense, int nx, int ny, int nz, const float o[3], const float d[3], float t0,
                     float step, int n)
{
    const __m256i lastX = _mm256_set1_epi32(nx - 2), lastY = _mm256_set1_epi32(ny - 2), lastZ = _mm256_set1_epi32(nz - 2);
    const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const int X = ny * nz, Y = nz;
    __m256 sum = _mm256_setzero_ps();
    for (int i = 0; i < n; i += 8) {
        const __m256i k = _mm256_add_epi32(_mm256_set1_epi32(i), lane);
        const __m256 live = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(n), k));
        const __m256 t = _mm256_add_ps(_mm256_set1_ps(t0), _mm256_mul_ps(_mm256_cvtepi32_ps(k), _mm256_set1_ps(step)));
        __m256 p[3];
        __m256i c[3];
        const __m256i last[3] = {lastX, lastY, lastZ};
        for (int a = 0; a < 3; ++a) {
            p[a] = _mm256_add_ps(_mm256_set1_ps(o[a]), _mm256_mul_ps(t, _mm256_set1_ps(d[a])));
            // Lanes past the ray's end read voxel 0 and count nothing.
            p[a] = _mm256_and_ps(p[a], live);
            c[a] = _mm256_min_epi32(_mm256_cvttps_epi32(p[a]), last[a]);
        }
        const __m256 fx = _mm256_sub_ps(p[0], _mm256_cvtepi32_ps(c[0]));
        const __m256 fy = _mm256_sub_ps(p[1], _mm256_cvtepi32_ps(c[1]));
        const __m256 fz = _mm256_sub_ps(p[2], _mm256_cvtepi32_ps(c[2]));
        const __m256i base = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(c[0], _mm256_set1_epi32(ny)), c[1]),
                                                                 _mm256_set1_epi32(nz)), c[2]);
        auto at = [&](int offset) { return _mm256_i32gather_ps(dense, _mm256_add_epi32(base, _mm256_set1_epi32(offset)), 4); };
        auto lerp = [](__m256 a, __m256 b, __m256 f) { return _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), f)); };
        const __m256 c00 = lerp(at(0), at(1), fz), c01 = lerp(at(Y), at(Y + 1), fz);
        const __m256 c10 = lerp(at(X), at(X + 1), fz), c11 = lerp(at(X + Y), at(X + Y + 1), fz);
        const __m256 v = lerp(lerp(c00, c01, fy), lerp(c10, c11, fy), fx);
        sum = _mm256_add_ps(sum, _mm256_and_ps(v, live));
    }
    alignas(32) float s[8];
    _mm256_store_ps(s, sum);
    return ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]));
}

} // namespace sparse::bench
