#include <sparse/Exceptions.h>
#include <sparse/Image.h>
#include <sparse/Resources.h>

#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfOutputFile.h>
#include <OpenEXR/ImfRgbaFile.h>
#include <OpenEXR/ImfStdIO.h>

#include <png.h>

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <memory>
#include <sstream>

// libjpeg's header needs size_t and FILE declared first.
#include <jpeglib.h>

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

namespace {

// The encoders write into memory (the OutputFile writes the bytes and checks every write)
// through the formats' own libraries: libpng, libjpeg and OpenEXR. (OpenImageIO did this
// before, and loading its 260 shared libraries cost every process 0.3 s at start.)

/// A buffer open_memstream() grows, freed with its owner.
struct MemStream
{
    char* data = nullptr;
    size_t size = 0;
    std::FILE* file = nullptr;
    MemStream() : file(open_memstream(&data, &size)) {}
    ~MemStream()
    {
        if (file) std::fclose(file);
        std::free(data);
    }
    MemStream(const MemStream&) = delete;
    MemStream& operator=(const MemStream&) = delete;
    /// Flush and close the stream; false if it failed.
    bool close()
    {
        const bool ok = file && std::fclose(file) == 0;
        file = nullptr;
        return ok;
    }
};

/// 8-bit sRGB RGBA (straight alpha) as PNG into @a out; the error in words, or empty.
std::string encodePng(const unsigned char* rgba, int width, int height, MemStream& out)
{
    if (!out.file) return "cannot open a memory stream";
    png_image image;
    std::memset(&image, 0, sizeof image);
    image.version = PNG_IMAGE_VERSION;
    image.width = png_uint_32(width);
    image.height = png_uint_32(height);
    image.format = PNG_FORMAT_RGBA;  // 8-bit sRGB (libpng writes the sRGB chunk)
    const int ok = png_image_write_to_stdio(&image, out.file, 0, rgba, 0, nullptr);
    std::string err = ok ? "" : std::string("libpng: ") + image.message;
    png_image_free(&image);
    if (!out.close() && err.empty()) err = "cannot flush the memory stream";
    return err;
}

struct JpegError
{
    jpeg_error_mgr mgr;
    std::jmp_buf jump;
    char message[JMSG_LENGTH_MAX];
};

[[noreturn]] void jpegErrorExit(j_common_ptr cinfo)
{
    JpegError* e = reinterpret_cast<JpegError*>(cinfo->err);
    (*cinfo->err->format_message)(cinfo, e->message);
    std::longjmp(e->jump, 1);
}

/// 8-bit sRGB RGB as JPEG (quality 95) into @a *out / @a *size (free() it); the error in
/// words, or empty. Only trivially destructible objects live between setjmp and longjmp.
std::string encodeJpeg(const unsigned char* rgb, int width, int height, unsigned char** out, unsigned long* size)
{
    jpeg_compress_struct cinfo;
    JpegError err;
    cinfo.err = jpeg_std_error(&err.mgr);
    err.mgr.error_exit = jpegErrorExit;
    if (setjmp(err.jump)) {
        jpeg_destroy_compress(&cinfo);
        return std::string("libjpeg: ") + err.message;
    }
    jpeg_create_compress(&cinfo);
    jpeg_mem_dest(&cinfo, out, size);
    cinfo.image_width = JDIMENSION(width);
    cinfo.image_height = JDIMENSION(height);
    cinfo.input_components = 3;
    cinfo.in_color_space = JCS_RGB;
    jpeg_set_defaults(&cinfo);
    jpeg_set_quality(&cinfo, 95, TRUE);
    jpeg_start_compress(&cinfo, TRUE);
    while (cinfo.next_scanline < cinfo.image_height) {
        JSAMPROW row = const_cast<JSAMPROW>(rgb + size_t(cinfo.next_scanline) * size_t(width) * 3);
        jpeg_write_scanlines(&cinfo, &row, 1);
    }
    jpeg_finish_compress(&cinfo);
    jpeg_destroy_compress(&cinfo);
    return "";
}

} // namespace

