#include <sparse/Models.h>

#include <sparse/Exceptions.h>
#include <sparse/Progress.h>
#include <sparse/Sampling.h>
#include <sparse/pipeline/Fuse.h>
#include <sparse/pipeline/Inputs.h>

#include <openvdb/tree/LeafManager.h>

#include <cmath>
#include <string>

namespace sparse {

namespace {

void poll(openvdb::util::NullInterrupter* interrupter, const char* what)
{
    if (interrupter && interrupter->wasInterrupted()) throw InterruptedError(std::string(what) + ": interrupted");
}

/// A grid of @a ValueT with the leaves of @a source (active tiles voxelised) and its
/// transform; every voxel is filled by the builder.
template<typename OutGridT, typename SrcTreeT>
typename OutGridT::Ptr gridLike(const SrcTreeT& source, const openvdb::math::Transform& xform,
                                const typename OutGridT::ValueType& background, const std::string& name)
{
    auto out = OutGridT::create(background);
    out->setTransform(xform.copy());
    out->setName(name);
    out->tree().topologyUnion(source);
    out->tree().voxelizeActiveTiles();
    return out;
}

void store(const Material& m, openvdb::Vec4s& colourAlpha, openvdb::Vec4s& emission, openvdb::Vec3s& phong)
{
    colourAlpha = openvdb::Vec4s(m.diffuse[0], m.diffuse[1], m.diffuse[2], m.alpha);
    emission = openvdb::Vec4s(m.emission[0], m.emission[1], m.emission[2], m.shininess);
    phong = openvdb::Vec3s(m.ka, m.kd, m.ks);
}

/// Fill material grids over the leaves of @a source with @a materialAt(accessor, ijk).
template<typename SrcGridT, typename MaterialFn>
MaterialGrids classifyLeaves(const SrcGridT& source, const Material& background, bool threaded,
                             openvdb::util::NullInterrupter* interrupter, const MaterialFn& materialAt)
{
    MaterialGrids out;
    openvdb::Vec4s ca, em;
    openvdb::Vec3s ph;
    store(background, ca, em, ph);
    const std::string name = source.getName();
    out.colourAlpha = gridLike<Vec4SGrid>(source.tree(), source.transform(), ca, name + "_colour_alpha");
    out.emission = gridLike<Vec4SGrid>(source.tree(), source.transform(), em, name + "_emission");
    out.phong = gridLike<openvdb::Vec3SGrid>(source.tree(), source.transform(), ph, name + "_phong");
    Vec4STree& emTree = out.emission->tree();
    openvdb::Vec3STree& phTree = out.phong->tree();
    openvdb::tree::LeafManager<Vec4STree> leaves(out.colourAlpha->tree());
    ProgressTask progress("preclassify", leaves.leafCount());
    leaves.foreach([&](Vec4STree::LeafNodeType& leaf, size_t) {
        poll(interrupter, "preclassify");
        progress.advance();
        typename SrcGridT::ConstAccessor acc = source.getConstAccessor();
        auto* emLeaf = emTree.probeLeaf(leaf.origin());
        auto* phLeaf = phTree.probeLeaf(leaf.origin());
        for (openvdb::Index i = 0; i < Vec4STree::LeafNodeType::SIZE; ++i) {
            openvdb::Vec4s c, e;
            openvdb::Vec3s p;
            store(materialAt(acc, leaf.offsetToGlobalCoord(i)), c, e, p);
            leaf.setValueOnly(i, c);
            emLeaf->setValueOnly(i, e);
            phLeaf->setValueOnly(i, p);
        }
    }, threaded);
    return out;
}

} // namespace

Material MaterialGrids::material(const openvdb::Coord& ijk) const
{
    return materialFromChannels(colourAlpha->tree().getValue(ijk), emission->tree().getValue(ijk), phong->tree().getValue(ijk));
}

size_t MaterialGrids::memUsage() const
{
    return size_t(colourAlpha->memUsage() + emission->memUsage() + phong->memUsage());
}

MaterialGrids preclassify(const openvdb::FloatGrid& grid, const Classifier& cls, const openvdb::Vec3SGrid* gradient,
                          bool threaded, openvdb::util::NullInterrupter* interrupter)
{
    if (cls.kind == Classifier::Kind::Labels) {
        throw ValueError("preclassify: grid '" + grid.getName() + "' is scalar; expected a transfer function, got a label table");
    }
    if (cls.kind == Classifier::Kind::Function2D) {
        if (!gradient) throw ValueError("preclassify: a 2D transfer function needs the gradient of grid '" + grid.getName() + "'");
        return classifyLeaves(grid, cls.tf2.classify(grid.background(), 0.0f), threaded, interrupter,
            [&, grads = gradient](const openvdb::FloatGrid::ConstAccessor& acc, const openvdb::Coord& c) {
                // The gradient is read through the tree, without an accessor of its own: 2D
                // functions are the rare case.
                return cls.tf2.classify(acc.getValue(c), grads->tree().getValue(c).length());
            });
    }
    return classifyLeaves(grid, cls.tf1.classify(grid.background()), threaded, interrupter,
        [&](const openvdb::FloatGrid::ConstAccessor& acc, const openvdb::Coord& c) { return cls.tf1.classify(acc.getValue(c)); });
}

MaterialGrids preclassify(const openvdb::Int32Grid& grid, const Classifier& cls, bool threaded,
                          openvdb::util::NullInterrupter* interrupter)
{
    if (cls.kind != Classifier::Kind::Labels) {
        throw ValueError("preclassify: grid '" + grid.getName() + "' holds labels; expected a label table, got a transfer function");
    }
    return classifyLeaves(grid, cls.labels.classify(grid.background()), threaded, interrupter,
        [&](const openvdb::Int32Grid::ConstAccessor& acc, const openvdb::Coord& c) { return cls.labels.classify(acc.getValue(c)); });
}

Vec4SGrid::Ptr preshade(const MaterialGrids& materials, const openvdb::Vec3SGrid& gradient, const Lighting& lighting,
                                 const PreshadeOptions& options, bool threaded, openvdb::util::NullInterrupter* interrupter)
{
    const ShadingLights lights(lighting);
    const openvdb::math::Transform& xform = materials.colourAlpha->transform();
    const bool surface = options.shading == ShadingModel::SurfaceAndVolume;
    const Camera* camera = options.camera;
    const pipeline::SurfaceRamp ramp(options.surfaceLo, options.surfaceHi);
    auto shade = [&](const Material& m, const openvdb::Vec3s& g, const openvdb::Coord& ijk) {
        const openvdb::Vec3d world = xform.indexToWorld(ijk);
        const openvdb::Vec3s pw(world);
        if (camera) {
            const openvdb::Vec3d toEye = camera->projection() == Camera::Projection::Perspective
                ? (camera->eye() - world).unitSafe() : -camera->forward();
            return pipeline::shadeSample<float>(m, g, surface, ramp, lights, openvdb::Vec3s(toEye), pw);
        }
        const float gm = g.length();
        const float w = surface ? ramp.weight(gm) : 0.0f;
        if (w <= 0.0f) return m.emission;
        // View-independent: ambient plus two-sided Lambert diffuse.
        const openvdb::Vec3s n = g * (1.0f / gm);
        openvdb::Vec3s sum = m.ka * m.ambient * lights.ambient;
        for (const ShadingLights::Entry& l : lights.lights) {
            openvdb::Vec3s toLight = l.vector;
            if (l.point) toLight = (toLight - pw).unitSafe();
            sum += l.radiance * (m.kd * std::abs(n.dot(toLight)) * m.diffuse);
        }
        return m.emission + w * sum;
    };
    const Material bg = materialFromChannels(materials.colourAlpha->background(), materials.emission->background(),
                             materials.phong->background());
    auto out = gridLike<Vec4SGrid>(materials.colourAlpha->tree(), xform,
                                            openvdb::Vec4s(bg.emission[0], bg.emission[1], bg.emission[2], bg.alpha),
                                            materials.colourAlpha->getName() + "_shaded");
    openvdb::tree::LeafManager<Vec4STree> leaves(out->tree());
    ProgressTask progress("preshade", leaves.leafCount());
    leaves.foreach([&](Vec4STree::LeafNodeType& leaf, size_t) {
        poll(interrupter, "preshade");
        progress.advance();
        Vec4SGrid::ConstAccessor ca = materials.colourAlpha->getConstAccessor(), em = materials.emission->getConstAccessor();
        openvdb::Vec3SGrid::ConstAccessor ph = materials.phong->getConstAccessor(), gr = gradient.getConstAccessor();
        for (openvdb::Index i = 0; i < Vec4STree::LeafNodeType::SIZE; ++i) {
            const openvdb::Coord c = leaf.offsetToGlobalCoord(i);
            const Material m = materialFromChannels(ca.getValue(c), em.getValue(c), ph.getValue(c));
            const openvdb::Vec3s rgb = shade(m, gr.getValue(c), c);
            leaf.setValueOnly(i, openvdb::Vec4s(rgb[0], rgb[1], rgb[2], m.alpha));
        }
    }, threaded);
    return out;
}

openvdb::FloatGrid::Ptr fuseProperties(const std::vector<FusionGrid>& grids, const WeightFunction& weights,
                                       const openvdb::math::Transform& target,
                                       const std::vector<openvdb::Vec3SGrid::ConstPtr>& gradients, bool threaded,
                                       openvdb::util::NullInterrupter* interrupter)
{
    const size_t n = grids.size();
    if (n == 0 || n > kMaxInputs) {
        throw ValueError("fuseProperties: expected 1 to " + std::to_string(kMaxInputs) + " inputs, got " + std::to_string(n));
    }
    if (weights.kind == WeightFunction::Kind::Opacity) {
        throw ValueError("fuseProperties: opacity weights need materials; the fused property has none");
    }
    const bool needGradients = weights.usesGradients();
    if (needGradients && gradients.size() != n) {
        throw ValueError("fuseProperties: the weights read gradient magnitudes: expected " + std::to_string(n) +
                         " gradient grids, got " + std::to_string(gradients.size()));
    }
    struct Input
    {
        openvdb::FloatGrid::ConstPtr scalar;
        openvdb::Int32Grid::ConstPtr label;
        const openvdb::math::Transform* xform = nullptr;
        pipeline::ResolvedInput resolved;
    };
    std::vector<Input> inputs;
    openvdb::BoolTree topology(false);
    for (size_t i = 0; i < n; ++i) {
        const FusionGrid& g = grids[i];
        if (!g.grid) throw ValueError("fuseProperties: input " + std::to_string(i) + ": expected a grid, got none");
        Input in;
        in.resolved = pipeline::resolveInput(*g.grid, g.lo, g.hi, Classifier{}, FusionMode::Property, nullptr, needGradients);
        in.xform = &g.grid->transform();
        if (in.resolved.colour) {
            throw ValueError("fuseProperties: input " + std::to_string(i) + " ('" + g.grid->getName() +
                             "') is a colour grid; expected scalars or labels (fuse its colourChannel())");
        }
        openvdb::BoolTree active(false);
        if (in.resolved.label) {
            in.label = openvdb::gridConstPtrCast<openvdb::Int32Grid>(g.grid);
            active.topologyUnion(in.label->tree());
        } else {
            in.scalar = openvdb::gridConstPtrCast<openvdb::FloatGrid>(g.grid);
            active.topologyUnion(in.scalar->tree());
        }
        if (needGradients && !in.label && !gradients[i]) {
            throw ValueError("fuseProperties: no gradient given for input " + std::to_string(i) + " ('" + g.grid->getName() + "')");
        }
        // The target leaves that the input's leaves reach.
        active.voxelizeActiveTiles();
        for (auto leaf = active.cbeginLeaf(); leaf; ++leaf) {
            touchLeavesReached(topology, leaf->origin(),
                               [&](const openvdb::Vec3d& p) { return target.worldToIndex(in.xform->indexToWorld(p)); });
        }
        inputs.push_back(std::move(in));
    }

    // Where no input has data: every input at its empty value.
    auto fuse = [&](const float* u, const float* gm, const int* ids) {
        float beta[kMaxInputs], alphas[kMaxInputs] = {};
        weights.evaluate(u, gm, ids, alphas, beta, n);
        return pipeline::fuseProperty(beta, u, n);
    };
    float u0[kMaxInputs], gm0[kMaxInputs];
    int ids0[kMaxInputs];
    for (size_t i = 0; i < n; ++i) {
        u0[i] = inputs[i].resolved.uEmpty;
        gm0[i] = 0.0f;
        ids0[i] = inputs[i].resolved.labelBackground;
    }
    auto out = openvdb::FloatGrid::create(fuse(u0, gm0, ids0));
    out->setTransform(target.copy());
    out->setName("fused_property");
    out->tree().topologyUnion(topology);
    out->tree().voxelizeActiveTiles();
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(out->tree());
    ProgressTask progress("fuseProperties", leaves.leafCount());
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
        poll(interrupter, "fuseProperties");
        progress.advance();
        std::vector<std::unique_ptr<LeafCachedSampler<openvdb::FloatTree>>> scalars(n);
        std::vector<std::unique_ptr<LeafCachedSampler<openvdb::Int32Tree>>> labels(n);
        std::vector<std::unique_ptr<LeafCachedSampler<openvdb::Vec3STree>>> grads(n);
        for (size_t i = 0; i < n; ++i) {
            if (inputs[i].label) labels[i] = std::make_unique<LeafCachedSampler<openvdb::Int32Tree>>(inputs[i].label->tree());
            else scalars[i] = std::make_unique<LeafCachedSampler<openvdb::FloatTree>>(inputs[i].scalar->tree());
            if (needGradients && gradients[i]) grads[i] = std::make_unique<LeafCachedSampler<openvdb::Vec3STree>>(gradients[i]->tree());
        }
        float u[kMaxInputs], gm[kMaxInputs];
        int ids[kMaxInputs];
        for (openvdb::Index v = 0; v < openvdb::FloatTree::LeafNodeType::SIZE; ++v) {
            const openvdb::Vec3d w = target.indexToWorld(leaf.offsetToGlobalCoord(v));
            bool active = false;
            for (size_t i = 0; i < n; ++i) {
                const pipeline::ResolvedInput& in = inputs[i].resolved;
                const openvdb::Vec3d p = inputs[i].xform->worldToIndex(w);
                ids[i] = in.labelBackground;
                gm[i] = 0.0f;
                if (in.label) {
                    ids[i] = labels[i]->nearest(p);
                    u[i] = ids[i] != in.labelBackground ? 1.0f : 0.0f;
                    active = active || ids[i] != in.labelBackground;
                } else {
                    u[i] = (scalars[i]->trilinear(p) - in.lo) * in.invRange;
                    active = active || scalars[i]->cellActive(p);
                }
                if (grads[i]) gm[i] = grads[i]->trilinear(p).length() * in.invRange;
            }
            leaf.setValueOnly(v, fuse(u, gm, ids));
            leaf.setActiveState(v, active);
        }
    }, threaded);
    return out;
}

