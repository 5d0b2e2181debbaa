// Registration matrix files: read, converted from RAS and validated.
#include "FuzzSupport.h"

#include <sparse/Registration.h>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    static const std::string path = sparse::fuzz::scratchPath(".txt");
    sparse::fuzz::writeScratch(path, data, size);
    try {
        const openvdb::Mat4d m = sparse::readMatrixFile(path);
        sparse::validateRegistration(m, path);
        sparse::validateRegistration(sparse::toLps(m, sparse::WorldFrame::RAS), path);
    } catch (const sparse::Exception&) {
    }
    return 0;
}
