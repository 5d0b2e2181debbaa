// Joint histograms (sparse/JointHistogram.h): counts against a brute-force count on a pair of
// non-aligned grids, label axes, refusals, and the plot with a joint function's regions.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/JointHistogram.h>

#include <openvdb/tools/Interpolation.h>

#include <cmath>

using namespace sparse;

namespace {

/// A: 1 mm voxels, value x + 2y on [0, 15]^3. B: 1.7 mm voxels rotated 20 degrees about z and
/// shifted, value 3z + x on [0, 11]^3 (coarser, so A's voxels are the points). Both scanned
/// boxes are their value boxes.
std::pair<Modality, Modality> pair()
{
    openvdb::initialize();
    auto a = openvdb::FloatGrid::create(0.0f);
    a->setName("A");
    for (int x = 0; x < 16; ++x) for (int y = 0; y < 16; ++y) for (int z = 0; z < 16; ++z) {
        a->tree().setValue(openvdb::Coord(x, y, z), float(x + 2 * y));
    }
    auto b = openvdb::FloatGrid::create(0.0f);
    b->setName("B");
    openvdb::math::Transform::Ptr xb = openvdb::math::Transform::createLinearTransform(1.7);
    xb->postRotate(20.0 * M_PI / 180.0, openvdb::math::Z_AXIS);
    xb->postTranslate(openvdb::Vec3d(3.0, -2.0, 1.5));
    b->setTransform(xb);
    for (int x = 0; x < 12; ++x) for (int y = 0; y < 12; ++y) for (int z = 0; z < 12; ++z) {
        b->tree().setValue(openvdb::Coord(x, y, z), float(3 * z + x));
    }
    Modality ma(a), mb(b);
    ma.setIndexDims(openvdb::Coord(16));
    mb.setIndexDims(openvdb::Coord(12));
    ma.setValueRange(0.0, 45.0);
    mb.setValueRange(0.0, 44.0);
    return {ma, mb};
}

} // namespace

TEST(JointHistogram, CountsEqualABruteForceCountOnNonAlignedGrids)
{
    const auto [a, b] = pair();
    const int bins = 12;
    const JointHistogram h = jointHistogram(a, b, bins, std::make_pair(0.0, 45.0), std::make_pair(0.0, 44.0));
    const JointHistogram serial = jointHistogram(a, b, bins, std::make_pair(0.0, 45.0), std::make_pair(0.0, 44.0), false);
    EXPECT_EQ(h.counts, serial.counts);
    // Brute force: every voxel centre of A in world space, B sampled there through OpenVDB's
    // world-space sampler, kept inside the hull of B's voxel centres.
    std::vector<std::uint64_t> want(size_t(bins) * bins, 0);
    std::uint64_t n = 0;
    const openvdb::FloatGrid& gb = *b.gridAs<openvdb::FloatGrid>();
    openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> sampleB(gb);
    const openvdb::CoordBBox fb = b.fieldOfView();
    for (int x = 0; x < 16; ++x) for (int y = 0; y < 16; ++y) for (int z = 0; z < 16; ++z) {
        const openvdb::Vec3d w = a.grid()->transform().indexToWorld(openvdb::Coord(x, y, z));
        const openvdb::Vec3d q = gb.transform().worldToIndex(w);
        bool inside = true;
        for (int k = 0; k < 3; ++k) inside = inside && q[k] >= fb.min()[k] && q[k] <= fb.max()[k];
        if (!inside) continue;
        const double va = x + 2 * y, vb = sampleB.wsSample(w);
        auto bin = [&](double v, double lo, double hi) { return std::min(bins - 1, std::max(0, int(std::floor((v - lo) / (hi - lo) * bins)))); };
        ++want[size_t(bin(vb, 0.0, 44.0)) * bins + size_t(bin(va, 0.0, 45.0))];
        ++n;
    }
    EXPECT_GT(n, 500u);
    EXPECT_LT(n, 4096u);  // part of A lies outside B
    EXPECT_EQ(h.samples, n);
    EXPECT_EQ(h.counts, want);
    // The other way round gives the transpose (the points are A's voxels either way).
    const JointHistogram t = jointHistogram(b, a, bins, std::make_pair(0.0, 44.0), std::make_pair(0.0, 45.0));
    for (int i = 0; i < bins; ++i) for (int k = 0; k < bins; ++k) EXPECT_EQ(t.at(i, k), h.at(k, i));
}

