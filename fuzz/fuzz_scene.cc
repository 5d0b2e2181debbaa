// Scene JSON: parseScene must accept or refuse with a sparse::Exception, never crash.
#include "FuzzSupport.h"

#include <sparse/Scene.h>

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    const std::string text(reinterpret_cast<const char*>(data), size);
    try {
        const sparse::Scene scene = sparse::parseScene(text, "fuzz.json");
        scene.validate();
    } catch (const sparse::Exception&) {
    }
    return 0;
}
