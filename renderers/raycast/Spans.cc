#include "Spans.h"

#include <vector>

namespace sparse::raycast::detail {

bool Spans::set(openvdb::BoolGrid::Ptr leaves)
{
    mask = std::move(leaves);
    intersector.reset();
    proximity.reset();
    if (mask->tree().empty()) return false;
    intersector = std::make_unique<Intersector>(*mask, 0);
    std::vector<openvdb::Coord> origins;
    for (auto leaf = mask->tree().cbeginLeaf(); leaf; ++leaf) origins.push_back(leaf->origin());
    proximity = std::make_unique<LeafProximity>(origins);
    return true;
}

void Spans::loadAllOn(StoredModel& in)
{
    const std::vector<openvdb::Coord> origins = in.vector<openvdb::Coord>();
    mask = openvdb::BoolGrid::create(false);
    openvdb::tree::ValueAccessor<openvdb::BoolTree> acc(mask->tree());  // neighbours share nodes
    for (const openvdb::Coord& o : origins) {
        if ((o.x() & 7) || (o.y() & 7) || (o.z() & 7)) {
            throw FormatError("stored spans: (" + std::to_string(o.x()) + ", " + std::to_string(o.y()) + ", " +
                              std::to_string(o.z()) + ") is not a leaf's origin");
        }
        acc.addLeaf(new openvdb::BoolTree::LeafNodeType(o, false, true));
    }
    if (mask->tree().leafCount() != origins.size()) throw FormatError("stored spans: a leaf stored twice");
    proximity = std::make_unique<LeafProximity>(in);
    if (origins.empty()) {
        proximity.reset();  // as set() leaves an empty mask
        return;
    }
    intersector = std::make_unique<Intersector>(*mask, 0);
}

void Spans::saveAllOn(ModelWriter& out, std::vector<openvdb::Coord>& origins) const
{
    origins.clear();
    for (auto leaf = mask->tree().cbeginLeaf(); leaf; ++leaf) origins.push_back(leaf->origin());
    out.vector(origins);
    static const LeafProximity none(std::vector<openvdb::Coord>{});
    (proximity ? *proximity : none).save(out);
}

} // namespace sparse::raycast::detail
