// Scenes and studies shared by the renderer tests: closed-form slabs and boxes, and the
// phantom's fusion of MR and PET.
#pragma once

#include "TestUtil.h"

#include <sparse/Scene.h>
#include <sparse/Study.h>

#include <string>
#include <vector>

namespace sparse::test {

/// A float grid named @a name: value @a v on the index box @a box, 1 mm voxels unless given;
/// values from 0 to @a v.
inline Modality boxModality(const openvdb::CoordBBox& box, float v, openvdb::math::Transform::Ptr xform = nullptr,
                            const std::string& name = "box")
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName(name);
    grid->setTransform(xform ? xform : openvdb::math::Transform::createLinearTransform(1.0));
    grid->denseFill(box, v, true);
    Modality m(grid);
    m.setValueRange(0.0, v);
    return m;
}

/// A study of boxModality().
inline Study boxStudy(const openvdb::CoordBBox& box, float v, openvdb::math::Transform::Ptr xform = nullptr)
{
    Study s;
    s.add(boxModality(box, v, xform));
    return s;
}

/// Scene: volume shading, a step transfer function (alpha @a a per mm above value 0.5),
/// orthographic view along +y, no early termination.
inline Scene slabScene(float a, double step)
{
    Scene s = defaultScene();
    s.shading = ShadingModel::Volume;
    ControlPoint lo, hi;
    lo.value = 0.49;
    lo.alpha = 0.0f;
    hi.value = 0.51;
    hi.alpha = a;
    s.classification.kind = ClassificationSpec::Kind::Points;
    s.classification.points = {lo, hi};
    s.camera.eye = openvdb::Vec3d(0, -100, 0);
    s.camera.target = openvdb::Vec3d(0, 0, 0);
    s.camera.up = openvdb::Vec3d(0, 0, 1);
    s.camera.orthographic = true;
    s.camera.orthoHeight = 40.0;
    s.width = s.height = 64;
    s.settings.step = step;
    s.settings.earlyTermination = 1.0f;
    return s;
}

/// The phantom's view of the fusion tests.
inline Scene phantomScene()
{
    Scene s = defaultScene();
    s.width = s.height = 96;
    s.camera.azimuth = 35.0;
    s.camera.elevation = 20.0;
    return s;
}

/// A fusion of the phantom's MR and PET with transfer functions in relative values (so
/// the same function on the common scale classifies PF's fused property alike).
inline FusionSpec mrPet(FusionMode mode, std::vector<float> beta)
{
    FusionSpec f;
    f.mode = mode;
    for (const char* name : {"MR", "PET"}) {
        FusionInput in;
        in.modality = name;
        in.classification.kind = ClassificationSpec::Kind::Points;
        in.classification.relative = true;
        ControlPoint a, b, c;
        a.value = 0.2; a.alpha = 0.0f; a.colour = openvdb::Vec3s(0.9f, 0.7f, 0.6f);
        b.value = 0.5; b.alpha = 0.3f; b.colour = openvdb::Vec3s(0.9f, 0.8f, 0.7f);
        c.value = 1.0; c.alpha = 0.8f; c.colour = openvdb::Vec3s(1.0f, 0.3f, 0.2f);
        in.classification.points = {a, b, c};
        f.inputs.push_back(in);
    }
    f.weights.constant = std::move(beta);
    f.fused = f.inputs[0].classification;
    f.fusedGiven = true;
    return f;
}

/// The monomodal scene of the first input of @a f under phantomScene()'s camera (the same
/// step as the fused render when that input has the finest voxel: the phantom's MR).
inline Scene monomodalScene(const FusionSpec& f)
{
    Scene s = phantomScene();
    s.modality = f.inputs[0].modality;
    s.classification = f.inputs[0].classification;
    return s;
}

/// Weights @a chosen where condition @a cond holds, else @a otherwise: one rule.
inline WeightFunction oneRule(WeightCondition cond, std::vector<float> chosen, std::vector<float> otherwise)
{
    WeightFunction w;
    w.kind = WeightFunction::Kind::Rules;
    WeightRule rule;
    rule.conditions = {cond};
    rule.weights = std::move(chosen);
    w.rules = {rule};
    w.otherwise = std::move(otherwise);
    return w;
}

/// Binary selection of two inputs: (1, 0) where input @a input is above @a above, else (0, 1).
inline WeightFunction selection(int input, double above)
{
    WeightCondition cond;
    cond.input = input;
    cond.above = above;
    return oneRule(cond, {1.0f, 0.0f}, {0.0f, 1.0f});
}

/// Weights @a steep where input @a input's gradient magnitude is above @a threshold, else
/// @a otherwise (the paper's Figure 2: one input's edges replaced).
inline WeightFunction gradientSelection(int input, double threshold, std::vector<float> steep, std::vector<float> otherwise)
{
    WeightCondition cond;
    cond.input = input;
    cond.gradientAbove = threshold;
    return oneRule(cond, std::move(steep), std::move(otherwise));
}

/// A relative transfer function that is transparent below @a step and the constant
/// material @a colour with opacity @a alpha above it (a ramp of 1e-3 between).
inline ClassificationSpec stepFunction(double step, openvdb::Vec3s colour, float alpha)
{
    ClassificationSpec c;
    c.kind = ClassificationSpec::Kind::Points;
    c.relative = true;
    ControlPoint a, b, top;
    a.value = step - 1e-3;
    a.alpha = 0.0f;
    b.value = step;
    top.value = 1.0;
    b.alpha = top.alpha = alpha;
    a.colour = b.colour = top.colour = colour;
    c.points = {a, b, top};
    return c;
}

/// A box of the joint space of @a axes axes, bounded from below on the axes of @a lo (index,
/// value), classified to @a colour with opacity @a alpha (a step function's material).
inline JointRegion jointBox(size_t axes, std::vector<std::pair<size_t, float>> lo, openvdb::Vec3s colour, float alpha)
{
    JointRegion r;
    for (const auto& [a, v] : lo) {
        if (a < axes) r.lo[a] = v;
    }
    r.point.colour = colour;
    r.point.alpha = alpha;
    return r;
}

} // namespace sparse::test
