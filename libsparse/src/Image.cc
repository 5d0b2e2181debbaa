#include <sparse/Exceptions.h>
#include <sparse/Image.h>
#include <sparse/Resources.h>

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <Imath/half.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>

namespace fs = std::filesystem;

namespace sparse {

std::uint64_t Image::memoryBytes(int width, int height)
{
    // RGBA, depth and value here, and about as much again in a renderer's frame buffers.
    const std::uint64_t perPixel = 2 * (sizeof(openvdb::Vec4s) + 2 * sizeof(float));
    return saturatingMul(saturatingMul(std::uint64_t(std::max(width, 0)), std::uint64_t(std::max(height, 0))), perPixel);
}

namespace {
int checkedWidth(int width, int height)
{
    if (width < 0 || height < 0) {
        throw ValueError("image size: expected positive sizes, got " + std::to_string(width) + "x" + std::to_string(height));
    }
    checkMemory("an image of " + std::to_string(width) + "x" + std::to_string(height) + " pixels",
                Image::memoryBytes(width, height));
    return width;
}
} // namespace

Image::Image(int width, int height)
    : mWidth(checkedWidth(width, height)), mHeight(height),
      mRgba(size_t(width) * size_t(height), openvdb::Vec4s(0.0f)),
      mDepth(size_t(width) * size_t(height), std::numeric_limits<float>::infinity()),
      mValue(size_t(width) * size_t(height), std::numeric_limits<float>::quiet_NaN())
{
}

Image::Layer& Image::addLayer(const std::string& name)
{
    if (name.empty() || name.find('.') != std::string::npos) {
        throw ValueError("image layer: expected a name without '.', got '" + name + "'");
    }
    for (const Layer& l : mLayers) {
        if (l.name == name) throw ValueError("image layer '" + name + "': the image has one of that name already");
    }
    const size_t n = size_t(mWidth) * size_t(mHeight);
    checkMemory("image layer '" + name + "'", saturatingMul(std::uint64_t(n), sizeof(openvdb::Vec4s) + 2 * sizeof(float)));
    Layer l;
    l.name = name;
    l.rgba.assign(n, openvdb::Vec4s(0.0f));
    l.depth.assign(n, std::numeric_limits<float>::infinity());
    l.weight.assign(n, 0.0f);
    mLayers.push_back(std::move(l));
    return mLayers.back();
}

bool Image::identical(const Image& o) const
{
    auto same = [](const void* a, const void* b, size_t n) { return std::memcmp(a, b, n) == 0; };
    return mWidth == o.mWidth && mHeight == o.mHeight
        && same(mRgba.data(), o.mRgba.data(), mRgba.size() * sizeof(openvdb::Vec4s))
        && same(mDepth.data(), o.mDepth.data(), mDepth.size() * sizeof(float))
        && same(mValue.data(), o.mValue.data(), mValue.size() * sizeof(float));
}

namespace {

/// The lower-case extension of @a path. @throw ValueError unless it is an image format.
std::string imageFormat(const std::string& path)
{
    std::string ext = fs::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext == ".jpeg") ext = ".jpg";
    if (ext != ".exr" && ext != ".png" && ext != ".jpg") {
        throw ValueError(path + ": unknown image format '" + ext + "': expected .exr, .png, .jpg or .jpeg");
    }
    return ext;
}

} // namespace

float linearToSrgb(float v)
{
    v = std::min(1.0f, std::max(0.0f, v));
    return v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
}

void Image::write(const std::string& path, const openvdb::Vec4s& bg, bool overwrite, bool withValue) const
{
    imageFormat(path);  // an unknown extension fails before the output is claimed
    io::OutputFile out(path, overwrite);
    write(out, bg, withValue);
}

