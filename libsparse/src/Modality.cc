#include <sparse/Exceptions.h>
#include <sparse/Format.h>
#include <sparse/Modality.h>
#include <sparse/Registration.h>

#include "Quantile.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <vector>
#include <cctype>

namespace sparse {

namespace {

const char* const kKindKey = "sparse_kind";
const char* const kUnitsKey = "sparse_units";
const char* const kSourceKey = "sparse_source";
const char* const kMinKey = "sparse_value_min";
const char* const kMaxKey = "sparse_value_max";
const char* const kDimsKey = "sparse_index_dims";
const char* const kRegistrationKey = "sparse_registration";
const char* const kRobustLoKey = "sparse_robust_min";
const char* const kRobustHiKey = "sparse_robust_max";
const char* const kBackgroundNoteKey = "sparse_background_rule";
const char* const kNanVoxelsKey = "sparse_nan_voxels";
const char* const kFrameKey = "sparse_frame";
const char* const kFrameCountKey = "sparse_frame_count";
const char* const kFrameTimeKey = "sparse_frame_time_s";
const char* const kFrameDurationKey = "sparse_frame_duration_s";
const char* const kEchoTimeKey = "sparse_echo_time_s";
const char* const kBValueKey = "sparse_b_value";
const char* const kGradientKey = "sparse_gradient";
const char* const kFrameOriginKey = "sparse_frame_origin";

struct KindEntry { ModalityKind kind; const char* name; };
const KindEntry kKinds[] = {
    {ModalityKind::MR, "MR"},         {ModalityKind::CT, "CT"},
    {ModalityKind::PET, "PET"},       {ModalityKind::SPECT, "SPECT"},
    {ModalityKind::MRA, "MRA"},       {ModalityKind::fMRI, "fMRI"},
    {ModalityKind::Label, "label"},   {ModalityKind::Colour, "colour"},
    {ModalityKind::Surface, "surface"}, {ModalityKind::Other, "other"},
};

std::string lower(std::string s)
{
    std::transform(s.begin(), s.end(), s.begin(),
        [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return s;
}

template<typename MetaT, typename ValueT>
ValueT metaOr(const openvdb::GridBase& grid, const char* key, const ValueT& fallback)
{
    if (auto m = grid.getMetadata<MetaT>(key)) return m->value();
    return fallback;
}

} // namespace

std::string kindName(ModalityKind kind)
{
    for (const auto& e : kKinds) if (e.kind == kind) return e.name;
    return "other";
}

ModalityKind parseModalityKind(const std::string& text)
{
    const std::string t = lower(text);
    for (const auto& e : kKinds) if (lower(e.name) == t) return e.kind;
    if (t == "labels" || t == "atlas") return ModalityKind::Label;
    if (t == "color" || t == "rgb") return ModalityKind::Colour;
    std::string names;
    for (const auto& e : kKinds) names += std::string(names.empty() ? "" : ", ") + e.name;
    throw ValueError("unknown modality kind '" + text + "': expected one of " + names);
}

Modality::Modality(openvdb::GridBase::Ptr grid)
    : mGrid(std::move(grid))
{
    if (!mGrid) throw ValueError("modality: null grid");
    if (mGrid->getName().empty()) throw ValueError("modality: the grid has no name");
    if (!mGrid->isType<openvdb::FloatGrid>() && !mGrid->isType<openvdb::Int32Grid>()
        && !mGrid->isType<openvdb::Vec3SGrid>()) {
        throw ValueError("modality '" + mGrid->getName() + "': unsupported grid type '"
            + mGrid->type() + "': expected float, int32 or vec3s");
    }
    if (!mGrid->transform().isLinear()) {
        throw ValueError("modality '" + mGrid->getName()
            + "': the grid transform is not linear (" + mGrid->transform().mapType()
            + "): expected an affine index-to-world map");
    }
    // A grid from another tool has no stored value range: its active values give one (what
    // windows, presets and pre-integration read), the finite ones only.
    if (!mGrid->getMetadata<openvdb::DoubleMetadata>(kMinKey)) {
        if (const auto scalars = openvdb::GridBase::grid<openvdb::FloatGrid>(mGrid)) {
            double lo = HUGE_VAL, hi = -HUGE_VAL;
            for (auto it = scalars->cbeginValueOn(); it; ++it) {
                if (!std::isfinite(*it)) continue;
                lo = std::min(lo, double(*it));
                hi = std::max(hi, double(*it));
            }
            if (lo <= hi) setValueRange(lo, hi);
        }
    }
}

namespace {

bool finiteValue(float v) { return std::isfinite(v); }
bool finiteValue(const openvdb::Vec3s& v) { return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]); }

/// Count the non-finite values of @a grid (voxels in parallel, tiles and background after)
/// and give the first one's position.
template<typename GridT>
openvdb::Index64 countNonFinite(const GridT& grid, openvdb::Coord& first)
{
    using LeafT = typename GridT::TreeType::LeafNodeType;
    std::vector<const LeafT*> leaves;
    grid.tree().getNodes(leaves);
    std::atomic<openvdb::Index64> count{0};
    tbb::parallel_for(tbb::blocked_range<size_t>(0, leaves.size()), [&](const tbb::blocked_range<size_t>& r) {
        openvdb::Index64 local = 0;
        for (size_t i = r.begin(); i != r.end(); ++i) {
            for (auto it = leaves[i]->cbeginValueAll(); it; ++it) local += finiteValue(*it) ? 0 : 1;
        }
        count += local;
    });
    openvdb::Index64 n = count.load();
    if (n > 0) {
        for (const LeafT* leaf : leaves) {
            for (auto it = leaf->cbeginValueAll(); it; ++it) {
                if (!finiteValue(*it)) {
                    first = it.getCoord();
                    return n;
                }
            }
        }
    }
    auto tiles = grid.tree().cbeginValueAll();
    tiles.setMaxDepth(GridT::TreeType::ValueAllCIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) {
        if (!finiteValue(*tiles)) {
            if (n == 0) first = tiles.getCoord();
            ++n;
        }
    }
    if (!finiteValue(grid.background())) ++n;
    return n;
}

} // namespace

void Modality::validateContents() const
{
    requireGrid();
    const std::string where = "modality '" + name() + "'";
    try {
        kind();
    } catch (const ValueError& e) {
        throw ValueError(where + ": " + e.what());
    }
    if (isSurface() && voxelClass() != VoxelClass::Scalar) {
        throw ValueError(where + ": kind surface: expected a float grid of signed distances, got a " + mGrid->valueType() + " grid");
    }
    const auto range = valueRange();
    if (!std::isfinite(range.first) || !std::isfinite(range.second) || range.first > range.second) {
        std::ostringstream got;
        got << range.first << " " << range.second;
        throw ValueError(where + ": value range metadata: expected finite LO <= HI, got " + got.str());
    }
    const openvdb::Vec3i d = metaOr<openvdb::Vec3IMetadata>(*mGrid, kDimsKey, openvdb::Vec3i(0, 0, 0));
    if (d[0] < 0 || d[1] < 0 || d[2] < 0 || d[0] > (1 << 24) || d[1] > (1 << 24) || d[2] > (1 << 24)) {
        throw ValueError(where + ": index dims metadata: expected 0 (unknown) or 1 to 16777216 per axis, got "
            + std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]));
    }
    if (const auto nan = mGrid->getMetadata<openvdb::Int64Metadata>(kNanVoxelsKey)) {
        const double voxels = double(d[0]) * double(d[1]) * double(d[2]);
        if (nan->value() < 0 || (voxels > 0.0 && double(nan->value()) >= voxels)) {
            char most[32];
            std::snprintf(most, sizeof most, "%.0f", voxels - 1.0);
            throw ValueError(where + ": NaN voxel count metadata (" + std::string(kNanVoxelsKey) + "): expected 0 to "
                + (voxels > 0.0 ? std::string(most) + " (fewer than the voxels)" : std::string("the voxel count")) + ", got "
                + std::to_string(nan->value()));
        }
    }
    validateRegistration(indexToWorld(), where + ": index-to-world transform");
    openvdb::Coord first;
    openvdb::Index64 bad = 0;
    switch (voxelClass()) {
    case VoxelClass::Scalar: bad = countNonFinite(*gridAs<openvdb::FloatGrid>(), first); break;
    case VoxelClass::Label: break;
    case VoxelClass::Colour: bad = countNonFinite(*gridAs<openvdb::Vec3SGrid>(), first); break;
    }
    if (bad > 0) {
        throw ValueError(where + ": " + std::to_string(bad) + " values are NaN or infinite (the first at voxel "
            + std::to_string(first.x()) + "," + std::to_string(first.y()) + "," + std::to_string(first.z())
            + "): expected finite values");
    }
}

