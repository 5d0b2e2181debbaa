#include <sparse/pipeline/Composite.h>

#include <sparse/Exceptions.h>

#include <algorithm>
#include <string>

namespace sparse::pipeline {

void blendImage(Image& out, const Image& image, float weight)
{
    if (out.width() != image.width() || out.height() != image.height()) {
        throw ValueError("blendImage: expected a " + std::to_string(out.width()) + "x" + std::to_string(out.height()) +
                         " image, got " + std::to_string(image.width()) + "x" + std::to_string(image.height()));
    }
    for (int y = 0; y < out.height(); ++y) {
        for (int x = 0; x < out.width(); ++x) {
            out.rgba(x, y) += weight * image.rgba(x, y);
            out.depth(x, y) = std::min(out.depth(x, y), image.depth(x, y));
        }
    }
}

} // namespace sparse::pipeline
