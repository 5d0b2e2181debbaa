// The study loader on arbitrary VDB files with arbitrary sparse metadata. Two inputs:
// - bytes starting with the VDB magic number: sparse's structure check of the file
//   (io::checkVdbStructure), which runs before OpenVDB reads anything;
// - otherwise a text description of grids (type, name, transform, voxels, tiles,
//   background, metadata of any type under sparse's keys or others), written by OpenVDB
//   and read back with Study::load and every accessor of its modalities.
// The seeds are real studies described by fuzz_describe_study.
#include "FuzzSupport.h"

#include <sparse/Study.h>
#include <sparse/io/VdbFile.h>

#include <openvdb/io/File.h>
#include <openvdb/tools/ChangeBackground.h>

#include <algorithm>
#include <cstdlib>
#include <limits>
#include <sstream>

namespace {

double number(std::istream& in)
{
    std::string t;
    in >> t;
    return std::strtod(t.c_str(), nullptr);
}

/// An int32 from the text: out-of-range numbers clamp (NaN is 0), as a converter must not
/// invoke undefined behaviour on the harness's side.
int integer(std::istream& in)
{
    const double v = number(in);
    if (!(v == v)) return 0;
    return int(std::clamp(v, double(std::numeric_limits<int>::min()), double(std::numeric_limits<int>::max())));
}

int coord(std::istream& in)
{
    const double v = number(in);
    return (v >= -4096.0 && v <= 4096.0) ? int(v) : 0;
}

template<typename GridT>
void addVoxels(GridT& grid, std::istream& line, const std::string& what)
{
    using ValueT = typename GridT::ValueType;
    auto value = [&](std::istream& in) {
        if constexpr (std::is_same_v<ValueT, openvdb::Vec3s>) {
            const float x = float(number(in)), y = float(number(in)), z = float(number(in));
            return ValueT(x, y, z);
        } else if constexpr (std::is_integral_v<ValueT>) {
            return ValueT(integer(in));
        } else {
            return ValueT(number(in));
        }
    };
    if (what == "voxel") {
        const int i = coord(line), j = coord(line), k = coord(line);
        grid.tree().setValue(openvdb::Coord(i, j, k), value(line));
    } else if (what == "tile") {
        const int level = 1 + (std::abs(coord(line)) % 3);
        const int i = coord(line), j = coord(line), k = coord(line);
        grid.tree().addTile(openvdb::Index(level), openvdb::Coord(i, j, k), value(line), true);
    } else if (what == "bg") {
        openvdb::tools::changeBackground(grid.tree(), value(line));
    }
}

void addMeta(openvdb::GridBase& grid, std::istream& line)
{
    std::string key, type;
    line >> key >> type;
    if (key.empty()) return;
    if (type == "string") {
        std::string rest;
        std::getline(line, rest);
        if (!rest.empty() && rest[0] == ' ') rest.erase(0, 1);
        for (size_t p; (p = rest.find("\\n")) != std::string::npos;) rest.replace(p, 2, "\n");
        grid.insertMeta(key, openvdb::StringMetadata(rest));
    } else if (type == "double") {
        grid.insertMeta(key, openvdb::DoubleMetadata(number(line)));
    } else if (type == "float") {
        grid.insertMeta(key, openvdb::FloatMetadata(float(number(line))));
    } else if (type == "int") {
        grid.insertMeta(key, openvdb::Int32Metadata(openvdb::Int32(integer(line))));
    } else if (type == "vec3i") {
        const int a = integer(line), b = integer(line), c = integer(line);
        grid.insertMeta(key, openvdb::Vec3IMetadata(openvdb::Vec3i(a, b, c)));
    } else if (type == "vec3d") {
        const double a = number(line), b = number(line), c = number(line);
        grid.insertMeta(key, openvdb::Vec3DMetadata(openvdb::Vec3d(a, b, c)));
    } else if (type == "bool") {
        grid.insertMeta(key, openvdb::BoolMetadata(number(line) != 0.0));
    } else if (type == "mat4d") {
        openvdb::Mat4d m;
        for (int r = 0; r < 4; ++r) for (int c = 0; c < 4; ++c) m(r, c) = number(line);
        grid.insertMeta(key, openvdb::Mat4DMetadata(m));
    }
}

openvdb::GridBase::Ptr makeGrid(const std::string& type)
{
    if (type == "float") return openvdb::FloatGrid::create(0.0f);
    if (type == "int32") return openvdb::Int32Grid::create(0);
    if (type == "vec3s") return openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
    if (type == "double") return openvdb::DoubleGrid::create(0.0);
    if (type == "bool") return openvdb::BoolGrid::create(false);
    return nullptr;
}

void describedStudy(const std::string& text, const std::string& path)
{
    openvdb::GridPtrVec grids;
    std::istringstream lines(text);
    for (std::string l; std::getline(lines, l) && grids.size() < 8;) {
        std::istringstream line(l);
        std::string what;
        line >> what;
        if (what == "grid") {
            std::string type, name;
            line >> type >> name;
            if (auto g = makeGrid(type)) {
                g->setName(name);
                grids.push_back(g);
            }
            continue;
        }
        if (grids.empty()) continue;
        openvdb::GridBase& grid = *grids.back();
        if (what == "meta") {
            addMeta(grid, line);
        } else if (what == "xform") {
            openvdb::Mat4d m = openvdb::Mat4d::identity();
            for (int r = 0; r < 3; ++r) for (int c = 0; c < 4; ++c) m(c, r) = number(line);  // row-vector convention
            try {
                grid.setTransform(openvdb::math::Transform::createLinearTransform(m));
            } catch (const openvdb::Exception&) {
            }
        } else if (auto* f = dynamic_cast<openvdb::FloatGrid*>(&grid)) {
            addVoxels(*f, line, what);
        } else if (auto* i = dynamic_cast<openvdb::Int32Grid*>(&grid)) {
            addVoxels(*i, line, what);
        } else if (auto* v = dynamic_cast<openvdb::Vec3SGrid*>(&grid)) {
            addVoxels(*v, line, what);
        }
    }
    openvdb::io::File(path).write(grids);  // throws for metadata OpenVDB reserves (file_*) of another type
}

} // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***)
{
    sparse::fuzz::setFuzzBudget();
    openvdb::initialize();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, size_t size)
{
    const std::string bytes(reinterpret_cast<const char*>(data), size);
    if (size >= 4 && bytes.compare(0, 4, " BDV") == 0) {
        std::istringstream in(bytes);
        try {
            sparse::io::checkVdbStructure(in, size, "fuzz.vdb");
        } catch (const sparse::Exception&) {
        }
        return 0;
    }
    static const std::string path = sparse::fuzz::scratchPath(".vdb");
    try {
        describedStudy(bytes, path);
    } catch (const openvdb::Exception&) {
        return 0;  // not a file the loader is given: OpenVDB would not write it
    }
    try {
        const sparse::Study study = sparse::Study::load(path);
        (void)study.worldBBox();
        for (const sparse::Modality& m : study.modalities()) {
            (void)m.kind();
            (void)m.units();
            (void)m.valueRange();
            (void)m.indexBBox();
            (void)m.voxelSize();
            (void)m.activeVoxelCount();
        }
        if (study.size() >= 2) (void)sparse::computeOverlap(study[0], study[1], 4096);
    } catch (const sparse::Exception&) {
    }
    return 0;
}
