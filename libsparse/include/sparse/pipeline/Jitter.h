/// @file pipeline/Jitter.h
/// @brief Where a ray's samples start: a fixed per-pixel offset of the sample lattice, so that
/// the lattice of neighbouring rays does not line up into wood-grain rings on steep transfer
/// functions. The offset is a function of the pixel alone (no random state): the same pixel
/// always gets the same offset, threaded renders equal serial ones and the same scene gives
/// the same image.
#pragma once

#include <cstdint>

namespace sparse::pipeline {

/// @brief The lattice offset of pixel (@a x, @a y), in [0, 1) steps: a 32-bit integer hash
/// of the pixel (Wellons' "lowbias32" mix), whose values are independent between neighbours
/// (white noise: fine grain, no structure for the lattice to beat against; a structured
/// pattern such as interleaved gradient noise shows as moire on a smooth surface). Integer
/// arithmetic: every platform gives the same offsets.
inline double rayOffset(int x, int y)
{
    std::uint32_t h = std::uint32_t(x) * 0x9E3779B1u ^ std::uint32_t(y) * 0x85EBCA77u;
    h ^= h >> 16;
    h *= 0x7FEB352Du;
    h ^= h >> 15;
    h *= 0x846CA68Bu;
    h ^= h >> 16;
    return double(h) * (1.0 / 4294967296.0);
}

} // namespace sparse::pipeline