void Modality::requireGrid() const
{
    if (!mGrid) throw ValueError("empty modality (no grid)");
}

std::string Modality::name() const { requireGrid(); return mGrid->getName(); }
void Modality::setName(const std::string& name)
{
    requireGrid();
    if (name.empty() || name.find('\n') != std::string::npos) {
        throw ValueError("modality name must be one non-empty line, got '" + name + "'");
    }
    mGrid->setName(name);
}

VoxelClass Modality::voxelClass() const
{
    requireGrid();
    if (mGrid->isType<openvdb::Int32Grid>()) return VoxelClass::Label;
    if (mGrid->isType<openvdb::Vec3SGrid>()) return VoxelClass::Colour;
    return VoxelClass::Scalar;
}

ModalityKind Modality::kind() const
{
    requireGrid();
    const std::string s = metaOr<openvdb::StringMetadata>(*mGrid, kKindKey, std::string());
    if (s.empty()) {
        switch (voxelClass()) {
        case VoxelClass::Label: return ModalityKind::Label;
        case VoxelClass::Colour: return ModalityKind::Colour;
        case VoxelClass::Scalar:
            return mGrid->getGridClass() == openvdb::GRID_LEVEL_SET ? ModalityKind::Surface : ModalityKind::Other;
        }
    }
    return parseModalityKind(s);
}
void Modality::setKind(ModalityKind kind)
{
    requireGrid();
    mGrid->insertMeta(kKindKey, openvdb::StringMetadata(kindName(kind)));
}

