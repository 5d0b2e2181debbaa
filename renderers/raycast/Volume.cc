#include "Volume.h"

#include <sparse/Exceptions.h>
#include <sparse/Gradient.h>
#include <sparse/ModelStore.h>

#include <type_traits>

namespace sparse::raycast::detail {

bool VolumeBase::setVisible(std::vector<Bricks::CellMask> masks, const pipeline::Clipping& clips)
{
    visible = std::move(masks);
    mClips = clips;
    // Cells have data where all eight corners were scanned: origins in [min, max - 1].
    const openvdb::CoordBBox cells(dataField.min(), dataField.max() - openvdb::Coord(1));
    auto leaves = openvdb::BoolGrid::create(false);
    for (size_t i = 0; i < bricks->size(); ++i) {
        if (visible[i].isOff()) continue;
        const openvdb::Coord origin = bricks->brick(i).origin;
        const openvdb::CoordBBox leafBox(origin, origin.offsetBy(7));
        if (!cells.isInside(leafBox)) {
            if (!cells.hasOverlap(leafBox)) {
                visible[i].setOff();
                continue;
            }
            for (auto on = visible[i].beginOn(); on; ++on) {
                const openvdb::Index n = on.pos();
                if (!cells.isInside(origin.offsetBy(int(n >> 6), int((n >> 3) & 7), int(n & 7)))) visible[i].setOff(n);
            }
            if (visible[i].isOff()) continue;
        }
        if (!clips.empty()) {
            openvdb::Vec3d corners[8];
            for (int c = 0; c < 8; ++c) {
                const openvdb::Vec4d p = indexToWorld * openvdb::Vec4d(origin.x() + 8.0 * ((c >> 2) & 1), origin.y() + 8.0 * ((c >> 1) & 1),
                                                                       origin.z() + 8.0 * (c & 1), 1.0);
                corners[c] = openvdb::Vec3d(p.x(), p.y(), p.z());
            }
            if (pipeline::cutsAway(clips, corners)) {
                visible[i].setOff();
                continue;
            }
        }
        auto* leaf = new openvdb::BoolTree::LeafNodeType(bricks->brick(i).origin, false);
        leaf->getValueMask() = visible[i];
        leaves->tree().addLeaf(leaf);
    }
    return spans.set(leaves);
}

namespace {

/// The bricks of @a grid, from @a store when it holds them (@a key: the grid's content and
/// the bricks' layout), else built in place in a new entry of the store (or, where it cannot
/// place one, built in memory and stored).
template<typename GridT>
std::unique_ptr<Bricks> storedBricks(const GridT& grid, ModelStore* store, ModelKey& key)
{
    constexpr std::uint32_t kFormat = 1;  // bump when what Bricks stores changes
    if (!store) return std::make_unique<Bricks>(grid);
    key = ModelKey().add(fingerprint(grid)).add(kFormat).add(std::uint32_t(sizeof(Bricks::Brick))).add(std::uint32_t(Bricks::kSide));
    const std::string kind = "raycast-bricks";
    if (std::unique_ptr<StoredModel> stored = store->find(kind, key)) {
        try {
            return std::make_unique<Bricks>(*stored);
        } catch (const FormatError& e) {
            store->discard(kind, key, e.what());
        }
    }
    std::unique_ptr<PlacedModel> placed;
    auto place = [&](const Bricks& tables, size_t count) {
        ModelWriter layout;
        tables.saveTables(layout, count);
        const size_t piece = layout.reserve<Bricks::Brick>(count);
        placed = store->place(kind, key, layout);
        if (!placed) return PageArray<Bricks::Brick>(count);
        return PageArray<Bricks::Brick>(placed->mapping(), static_cast<const Bricks::Brick*>(placed->piece(piece)), count);
    };
    auto bricks = std::make_unique<Bricks>(grid, true, place);
    if (placed) {
        placed->commit();
    } else {
        ModelWriter out;
        bricks->save(out);
        store->put(kind, key, out);
    }
    return bricks;
}

/// The visible cells of @a bricks bricks (stored under @a key, which names the bricks and
/// what makes a cell visible) from @a store when it holds them, else built and stored, each
/// mask as its 64-bit words.
std::vector<Bricks::CellMask> storedCells(ModelStore* store, const ModelKey& key, size_t bricks,
                                          const std::function<std::vector<Bricks::CellMask>()>& build)
{
    using Masks = std::vector<Bricks::CellMask>;
    constexpr size_t kWords = Bricks::CellMask::WORD_COUNT;
    auto read = [&](StoredModel& in) {
        const std::vector<openvdb::Index64> words = in.vector<openvdb::Index64>();
        if (words.size() != bricks * kWords || !in.atEnd()) throw FormatError("stored cells: not one mask per brick");
        Masks masks(bricks);
        for (size_t b = 0; b < bricks; ++b) {
            for (size_t w = 0; w < kWords; ++w) masks[b].getWord<openvdb::Index64>(openvdb::Index(w)) = words[b * kWords + w];
        }
        return masks;
    };
    std::vector<openvdb::Index64> words;  // kept until the store has written them
    auto write = [&](const Masks& masks, ModelWriter& out) {
        words.resize(masks.size() * kWords);
        for (size_t b = 0; b < masks.size(); ++b) {
            for (size_t w = 0; w < kWords; ++w) words[b * kWords + w] = masks[b].getWord<openvdb::Index64>(openvdb::Index(w));
        }
        out.vector(words);
    };
    return findOrBuild<Masks>(store, "raycast-cells", key, read, build, write);
}

} // namespace

template<typename GridT>
Volume<GridT>::Volume(typename GridT::ConstPtr g, const openvdb::CoordBBox& fieldBox, ModelStore* store)
    : grid(std::move(g))
{
    field = fieldBox;
    indexToWorld = grid->transform().baseMap()->getAffineMap()->getMat4().transpose();
    spans.worldToIndex = indexToWorld.inverse();
    const openvdb::Vec3d vs = grid->voxelSize();
    finestVoxel = std::min(vs.x(), std::min(vs.y(), vs.z()));
    bricks = storedBricks(*grid, store, storeKey);
}

template<typename GridT>
bool Volume<GridT>::setSpanThreshold(double threshold, const pipeline::Clipping& clips, ModelStore* store)
{
    static_assert(std::is_same_v<GridT, openvdb::FloatGrid>);
    if (spans.intersector && threshold == mThreshold && clips == mClips) return true;
    mThreshold = threshold;
    mCrossings = false;
    if (threshold == HUGE_VAL || threshold == -HUGE_VAL || storeKey.empty()) store = nullptr;  // nothing to save
    const ModelKey key = ModelKey(storeKey).add(std::uint32_t(0x54485245)).add(threshold);  // "THRE": cells reaching it
    return setVisible(threshold == HUGE_VAL ? std::vector<Bricks::CellMask>(bricks->size())
                                            : storedCells(store, key, bricks->size(), [&] { return bricks->cellsReaching(threshold); }),
                      clips);
}

template<typename GridT>
bool Volume<GridT>::setCrossings(const pipeline::Clipping& clips, ModelStore* store)
{
    static_assert(std::is_same_v<GridT, openvdb::FloatGrid>);
    if (spans.intersector && mCrossings && clips == mClips) return true;
    mThreshold = std::numeric_limits<double>::quiet_NaN();
    mCrossings = true;
    if (storeKey.empty()) store = nullptr;
    const ModelKey key = ModelKey(storeKey).add(std::uint32_t(0x5a45524f));  // "ZERO": the zero crossings
    return setVisible(storedCells(store, key, bricks->size(), [&] { return bricks->cellsCrossing(0.0f); }), clips);
}

template<typename GridT>
bool Volume<GridT>::setVisibleLabels(const std::function<bool(int)>& isVisible, const pipeline::Clipping& clips, ModelStore* store)
{
    static_assert(std::is_same_v<GridT, openvdb::Int32Grid>);
    std::vector<char> ids;
    for (int id : bricks->labels()) ids.push_back(isVisible(id));
    if (spans.intersector && ids == mVisibleIds && clips == mClips) return true;
    mVisibleIds = std::move(ids);
    if (storeKey.empty()) store = nullptr;
    const ModelKey key = ModelKey(storeKey).add(std::uint32_t(0x4c41424c)).add(mVisibleIds);  // "LABL": the labels shown
    return setVisible(storedCells(store, key, bricks->size(), [&] { return bricks->cellsWithLabels(isVisible); }), clips);
}

template Volume<openvdb::FloatGrid>::Volume(openvdb::FloatGrid::ConstPtr, const openvdb::CoordBBox&, ModelStore*);
template Volume<openvdb::Int32Grid>::Volume(openvdb::Int32Grid::ConstPtr, const openvdb::CoordBBox&, ModelStore*);
template bool Volume<openvdb::FloatGrid>::setSpanThreshold(double, const pipeline::Clipping&, ModelStore*);
template bool Volume<openvdb::FloatGrid>::setCrossings(const pipeline::Clipping&, ModelStore*);
template bool Volume<openvdb::Int32Grid>::setVisibleLabels(const std::function<bool(int)>&, const pipeline::Clipping&, ModelStore*);

openvdb::BoolGrid::Ptr unionLeaves(const std::vector<const VolumeBase*>& inputs, const VolumeBase& common)
{
    auto out = openvdb::BoolGrid::create(false);
    openvdb::BoolTree& tree = out->tree();
    for (const VolumeBase* in : inputs) {
        const openvdb::Mat4d toCommon = common.spans.worldToIndex * in->indexToWorld;
        for (auto leaf = in->spans.mask->tree().cbeginLeaf(); leaf; ++leaf) {
            touchLeavesReached(tree, leaf->origin(), [&](const openvdb::Vec3d& p) {
                const openvdb::Vec4d m = toCommon * openvdb::Vec4d(p.x(), p.y(), p.z(), 1.0);
                return openvdb::Vec3d(m.x(), m.y(), m.z());
            });
        }
    }
    // The intersector bounds its rays by the active voxels.
    for (auto leaf = tree.beginLeaf(); leaf; ++leaf) leaf->setValuesOn();
    return out;
}

} // namespace sparse::raycast::detail
