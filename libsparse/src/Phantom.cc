#include "DenseScan.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cmath>

namespace sparse {

void PhantomOptions::validate() const
{
    if (!(voxelScale > 0.0) || !std::isfinite(voxelScale)) {
        throw ValueError("phantom voxel scale must be a positive number, got " + std::to_string(voxelScale));
    }
}

namespace phantom {

namespace {

const openvdb::Vec3d kAxes(70.0, 85.0, 75.0);
// Right frontal lobe: right is -x and anterior is -y in LPS.
const openvdb::Vec3d kHotSpot(-25.0, -40.0, 20.0);
const double kHotSigma = 8.0;

} // namespace

openvdb::Vec3d headSemiAxes() { return kAxes; }

namespace {

enum class Tissue { Air, Skin, Bone, Csf, Grey, White };

/// Normalised ellipsoidal radius: 1 on the skin surface.
double radius(const openvdb::Vec3d& w, const PhantomOptions& o)
{
    const openvdb::Vec3d d = w - o.centre;
    return std::sqrt(openvdb::math::Pow2(d.x() / kAxes.x()) + openvdb::math::Pow2(d.y() / kAxes.y())
                     + openvdb::math::Pow2(d.z() / kAxes.z()));
}

Tissue tissue(const openvdb::Vec3d& w, const PhantomOptions& o)
{
    const double r = radius(w, o);
    if (r > 1.0) return Tissue::Air;
    if (r > 0.93) return Tissue::Skin;
    if (r > 0.84) return Tissue::Bone;
    if (r > 0.80) return Tissue::Csf;
    if (r > 0.65) return Tissue::Grey;
    return Tissue::White;
}

bool inBrain(Tissue t) { return t == Tissue::Grey || t == Tissue::White; }

} // namespace

float ctValue(const openvdb::Vec3d& w, const PhantomOptions& o)
{
    switch (tissue(w, o)) {
    case Tissue::Air: return -1000.0f;
    case Tissue::Skin: return 40.0f;
    case Tissue::Bone: return 1200.0f;
    case Tissue::Csf: return 10.0f;
    case Tissue::Grey: case Tissue::White: return 35.0f;
    }
    return 0.0f;
}

float mrValue(const openvdb::Vec3d& w, const PhantomOptions& o)
{
    switch (tissue(w, o)) {
    case Tissue::Air: return 0.0f;
    case Tissue::Skin: return 140.0f;
    case Tissue::Bone: return 20.0f;
    case Tissue::Csf: return 30.0f;
    case Tissue::Grey: return 110.0f;
    case Tissue::White: return 190.0f;
    }
    return 0.0f;
}

float petValue(const openvdb::Vec3d& w, const PhantomOptions& o)
{
    const Tissue t = tissue(w, o);
    if (!inBrain(t)) return 0.0f;
    const double d2 = (w - (o.centre + kHotSpot)).lengthSqr();
    const double hot = std::exp(-0.5 * d2 / (kHotSigma * kHotSigma));
    return float((t == Tissue::Grey ? 0.2 : 0.1) + 0.8 * hot);
}

int labelValue(const openvdb::Vec3d& w, const PhantomOptions& o)
{
    if (!inBrain(tissue(w, o))) return 0;
    if ((w - (o.centre + kHotSpot)).length() <= 1.5 * kHotSigma) return 3;
    return w.x() >= o.centre.x() ? 1 : 2;  // +x is the patient's left in LPS
}

} // namespace phantom

namespace {

openvdb::Mat3d rotation(const openvdb::Vec3d& axis, double degrees)
{
    return openvdb::math::rotation<openvdb::Mat3d>(axis, degrees * M_PI / 180.0);
}

/// Sample @a field on a grid with voxel size @a voxel, rotated by @a rot about the centre,
/// covering the head, and convert it like a scan.
template<typename FieldT>
Modality sampleModality(const std::string& name, ModalityKind kind, const openvdb::Vec3d& voxel,
                        const openvdb::Mat3d& rot, double background, const FieldT& field,
                        const PhantomOptions& o)
{
    // Bound the head's box (5% margin) in the rotated frame.
    const openvdb::Vec3d half = 1.05 * phantom::headSemiAxes();
    openvdb::Vec3d lo(1e30), hi(-1e30);
    for (int corner = 0; corner < 8; ++corner) {
        const openvdb::Vec3d d((corner & 1) ? half.x() : -half.x(), (corner & 2) ? half.y() : -half.y(),
                               (corner & 4) ? half.z() : -half.z());
        const openvdb::Vec3d local = rot.transpose() * d;
        lo = openvdb::math::minComponent(lo, local);
        hi = openvdb::math::maxComponent(hi, local);
    }
    io::detail::DenseScan scan;
    scan.source = "phantom";
    for (int i = 0; i < 3; ++i) scan.dims[i] = int(std::ceil((hi[i] - lo[i]) / voxel[i])) + 1;
    // world = centre + rot * (diag(voxel) * ijk + lo)
    openvdb::Mat4d m = openvdb::Mat4d::identity();
    const openvdb::Vec3d t = o.centre + rot * lo;
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) m(r, c) = rot(r, c) * voxel[c];
        m(r, 3) = t[r];
    }
    scan.indexToWorld = m;
    scan.values.resize(scan.voxelCount());
    const int nx = scan.dims.x(), ny = scan.dims.y();
    tbb::parallel_for(tbb::blocked_range<int>(0, scan.dims.z()), [&](const tbb::blocked_range<int>& r) {
        for (int k = r.begin(); k != r.end(); ++k) {
            for (int j = 0; j < ny; ++j) {
                for (int i = 0; i < nx; ++i) {
                    const openvdb::Vec4d w = m * openvdb::Vec4d(i, j, k, 1.0);
                    scan.values[(size_t(k) * ny + j) * nx + i] =
                        float(field(openvdb::Vec3d(w.x(), w.y(), w.z()), o));
                }
            }
        }
    });
    io::ConversionOptions conv;
    conv.name = name;
    conv.kind = kind;
    conv.background = background;
    Modality modality = io::detail::buildModality(scan, conv);
    modality.setSourceFile("sparse phantom");
    return modality;
}

} // namespace

Study makePhantom(const PhantomOptions& o)
{
    o.validate();
    const double s = o.voxelScale;
    const openvdb::Mat3d identity = openvdb::Mat3d::identity();
    Study study;
    Modality ct = sampleModality("CT", ModalityKind::CT, openvdb::Vec3d(1.25 * s), identity, -1000.0,
                                 phantom::ctValue, o);
    ct.setUnits("HU");
    study.add(ct);
    study.add(sampleModality("MR", ModalityKind::MR, openvdb::Vec3d(1.0 * s),
                             rotation(openvdb::Vec3d(0, 0, 1), 12.0) * rotation(openvdb::Vec3d(1, 0, 0), 6.0),
                             0.0, phantom::mrValue, o));
    study.add(sampleModality("PET", ModalityKind::PET, openvdb::Vec3d(3.0 * s, 3.0 * s, 2.5 * s),
                             rotation(openvdb::Vec3d(0, 1, 0), 20.0), 0.0, phantom::petValue, o));
    study.add(sampleModality("labels", ModalityKind::Label, openvdb::Vec3d(2.0 * s), identity, 0.0,
                             phantom::labelValue, o));
    return study;
}

} // namespace sparse
