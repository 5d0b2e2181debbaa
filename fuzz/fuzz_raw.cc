// Raw conversion with options: the first 16 bytes of the input choose the layout (dims,
// voxel type, endianness, header offset, spacing, origin) and the conversion options; the
// rest is the file.
#include "FuzzSupport.h"

#include <sparse/io/ScanReader.h>

#include <cstring>

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    if (size < 16) return 0;
    static const std::string path = sparse::fuzz::scratchPath(".raw");
    sparse::fuzz::writeScratch(path, data + 16, size - 16);
    using namespace sparse::io;
    RawLayout layout;
    auto dim = [&](int i) { return int(std::int16_t(data[2 * i] | (data[2 * i + 1] << 8))); };
    layout.dims = openvdb::Coord(dim(0), dim(1), dim(2));
    const VoxelType types[] = {VoxelType::UInt8, VoxelType::Int8, VoxelType::UInt16, VoxelType::Int16,
                               VoxelType::UInt32, VoxelType::Int32, VoxelType::Float32, VoxelType::Float64};
    layout.type = types[data[6] & 7];
    layout.endian = (data[6] & 8) ? Endian::Big : Endian::Little;
    layout.headerOffset = data[7];
    const double scales[] = {1.0, 0.5, 2.0, 1e-7, 1e7, -1.0, 0.0, 3.3};
    for (int i = 0; i < 3; ++i) {
        layout.spacing[i] = scales[(data[8] >> (2 * i)) & 7];
        layout.origin[i] = double(std::int8_t(data[9 + i])) * ((data[8] & 0x80) ? 1e6 : 1.0);
    }
    ConversionOptions options;
    const sparse::ModalityKind kinds[] = {sparse::ModalityKind::CT, sparse::ModalityKind::Label,
                                          sparse::ModalityKind::Colour, sparse::ModalityKind::MR};
    options.kind = kinds[data[12] & 3];
    options.background = double(std::int8_t(data[13]));
    options.tolerance = double(data[14] & 0x3f);
    if (data[14] & 0x80) options.window = std::make_pair(double(std::int8_t(data[15])), double(std::int8_t(data[15])) + 50.0);
    options.half = (data[14] & 0x40) != 0;
    options.name = "fuzz";
    try {
        const sparse::Modality m = readRaw(path, layout, options);
        m.validateContents();
        (void)m.worldBBox();
    } catch (const sparse::Exception&) {
    }
    return 0;
}
