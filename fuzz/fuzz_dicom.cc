// sparse's check of a DICOM folder (libsparse/src/DicomCheck.cc), which runs before GDCM
// (through ITK) is shown any file: GDCM aborts on some damaged files, so this check is what
// stands before it. The input is a folder of 1 to 4 files: its first byte says how many
// (bits 0-1) and whether they are named .dcm (bit 2; else they have no extension), the rest
// is split evenly between them. Each file is parsed, the files are grouped into series, and
// each series is checked as one stack of slices.
#include "FuzzSupport.h"

#include "DicomCheck.h"

#include <filesystem>
#include <string>

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    namespace fs = std::filesystem;
    static const std::string dir = sparse::fuzz::scratchPath("_dicom");
    if (size == 0) return 0;
    std::error_code ec;
    fs::remove_all(dir, ec);
    fs::create_directories(dir, ec);
    const size_t files = 1 + (data[0] & 3);
    const char* ext = (data[0] & 4) ? ".dcm" : "";
    const size_t part = (size - 1) / files;
    for (size_t i = 0; i < files; ++i) {
        const size_t n = i + 1 == files ? size - 1 - part * i : part;
        sparse::fuzz::writeScratch(dir + "/slice" + std::to_string(i) + ext, data + 1 + part * i, n);
    }
    try {
        const sparse::io::detail::DicomFolder folder = sparse::io::detail::scanDicomFolder(dir);
        (void)folder.whyNoSeries();
        (void)folder.seriesList();
        for (const auto& series : folder.series) (void)sparse::io::detail::checkDicomSeries(dir, series.files);
    } catch (const sparse::Exception&) {
    }
    return 0;
}
