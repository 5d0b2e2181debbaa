// sparse's NIfTI, MetaImage and NRRD checks (libsparse/src/ScanHeaders.cc), which run
// before ITK reads a scan, and sparse's own NIfTI reader (ScanFrames.cc: NIfTI-2, 4-D and
// 5-D frames, sidecar-free): the input is the file, its format is chosen at build time
// (SPARSE_FUZZ_FORMAT: 0 NIfTI, 1 MetaImage, 2 NRRD). ITK itself is not built with clang
// here (Debian's ITK headers accept GCC only); these checks are what stands before it.
#include "FuzzSupport.h"

#include "DenseScan.h"
#include "ScanHeaders.h"

#include <algorithm>

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    static const char* const kExt[] = {".nii", ".mha", ".nrrd"};
    static const std::string path = sparse::fuzz::scratchPath(kExt[SPARSE_FUZZ_FORMAT]);
    sparse::fuzz::writeScratch(path, data, size);
    try {
        switch (SPARSE_FUZZ_FORMAT) {
        case 0: {
            sparse::io::detail::checkNifti(path);
            // A file the checks pass is one sparse's reader reads: its first frames.
            const auto frames = sparse::io::detail::readNiftiHeader(path).frameCount();
            const int last = int(std::min<std::uint64_t>(frames, 3)) - 1;
            sparse::io::detail::readNiftiFrames(path, 0, last, [](int, sparse::io::detail::DenseScan&) {});
            break;
        }
        case 1: sparse::io::detail::checkMetaImage(path); break;
        default: sparse::io::detail::checkNrrd(path); break;
        }
    } catch (const sparse::Exception&) {
    }
    return 0;
}
