// Seeds for fuzz_study from real studies: prints a study file as fuzz_study's text
// description (grid type and name, transform, sparse metadata, up to N active voxels).
//   fuzz_describe_study STUDY.vdb [VOXELS] > seed.txt
#include <sparse/Study.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>

namespace {

template<typename GridT>
void voxels(const GridT& grid, int limit)
{
    int n = 0;
    for (auto it = grid.cbeginValueOn(); it && n < limit; ++it, ++n) {
        const openvdb::Coord c = it.getCoord();
        std::cout << (it.isVoxelValue() ? "voxel " : "tile 1 ") << c.x() << " " << c.y() << " " << c.z() << " ";
        if constexpr (std::is_same_v<typename GridT::ValueType, openvdb::Vec3s>) {
            std::cout << (*it)[0] << " " << (*it)[1] << " " << (*it)[2] << "\n";
        } else {
            std::cout << *it << "\n";
        }
    }
}

} // namespace

int main(int argc, char** argv)
{
    if (argc < 2) {
        std::cerr << "usage: fuzz_describe_study STUDY.vdb [VOXELS]\n";
        return 2;
    }
    const int limit = argc > 2 ? std::atoi(argv[2]) : 64;
    try {
        const sparse::Study study = sparse::Study::load(argv[1]);
        for (const sparse::Modality& m : study.modalities()) {
            const auto& g = *m.grid();
            const char* type = m.voxelClass() == sparse::VoxelClass::Label ? "int32"
                : m.voxelClass() == sparse::VoxelClass::Colour ? "vec3s" : "float";
            std::cout << "grid " << type << " " << m.name() << "\nxform";
            const openvdb::Mat4d x = g.transform().baseMap()->getAffineMap()->getMat4();
            for (int r = 0; r < 3; ++r) for (int c = 0; c < 4; ++c) std::cout << " " << x(c, r);
            std::cout << "\n";
            for (auto it = g.beginMeta(); it != g.endMeta(); ++it) {
                const std::string& key = it->first;
                if (key.rfind("sparse_", 0) != 0) continue;
                const std::string type = it->second->typeName();
                std::string value = it->second->str();
                for (char& ch : value) if (ch == '\n') ch = ' ';
                if (type == "string") std::cout << "meta " << key << " string " << value << "\n";
                else if (type == "double") std::cout << "meta " << key << " double " << value << "\n";
                else if (type == "vec3i") {
                    const auto v = static_cast<const openvdb::Vec3IMetadata&>(*it->second).value();
                    std::cout << "meta " << key << " vec3i " << v[0] << " " << v[1] << " " << v[2] << "\n";
                } else if (type == "mat4d") {
                    const auto v = static_cast<const openvdb::Mat4DMetadata&>(*it->second).value();
                    std::cout << "meta " << key << " mat4d";
                    for (int r = 0; r < 4; ++r) for (int c = 0; c < 4; ++c) std::cout << " " << v(r, c);
                    std::cout << "\n";
                }
            }
            switch (m.voxelClass()) {
            case sparse::VoxelClass::Scalar: voxels(*m.gridAs<openvdb::FloatGrid>(), limit); break;
            case sparse::VoxelClass::Label: voxels(*m.gridAs<openvdb::Int32Grid>(), limit); break;
            case sparse::VoxelClass::Colour: voxels(*m.gridAs<openvdb::Vec3SGrid>(), limit); break;
            }
        }
    } catch (const std::exception& e) {
        std::cerr << "fuzz_describe_study: " << e.what() << "\n";
        return 1;
    }
    return 0;
}
