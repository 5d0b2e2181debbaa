// Bad input, round 3 (issue 34): surfaces and meshes that would not fit or make no sense,
// lookup images that claim too much, outputs named like a render's inputs, transforms that
// are not what their message said. Every refusal is one line, a non-zero exit and nothing
// left behind.
#include "ToolRun.h"

#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstring>

using namespace sparse;
using namespace sparse::test;

namespace {

const std::string kTemplates = "/usr/share/mricron/templates/";

/// The closed cube [0, 10]^3 mm as an ASCII STL (12 triangles, wound outwards).
void writeCubeStl(const std::string& path)
{
    const double c[8][3] = {{0, 0, 0}, {10, 0, 0}, {0, 10, 0}, {10, 10, 0}, {0, 0, 10}, {10, 0, 10}, {0, 10, 10}, {10, 10, 10}};
    const int f[12][3] = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                          {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
    std::ofstream out(path);
    out << "solid cube\n";
    for (const auto& t : f) {
        out << "facet normal 0 0 0\nouter loop\n";
        for (int k = 0; k < 3; ++k) out << "vertex " << c[t[k]][0] << " " << c[t[k]][1] << " " << c[t[k]][2] << "\n";
        out << "endloop\nendfacet\n";
    }
    out << "endsolid cube\n";
}

/// An OBJ of the box [0, 10]^3 with the faces of @a faces (of the six, as quads).
void writeBoxObj(const std::string& path, const std::vector<int>& faces, const std::string& firstPoint = "0 0 0")
{
    static const char* quads[6] = {"f 1 3 4 2", "f 5 6 8 7", "f 1 2 6 5", "f 3 7 8 4", "f 1 5 7 3", "f 2 4 8 6"};
    std::ofstream out(path);
    for (int i = 0; i < 8; ++i) {
        if (i == 0) out << "v " << firstPoint << "\n";
        else out << "v " << (i & 1 ? 10 : 0) << " " << (i & 2 ? 10 : 0) << " " << (i & 4 ? 10 : 0) << "\n";
    }
    for (int f : faces) out << quads[f] << "\n";
}

/// A PNG of @a width x @a height whose one IDAT chunk holds a few compressed zero rows: the
/// header claims the size, the data do not follow (nothing may decode it).
void writeClaimedPng(const std::string& path, std::uint32_t width, std::uint32_t height)
{
    std::vector<unsigned char> out = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    auto be32 = [&](std::uint32_t v) {
        for (int s = 24; s >= 0; s -= 8) out.push_back((unsigned char)(v >> s));
    };
    auto chunk = [&](const char* type, const std::vector<unsigned char>& data) {
        be32(std::uint32_t(data.size()));
        const size_t start = out.size();
        out.insert(out.end(), type, type + 4);
        out.insert(out.end(), data.begin(), data.end());
        be32(std::uint32_t(crc32(0, out.data() + start, uInt(out.size() - start))));
    };
    std::vector<unsigned char> ihdr;
    for (std::uint32_t v : {width, height}) for (int s = 24; s >= 0; s -= 8) ihdr.push_back((unsigned char)(v >> s));
    ihdr.insert(ihdr.end(), {8, 6, 0, 0, 0});  // 8-bit RGBA
    chunk("IHDR", ihdr);
    std::vector<unsigned char> zeros(std::min<size_t>(4096, size_t(height) * (1 + 4 * size_t(width))), 0), packed(8192);
    uLongf n = uLongf(packed.size());
    compress(packed.data(), &n, zeros.data(), uLong(zeros.size()));
    packed.resize(n);
    chunk("IDAT", packed);
    chunk("IEND", {});
    std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(out.data()), std::streamsize(out.size()));
}

} // namespace

TEST(BadInput, SurfacesOnFineVoxelsAreRefusedBeforeTheyAreBuilt)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    writeCubeStl(d + "cube.stl");
    // 600 mm^2 on 1 micrometre voxels: ~3.6e9 band voxels, far past any budget.
    expectFailure(dir, "--memory-limit 4G -o " + d + "o.vdb -i " + d + "cube.stl --kind surface --voxel-size 0.001", 1,
                  {"surface 'cube'", "a level set of 600 mm^2 on voxels of 0.001 mm", "memory budget"});
    // The same cube at 0.25 mm converts, under the same limit.
    const Result ok = convert(dir, "-q --memory-limit 4G -o " + d + "ok.vdb -i " + d + "cube.stl --kind surface --voxel-size 0.25");
    EXPECT_EQ(ok.rc, 0) << ok.err;
    fs::remove(d + "ok.vdb");
    if (!fs::exists(kTemplates + "aal.nii.gz")) {
        std::cout << "skipped: " << kTemplates << "aal.nii.gz is absent (Debian's mricron-data)\n";
        return;
    }
    expectFailure(dir, "--memory-limit 4G -o " + d + "o.vdb -i " + kTemplates + "aal.nii.gz --kind label --surface-from-label 37 --voxel-size 0.01",
                  1, {"surface", "on voxels of 0.01 mm", "memory budget"});
    expectFailure(dir, "--memory-limit 4G -o " + d + "o.vdb -i " + kTemplates + "ch2.nii.gz --surface-at 128 --voxel-size 0.02", 1,
                  {"surface", "on voxels of 0.02 mm", "memory budget"});
}

