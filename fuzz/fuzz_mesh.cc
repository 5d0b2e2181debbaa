// Mesh files before Assimp reads them: the PLY and STL header claims (the first byte picks
// the name's extension, the rest is the file), and the closed-surface check over a mesh
// made from the same bytes (points from 16-bit coordinates, faces from 8-bit indices).
#include "FuzzSupport.h"

#include "MeshCheck.h"

#include <cstring>

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    if (size < 1) return 0;
    static const char* names[] = {"fuzz.ply", "fuzz.stl", "fuzz.obj", "fuzz.STL"};
    const char* bytes = reinterpret_cast<const char*>(data + 1);
    const size_t n = size - 1;
    using namespace sparse::io::detail;
    try {
        const MeshClaim claim = claimOfMesh(bytes, n, n, names[data[0] & 3]);
        (void)claim.importBytes();
    } catch (const sparse::Exception&) {
    }
    // Up to 16 points of three 16-bit coordinates, then triangles of 8-bit indices.
    sparse::Mesh mesh;
    const size_t points = std::min<size_t>(16, n / 6);
    for (size_t i = 0; i < points; ++i) {
        std::int16_t c[3];
        std::memcpy(c, bytes + 6 * i, 6);
        mesh.points.emplace_back(float(c[0]), float(c[1]), float(c[2]));
    }
    for (size_t at = 6 * points; points > 0 && at + 3 <= n; at += 3) {
        const auto* p = reinterpret_cast<const std::uint8_t*>(bytes + at);
        // An index past the points now and then: the check must say so, not read it.
        mesh.triangles.emplace_back(p[0] % (points + 1), p[1] % points, p[2] % points);
    }
    try {
        checkClosedMesh(mesh, "fuzz");
    } catch (const sparse::Exception&) {
    }
    return 0;
}
