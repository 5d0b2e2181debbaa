// Transfer-function JSON: the input is the "transfer_function" block of a scene (presets,
// points, 2D levels, label tables, palettes, channels).
#include "FuzzSupport.h"

#include <sparse/Classifier.h>
#include <sparse/Scene.h>

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    const std::string block(reinterpret_cast<const char*>(data), size);
    try {
        const sparse::Scene scene = sparse::parseScene("{\"transfer_function\": " + block + "\n}", "fuzz.json");
        // Resolve it as a renderer would, for each kind of grid over a value range.
        for (sparse::VoxelClass c : {sparse::VoxelClass::Scalar, sparse::VoxelClass::Label, sparse::VoxelClass::Colour}) {
            sparse::ClassifiedGrid grid;
            grid.voxelClass = c;
            grid.lo = -1024.0;
            grid.hi = 3071.0;
            try {
                (void)sparse::resolveClassifier(scene.classification, grid);
            } catch (const sparse::Exception&) {
            }
        }
    } catch (const sparse::Exception&) {
    }
    return 0;
}