std::string Modality::units() const
{
    requireGrid();
    return metaOr<openvdb::StringMetadata>(*mGrid, kUnitsKey, std::string());
}
void Modality::setUnits(const std::string& units)
{
    requireGrid();
    mGrid->insertMeta(kUnitsKey, openvdb::StringMetadata(units));
}

std::string Modality::sourceFile() const
{
    requireGrid();
    return metaOr<openvdb::StringMetadata>(*mGrid, kSourceKey, std::string());
}
void Modality::setSourceFile(const std::string& path)
{
    requireGrid();
    mGrid->insertMeta(kSourceKey, openvdb::StringMetadata(path));
}

std::optional<FrameInfo> Modality::frame() const
{
    requireGrid();
    if (!mGrid->getMetadata<openvdb::Int32Metadata>(kFrameKey)) return std::nullopt;
    FrameInfo f;
    f.index = metaOr<openvdb::Int32Metadata>(*mGrid, kFrameKey, 0);
    f.count = metaOr<openvdb::Int32Metadata>(*mGrid, kFrameCountKey, 1);
    auto number = [&](const char* key, std::optional<double>& out) {
        if (auto m = mGrid->getMetadata<openvdb::DoubleMetadata>(key)) out = m->value();
    };
    number(kFrameTimeKey, f.time);
    number(kFrameDurationKey, f.duration);
    number(kEchoTimeKey, f.echoTime);
    number(kBValueKey, f.bValue);
    if (auto m = mGrid->getMetadata<openvdb::Vec3DMetadata>(kGradientKey)) f.direction = m->value();
    f.origin = metaOr<openvdb::StringMetadata>(*mGrid, kFrameOriginKey, std::string());
    return f;
}
void Modality::setFrame(const FrameInfo& f)
{
    requireGrid();
    mGrid->insertMeta(kFrameKey, openvdb::Int32Metadata(f.index));
    mGrid->insertMeta(kFrameCountKey, openvdb::Int32Metadata(f.count));
    auto number = [&](const char* key, const std::optional<double>& v) {
        if (v) mGrid->insertMeta(key, openvdb::DoubleMetadata(*v));
        else mGrid->removeMeta(key);
    };
    number(kFrameTimeKey, f.time);
    number(kFrameDurationKey, f.duration);
    number(kEchoTimeKey, f.echoTime);
    number(kBValueKey, f.bValue);
    if (f.direction) mGrid->insertMeta(kGradientKey, openvdb::Vec3DMetadata(*f.direction));
    else mGrid->removeMeta(kGradientKey);
    mGrid->insertMeta(kFrameOriginKey, openvdb::StringMetadata(f.origin));
}

