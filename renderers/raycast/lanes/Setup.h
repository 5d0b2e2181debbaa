/// @file raycast/lanes/Setup.h
/// @brief Baseline-side help for the kernels' plain structs (March.cc does not include it).
#pragma once

#include "March.h"

#include <sparse/Lighting.h>

#include <vector>

namespace sparse::raycast::lanes {

/// @a lights as the kernels read them into @a out; the entries live in @a storage (keep it
/// alive and unchanged while @a out is used).
void setLights(const ShadingLights& lights, std::vector<Light>& storage, Lights& out);

} // namespace sparse::raycast::lanes
