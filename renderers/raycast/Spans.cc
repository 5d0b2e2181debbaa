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

} // namespace sparse::raycast::detail
