#include "Sheets.h"

#include <sparse/Sampling.h>

#include <algorithm>

namespace sparse::splat::detail {

// --- footprints ---------------------------------------------------------------------

LatticeKernel::LatticeKernel(const openvdb::Mat3d& a, const Camera& camera, double s) : sigma(s)
{
    // M = R A: the index axes in camera space (rows of R: right, up, forward).
    const openvdb::Vec3d rows[3] = {camera.right(), camera.up(), camera.forward()};
    double m[3][3];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) m[r][c] = rows[r].dot(openvdb::Vec3d(a(0, c), a(1, c), a(2, c)));
    double cov[3][3];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) cov[r][c] = s * s * (m[r][0] * m[c][0] + m[r][1] * m[c][1] + m[r][2] * m[c][2]);
    szz = cov[2][2];
    mx = cov[0][2] / szz;
    my = cov[1][2] / szz;
    cxx = cov[0][0] - cov[0][2] * cov[0][2] / szz;
    cxy = cov[0][1] - cov[0][2] * cov[1][2] / szz;
    cyy = cov[1][1] - cov[1][2] * cov[1][2] / szz;
    zReach = kCut * std::sqrt(szz);
    peak = std::pow(2.0 * M_PI * s * s, -1.5);
}

SheetFootprint::SheetFootprint(const LatticeKernel& k, double depth, double s, double lowpass) : z(depth), scale(s)
{
    // Screen y points down: the cross term changes sign.
    const double ax = s * s * k.cxx, bxy = -s * s * k.cxy, cy = s * s * k.cyy;
    const double l2 = lowpass * lowpass;
    const double fx = ax + l2, fxy = bxy, fy = cy + l2;
    const double det = fx * fy - fxy * fxy, det0 = ax * cy - bxy * bxy;
    qxx = float(fy / det);
    qxy = float(-fxy / det);
    qyy = float(fx / det);
    ixx = float(fx);
    iyy = float(fy);
    sx = float(std::sqrt(fx));
    sy = float(std::sqrt(fy));
    const double d0 = std::max(det0, 1e-300);
    rxx = float(cy / d0);
    rxy = float(-bxy / d0);
    ryy = float(ax / d0);
    amp = float(k.peak * std::sqrt(d0 / det));
}

void SplatFrame::setCamera(const Camera& c)
{
    camera = c;
    focal = c.projection() == Camera::Projection::Orthographic ? c.height() / c.orthoHeight()
                                                                : c.height() / (2.0 * std::tan(0.5 * c.fovDeg() * M_PI / 180.0));
}

// --- voxel records --------------------------------------------------------------------

void buildLeafRecords(const SplatFrame& f, size_t leafIndex, LeafRecords& out)
{
    std::vector<pipeline::ChannelReader> readers;
    for (const SplatInput& in : f.inputs) readers.emplace_back(in);
    const openvdb::Coord origin = f.leaves[leafIndex].origin;
    const openvdb::BoolTree::LeafNodeType* mask = f.mask ? f.mask->probeConstLeaf(origin) : nullptr;
    std::vector<float> rec(static_cast<size_t>(f.recordStride), 0.0f);
    float* ids = rec.data() + 3;
    float* ch = ids + f.labels;
    ch[0] = 1.0f;  // the weight
    const Camera& cam = f.camera;
    out.data.clear();
    for (int n = 0; n < 512; ++n) {
        if (mask && !mask->isValueOn(openvdb::Index(n))) continue;
        const openvdb::Coord c = origin.offsetBy(n >> 6, (n >> 3) & 7, n & 7);
        const openvdb::Vec3d pw = apply(f.refIndexToWorld, c.asVec3d());
        for (size_t i = 0; i < f.inputs.size(); ++i) {
            const SplatInput& in = f.inputs[i];
            if (!in.readable) {
                std::fill(ch + in.channel, ch + in.channel + channelCount(in.source), 0.0f);
                if (in.labelSlot >= 0) ids[in.labelSlot] = float(in.res->labelBackground);
                continue;
            }
            readers[i].gather(c, pw, f.channelBackground.data() + in.channel, ch + in.channel,
                              in.labelSlot >= 0 ? ids + in.labelSlot : nullptr);
        }
        const int last = f.dataChannel > 0 ? f.dataChannel : f.channels;
        bool any = std::any_of(ch + 1, ch + last, [](float v) { return v != 0.0f; });
        for (size_t i = 0; i < f.inputs.size() && !any; ++i) {
            const SplatInput& in = f.inputs[i];
            if (in.labelSlot >= 0 && int(ids[in.labelSlot]) != in.res->labelBackground) any = true;
        }
        // Projections (one input, the reference): where its voxels are active.
        if (f.dataChannel > 0) ch[f.dataChannel] = readers[0].active(c) ? 1.0f : 0.0f;
        // Inside the mask every voxel is splatted, data or not, so that the weights sum to
        // the kernel's whole lattice sum wherever a sample can be visible.
        if (!any && !mask) continue;
        const openvdb::Vec3d d = pw - cam.eye();
        rec[0] = float(d.dot(cam.right()));
        rec[1] = float(d.dot(cam.up()));
        rec[2] = float(d.dot(cam.forward()));
        out.data.insert(out.data.end(), rec.begin(), rec.end());
    }
}

} // namespace sparse::splat::detail
