#include <sparse/pipeline/Composite.h>

#include <sparse/Exceptions.h>

#include <algorithm>
#include <string>

namespace sparse::pipeline {

namespace {

void requireSameSize(const Image& out, const Image& image, const char* what)
{
    if (out.width() != image.width() || out.height() != image.height()) {
        throw ValueError(std::string(what) + ": expected a " + std::to_string(out.width()) + "x" + std::to_string(out.height()) +
                         " image, got " + std::to_string(image.width()) + "x" + std::to_string(image.height()));
    }
}

} // namespace

void blendImage(Image& out, const Image& image, float weight)
{
    requireSameSize(out, image, "blendImage");
    for (int y = 0; y < out.height(); ++y) {
        for (int x = 0; x < out.width(); ++x) {
            out.rgba(x, y) += weight * image.rgba(x, y);
            out.depth(x, y) = std::min(out.depth(x, y), image.depth(x, y));
        }
    }
}

void addImageLayer(Image& out, const std::string& name, const Image& image, float weight)
{
    requireSameSize(out, image, "addImageLayer");
    Image::Layer& layer = out.addLayer(name);
    for (int y = 0; y < out.height(); ++y) {
        for (int x = 0; x < out.width(); ++x) {
            const size_t p = layer.index(x, y, out.width());
            layer.rgba[p] = weight * image.rgba(x, y);
            layer.depth[p] = image.depth(x, y);
            layer.weight[p] = image.rgba(x, y)[3] > 0.0f ? weight : 0.0f;
        }
    }
}

} // namespace sparse::pipeline
