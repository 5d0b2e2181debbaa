#include <sparse/Gradient.h>

#include <sparse/Exceptions.h>
#include <sparse/Progress.h>
#include <sparse/Sampling.h>

#include <openvdb/tree/LeafManager.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <type_traits>

namespace sparse {

template<typename GridT>
GradientBox<GridT>::GradientBox(const GridT& grid)
    : mAccessor(grid.getConstAccessor()), mBackground(grid.background())
{
    // Index-space gradient -> world: g_w = J^{-T} g_i, J the index-to-world Jacobian.
    // OpenVDB stores row-vector matrices: world = ijk * J_vdb, so J = J_vdb^T and
    // J^{-T} = J_vdb^{-1}; in row-vector form g_w = g_i * (J_vdb^{-1})^T.
    const openvdb::Mat3d jacobian = grid.transform().baseMap()->getAffineMap()->getMat4().getMat3();
    mToWorld = openvdb::Mat3s(jacobian.inverse().transpose());
}

template<typename GridT>
void GradientBox<GridT>::operator()(const openvdb::Coord& min, const openvdb::Coord& dim, openvdb::Vec3s* out)
{
    // The box and a voxel around it; then central differences.
    const openvdb::Coord big = dim + openvdb::Coord(2);
    const size_t n = size_t(big.x()) * size_t(big.y()) * size_t(big.z());
    mValues.resize(n);
    if constexpr (std::is_same_v<typename GridT::ValueType, float>) {
        copyBox(mAccessor, min.offsetBy(-1), big, mValues.data());
    } else {
        // Label ids compared as ids (as floats large ones could equal the background).
        mRaw.resize(n);
        copyBox(mAccessor, min.offsetBy(-1), big, mRaw.data());
        for (size_t i = 0; i < n; ++i) mValues[i] = mRaw[i] != mBackground ? 1.0f : 0.0f;
    }
    const int Y = big.z(), X = big.y() * big.z();
    const openvdb::Coord max = min + dim - openvdb::Coord(1);
    // Leaf by leaf of the box: the gradient grid has voxels where the grid has a leaf or an
    // active tile (topology union, tiles voxelised), its zero background elsewhere.
    for (int lx = min.x() & ~7; lx <= max.x(); lx += 8)
    for (int ly = min.y() & ~7; ly <= max.y(); ly += 8)
    for (int lz = min.z() & ~7; lz <= max.z(); lz += 8) {
        const openvdb::Coord origin(lx, ly, lz);
        const bool held = mAccessor.probeConstLeaf(origin) != nullptr || mAccessor.isValueOn(origin);
        for (int x = std::max(lx, min.x()); x <= std::min(lx + 7, max.x()); ++x)
        for (int y = std::max(ly, min.y()); y <= std::min(ly + 7, max.y()); ++y)
        for (int z = std::max(lz, min.z()); z <= std::min(lz + 7, max.z()); ++z) {
            openvdb::Vec3s& g = out[(size_t(x - min.x()) * size_t(dim.y()) + size_t(y - min.y())) * size_t(dim.z()) + size_t(z - min.z())];
            if (!held) {
                g = openvdb::Vec3s(0.0f);
                continue;
            }
            const float* v = mValues.data() + (size_t(x - min.x() + 1) * size_t(big.y()) + size_t(y - min.y() + 1)) * size_t(big.z()) + size_t(z - min.z() + 1);
            const openvdb::Vec3s gi(0.5f * (v[X] - v[-X]), 0.5f * (v[Y] - v[-Y]), 0.5f * (v[1] - v[-1]));
            g = gi * mToWorld;
        }
    }
}

template class GradientBox<openvdb::FloatGrid>;
template class GradientBox<openvdb::Int32Grid>;

namespace {

template<typename GridT>
openvdb::Vec3SGrid::Ptr buildGradient(const GridT& grid, bool threaded, openvdb::util::NullInterrupter* interrupter)
{
    auto out = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
    out->setTransform(grid.transform().copy());
    out->setName(grid.getName() + "_gradient");
    // Same leaves as the source; every voxel of each leaf is filled below.
    out->tree().topologyUnion(grid.tree());
    out->tree().voxelizeActiveTiles();
    openvdb::tree::LeafManager<openvdb::Vec3STree> leaves(out->tree());
    ProgressTask progress("gradients", leaves.leafCount());
    const auto op = [&](const openvdb::tree::LeafManager<openvdb::Vec3STree>::LeafRange& range) {
        GradientBox<GridT> gradient(grid);
        openvdb::Vec3s values[openvdb::Vec3STree::LeafNodeType::SIZE];
        for (auto leaf = range.begin(); leaf; ++leaf) {
            if (interrupter && interrupter->wasInterrupted()) throw InterruptedError("worldGradient: interrupted");
            progress.advance();
            gradient(leaf->origin(), openvdb::Coord(8), values);
            for (openvdb::Index i = 0; i < openvdb::Vec3STree::LeafNodeType::SIZE; ++i) leaf->setValueOnly(i, values[i]);
        }
    };
    if (threaded) {
        tbb::parallel_for(leaves.leafRange(), op);
    } else {
        op(leaves.leafRange());
    }
    return out;
}

} // namespace

openvdb::Vec3SGrid::Ptr worldGradient(const openvdb::FloatGrid& grid, bool threaded, openvdb::util::NullInterrupter* interrupter)
{
    return buildGradient(grid, threaded, interrupter);
}

openvdb::Vec3SGrid::Ptr worldGradient(const openvdb::Int32Grid& grid, bool threaded, openvdb::util::NullInterrupter* interrupter)
{
    return buildGradient(grid, threaded, interrupter);
}

} // namespace sparse
