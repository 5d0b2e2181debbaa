/// @file Numbers.h
/// @brief Reading numbers from text the way every reader and tool here does: the whole text
/// is one finite number, or it is an error.
#pragma once

#include <cmath>
#include <exception>
#include <optional>
#include <string>

namespace sparse {

/// The finite number that is the whole of @a text (std::stod's syntax), or nothing.
inline std::optional<double> parseNumber(const std::string& text)
{
    size_t used = 0;
    double v = 0.0;
    try {
        v = std::stod(text, &used);
    } catch (const std::exception&) {
        return std::nullopt;
    }
    if (used == 0 || used != text.size() || !std::isfinite(v)) return std::nullopt;
    return v;
}

} // namespace sparse