void Image::write(io::OutputFile& out, const openvdb::Vec4s& bg, bool withValue) const
{
    const std::string& path = out.path();
    const std::string ext = imageFormat(path);
    const size_t n = size_t(mWidth) * size_t(mHeight);
    if (ext == ".exr") {
        // Channels: half RGBA, float Z (and value), then per layer half RGBA, float Z and
        // the float weight; each copied into a plane of its own file type.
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
        Imf::Header header(mWidth, mHeight);
        header.compression() = Imf::ZIP_COMPRESSION;
        Imf::FrameBuffer frame;
        std::vector<std::vector<Imath::half>> halves;
        std::vector<std::vector<float>> floats;
        for (const Channel& c : channels) {
            char* base;
            size_t bytes;
            if (c.half) {
                halves.emplace_back(n);
                for (size_t i = 0; i < n; ++i) halves.back()[i] = Imath::half(c.data[i * c.stride]);
                base = reinterpret_cast<char*>(halves.back().data());
                bytes = sizeof(Imath::half);
            } else {
                floats.emplace_back(n);
                for (size_t i = 0; i < n; ++i) {
                    const float v = c.data[i * c.stride];
                    floats.back()[i] = c.depth && !std::isfinite(v) ? std::numeric_limits<float>::max() : v;
                }
                base = reinterpret_cast<char*>(floats.back().data());
                bytes = sizeof(float);
            }
            const Imf::PixelType type = c.half ? Imf::HALF : Imf::FLOAT;
            header.channels().insert(c.name, Imf::Channel(type));
            frame.insert(c.name, Imf::Slice(type, base, bytes, bytes * size_t(mWidth)));
        }
        std::string encoded;
        try {
            Imf::StdOSStream stream;
            Imf::OutputFile file(stream, header);
            file.setFrameBuffer(frame);
            file.writePixels(mHeight);
            encoded = stream.str();
        } catch (const std::bad_alloc&) {
            throw;
        } catch (const std::exception& e) {
            throw IoError(path + ": cannot write image: OpenEXR: " + e.what());
        }
        out.write(encoded.data(), encoded.size());
        out.commit();
        return;
    }
    const bool png = ext == ".png";
    const int nc = png ? 4 : 3;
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
    if (png) {
        MemStream encoded;
        const std::string err = encodePng(buf.data(), mWidth, mHeight, encoded);
        if (!err.empty()) throw IoError(path + ": cannot write image: " + err);
        out.write(encoded.data, encoded.size);
    } else {
        unsigned char* encoded = nullptr;
        unsigned long size = 0;
        const std::string err = encodeJpeg(buf.data(), mWidth, mHeight, &encoded, &size);
        std::unique_ptr<unsigned char, void (*)(void*)> owner(encoded, std::free);
        if (!err.empty()) throw IoError(path + ": cannot write image: " + err);
        out.write(encoded, size);
    }
    out.commit();
}

} // namespace sparse