openvdb::FloatGrid::Ptr colourChannel(const openvdb::Vec3SGrid& grid, ColourChannel channel, bool threaded,
                                      openvdb::util::NullInterrupter* interrupter)
{
    auto out = openvdb::FloatGrid::create(colourScalar(grid.background(), channel));
    out->setTransform(grid.transform().copy());
    out->setName(grid.getName());
    out->tree().topologyUnion(grid.tree());
    // Active tiles keep their colour's scalar.
    for (auto tile = out->tree().beginValueOn(); tile; ++tile) {
        if (!tile.isTileValue()) continue;
        tile.setValue(colourScalar(grid.tree().getValue(tile.getCoord()), channel));
    }
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(out->tree());
    ProgressTask progress("colourChannel", leaves.leafCount());
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, size_t) {
        poll(interrupter, "colourChannel");
        progress.advance();
        const auto* src = grid.tree().probeConstLeaf(leaf.origin());
        for (openvdb::Index i = 0; i < openvdb::FloatTree::LeafNodeType::SIZE; ++i) {
            leaf.setValueOnly(i, colourScalar(src->getValue(i), channel));
        }
    }, threaded);
    return out;
}

ModelNeeds ModelNeeds::forMode(FusionMode mode)
{
    ModelNeeds n;
    n.fusedProperty = mode == FusionMode::Property;
    n.gradients = mode != FusionMode::Property && mode != FusionMode::Image;
    n.materials = mode == FusionMode::Material || mode == FusionMode::Shading || mode == FusionMode::Colour;
    n.shaded = mode == FusionMode::Colour;
    return n;
}

} // namespace sparse
