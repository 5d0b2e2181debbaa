/// @file sparse_bench/DenseGather.h
/// @brief The AVX2 gather baseline of `sparse_bench sampler` (DenseGather.cc).
#pragma once

namespace sparse::bench {

/// @brief The sum of @a n trilinear samples of the dense grid @a dense (@a nx x @a ny x @a nz,
/// z fastest) at o + (t0 + i step) d, i < n, eight at a time with AVX2 gathers. Call only on
/// a CPU with AVX2.
float denseGatherRay(const float* dense, int nx, int ny, int nz, const float o[3], const float d[3], float t0,
                     float step, int n);

} // namespace sparse::bench
