// Load a study and print its modalities: the smallest program using libsparse.
#include <sparse/Exceptions.h>
#include <sparse/Study.h>

#include <iostream>

int main(int argc, char** argv)
{
    if (argc != 2) {
        std::cerr << "usage: list_modalities STUDY.vdb\n";
        return 2;
    }
    try {
        const sparse::Study study = sparse::Study::load(argv[1]);
        for (const sparse::Modality& m : study.modalities()) {
            const openvdb::Coord d = m.indexDims();
            const openvdb::Vec3d v = m.voxelSize();
            std::cout << m.name() << "\t" << sparse::kindName(m.kind()) << "\t" << d.x() << "x" << d.y()
                      << "x" << d.z() << "\t" << v.x() << " mm\t" << m.activeVoxelCount()
                      << " active voxels\n";
        }
    } catch (const sparse::Exception& e) {
        std::cerr << "list_modalities: " << e.what() << "\n";
        return 1;
    }
    return 0;
}
