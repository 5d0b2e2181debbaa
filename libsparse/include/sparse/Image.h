/// @file Image.h
/// @brief Rendered images: premultiplied linear RGBA float, a depth channel, and for the
/// projection blend modes the projected value; written with OpenImageIO.
#pragma once

#include <sparse/io/OutputFile.h>

#include <openvdb/Types.h>

#include <cstdint>

#include <limits>
#include <string>
#include <vector>

namespace sparse {

/// @brief A float image, row-major from the top-left pixel. RGBA is premultiplied by alpha,
/// linear (not sRGB). Depth is the world-space distance along the ray where the accumulated
/// opacity first passed the depth threshold (+inf where it never did).
class Image
{
public:
    Image() = default;
    /// @throw ResourceError when the pixels do not fit the memory budget (Resources.h).
    Image(int width, int height);

    int width() const { return mWidth; }
    int height() const { return mHeight; }

    openvdb::Vec4s& rgba(int x, int y) { return mRgba[index(x, y)]; }
    const openvdb::Vec4s& rgba(int x, int y) const { return mRgba[index(x, y)]; }
    float& depth(int x, int y) { return mDepth[index(x, y)]; }
    float depth(int x, int y) const { return mDepth[index(x, y)]; }
    /// Projected value (MIP, MinIP, average), NaN where the ray missed every modality.
    float& value(int x, int y) { return mValue[index(x, y)]; }
    float value(int x, int y) const { return mValue[index(x, y)]; }

    const std::vector<openvdb::Vec4s>& pixels() const { return mRgba; }

    /// @brief Per-input outputs (AOVs) of a fused render, one layer per input: its own share
    /// of the premultiplied RGBA (the layers of an additive decomposition sum to the image),
    /// the depth at which its own opacity along the ray first reached the depth threshold
    /// (+inf where it never did), and its weight averaged over the composited opacity.
    /// Written to EXR as channels NAME.R, NAME.G, NAME.B, NAME.A, NAME.Z and weights.NAME
    /// (the OpenEXR layer convention).
    struct Layer
    {
        std::string name;
        std::vector<openvdb::Vec4s> rgba;
        std::vector<float> depth, weight;
        size_t index(int x, int y, int width) const { return size_t(y) * size_t(width) + size_t(x); }
    };
    /// @brief Add a layer named @a name, cleared (depth +inf, weight 0).
    /// @throw ValueError for an empty name, one with '.' or a repeated one; ResourceError
    /// beyond the memory budget.
    Layer& addLayer(const std::string& name);
    std::vector<Layer>& layers() { return mLayers; }
    const std::vector<Layer>& layers() const { return mLayers; }

    /// True if every channel of every pixel is bit-identical.
    bool identical(const Image& other) const;

    /// @brief Write the image through an io::OutputFile (checked, synced, locked, moved into
    /// place atomically; nothing left behind on failure). The format
    /// follows the extension: .exr (half RGBA, float Z and, if @a withValue, float "value";
    /// premultiplied; then the layers), .png (8-bit sRGB RGBA, straight alpha, after compositing over
    /// @a background), .jpg/.jpeg (8-bit sRGB RGB over @a background).
    /// @param background straight RGBA; alpha 1 makes the PNG opaque.
    /// @throw IoError if the file exists and @a overwrite is false, is not a regular file,
    /// is being written by another process, or cannot be written; ValueError for an
    /// unknown extension.
    void write(const std::string& path, const openvdb::Vec4s& background, bool overwrite,
               bool withValue = false) const;
    /// Write to (and commit) an output claimed earlier; the format follows its path.
    void write(io::OutputFile& out, const openvdb::Vec4s& background, bool withValue = false) const;

    /// Bytes an image of @a width x @a height takes in memory, with what a renderer keeps per pixel.
    static std::uint64_t memoryBytes(int width, int height);

private:
    size_t index(int x, int y) const { return size_t(y) * size_t(mWidth) + size_t(x); }
    int mWidth = 0, mHeight = 0;
    std::vector<openvdb::Vec4s> mRgba;
    std::vector<float> mDepth, mValue;
    std::vector<Layer> mLayers;
};

/// Linear to sRGB transfer function on [0, 1].
float linearToSrgb(float v);

/// @brief Read a PNG (8-bit sRGB, decoded to linear) or an EXR (its R, G, B, A; linear) as
/// straight (not premultiplied) RGBA, rows from the top; for images that parameterise a
/// render (a joint transfer function's lookup image): 4096 pixels on a side at most, texels finite, in [0, 1].
/// @throw IoError for a file that cannot be read, ValueError for another extension or a texel out of range.
std::vector<openvdb::Vec4s> readRgbaImage(const std::string& path, int& width, int& height);

} // namespace sparse