TEST(JointHistogram, LabelAxesTakeIdsAndBadRequestsAreRefused)
{
    const auto [a, b] = pair();
    openvdb::initialize();
    auto l = openvdb::Int32Grid::create(0);
    l->setName("L");
    for (int x = 0; x < 16; ++x) for (int y = 0; y < 16; ++y) for (int z = 0; z < 16; ++z) {
        l->tree().setValue(openvdb::Coord(x, y, z), x < 8 ? 1 : 3);
    }
    Modality labels(l);
    labels.setIndexDims(openvdb::Coord(16));
    const JointHistogram h = jointHistogram(a, labels, 3);
    EXPECT_TRUE(h.b.label);
    EXPECT_EQ(h.b.lo, 0.0);
    EXPECT_EQ(h.b.hi, 3.0);
    // Ids 0..3 over 3 bins by their centres ((id + 0.5) / 4): id 1 in bin 1, id 3 in bin 2,
    // none in bin 0 (id 0); x < 8 has id 1.
    std::uint64_t ones = 0, threes = 0;
    for (int i = 0; i < 3; ++i) {
        ones += h.at(i, 1);
        threes += h.at(i, 2);
        EXPECT_EQ(h.at(i, 0), 0u);
    }
    EXPECT_EQ(ones, 8u * 16 * 16);
    EXPECT_EQ(threes, 8u * 16 * 16);
    EXPECT_THROW(jointHistogram(a, labels, 3, std::nullopt, std::make_pair(0.0, 1.0)), ValueError);
    EXPECT_THROW(jointHistogram(a, b, 1), ValueError);
    EXPECT_THROW(jointHistogram(a, b, 16, std::make_pair(2.0, 2.0)), ValueError);
    auto far = openvdb::FloatGrid::create(0.0f);
    far->setName("far");
    far->setTransform(openvdb::math::Transform::createLinearTransform(2.0));
    far->transform().postTranslate(openvdb::Vec3d(1000.0, 0.0, 0.0));
    far->tree().setValue(openvdb::Coord(0, 0, 0), 1.0f);
    Modality farAway(far);
    farAway.setIndexDims(openvdb::Coord(4));
    farAway.setValueRange(0.0, 1.0);
    try {
        jointHistogram(a, farAway, 8);
        ADD_FAILURE() << "disjoint modalities accepted";
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("do not overlap"), std::string::npos) << e.what();
    }
}

TEST(JointHistogram, ThePlotShowsCountsAxesAndRegions)
{
    const auto [a, b] = pair();
    const JointHistogram h = jointHistogram(a, b, 64);
    JointFunction joint;
    joint.axes = {JointAxis{0, JointAxis::Quantity::Value}, JointAxis{1, JointAxis::Quantity::Value}};
    JointRegion box;
    box.lo[0] = 0.25f;
    box.hi[0] = 0.75f;
    box.lo[1] = 0.5f;  // unbounded above: to the top of the plot
    box.point.colour = openvdb::Vec3s(0.0f, 0.5f, 0.0f);  // drawn at full brightness: pure green
    joint.regions = {box};
    const int plot = 256;
    const Image img = drawJointHistogram(h, true, plot, &joint, 0, 1);
    const int left = 16, top = 40;
    ASSERT_EQ(img.width(), left + plot + 16);
    ASSERT_EQ(img.height(), top + plot + 56);
    auto green = [&](int x, int y) {
        const openvdb::Vec4s& p = img.rgba(x, y);
        return p[0] < 0.01f && p[1] > 0.99f && p[2] < 0.01f;
    };
    // The box's left edge at a quarter of the plot, from half its height to its top.
    EXPECT_TRUE(green(left + plot / 4, top + plot / 4));
    EXPECT_TRUE(green(left + 3 * plot / 4, top + plot / 3));
    EXPECT_TRUE(green(left + plot / 2, top + plot / 2));   // its bottom edge
    EXPECT_FALSE(green(left + plot / 2, top + 3 * plot / 4));
    // Counts: some bins lit, and the labels written above and below the plot.
    int lit = 0, text = 0;
    for (int y = top; y < top + plot; ++y) for (int x = left; x < left + plot; ++x) lit += img.rgba(x, y)[0] > 0.1f;
    for (int y = 0; y < top; ++y) for (int x = 0; x < img.width(); ++x) text += img.rgba(x, y)[0] > 0.9f;
    EXPECT_GT(lit, 100);
    EXPECT_GT(text, 50);
    // A joint function none of whose axes is b's (a T1 x SPECT function over a T1 x AAL
    // histogram) has no place on b's axis: refused, naming b.
    try {
        drawJointHistogram(h, true, plot, &joint, 0, -1);
        ADD_FAILURE() << "drew a joint function over an axis it does not span";
    } catch (const ValueError& e) {
        EXPECT_NE(std::string(e.what()).find("'" + b.name() + "' is none of the joint function's axes"), std::string::npos) << e.what();
    }
    EXPECT_THROW(drawJointHistogram(h, true, plot, &joint, -1, 1), ValueError);
}
