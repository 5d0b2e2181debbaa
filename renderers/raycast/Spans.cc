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

std::vector<std::uint8_t> tilesReaching(const openvdb::BoolGrid& mask, const openvdb::Mat4d& indexToWorld, const Camera& camera,
                                        int tile, size_t maxLeaves)
{
    const int w = camera.width(), h = camera.height();
    const int tilesX = (w + tile - 1) / tile, tilesY = (h + tile - 1) / tile;
    if (mask.tree().leafCount() > maxLeaves) return {};
    std::vector<std::uint8_t> live(size_t(tilesX) * size_t(tilesY), 0);
    for (auto leaf = mask.tree().cbeginLeaf(); leaf; ++leaf) {
        const openvdb::Coord o = leaf->origin();
        double x0 = HUGE_VAL, y0 = HUGE_VAL, x1 = -HUGE_VAL, y1 = -HUGE_VAL;
        for (int c = 0; c < 8; ++c) {
            const openvdb::Vec4d p = indexToWorld * openvdb::Vec4d(o.x() + 8.0 * ((c >> 2) & 1), o.y() + 8.0 * ((c >> 1) & 1),
                                                                   o.z() + 8.0 * (c & 1), 1.0);
            double x, y;
            if (!camera.project(openvdb::Vec3d(p.x(), p.y(), p.z()), x, y)) return {};  // behind the eye
            x0 = std::min(x0, x);
            x1 = std::max(x1, x);
            y0 = std::min(y0, y);
            y1 = std::max(y1, y);
        }
        if (x1 < -2.0 || y1 < -2.0 || x0 > w + 2.0 || y0 > h + 2.0) continue;  // off the image
        // Pixels whose centres (x + 0.5) lie within two pixels of the box's projection.
        auto first = [&](double lo, int n) { return std::max(0, std::min(n - 1, int(std::floor((lo - 2.0) / tile)))); };
        auto last = [&](double hi, int n) { return std::max(0, std::min(n - 1, int(std::floor((hi + 2.0) / tile)))); };
        const int tx0 = first(x0, tilesX), tx1 = last(x1, tilesX), ty0 = first(y0, tilesY), ty1 = last(y1, tilesY);
        for (int ty = ty0; ty <= ty1; ++ty) {
            for (int tx = tx0; tx <= tx1; ++tx) live[size_t(ty) * size_t(tilesX) + size_t(tx)] = 1;
        }
    }
    return live;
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