std::string FrameInfo::describe() const
{
    auto num = [](double v) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%.6g", v);
        return std::string(buf);
    };
    std::string s = "frame " + std::to_string(index) + " of " + std::to_string(count);
    std::string parts;
    auto add = [&](const std::string& p) { parts += (parts.empty() ? ": " : ", ") + p; };
    if (time) add("t = " + num(*time) + " s");
    if (duration) add(num(*duration) + " s long");
    if (echoTime) add("echo time " + num(*echoTime * 1000.0) + " ms");
    if (bValue) add("b = " + num(*bValue) + " s/mm^2");
    if (direction) add("gradient (" + num(direction->x()) + ", " + num(direction->y()) + ", " + num(direction->z()) + ")");
    s += parts;
    if (!origin.empty() && !parts.empty()) s += " (" + origin + ")";
    return s;
}

std::pair<double, double> Modality::valueRange() const
{
    requireGrid();
    return {metaOr<openvdb::DoubleMetadata>(*mGrid, kMinKey, 0.0),
            metaOr<openvdb::DoubleMetadata>(*mGrid, kMaxKey, 0.0)};
}
void Modality::setValueRange(double lo, double hi)
{
    requireGrid();
    mGrid->insertMeta(kMinKey, openvdb::DoubleMetadata(lo));
    mGrid->insertMeta(kMaxKey, openvdb::DoubleMetadata(hi));
}

std::pair<double, double> Modality::robustRange() const
{
    requireGrid();
    const auto full = valueRange();
    const double lo = metaOr<openvdb::DoubleMetadata>(*mGrid, kRobustLoKey, full.first);
    const double hi = metaOr<openvdb::DoubleMetadata>(*mGrid, kRobustHiKey, full.second);
    return hi > lo ? std::pair<double, double>(lo, hi) : full;
}
void Modality::setRobustRange(double lo, double hi)
{
    requireGrid();
    mGrid->insertMeta(kRobustLoKey, openvdb::DoubleMetadata(lo));
    mGrid->insertMeta(kRobustHiKey, openvdb::DoubleMetadata(hi));
}

void Modality::computeRobustRange()
{
    requireGrid();
    const auto grid = gridAs<openvdb::FloatGrid>();
    if (!grid) return;
    // A strided sample of at most ~2M active values (tiles by one value each per voxel
    // they stand for, capped) keeps this to tens of milliseconds on a 60 M-voxel CT.
    const openvdb::Index64 active = grid->activeVoxelCount();
    if (active == 0) return;
    const openvdb::Index64 stride = std::max<openvdb::Index64>(1, active / (openvdb::Index64(1) << 21));
    std::vector<float> sample;
    sample.reserve(size_t(std::min<openvdb::Index64>(active, openvdb::Index64(1) << 22)));
    openvdb::Index64 k = 0;
    for (auto it = grid->tree().cbeginValueOn(); it; ++it) {
        const openvdb::Index64 count = it.isVoxelValue() ? 1 : it.getVoxelCount();
        const openvdb::Index64 takes = (k % stride + count) / stride;
        for (openvdb::Index64 i = 0; i < takes && sample.size() < sample.capacity(); ++i) sample.push_back(*it);
        k += count;
    }
    if (sample.empty()) return;
    const double lo = detail::quantile(sample, 0.005), hi = detail::quantile(sample, 0.995);
    if (hi > lo) setRobustRange(lo, hi);
}

