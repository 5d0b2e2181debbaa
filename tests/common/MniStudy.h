// The real scans the renderers' own tests compare on: Colin27 T1 + AAL (Debian mricron-data)
// and the SPM SPECT template (../shared/data), with their fusion; and image comparisons.
#pragma once

#include "TestUtil.h"

#include <sparse/Renderer.h>
#include <sparse/Scene.h>
#include <sparse/Study.h>
#include <sparse/io/ScanReader.h>

#include <cmath>
#include <filesystem>
#include <string>

namespace sparse::test {

/// PSNR of the premultiplied RGB of @a a against @a b (both in [0, 1]).
inline double psnr(const Image& a, const Image& b)
{
    double se = 0.0;
    for (int y = 0; y < a.height(); ++y) {
        for (int x = 0; x < a.width(); ++x) {
            for (int c = 0; c < 3; ++c) {
                const double d = double(a.rgba(x, y)[c]) - double(b.rgba(x, y)[c]);
                se += d * d;
            }
        }
    }
    const double mse = se / (3.0 * a.width() * a.height());
    return mse > 0.0 ? 10.0 * std::log10(1.0 / mse) : HUGE_VAL;
}

inline Image renderWith(const std::string& renderer, const Study& study, Scene scene, double step, bool threaded = true)
{
    scene.renderer = renderer;
    scene.settings.step = step;
    const auto r = makeRenderer(renderer);
    r->setThreaded(threaded);
    return r->render(study, scene);
}

/// Colin27 T1 + AAL (mricron-data) + the SPM SPECT (../shared/data), or an empty study.
inline const Study& mniStudy()
{
    static const Study study = [] {
        Study s;
        const std::string t = "/usr/share/mricron/templates";
        const std::string dir = test::sharedDataDir();
        const std::string spect = dir + "/mni_pet_spect_fmri/spm12_OldNorm_SPECT.nii.gz";
        if (dir.empty() || !std::filesystem::exists(spect) || !std::filesystem::exists(t + "/ch2.nii.gz") || !std::filesystem::exists(t + "/aal.nii.gz")) return s;
        openvdb::initialize();
        auto read = [](const std::string& path, const char* name, ModalityKind kind) {
            io::ConversionOptions o;
            o.name = name;
            o.kind = kind;
            return io::readScan(path, o);
        };
        s.add(read(t + "/ch2.nii.gz", "T1", ModalityKind::MR));
        s.add(read(t + "/aal.nii.gz", "AAL", ModalityKind::Label));
        s.add(read(spect, "SPECT", ModalityKind::SPECT));
        return s;
    }();
    return study;
}

inline FusionSpec mniFusion(FusionMode mode)
{
    FusionSpec f;
    f.mode = mode;
    const char* names[] = {"T1", "AAL", "SPECT"};
    const char* presets[] = {"mr-skin", "", "hot-metal"};
    for (int i = 0; i < 3; ++i) {
        FusionInput in;
        in.modality = names[i];
        in.classification.preset = presets[i];
        f.inputs.push_back(in);
    }
    f.weights.constant = {1.0f / 3.0f, 1.0f / 3.0f, 1.0f / 3.0f};
    if (mode == FusionMode::Property) {
        f.fused.preset = "mr-skin";
        f.fusedGiven = true;
    }
    return f;
}

} // namespace sparse::test
