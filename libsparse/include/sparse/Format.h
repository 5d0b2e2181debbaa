/// @file Format.h
/// @brief Numbers as messages print them.
#pragma once

#include <cstdio>
#include <string>

namespace sparse {

/// @brief Up to 7 significant digits, with an exponent for very large or small magnitudes
/// ("1e+39", not std::to_string's 40 digits), "nan", "inf".
inline std::string formatNumber(double v)
{
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.7g", v);
    return buf;
}

} // namespace sparse
