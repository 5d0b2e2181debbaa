// Mesh files through Assimp (the only translation unit that includes it).
#include "MeshCheck.h"

#include <sparse/Exceptions.h>
#include <sparse/Resources.h>
#include <sparse/Surface.h>

#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <assimp/Importer.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <vector>

namespace sparse::io {

namespace {

/// Append the polygons of @a node and its children (with their transforms) to @a out.
void addNode(const aiScene& scene, const aiNode& node, const aiMatrix4x4& parent, const std::string& path, Mesh& out)
{
    const aiMatrix4x4 toWorld = parent * node.mTransformation;
    for (unsigned m = 0; m < node.mNumMeshes; ++m) {
        const aiMesh& mesh = *scene.mMeshes[node.mMeshes[m]];
        const openvdb::Index32 base = openvdb::Index32(out.points.size());
        for (unsigned v = 0; v < mesh.mNumVertices; ++v) {
            const aiVector3D p = toWorld * mesh.mVertices[v];
            if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
                throw FormatError(path + ": vertex " + std::to_string(v) + " of mesh " + std::to_string(node.mMeshes[m])
                                  + ": expected finite coordinates");
            }
            out.points.emplace_back(p.x, p.y, p.z);
        }
        for (unsigned f = 0; f < mesh.mNumFaces; ++f) {
            const aiFace& face = mesh.mFaces[f];
            // Triangulated on import: lines and points are all that is not a triangle.
            if (face.mNumIndices != 3) continue;
            out.triangles.emplace_back(base + face.mIndices[0], base + face.mIndices[1], base + face.mIndices[2]);
        }
    }
    for (unsigned c = 0; c < node.mNumChildren; ++c) addNode(scene, *node.mChildren[c], toWorld, path, out);
}

} // namespace

Mesh readMesh(const std::string& path)
{
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) throw IoError(path + ": cannot read mesh: no such file");
    // What the header claims, against the file's size and the memory budget, before Assimp
    // allocates for it.
    {
        std::ifstream in(path, std::ios::binary);
        std::vector<char> head(1 << 16);
        in.read(head.data(), std::streamsize(head.size()));
        const auto size = std::uint64_t(std::filesystem::file_size(path, ec));
        if (!in.good() && !in.eof()) throw IoError(path + ": cannot read mesh");
        const detail::MeshClaim claim = detail::claimOfMesh(head.data(), size_t(in.gcount()), size, path);
        checkMemory("mesh " + path, claim.importBytes());
    }
    Assimp::Importer importer;
    const aiScene* scene = importer.ReadFile(path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                                       aiProcess_SortByPType | aiProcess_ValidateDataStructure);
    if (!scene || !scene->mRootNode || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE)) {
        throw FormatError(path + ": cannot read mesh: " + std::string(importer.GetErrorString()) +
                          " (expected STL, OBJ, PLY or another format Assimp reads)");
    }
    Mesh out;
    addNode(*scene, *scene->mRootNode, aiMatrix4x4(), path, out);
    if (out.triangles.empty()) throw FormatError(path + ": expected a mesh with polygons, got none");
    return out;
}

} // namespace sparse::io
