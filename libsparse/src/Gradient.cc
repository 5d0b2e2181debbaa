#include <sparse/Gradient.h>

#include <sparse/Exceptions.h>
#include <sparse/Progress.h>

#include <openvdb/tree/LeafManager.h>

namespace sparse {

namespace {

template<typename GridT, typename ValueFn>
openvdb::Vec3SGrid::Ptr buildGradient(const GridT& grid, bool threaded, openvdb::util::NullInterrupter* interrupter,
                                      ValueFn valueOf)
{
    using SrcTree = typename GridT::TreeType;
    auto out = openvdb::Vec3SGrid::create(openvdb::Vec3s(0.0f));
    out->setTransform(grid.transform().copy());
    out->setName(grid.getName() + "_gradient");
    // Same leaves as the source; every voxel of each leaf is filled below.
    out->tree().topologyUnion(grid.tree());
    out->tree().voxelizeActiveTiles();
    // Index-space gradient -> world: g_w = J^{-T} g_i, J the index-to-world Jacobian.
    const openvdb::Mat3d jacobian = grid.transform().baseMap()->getAffineMap()->getMat4().getMat3();
    // OpenVDB stores row-vector matrices: world = ijk * J_vdb, so J = J_vdb^T and
    // J^{-T} = J_vdb^{-1}; in row-vector form g_w = g_i * (J_vdb^{-1})^T.
    const openvdb::Mat3s toWorld = openvdb::Mat3s(jacobian.inverse().transpose());
    openvdb::tree::LeafManager<openvdb::Vec3STree> leaves(out->tree());
    // The functor is copied per task, so each task owns its accessor.
    struct Op
    {
        const SrcTree* src;
        openvdb::Mat3s toWorld;
        ValueFn valueOf;
        openvdb::util::NullInterrupter* interrupter;
        ProgressTask* progress;
        void operator()(openvdb::Vec3STree::LeafNodeType& leaf, size_t) const
        {
            if (interrupter && interrupter->wasInterrupted()) throw InterruptedError("worldGradient: interrupted");
            progress->advance();
            openvdb::tree::ValueAccessor<const SrcTree> acc(*src);
            for (openvdb::Index i = 0; i < openvdb::Vec3STree::LeafNodeType::SIZE; ++i) {
                const openvdb::Coord c = leaf.offsetToGlobalCoord(i);
                const openvdb::Vec3s gi(
                    0.5f * (valueOf(acc.getValue(c.offsetBy(1, 0, 0))) - valueOf(acc.getValue(c.offsetBy(-1, 0, 0)))),
                    0.5f * (valueOf(acc.getValue(c.offsetBy(0, 1, 0))) - valueOf(acc.getValue(c.offsetBy(0, -1, 0)))),
                    0.5f * (valueOf(acc.getValue(c.offsetBy(0, 0, 1))) - valueOf(acc.getValue(c.offsetBy(0, 0, -1)))));
                leaf.setValueOnly(i, gi * toWorld);
            }
        }
    };
    ProgressTask progress("gradients", leaves.leafCount());
    leaves.foreach(Op{&grid.tree(), toWorld, valueOf, interrupter, &progress}, threaded);
    return out;
}

} // namespace

openvdb::Vec3SGrid::Ptr worldGradient(const openvdb::FloatGrid& grid, bool threaded, openvdb::util::NullInterrupter* interrupter)
{
    return buildGradient(grid, threaded, interrupter, [](float v) { return v; });
}

openvdb::Vec3SGrid::Ptr worldGradient(const openvdb::Int32Grid& grid, bool threaded, openvdb::util::NullInterrupter* interrupter)
{
    const openvdb::Int32 bg = grid.background();
    return buildGradient(grid, threaded, interrupter, [bg](openvdb::Int32 v) { return v != bg ? 1.0f : 0.0f; });
}

} // namespace sparse
