#include <sparse/Classifier.h>

#include <sparse/Exceptions.h>

namespace sparse {

ColourChannel parseColourChannel(const std::string& name)
{
    if (name == "luminance") return ColourChannel::Luminance;
    if (name == "red") return ColourChannel::Red;
    if (name == "green") return ColourChannel::Green;
    if (name == "blue") return ColourChannel::Blue;
    throw ValueError("colour channel: expected one of luminance, red, green, blue, got '" + name + "'");
}

Classifier resolveClassifier(const ClassificationSpec& spec, const ClassifiedGrid& grid)
{
    Classifier c;
    const double lo = grid.lo, hi = grid.hi;
    if (grid.voxelClass == VoxelClass::Colour) {
        throw ValueError("grid '" + grid.name + "' holds colours (RGB): classify it by its luminance or one channel");
    }
    if (grid.voxelClass == VoxelClass::Label) {
        if (spec.kind != ClassificationSpec::Kind::Labels && !(spec.kind == ClassificationSpec::Kind::Preset && spec.preset.empty())) {
            throw ValueError("modality '" + grid.name + "' is a label volume: its transfer function must be a label table (labels/palette)");
        }
        c.kind = Classifier::Kind::Labels;
        c.labels = spec.labelsGiven ? spec.labels : LabelTable::palette(1023, 0.5f);
        return c;
    }
    if (spec.kind == ClassificationSpec::Kind::Labels) {
        throw ValueError("modality '" + grid.name + "' is not a label volume: a label table cannot classify it");
    }
    auto place = [&](std::vector<ControlPoint> pts) {
        if (spec.relative) for (auto& p : pts) p.value = lo + p.value * (hi - lo);
        return pts;
    };
    switch (spec.kind) {
    case ClassificationSpec::Kind::Preset: {
        std::string name = spec.preset;
        if (name.empty()) name = grid.kind == ModalityKind::CT ? "ct-bone" : grid.kind == ModalityKind::MR ? "mr-skin" : "grey";
        // CT presets are in HU; the others sit on the robust range, which outliers do not spoil.
        const bool robust = grid.robustHi > grid.robustLo;
        c.tf1 = makePreset(name, robust ? grid.robustLo : lo, robust ? grid.robustHi : hi);
        break;
    }
    case ClassificationSpec::Kind::Points:
        c.tf1 = TransferFunction1D(place(spec.points));
        break;
    case ClassificationSpec::Kind::Function2D: {
        std::vector<TransferFunction1D> fs;
        for (const auto& pts : spec.levelPoints) fs.emplace_back(place(pts));
        c.kind = Classifier::Kind::Function2D;
        c.tf2 = TransferFunction2D(spec.gradientLevels, fs);
        break;
    }
    case ClassificationSpec::Kind::Labels:
        break;
    }
    return c;
}

Classifier resolveClassifier(const ClassificationSpec& spec, const Modality& m)
{
    ClassifiedGrid g;
    g.name = m.name();
    // Colour grids are classified on a channel (or the luminance) within their value range.
    g.voxelClass = m.voxelClass() == VoxelClass::Colour ? VoxelClass::Scalar : m.voxelClass();
    g.kind = m.kind();
    std::tie(g.lo, g.hi) = m.valueRange();
    if (m.voxelClass() == VoxelClass::Scalar) std::tie(g.robustLo, g.robustHi) = m.robustRange();
    Classifier c = resolveClassifier(spec, g);
    c.channel = spec.channel;
    return c;
}

} // namespace sparse
