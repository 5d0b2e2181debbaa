// Joint lookup images (readRgbaImage): the first byte picks PNG or EXR, the rest is the file.
// A header may claim any size: it must be refused before it is decoded, and texels out of
// range must be refused, never handed out.
#include "FuzzSupport.h"

#include <sparse/Image.h>

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    if (size < 1) return 0;
    static const std::string png = sparse::fuzz::scratchPath(".png"), exr = sparse::fuzz::scratchPath(".exr");
    const std::string& path = (data[0] & 1) ? exr : png;
    sparse::fuzz::writeScratch(path, data + 1, size - 1);
    try {
        int width = 0, height = 0;
        const std::vector<openvdb::Vec4s> texels = sparse::readRgbaImage(path, width, height);
        if (texels.size() != size_t(width) * size_t(height) || width > 4096 || height > 4096) std::abort();
        for (const openvdb::Vec4s& t : texels) {
            for (int c = 0; c < 4; ++c) {
                if (!(t[c] >= 0.0f && t[c] <= 1.0f)) std::abort();
            }
        }
    } catch (const sparse::Exception&) {
    }
    return 0;
}