namespace sparse {

namespace {

/// The largest side of an image read by readRgbaImage().
constexpr int kMaxRgbaImageSide = 4096;

/// Straight RGBA texels must be finite, colours and opacity in [0, 1] (half floats and the
/// division by a premultiplied EXR's alpha may overshoot 1 by a rounding error, clamped).
void checkTexels(const std::string& path, std::vector<openvdb::Vec4s>& texels, int width)
{
    constexpr float kSlack = 1e-3f;
    static const char* kChannel[4] = {"red", "green", "blue", "alpha"};
    for (size_t i = 0; i < texels.size(); ++i) {
        for (int c = 0; c < 4; ++c) {
            float& v = texels[i][c];
            if (std::isfinite(v) && v >= 0.0f && v <= 1.0f + kSlack) {
                v = std::min(v, 1.0f);
                continue;
            }
            std::ostringstream msg;
            msg << path << ": texel (" << i % size_t(width) << ", " << i / size_t(width) << ") has " << kChannel[c]
                << (c < 3 ? " (straight, not premultiplied) " : " ") << v << ": expected a finite value in [0, 1]";
            throw ValueError(msg.str());
        }
    }
}

} // namespace

std::vector<openvdb::Vec4s> readRgbaImage(const std::string& path, int& width, int& height)
{
    const std::string ext = imageFormat(path);
    std::error_code ec;
    const fs::file_status st = fs::status(path, ec);
    if (!fs::exists(st)) throw IoError(path + ": no such image file");
    if (!fs::is_regular_file(st)) {
        const char* what = fs::is_directory(st) ? "a directory" : fs::is_fifo(st) ? "a FIFO" : fs::is_character_file(st) ? "a character device"
            : fs::is_block_file(st) ? "a block device" : fs::is_socket(st) ? "a socket" : "not a regular file";
        throw IoError(path + ": expected an image file, got " + std::string(what));
    }
    // Bounded by side before anything is decoded: a small compressed file can claim a huge image.
    auto checkSize = [&](std::int64_t w, std::int64_t h) {
        if (w < 1 || h < 1 || w > kMaxRgbaImageSide || h > kMaxRgbaImageSide) {
            throw ValueError(path + ": a " + std::to_string(w) + "x" + std::to_string(h) + " image: expected 1 to " +
                             std::to_string(kMaxRgbaImageSide) + " pixels on a side");
        }
        checkMemory("image " + path, saturatingMul(std::uint64_t(w) * std::uint64_t(h), 2 * sizeof(openvdb::Vec4s)));
    };
    std::vector<openvdb::Vec4s> out;
    if (ext == ".exr") {
        try {
            Imf::RgbaInputFile file(path.c_str());
            const Imath::Box2i dw = file.dataWindow();
            checkSize(std::int64_t(dw.max.x) - dw.min.x + 1, std::int64_t(dw.max.y) - dw.min.y + 1);
            width = dw.max.x - dw.min.x + 1;
            height = dw.max.y - dw.min.y + 1;
            std::vector<Imf::Rgba> px(size_t(width) * size_t(height));
            file.setFrameBuffer(px.data() - std::ptrdiff_t(dw.min.x) - std::ptrdiff_t(dw.min.y) * std::ptrdiff_t(width), 1, size_t(width));
            file.readPixels(dw.min.y, dw.max.y);
            out.reserve(px.size());
            for (const Imf::Rgba& p : px) {
                const float a = float(p.a);
                // EXR stores premultiplied colour.
                out.emplace_back(a > 0.0f ? float(p.r) / a : 0.0f, a > 0.0f ? float(p.g) / a : 0.0f, a > 0.0f ? float(p.b) / a : 0.0f, a);
            }
        } catch (const std::bad_alloc&) {
            throw;
        } catch (const Exception&) {
            throw;
        } catch (const std::exception& e) {
            throw IoError(path + ": cannot read image: OpenEXR: " + e.what());
        }
        checkTexels(path, out, width);
        return out;
    }
    if (ext != ".png") throw ValueError(path + ": expected a .png or .exr image here, got '" + ext + "'");
    png_image image;
    std::memset(&image, 0, sizeof image);
    image.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_file(&image, path.c_str())) {
        const std::string why = image.message;
        png_image_free(&image);
        throw IoError(path + ": cannot read image: libpng: " + why);
    }
    image.format = PNG_FORMAT_RGBA;
    try {
        checkSize(std::int64_t(image.width), std::int64_t(image.height));
    } catch (...) {
        png_image_free(&image);
        throw;
    }
    width = int(image.width);
    height = int(image.height);
    std::vector<unsigned char> buf(PNG_IMAGE_SIZE(image));
    if (!png_image_finish_read(&image, nullptr, buf.data(), 0, nullptr)) {
        const std::string why = image.message;
        png_image_free(&image);
        throw IoError(path + ": cannot read image: libpng: " + why);
    }
    auto linear = [](unsigned char c) {
        const float v = float(c) / 255.0f;
        return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f);
    };
    out.reserve(size_t(width) * size_t(height));
    for (size_t i = 0; i + 3 < buf.size(); i += 4) {
        out.emplace_back(linear(buf[i]), linear(buf[i + 1]), linear(buf[i + 2]), float(buf[i + 3]) / 255.0f);
    }
    return out;
}

} // namespace sparse
