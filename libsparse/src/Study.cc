#include <sparse/Exceptions.h>
#include <sparse/Study.h>
#include <sparse/Version.h>
#include <sparse/io/VdbFile.h>

#include <openvdb/io/File.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace fs = std::filesystem;

namespace sparse {

namespace {
const char* const kOrderKey = "sparse_modality_order";
}

Study Study::load(const std::string& path)
{
    openvdb::initialize();
    std::error_code ec;
    if (!fs::exists(path, ec)) throw IoError(path + ": no such study file");
    if (fs::is_directory(path, ec)) throw IoError(path + ": is a directory, expected a .vdb study file");
    {
        std::ifstream probe(path, std::ios::binary);
        if (!probe) throw IoError(path + ": cannot open study file for reading");
        const std::uint64_t size = fs::file_size(path, ec);
        if (ec) throw IoError(path + ": cannot read its size: " + ec.message());
        io::checkVdbStructure(probe, size, path);
    }
    openvdb::GridPtrVecPtr grids;
    std::string order;
    try {
        openvdb::io::File file(path);
        file.open(/*delayLoad=*/false);
        grids = file.getGrids();
        if (auto meta = file.getMetadata()) {
            if (auto o = meta->getMetadata<openvdb::StringMetadata>(kOrderKey)) order = o->value();
        }
        file.close();
    } catch (const std::bad_alloc&) {
        throw;
    } catch (const std::exception& e) {
        throw FormatError(path + ": not a readable VDB study file: " + e.what());
    }
    if (!grids || grids->empty()) throw FormatError(path + ": the VDB file holds no grids: expected at least one modality");
    // OpenVDB files list grids by name; the study's own order is kept in the file metadata.
    std::vector<openvdb::GridBase::Ptr> ordered;
    std::istringstream names(order);
    for (std::string name; std::getline(names, name);) {
        for (auto& grid : *grids) {
            if (grid && grid->getName() == name) {
                ordered.push_back(grid);
                grid.reset();
                break;
            }
        }
    }
    for (auto& grid : *grids) if (grid) ordered.push_back(grid);

    Study study;
    for (auto& grid : ordered) {
        try {
            Modality m(grid);
            m.validateContents();
            // Studies written before robust ranges were stored get one now (tens of ms).
            if (m.voxelClass() == VoxelClass::Scalar && m.robustRange() == m.valueRange()) m.computeRobustRange();
            study.add(std::move(m));
        } catch (const Exception& e) {
            throw FormatError(path + ": " + e.what());
        }
    }
    return study;
}

void Study::save(const std::string& path, bool overwrite) const
{
    if (empty()) throw ValueError(path + ": refusing to write a study with no modalities");
    io::OutputFile out(path, overwrite);
    save(out);
}

void Study::save(io::OutputFile& out) const
{
    openvdb::initialize();
    if (empty()) throw ValueError(out.path() + ": refusing to write a study with no modalities");
    // Nothing is written that load() would refuse.
    for (const auto& m : mModalities) {
        try {
            m.validateContents();
        } catch (const Exception& e) {
            throw ValueError(out.path() + ": refusing to write a study that cannot be read back: " + e.what());
        }
    }
    openvdb::GridCPtrVec grids;
    for (const auto& m : mModalities) grids.push_back(m.grid());
    openvdb::MetaMap fileMeta;
    fileMeta.insertMeta("sparse_version", openvdb::StringMetadata(SPARSE_VERSION_STRING));
    fileMeta.insertMeta("sparse_world_frame", openvdb::StringMetadata("LPS mm"));
    std::string order;
    for (const auto& m : mModalities) order += m.name() + "\n";
    fileMeta.insertMeta(kOrderKey, openvdb::StringMetadata(order));
    io::writeVdb(out, grids, fileMeta);
    out.commit();
}

const Modality* Study::find(const std::string& name) const
{
    for (const auto& m : mModalities) if (m.name() == name) return &m;
    return nullptr;
}

const Modality& Study::at(const std::string& name) const
{
    if (const Modality* m = find(name)) return *m;
    std::string list;
    for (const auto& n : names()) list += (list.empty() ? "" : ", ") + n;
    throw KeyError("no modality named '" + name + "' in the study (it has: "
        + (list.empty() ? std::string("none") : list) + ")");
}

std::vector<std::string> Study::names() const
{
    std::vector<std::string> out;
    for (const auto& m : mModalities) out.push_back(m.name());
    return out;
}

void Study::add(Modality modality)
{
    if (modality.empty()) throw ValueError("cannot add an empty modality to a study");
    if (find(modality.name())) {
        throw ValueError("the study already has a modality named '" + modality.name()
            + "' (replace it, or choose another name)");
    }
    mModalities.push_back(std::move(modality));
}

void Study::replace(Modality modality)
{
    if (modality.empty()) throw ValueError("cannot replace with an empty modality");
    for (auto& m : mModalities) {
        if (m.name() == modality.name()) {
            m = std::move(modality);
            return;
        }
    }
    at(modality.name());  // throws KeyError with the list of names
}

void Study::remove(const std::string& name)
{
    at(name);
    mModalities.erase(std::remove_if(mModalities.begin(), mModalities.end(),
        [&](const Modality& m) { return m.name() == name; }), mModalities.end());
}

openvdb::BBoxd Study::worldBBox() const
{
    openvdb::BBoxd box;
    for (const auto& m : mModalities) {
        const openvdb::BBoxd b = m.worldBBox();
        if (b.min().x() <= b.max().x()) {
            box.expand(b.min());
            box.expand(b.max());
        }
    }
    return box;
}

openvdb::Index64 Study::memoryBytes() const
{
    openvdb::Index64 total = 0;
    for (const auto& m : mModalities) total += m.memoryBytes();
    return total;
}

namespace {

double boxVolume(const openvdb::BBoxd& b)
{
    const openvdb::Vec3d e = b.max() - b.min();
    return (e.x() > 0 && e.y() > 0 && e.z() > 0) ? e.x() * e.y() * e.z() : 0.0;
}

/// Fractions of @a a's active voxels inside @a b's field of view and on @a b's active voxels.
template<typename GridA, typename GridB>
std::pair<double, double> activeFractions(const GridA& a, const GridB& b,
                                          const openvdb::CoordBBox& bField, size_t maxSamples)
{
    const openvdb::Index64 count = a.activeVoxelCount();
    if (count == 0) return {0.0, 0.0};
    const openvdb::Index64 stride = std::max<openvdb::Index64>(1, count / maxSamples);
    auto acc = b.getConstAccessor();
    // Each voxel sample counts once. An active tile is sampled on a lattice of at most 8^3
    // points (every voxel of a leaf-sized tile), each weighted by the voxels it stands for.
    double seen = 0, inField = 0, onActive = 0;
    auto sample = [&](const openvdb::Vec3d& ijkA, double weight) {
        seen += weight;
        const openvdb::Vec3d w = a.transform().indexToWorld(ijkA);
        const openvdb::Coord ijk = b.transform().worldToIndexNodeCentered(w);
        if (bField.isInside(ijk)) inField += weight;
        if (acc.isValueOn(ijk)) onActive += weight;
    };
    openvdb::Index64 i = 0;
    for (auto it = a.cbeginValueOn(); it; ++it) {
        if (it.isVoxelValue()) {
            if ((i++ % stride) == 0) sample(it.getCoord().asVec3d(), double(stride));
            continue;
        }
        const openvdb::CoordBBox tile = it.getBoundingBox();
        const int dim = tile.dim().x();
        const int step = std::max(1, dim / 8);
        const double weight = double(step) * step * step;
        for (int x = 0; x < dim; x += step)
            for (int y = 0; y < dim; y += step)
                for (int z = 0; z < dim; z += step)
                    sample((tile.min() + openvdb::Coord(x, y, z)).asVec3d(), weight);
    }
    return {inField / seen, onActive / seen};
}

template<typename GridA>
std::pair<double, double> activeFractionsDispatchB(const GridA& a, const Modality& b, size_t maxSamples)
{
    switch (b.voxelClass()) {
    case VoxelClass::Scalar:
        return activeFractions(a, *b.gridAs<openvdb::FloatGrid>(), b.indexBBox(), maxSamples);
    case VoxelClass::Label:
        return activeFractions(a, *b.gridAs<openvdb::Int32Grid>(), b.indexBBox(), maxSamples);
    case VoxelClass::Colour:
        return activeFractions(a, *b.gridAs<openvdb::Vec3SGrid>(), b.indexBBox(), maxSamples);
    }
    return {0.0, 0.0};
}

std::pair<double, double> activeFractionsDispatch(const Modality& a, const Modality& b, size_t maxSamples)
{
    switch (a.voxelClass()) {
    case VoxelClass::Scalar: return activeFractionsDispatchB(*a.gridAs<openvdb::FloatGrid>(), b, maxSamples);
    case VoxelClass::Label: return activeFractionsDispatchB(*a.gridAs<openvdb::Int32Grid>(), b, maxSamples);
    case VoxelClass::Colour: return activeFractionsDispatchB(*a.gridAs<openvdb::Vec3SGrid>(), b, maxSamples);
    }
    return {0.0, 0.0};
}

} // namespace

Overlap computeOverlap(const Modality& a, const Modality& b, size_t maxSamples)
{
    Overlap o;
    const openvdb::BBoxd ba = a.worldBBox(), bb = b.worldBBox();
    openvdb::BBoxd inter(openvdb::math::maxComponent(ba.min(), bb.min()),
                         openvdb::math::minComponent(ba.max(), bb.max()));
    o.bboxVolume = boxVolume(inter);
    const double va = boxVolume(ba), vb = boxVolume(bb);
    o.bboxFractionA = va > 0 ? o.bboxVolume / va : 0.0;
    o.bboxFractionB = vb > 0 ? o.bboxVolume / vb : 0.0;
    maxSamples = std::max<size_t>(maxSamples, 1);
    std::tie(o.activeInFieldA, o.activeOnActiveA) = activeFractionsDispatch(a, b, maxSamples);
    std::tie(o.activeInFieldB, o.activeOnActiveB) = activeFractionsDispatch(b, a, maxSamples);
    return o;
}

} // namespace sparse
