// Checks of mesh files before Assimp reads them, and of the meshes read, without Assimp (the
// fuzz target fuzz_mesh reaches them).
#pragma once

#include <sparse/Surface.h>

#include <cstdint>
#include <string>

namespace sparse::io::detail {

/// @brief What a mesh file's header claims: vertices and faces (0 where the format has no
/// header counts: then they are bounded by the file's size).
struct MeshClaim
{
    std::string format;  ///< "PLY", "STL" or "" (another format Assimp reads)
    std::uint64_t vertices = 0, faces = 0;
    std::uint64_t fileBytes = 0;
    /// Memory the import is expected to take (Assimp's structures and sparse's mesh).
    std::uint64_t importBytes() const;
};

/// @brief Read the header of the mesh file @a bytes of @a size (its first bytes may be all of
/// it: @a size is the whole file's size, @a have how many of its bytes are at @a bytes):
/// PLY element counts and STL triangle counts against the bytes they need.
/// @throw FormatError naming @a where when a header claims more than the file can hold or
/// is malformed.
MeshClaim claimOfMesh(const char* bytes, size_t have, std::uint64_t size, const std::string& where);

/// @brief The edges of @a mesh that border an odd number of faces (one: an open surface) and
/// the volume it encloses: @throw ValueError naming @a where for an open mesh (with the number
/// of such edges and the first one's points), one that encloses no volume (flat) or with faces on
/// repeated points only.
void checkClosedMesh(const Mesh& mesh, const std::string& where);

} // namespace sparse::io::detail