openvdb::Index64 Modality::nanVoxelCount() const
{
    requireGrid();
    const std::int64_t n = metaOr<openvdb::Int64Metadata>(*mGrid, kNanVoxelsKey, std::int64_t(0));
    return n > 0 ? openvdb::Index64(n) : 0;
}
void Modality::setNanVoxelCount(openvdb::Index64 count)
{
    requireGrid();
    if (count == 0) mGrid->removeMeta(kNanVoxelsKey);
    else mGrid->insertMeta(kNanVoxelsKey, openvdb::Int64Metadata(std::int64_t(count)));
}

std::string Modality::backgroundNote() const
{
    requireGrid();
    return metaOr<openvdb::StringMetadata>(*mGrid, kBackgroundNoteKey, std::string());
}
void Modality::setBackgroundNote(const std::string& note)
{
    requireGrid();
    mGrid->insertMeta(kBackgroundNoteKey, openvdb::StringMetadata(note));
}

openvdb::CoordBBox Modality::fieldOfView() const
{
    requireGrid();
    if (mGrid->getMetadata<openvdb::Vec3IMetadata>(kDimsKey)) return indexBBox();
    return kWholeIndexSpace;
}

openvdb::Coord Modality::indexDims() const
{
    return indexBBox().dim();
}

openvdb::CoordBBox Modality::indexBBox() const
{
    requireGrid();
    const openvdb::Vec3i d =
        metaOr<openvdb::Vec3IMetadata>(*mGrid, kDimsKey, openvdb::Vec3i(0, 0, 0));
    if (d[0] > 0 && d[1] > 0 && d[2] > 0) {
        return openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(d[0] - 1, d[1] - 1, d[2] - 1));
    }
    return mGrid->evalActiveVoxelBoundingBox();
}

void Modality::setIndexDims(const openvdb::Coord& dims)
{
    requireGrid();
    mGrid->insertMeta(kDimsKey, openvdb::Vec3IMetadata(openvdb::Vec3i(dims.x(), dims.y(), dims.z())));
}

openvdb::Mat4d Modality::indexToWorld() const
{
    requireGrid();
    return toVdbConvention(mGrid->transform().baseMap()->getAffineMap()->getMat4());
}

openvdb::Vec3d Modality::voxelSize() const
{
    requireGrid();
    return mGrid->voxelSize();
}

openvdb::BBoxd Modality::worldBBox() const
{
    requireGrid();
    const openvdb::CoordBBox ib = indexBBox();
    openvdb::BBoxd box;  // starts empty (min = +max, max = -max)
    if (ib.empty()) return box;
    const openvdb::math::Transform& xform = mGrid->transform();
    for (int corner = 0; corner < 8; ++corner) {
        const openvdb::Vec3d ijk((corner & 1) ? ib.max().x() : ib.min().x(),
                                 (corner & 2) ? ib.max().y() : ib.min().y(),
                                 (corner & 4) ? ib.max().z() : ib.min().z());
        box.expand(xform.indexToWorld(ijk));
    }
    return box;
}

openvdb::Index64 Modality::activeVoxelCount() const
{
    requireGrid();
    return mGrid->activeVoxelCount();
}

openvdb::Index64 Modality::memoryBytes() const
{
    requireGrid();
    return mGrid->memUsage();
}

openvdb::Mat4d Modality::registration() const
{
    requireGrid();
    return toVdbConvention(metaOr<openvdb::Mat4DMetadata>(*mGrid, kRegistrationKey,
                                                          openvdb::Mat4d::identity()));
}

void Modality::applyRegistration(const openvdb::Mat4d& worldToWorld)
{
    requireGrid();
    validateRegistration(worldToWorld, "registration of modality '" + name() + "'");
    // Column convention: p_world' = R * A * ijk. OpenVDB composes row vectors, so the
    // stored map is (R * A)^T = A^T * R^T.
    const openvdb::Mat4d composed = worldToWorld * indexToWorld();
    mGrid->setTransform(openvdb::math::Transform::createLinearTransform(toVdbConvention(composed)));
    const openvdb::Mat4d total = worldToWorld * registration();
    mGrid->insertMeta(kRegistrationKey, openvdb::Mat4DMetadata(toVdbConvention(total)));
}

} // namespace sparse