void Image::write(io::OutputFile& out, const openvdb::Vec4s& bg, bool withValue) const
{
    const std::string& path = out.path();
    const std::string ext = imageFormat(path);
    const bool exr = ext == ".exr", png = ext == ".png", jpg = !exr && !png;
    const size_t n = size_t(mWidth) * size_t(mHeight);
    // Encoded in memory and written by the OutputFile, which checks every write.
    auto writer = OIIO::ImageOutput::create(ext.substr(1));
    if (!writer) throw IoError(path + ": cannot create an image writer: " + OIIO::geterror());
    std::vector<unsigned char> encoded;
    OIIO::Filesystem::IOVecOutput proxy(encoded);
    const bool inMemory = writer->supports("ioproxy") != 0 && writer->set_ioproxy(&proxy);
    const std::string target = inMemory ? path : out.writePath();
    bool ok = false;
    if (exr) {
        // Channels: half RGBA, float Z (and value), then per layer half RGBA, float Z and
        // the float weight, interleaved per pixel in native formats.
        struct Channel
        {
            std::string name;
            bool half;
            const float* data;  ///< the pixel's first value
            size_t stride;      ///< floats from one pixel to the next
            bool depth;         ///< +inf is written as the largest float
        };
        std::vector<Channel> channels;
        auto rgba = [&](const std::string& prefix, const std::vector<openvdb::Vec4s>& v) {
            const char* names[4] = {"R", "G", "B", "A"};
            const float* first = v.empty() ? nullptr : v.data()->asPointer();
            for (int c = 0; c < 4; ++c) channels.push_back({prefix + names[c], true, first + c, 4, false});
        };
        rgba("", mRgba);
        channels.push_back({"Z", false, mDepth.data(), 1, true});
        if (withValue) channels.push_back({"value", false, mValue.data(), 1, false});
        for (const Layer& l : mLayers) {
            rgba(l.name + ".", l.rgba);
            channels.push_back({l.name + ".Z", false, l.depth.data(), 1, true});
            channels.push_back({"weights." + l.name, false, l.weight.data(), 1, false});
        }
        OIIO::ImageSpec spec(mWidth, mHeight, int(channels.size()), OIIO::TypeDesc::FLOAT);
        spec.channelnames.clear();
        spec.channelformats.clear();
        size_t pixelBytes = 0;
        for (const Channel& c : channels) {
            spec.channelnames.push_back(c.name);
            spec.channelformats.push_back(c.half ? OIIO::TypeDesc::HALF : OIIO::TypeDesc::FLOAT);
            pixelBytes += c.half ? sizeof(Imath::half) : sizeof(float);
        }
        spec.alpha_channel = 3;
        spec.z_channel = 4;
        spec.attribute("compression", "zip");
        std::vector<unsigned char> buf(n * pixelBytes);
        for (size_t i = 0; i < n; ++i) {
            unsigned char* p = buf.data() + i * pixelBytes;
            for (const Channel& c : channels) {
                float v = c.data[i * c.stride];
                if (c.depth && !std::isfinite(v)) v = std::numeric_limits<float>::max();
                if (c.half) {
                    const Imath::half h(v);
                    std::memcpy(p, &h, sizeof h);
                    p += sizeof h;
                } else {
                    std::memcpy(p, &v, sizeof v);
                    p += sizeof v;
                }
            }
        }
        ok = writer->open(target, spec)
            && writer->write_image(OIIO::TypeDesc::UNKNOWN, buf.data());
    } else {
        const int nc = png ? 4 : 3;
        OIIO::ImageSpec spec(mWidth, mHeight, nc, OIIO::TypeDesc::UINT8);
        spec.attribute("oiio:ColorSpace", "sRGB");
        if (jpg) spec.attribute("CompressionQuality", 95);
        std::vector<unsigned char> buf(n * size_t(nc));
        for (size_t i = 0; i < n; ++i) {
            // Composite the premultiplied pixel over the straight background.
            const openvdb::Vec4s& c = mRgba[i];
            const float a = c[3] + (1.0f - c[3]) * bg[3];
            for (int k = 0; k < 3; ++k) {
                float v = c[k] + (1.0f - c[3]) * bg[k] * bg[3];
                if (png) v = a > 0.0f ? v / a : 0.0f;  // PNG stores straight alpha
                buf[i * nc + k] = static_cast<unsigned char>(std::lround(255.0f * linearToSrgb(v)));
            }
            if (png) buf[i * nc + 3] = static_cast<unsigned char>(std::lround(255.0f * std::min(1.0f, a)));
        }
        ok = writer->open(target, spec)
            && writer->write_image(OIIO::TypeDesc::UINT8, buf.data());
    }
    const std::string err = writer->geterror();
    ok = writer->close() && ok;
    if (!ok) throw IoError(path + ": cannot write image: " + err);
    if (inMemory) out.write(encoded.data(), encoded.size());
    out.commit();
}

} // namespace sparse
