// Internal: quantiles of samples, for the conversion's background and robust ranges.
#pragma once

#include <algorithm>
#include <cstddef>
#include <vector>

namespace sparse::detail {

/// The @a q quantile (0..1) of the non-empty @a v, which it reorders.
inline double quantile(std::vector<float>& v, double q)
{
    const size_t i = std::min(v.size() - 1, size_t(q * double(v.size() - 1) + 0.5));
    std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(i), v.end());
    return double(v[i]);
}

} // namespace sparse::detail
