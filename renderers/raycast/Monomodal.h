/// @file raycast/Monomodal.h
/// @brief The march of one modality: composition with its transfer function, or maximum,
/// minimum or average intensity projection.
#pragma once

#include "Frame.h"
#include "Volume.h"

#include <sparse/Classifier.h>

namespace sparse::raycast::detail {

/// @brief Render every pixel of @a image from @a volume under @a cls and the frame @a frame
/// (its settings choose composition or a projection; its stage whether to shade). A colour
/// modality's @a volume holds the channel @a cls reads, and @a colour its RGB.
template<typename GridT>
void renderVolume(const Volume<GridT>& volume, const Classifier& cls, const Frame& frame, bool threaded, Image& image,
                  RenderStats& stats, const ProgressFn& progress, const Bricks* colour = nullptr);

} // namespace sparse::raycast::detail
