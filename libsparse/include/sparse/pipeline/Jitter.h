/// @file pipeline/Jitter.h
/// @brief Where a ray's samples start: a fixed per-pixel offset of the sample lattice, so that
/// the lattice of neighbouring rays does not line up into wood-grain rings on steep transfer
/// functions. The offset is a function of the pixel alone (no random state): the same pixel
/// always gets the same offset, threaded renders equal serial ones and the same scene gives
/// the same image.
#pragma once

#include <cmath>

namespace sparse::pipeline {

/// @brief The lattice offset of pixel (@a x, @a y), in [0, 1) steps: interleaved gradient
/// noise (Jimenez 2014), frac(52.9829189 frac(0.06711056 x + 0.00583715 y)), whose
/// neighbouring values are spread over [0, 1) like blue noise. In double precision, so that
/// every platform gives the same offsets.
inline double rayOffset(int x, int y)
{
    const double inner = 0.06711056 * double(x) + 0.00583715 * double(y);
    const double outer = 52.9829189 * (inner - std::floor(inner));
    return outer - std::floor(outer);
}

} // namespace sparse::pipeline
