#include "MeshCheck.h"

#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Resources.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <numeric>
#include <sstream>
#include <vector>

namespace sparse::io::detail {

namespace {

/// The longest PLY header read (the rest of a file is data).
constexpr size_t kMaxPlyHeader = 1 << 16;

/// Bytes of a PLY scalar type, 0 for an unknown one.
int plyTypeBytes(const std::string& t)
{
    if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
    if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
    if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32") return 4;
    if (t == "double" || t == "float64") return 8;
    return 0;
}

MeshClaim claimOfPly(const char* bytes, size_t have, std::uint64_t size, const std::string& where)
{
    const char* end = static_cast<const char*>(std::memchr(bytes, 0, std::min(have, kMaxPlyHeader)));
    const std::string head(bytes, end ? size_t(end - bytes) : std::min(have, kMaxPlyHeader));
    const size_t stop = head.find("end_header");
    if (stop == std::string::npos) {
        throw FormatError(where + ": PLY header: expected 'end_header' within its first " + std::to_string(kMaxPlyHeader) + " bytes");
    }
    const size_t dataStart = head.find('\n', stop);
    const std::uint64_t dataBytes = dataStart == std::string::npos ? 0 : size - std::min<std::uint64_t>(size, dataStart + 1);
    std::istringstream lines(head.substr(0, stop));
    bool ascii = true;
    struct Element
    {
        std::string name;
        std::uint64_t count = 0, minBytes = 0;
    };
    std::vector<Element> elements;
    int lineNo = 0;
    for (std::string line; std::getline(lines, line);) {
        ++lineNo;
        std::istringstream words(line);
        std::string key;
        words >> key;
        auto bad = [&](const std::string& what) {
            throw FormatError(where + ": PLY header line " + std::to_string(lineNo) + ": " + what + ", got '" + line + "'");
        };
        if (key == "format") {
            std::string f;
            words >> f;
            if (f != "ascii" && f != "binary_little_endian" && f != "binary_big_endian") {
                bad("expected format ascii, binary_little_endian or binary_big_endian");
            }
            ascii = f == "ascii";
        } else if (key == "element") {
            Element e;
            std::string count;
            words >> e.name >> count;
            if (e.name.empty() || count.empty() || count.find_first_not_of("0123456789") != std::string::npos || count.size() > 19) {
                bad("expected 'element NAME COUNT'");
            }
            e.count = std::stoull(count);
            elements.push_back(e);
        } else if (key == "property") {
            if (elements.empty()) bad("a property before any element");
            std::string type;
            words >> type;
            std::uint64_t b = 0;
            if (type == "list") {
                std::string countType, itemType;
                words >> countType >> itemType;
                if (!plyTypeBytes(countType) || !plyTypeBytes(itemType)) bad("expected 'property list COUNT_TYPE ITEM_TYPE NAME'");
                b = std::uint64_t(plyTypeBytes(countType));  // an empty list at least
            } else {
                if (!plyTypeBytes(type)) bad("expected a property of a known type");
                b = std::uint64_t(plyTypeBytes(type));
            }
            // ASCII: a digit and a separator at least.
            elements.back().minBytes += ascii ? 2 : b;
        }
    }
    MeshClaim claim;
    claim.format = "PLY";
    claim.fileBytes = size;
    std::uint64_t need = 0;
    for (const Element& e : elements) {
        if (e.name == "vertex") claim.vertices = e.count;
        else if (e.name == "face") claim.faces = e.count;
        need = saturatingAdd(need, saturatingMul(e.count, std::max<std::uint64_t>(1, e.minBytes)));
        if (need > dataBytes) {
            throw FormatError(where + ": PLY header claims " + std::to_string(e.count) + " " + e.name + " elements, which need at least " +
                              formatBytes(need) + " with the elements before them, but the file holds " + std::to_string(dataBytes) +
                              " bytes after its header");
        }
    }
    return claim;
}

MeshClaim claimOfStl(const char* bytes, size_t have, std::uint64_t size, const std::string& where)
{
    MeshClaim claim;
    claim.format = "STL";
    claim.fileBytes = size;
    size_t at = 0;
    while (at < have && std::isspace(static_cast<unsigned char>(bytes[at]))) ++at;
    const bool solid = have - at >= 5 && std::memcmp(bytes + at, "solid", 5) == 0;
    if (size >= 84 && have >= 84) {
        std::uint32_t n;
        std::memcpy(&n, bytes + 80, 4);  // little-endian, as STL stores it (hosts here are too)
        const std::uint64_t need = 84 + 50 * std::uint64_t(n);
        if (need <= size) {
            claim.faces = n;
            claim.vertices = 3 * std::uint64_t(n);
            return claim;
        }
        if (!solid) {
            throw FormatError(where + ": binary STL header claims " + std::to_string(n) + " triangles (" + std::to_string(need) +
                              " bytes), but the file holds " + std::to_string(size) + " bytes");
        }
    } else if (!solid) {
        throw FormatError(where + ": expected an STL file (ASCII, starting 'solid', or binary, 84 bytes and more), got " +
                          std::to_string(size) + " bytes");
    }
    // ASCII: a facet takes some 80 characters at the least.
    claim.faces = size / 80;
    claim.vertices = 3 * claim.faces;
    return claim;
}

} // namespace

std::uint64_t MeshClaim::importBytes() const
{
    // Assimp's vertices (position, normal, the joining of identical ones) and faces, and
    // sparse's mesh; a format without counts by its size.
    if (vertices == 0 && faces == 0) return saturatingMul(fileBytes, 8);
    return saturatingAdd(saturatingMul(vertices, 96), saturatingMul(faces, 64));
}

MeshClaim claimOfMesh(const char* bytes, size_t have, std::uint64_t size, const std::string& where)
{
    if (have >= 4 && std::memcmp(bytes, "ply", 3) == 0 && (bytes[3] == '\n' || bytes[3] == '\r')) {
        return claimOfPly(bytes, have, size, where);
    }
    std::string ext = where.size() >= 4 ? where.substr(where.size() - 4) : std::string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext == ".stl") return claimOfStl(bytes, have, size, where);
    if (ext == ".ply") throw FormatError(where + ": expected a PLY file (starting 'ply'), got other bytes");
    MeshClaim claim;
    claim.fileBytes = size;
    return claim;
}

