#include <sparse/Exceptions.h>
#include <sparse/Image.h>

#include <OpenImageIO/imageio.h>

#include <Imath/half.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <unistd.h>

namespace fs = std::filesystem;

namespace sparse {

Image::Image(int width, int height)
    : mWidth(width), mHeight(height),
      mRgba(size_t(width) * size_t(height), openvdb::Vec4s(0.0f)),
      mDepth(size_t(width) * size_t(height), std::numeric_limits<float>::infinity()),
      mValue(size_t(width) * size_t(height), std::numeric_limits<float>::quiet_NaN())
{
}

bool Image::identical(const Image& o) const
{
    auto same = [](const void* a, const void* b, size_t n) { return std::memcmp(a, b, n) == 0; };
    return mWidth == o.mWidth && mHeight == o.mHeight
        && same(mRgba.data(), o.mRgba.data(), mRgba.size() * sizeof(openvdb::Vec4s))
        && same(mDepth.data(), o.mDepth.data(), mDepth.size() * sizeof(float))
        && same(mValue.data(), o.mValue.data(), mValue.size() * sizeof(float));
}

float linearToSrgb(float v)
{
    v = std::min(1.0f, std::max(0.0f, v));
    return v <= 0.0031308f ? 12.92f * v : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
}

void Image::write(const std::string& path, const openvdb::Vec4s& bg, bool overwrite, bool withValue) const
{
    std::string ext = fs::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    const bool exr = ext == ".exr", png = ext == ".png", jpg = ext == ".jpg" || ext == ".jpeg";
    if (!exr && !png && !jpg) {
        throw ValueError(path + ": unknown image format '" + ext + "': expected .exr, .png, .jpg or .jpeg");
    }
    std::error_code ec;
    if (!overwrite && fs::exists(path, ec)) {
        throw IoError(path + ": output image exists and overwriting was not asked for");
    }
    const fs::path target(path);
    const fs::path dir = target.has_parent_path() ? target.parent_path() : fs::path(".");
    static std::atomic<unsigned> counter{0};
    const fs::path tmp = dir / ("." + target.stem().string() + ".tmp" + std::to_string(::getpid()) + "_"
        + std::to_string(counter++) + ext);

    const size_t n = size_t(mWidth) * size_t(mHeight);
    auto out = OIIO::ImageOutput::create(tmp.string());
    if (!out) throw IoError(path + ": cannot create an image writer: " + OIIO::geterror());
    bool ok = false;
    if (exr) {
        const int nc = withValue ? 6 : 5;
        OIIO::ImageSpec spec(mWidth, mHeight, nc, OIIO::TypeDesc::FLOAT);
        spec.channelnames = {"R", "G", "B", "A", "Z"};
        spec.channelformats = {OIIO::TypeDesc::HALF, OIIO::TypeDesc::HALF, OIIO::TypeDesc::HALF,
                               OIIO::TypeDesc::HALF, OIIO::TypeDesc::FLOAT};
        if (withValue) {
            spec.channelnames.push_back("value");
            spec.channelformats.push_back(OIIO::TypeDesc::FLOAT);
        }
        spec.alpha_channel = 3;
        spec.z_channel = 4;
        spec.attribute("compression", "zip");
        // Native per-channel data: half RGBA then float Z (and value), interleaved per pixel.
        const size_t pixelBytes = 4 * sizeof(Imath::half) + (nc - 4) * sizeof(float);
        std::vector<unsigned char> buf(n * pixelBytes);
        for (size_t i = 0; i < n; ++i) {
            unsigned char* p = buf.data() + i * pixelBytes;
            for (int c = 0; c < 4; ++c) {
                const Imath::half h(mRgba[i][c]);
                std::memcpy(p + c * sizeof(Imath::half), &h, sizeof h);
            }
            const float z = std::isfinite(mDepth[i]) ? mDepth[i] : std::numeric_limits<float>::max();
            std::memcpy(p + 4 * sizeof(Imath::half), &z, sizeof z);
            if (withValue) std::memcpy(p + 4 * sizeof(Imath::half) + sizeof(float), &mValue[i], sizeof(float));
        }
        ok = out->open(tmp.string(), spec) && out->write_image(OIIO::TypeDesc::UNKNOWN, buf.data());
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
        ok = out->open(tmp.string(), spec) && out->write_image(OIIO::TypeDesc::UINT8, buf.data());
    }
    const std::string err = out->geterror();
    ok = out->close() && ok;
    if (!ok) {
        fs::remove(tmp, ec);
        throw IoError(path + ": cannot write image: " + err);
    }
    fs::rename(tmp, target, ec);
    if (ec) {
        std::error_code ignored;
        fs::remove(tmp, ignored);
        throw IoError(path + ": cannot move the written image into place: " + ec.message());
    }
}

} // namespace sparse