TEST(BadInput, MeshHeadersThatClaimMoreThanTheFileHoldsAreRefused)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    // 287 bytes claiming 1e9 vertices: refused from the header, without allocating them.
    {
        std::ofstream(d + "huge.ply") << "ply\nformat binary_little_endian 1.0\ncomment a header that lies\n"
                                         "element vertex 1000000000\nproperty float x\nproperty float y\nproperty float z\n"
                                         "element face 1000000000\nproperty list uchar int vertex_indices\nend_header\n"
                                      << std::string(40, '\0');
    }
    expectFailure(dir, "-o " + d + "o.vdb -i " + d + "huge.ply --kind surface", 1,
                  {"huge.ply", "PLY header claims 1000000000 vertex elements", "the file holds 40 bytes after its header"});
    {
        std::ofstream(d + "ascii.ply") << "ply\nformat ascii 1.0\nelement vertex 100000\nproperty float x\nproperty float y\n"
                                          "property float z\nend_header\n0 0 0\n";
    }
    expectFailure(dir, "-o " + d + "o.vdb -i " + d + "ascii.ply --kind surface", 1, {"ascii.ply", "100000 vertex elements"});
    // A binary STL whose count needs 50 GB.
    {
        std::string stl(84, '\0');
        const std::uint32_t n = 1000000000u;
        std::memcpy(&stl[80], &n, 4);
        std::ofstream(d + "huge.stl", std::ios::binary) << stl << std::string(100, '\0');
    }
    expectFailure(dir, "-o " + d + "o.vdb -i " + d + "huge.stl --kind surface", 1,
                  {"huge.stl", "binary STL header claims 1000000000 triangles (50000000084 bytes)", "holds 184 bytes"});
}

TEST(BadInput, OpenFlatAndFarMeshesAreRefused)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    auto surface = [&](const std::string& mesh, const std::string& options = "--kind surface --voxel-size 0.5") {
        return "-o " + d + "o.vdb -i " + d + mesh + " " + options;
    };
    writeBoxObj(d + "closed.obj", {0, 1, 2, 3, 4, 5});
    const Result ok = convert(dir, "-q " + surface("closed.obj"));
    ASSERT_EQ(ok.rc, 0) << ok.err;
    fs::remove(d + "o.vdb");
    expectFailure(dir, surface("closed.obj", "--kind MR"), 2, {"closed.obj: a mesh converts to a surface", "got --kind MR"});
    writeBoxObj(d + "open.obj", {0, 1, 2, 3});  // two faces missing
    expectFailure(dir, surface("open.obj"), 1, {"open.obj", "the mesh is open: 8 edges border an odd number of faces", "expected a closed surface"});
    {
        std::ofstream(d + "triangle.obj") << "v 0 0 0\nv 10 0 0\nv 0 10 0\nf 1 2 3\n";
        // Both sides of a square: closed, but around nothing.
        std::ofstream(d + "flat.obj") << "v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nf 1 2 3 4\nf 4 3 2 1\n";
        std::ofstream(d + "point.obj") << "v 1 2 3\n";
    }
    expectFailure(dir, surface("triangle.obj"), 1, {"triangle.obj", "the mesh is open: 3 edges"});
    expectFailure(dir, surface("flat.obj"), 1, {"flat.obj", "encloses no volume"});
    expectFailure(dir, surface("point.obj"), 1, {"point.obj"});
    // A point at 1e30 mm converted, and the study could not be read back.
    writeBoxObj(d + "far.obj", {0, 1, 2, 3, 4, 5}, "0 0 1e30");
    expectFailure(dir, surface("far.obj", "--kind surface"), 1,
                  {"far.obj", "point 0 of the mesh lies at (0, 0, 1e+30)", "within 1e+07 mm of the world origin"});
    // Voxel sizes OpenVDB cannot take, named as the option's.
    expectFailure(dir, surface("closed.obj", "--kind surface --voxel-size 1e9"), 1,
                  {"voxel size: expected 0.0001 to 10000 mm (or 0: by its source), got 1e+09"});
    expectFailure(dir, surface("closed.obj", "--kind surface --voxel-size 1e-6"), 1, {"voxel size: expected 0.0001 to 10000 mm", "got 1e-06"});
}

