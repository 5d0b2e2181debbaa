#include <sparse/pipeline/Inputs.h>

#include <sparse/Format.h>
#include <sparse/pipeline/Fuse.h>
#include <sparse/pipeline/Sample.h>

#include <sparse/Exceptions.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>

#include <cmath>

namespace sparse::pipeline {

ResolvedInput resolveInput(const openvdb::GridBase& grid, double lo, double hi, Classifier cls, FusionMode mode,
                           const Classifier* fused, bool gradientWeights)
{
    ResolvedInput in;
    in.cls = std::move(cls);
    in.needGradientMagnitude = gradientWeights || in.cls.kind == Classifier::Kind::Function2D;
    // Property fusion: a cell is worth sampling when its input's value on the common scale
    // reaches the fused function's first opaque value p0 (the fused value is a convex mix,
    // never above the largest). Other modes: when its own transfer function can see it.
    const double p0 = mode != FusionMode::Property ? std::numeric_limits<double>::quiet_NaN()
                    : fused && fused->kind == Classifier::Kind::Function1D ? fused->tf1.firstOpaqueValue()
                    : -HUGE_VAL;
    if (const auto* labels = dynamic_cast<const openvdb::Int32Grid*>(&grid)) {
        in.label = true;
        in.labelBackground = labels->background();
        in.labelVisibleFrom = p0;
        return in;
    }
    const auto* scalars = dynamic_cast<const openvdb::FloatGrid*>(&grid);
    const auto* colours = dynamic_cast<const openvdb::Vec3SGrid*>(&grid);
    if (!scalars && !colours) {
        throw ValueError("fusion input '" + grid.getName() + "': expected a scalar (float), label (int32) or colour (vec3s) grid, got " +
                         grid.valueType());
    }
    if (!(hi > lo)) {
        throw ValueError("fusion input '" + grid.getName() + "': expected a window lo < hi, got [" + formatNumber(lo) + ", " +
                         formatNumber(hi) + "]");
    }
    in.lo = float(lo);
    in.invRange = float(1.0 / (hi - lo));
    in.colour = colours != nullptr;
    in.background = colours ? colourScalar(colours->background(), in.cls.channel) : scalars->background();
    in.uEmpty = (in.background - in.lo) * in.invRange;
    if (mode == FusionMode::Property) {
        in.visibleFrom = std::isfinite(p0) ? lo + p0 * (hi - lo) : p0;
    } else if (in.cls.kind == Classifier::Kind::Function1D) {
        in.visibleFrom = in.cls.tf1.firstOpaqueValue();
    }
    return in;
}

void StageFrame::setJoint(const FusionSpec& spec)
{
    joint = spec.joint && spec.mode == FusionMode::PropertyGradient ? std::make_shared<const JointFunction>(*spec.joint) : nullptr;
}

Classifier inputClassifier(const FusionSpec& fusion, size_t i, const Modality& m)
{
    const ClassificationSpec& spec = fusion.inputs[i].classification;
    if (!m.isSurface()) return resolveClassifier(spec, m);
    if (spec.kind != ClassificationSpec::Kind::Preset || !spec.preset.empty()) {
        throw ValueError("fusion.inputs[" + std::to_string(i) + "].transfer_function: '" + m.name()
                         + "' is a surface (a level set), drawn with its surface material: it takes no transfer function");
    }
    // Empty (no opacity, no colour): a surface shows only at its crossings.
    ControlPoint empty;
    empty.colour = openvdb::Vec3s(0.0f);
    empty.ke = 0.0f;
    Classifier cls;
    cls.tf1 = TransferFunction1D({empty});
    return cls;
}

std::vector<ResolvedInput> resolveInputs(const Study& study, const FusionSpec& fusion, const Classifier* fused,
                                         const Clipping& sceneClip)
{
    std::vector<ResolvedInput> out;
    const bool gradientWeights = fusion.weights.usesGradients();
    for (size_t i = 0; i < fusion.inputs.size(); ++i) {
        const FusionInput& input = fusion.inputs[i];
        const Modality& m = study.at(input.modality);
        if (m.voxelClass() == VoxelClass::Label && input.windowGiven) {
            throw ValueError("fusion.inputs[" + std::to_string(i) + "].window: '" + m.name()
                             + "' is a label volume, whose fusion value is 1 inside a label and 0 outside: it takes no window");
        }
        const bool surface = m.isSurface();
        auto [lo, hi] = m.voxelClass() == VoxelClass::Label ? std::pair<double, double>(0.0, 1.0) : fusionWindow(input, m);
        if (surface && !(hi > lo)) {
            // A level set from another tool has no value range: its narrow band's.
            const double band = std::abs(double(m.gridAs<openvdb::FloatGrid>()->background()));
            lo = -band;
            hi = band > 0.0 ? band : 1.0;
        }
        out.push_back(resolveInput(*m.grid(), lo, hi, inputClassifier(fusion, i, m), fusion.mode, fused, gradientWeights));
        if (surface) {
            out.back().surface = true;
            out.back().surfaceMaterial = materialOf(input.surface);
            out.back().visibleFrom = HUGE_VAL;  // no cell is visible as a volume
        }
        out.back().field = m.fieldOfView();
        out.back().clips = sceneClip;
        out.back().clips.insert(out.back().clips.end(), input.clip.begin(), input.clip.end());
    }
    if (fusion.joint && fusion.mode == FusionMode::PropertyGradient) {
        // A joint function classifies in place of each input's own: a cell is worth sampling
        // where its input reaches the lowest value a region with opacity takes on its axis
        // (an input on no value axis makes no sample visible by itself; label inputs, whose
        // axis takes ids, every cell); gradient axes read gradient magnitudes.
        const JointFunction& joint = *fusion.joint;
        std::vector<bool> labels;
        for (const ResolvedInput& in : out) labels.push_back(in.label);
        joint.validate(out.size(), labels, "fusion.joint");
        for (size_t i = 0; i < out.size(); ++i) {
            ResolvedInput& in = out[i];
            const float u0 = joint.visibleFrom(int(i));
            for (const JointAxis& axis : joint.axes) {
                if (axis.input == int(i) && axis.quantity == JointAxis::Quantity::Gradient) in.needGradientMagnitude = true;
            }
            if (in.label) {
                in.labelVisibleFrom = u0 < HUGE_VALF ? -HUGE_VAL : HUGE_VAL;
            } else {
                in.visibleFrom = std::isfinite(u0) ? double(in.lo) + double(u0) / double(in.invRange) : double(u0);
            }
        }
    }
    return out;
}

} // namespace sparse::pipeline