void checkClosedMesh(const Mesh& mesh, const std::string& where)
{
    // Points joined by position (the meshes of one file index their own points).
    const size_t n = mesh.points.size();
    std::vector<openvdb::Index32> order(n), id(n);
    std::iota(order.begin(), order.end(), 0u);
    auto less = [&](openvdb::Index32 a, openvdb::Index32 b) {
        const openvdb::Vec3s &p = mesh.points[a], &q = mesh.points[b];
        return p.x() < q.x() || (p.x() == q.x() && (p.y() < q.y() || (p.y() == q.y() && p.z() < q.z())));
    };
    std::sort(order.begin(), order.end(), less);
    for (size_t i = 0, k = 0; i < n; ++i) {
        if (i > 0 && less(order[i - 1], order[i])) ++k;
        id[order[i]] = openvdb::Index32(k);
    }
    auto point = [&](openvdb::Index32 i) {
        if (i >= n) throw ValueError(where + ": a face indexes point " + std::to_string(i) + " of " + std::to_string(n));
        return id[i];
    };
    std::vector<std::uint64_t> edges;
    edges.reserve(3 * mesh.triangles.size() + 4 * mesh.quads.size());
    double volume = 0.0;
    size_t faces = 0;
    auto addPolygon = [&](const openvdb::Index32* v, int corners) {
        openvdb::Index32 c[4];
        for (int k = 0; k < corners; ++k) c[k] = point(v[k]);
        for (int k = 0; k < corners; ++k) {
            const openvdb::Index32 a = c[k], b = c[(k + 1) % corners];
            if (a != b) edges.push_back(std::uint64_t(std::min(a, b)) << 32 | std::max(a, b));
        }
        // The signed volume under each triangle of the fan (divergence theorem).
        for (int k = 1; k + 1 < corners; ++k) {
            if (c[0] == c[k] || c[k] == c[k + 1] || c[0] == c[k + 1]) continue;
            const openvdb::Vec3d p(mesh.points[v[0]]), q(mesh.points[v[k]]), r(mesh.points[v[k + 1]]);
            volume += p.dot(q.cross(r)) / 6.0;
            ++faces;
        }
    };
    for (const openvdb::Vec3I& t : mesh.triangles) addPolygon(t.asPointer(), 3);
    for (const openvdb::Vec4I& q : mesh.quads) addPolygon(q.asPointer(), 4);
    if (faces == 0) throw ValueError(where + ": every face of the mesh has repeated points: expected a closed surface");
    std::sort(edges.begin(), edges.end());
    size_t open = 0;
    std::uint64_t first = 0;
    for (size_t i = 0; i < edges.size();) {
        size_t j = i;
        while (j < edges.size() && edges[j] == edges[i]) ++j;
        if ((j - i) % 2 == 1) {
            if (open++ == 0) first = edges[i];
        }
        i = j;
    }
    if (open > 0) {
        // The first open edge's points, by their joined ids.
        const openvdb::Index32 a = openvdb::Index32(first >> 32), b = openvdb::Index32(first & 0xffffffffu);
        openvdb::Vec3s pa(0.0f), pb(0.0f);
        for (size_t i = 0; i < n; ++i) {
            if (id[i] == a) pa = mesh.points[i];
            if (id[i] == b) pb = mesh.points[i];
        }
        std::ostringstream msg;
        msg << where << ": the mesh is open: " << open << " edge" << (open == 1 ? "" : "s") << " border an odd number of faces, one where it is open (the first from ("
            << pa.x() << ", " << pa.y() << ", " << pa.z() << ") to (" << pb.x() << ", " << pb.y() << ", " << pb.z()
            << ")): expected a closed surface, whose inside a level set can tell";
        throw ValueError(msg.str());
    }
    openvdb::BBoxd box;
    for (const openvdb::Vec3s& p : mesh.points) box.expand(openvdb::Vec3d(p));
    const openvdb::Vec3d e = box.extents();
    const double scale = std::max(e.x(), std::max(e.y(), e.z()));
    if (!(std::abs(volume) > 1e-9 * scale * scale * scale)) {
        throw ValueError(where + ": the closed mesh encloses no volume (" + formatNumber(std::abs(volume)) +
                         " mm^3: flat, or its faces wound both ways): expected a surface around a solid");
    }
}

} // namespace sparse::io::detail