TEST(BadInput, ALargeAxisIsNotASingularMatrix)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    writeBytes(d + "vol.raw", 8 * 8 * 8);
    std::ofstream(d + "long.txt") << "1e20 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    expectFailure(dir, "-o " + d + "o.vdb -i " + d + "vol.raw --raw-dims 8 8 8 --registration " + d + "long.txt", 1,
                  {"axis 0 has a scale (voxel size) of 1e+20: expected 1e-6 to 1e6 (mm)"});
    std::ofstream(d + "flat.txt") << "1 1 0 0\n0 1e-12 0 0\n0 0 1 0\n0 0 0 1\n";  // axes 0 and 1 nearly parallel
    expectFailure(dir, "-o " + d + "o.vdb -i " + d + "vol.raw --raw-dims 8 8 8 --registration " + d + "flat.txt", 1,
                  {"singular matrix (determinant 1e-12"});
}

TEST(BadInput, LookupImagesAreBoundedAndReadOnly)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    ASSERT_EQ(convert(dir, "-q --phantom -o " + d + "study.vdb").rc, 0);
    const std::string study = d + "study.vdb";
    // A 20000 x 20000 lookup image in under a kilobyte: refused from its header.
    writeClaimedPng(d + "bomb.png", 20000, 20000);
    const std::string axes = R"("axes": [{"modality": "MR"}, {"modality": "PET"}])";
    std::ofstream(d + "bomb.json") << R"({"fusion": {"mode": "pgf", "inputs": [{"modality": "MR"}, {"modality": "PET"}], "joint": {)"
                                   << axes << R"(, "image": "bomb.png"}}})";
    expectFailure(dir, study + " -s " + d + "bomb.json -o " + d + "x.png", 1,
                  {"bomb.png: a 20000x20000 image: expected 1 to 4096 pixels on a side"}, SPARSE_RENDER_EXE);
    // An output named like the scene's lookup image is refused, even with --force.
    writeClaimedPng(d + "lut.png", 4, 4);
    std::ofstream(d + "lut.json") << R"({"fusion": {"mode": "pgf", "inputs": [{"modality": "MR"}, {"modality": "PET"}], "joint": {)"
                                  << axes << R"(, "image": "lut.png"}}})";
    const std::string before = slurp(d + "lut.png");
    expectFailure(dir, study + " -s " + d + "lut.json -o " + d + "lut.png --force", 2, {"lut.png", "is also an input"},
                  SPARSE_RENDER_EXE);
    EXPECT_EQ(slurp(d + "lut.png"), before);
    expectFailure(dir, study + " --histogram2d MR,PET --scene " + d + "lut.json -o " + d + "lut.png --force", 2,
                  {"--histogram2d: output", "lut.png is also an input"}, SPARSE_INFO_EXE);
    expectFailure(dir, study + " --histogram2d MR,PET -o " + study + " --force", 2, {"study.vdb is also an input"}, SPARSE_INFO_EXE);
    EXPECT_EQ(slurp(d + "lut.png"), before);
}

TEST(BadInput, SurfacesAreDrawnByCompositionOnly)
{
    test::TempDir dir;
    const std::string d = dir.path().string() + "/";
    writeBoxObj(d + "box.obj", {0, 1, 2, 3, 4, 5});
    ASSERT_EQ(convert(dir, "-q -o " + d + "s.vdb -i " + d + "box.obj --kind surface --voxel-size 0.5").rc, 0);
    for (const char* blend : {"mip", "minip", "average"}) {
        expectFailure(dir, d + "s.vdb --size 32x32 --model-store off --blend " + std::string(blend) + " -o " + d + "x.png", 1,
                      {"modality 'box' is a surface (a level set), drawn by composition only: expected composite, got " + std::string(blend)},
                      SPARSE_RENDER_EXE);
    }
    const Result ok = render(dir, "-q " + d + "s.vdb --size 32x32 --model-store off -o " + d + "x.png");
    EXPECT_EQ(ok.rc, 0) << ok.err;
}
