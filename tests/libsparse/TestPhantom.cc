#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>

using namespace sparse;

namespace {

const PhantomOptions kOpts = [] { PhantomOptions o; o.voxelScale = 2.0; return o; }();

bool isAxisAligned(const openvdb::Mat4d& m)
{
    for (int r = 0; r < 3; ++r) for (int c = 0; c < 3; ++c) {
        if (r != c && std::abs(m(r, c)) > 1e-12) return false;
    }
    return true;
}

/// Every active voxel holds the analytic field at its world-space centre.
template<typename GridT, typename FieldT>
void expectSamplesField(const GridT& grid, const FieldT& field)
{
    size_t checked = 0, wrong = 0;
    for (auto it = grid.cbeginValueOn(); it; ++it) {
        if (!it.isVoxelValue()) continue;
        const openvdb::Vec3d w = grid.transform().indexToWorld(it.getCoord());
        if (std::abs(double(*it) - double(field(w, kOpts))) > 1e-5) ++wrong;
        ++checked;
    }
    EXPECT_GT(checked, 1000u);
    EXPECT_EQ(wrong, 0u);
}

} // namespace

TEST(Phantom, FourModalitiesAtDifferentResolutionsAndOrientations)
{
    const Study s = makePhantom(kOpts);
    ASSERT_EQ(s.names(), (std::vector<std::string>{"CT", "MR", "PET", "labels"}));
    EXPECT_EQ(s.at("CT").kind(), ModalityKind::CT);
    EXPECT_EQ(s.at("CT").units(), "HU");
    EXPECT_EQ(s.at("labels").voxelClass(), VoxelClass::Label);
    EXPECT_NEAR(s.at("CT").voxelSize().x(), 2.5, 1e-12);
    EXPECT_NEAR(s.at("MR").voxelSize().x(), 2.0, 1e-12);
    EXPECT_NEAR(s.at("PET").voxelSize().z(), 5.0, 1e-12);
    EXPECT_NEAR(s.at("labels").voxelSize().y(), 4.0, 1e-12);
    EXPECT_TRUE(isAxisAligned(s.at("CT").indexToWorld()));
    EXPECT_TRUE(isAxisAligned(s.at("labels").indexToWorld()));
    EXPECT_FALSE(isAxisAligned(s.at("MR").indexToWorld()));
    EXPECT_FALSE(isAxisAligned(s.at("PET").indexToWorld()));
}

TEST(Phantom, GridsSampleTheAnalyticFieldsInWorldSpace)
{
    const Study s = makePhantom(kOpts);
    expectSamplesField(*s.at("CT").gridAs<openvdb::FloatGrid>(), phantom::ctValue);
    expectSamplesField(*s.at("MR").gridAs<openvdb::FloatGrid>(), phantom::mrValue);
    expectSamplesField(*s.at("PET").gridAs<openvdb::FloatGrid>(), phantom::petValue);
    expectSamplesField(*s.at("labels").gridAs<openvdb::Int32Grid>(), phantom::labelValue);
}

TEST(Phantom, EmptySpaceIsInactive)
{
    const Study s = makePhantom(kOpts);
    auto ct = s.at("CT").gridAs<openvdb::FloatGrid>();
    EXPECT_EQ(ct->background(), -1000.0f);
    for (auto it = ct->cbeginValueOn(); it; ++it) ASSERT_NE(*it, -1000.0f);
    // The head ellipsoid fills pi/6 of its box; the CT box has a margin around it.
    const openvdb::Coord d = s.at("CT").indexDims();
    const double fraction = double(ct->activeVoxelCount()) / (double(d.x()) * d.y() * d.z());
    EXPECT_GT(fraction, 0.3);
    EXPECT_LT(fraction, 0.55);
    // PET is active in the brain only, so sparser than CT.
    EXPECT_LT(s.at("PET").activeVoxelCount() * 27.0 * 2.5 / 3.0,
              double(s.at("MR").activeVoxelCount()) * 8.0);
}

TEST(Phantom, AnatomyIsConsistentAcrossFields)
{
    const openvdb::Vec3d centre(0, 0, 0), left(30, 0, 0), right(-30, 0, 0), outside(0, 0, 90);
    EXPECT_EQ(phantom::labelValue(left), 1);
    EXPECT_EQ(phantom::labelValue(right), 2);
    EXPECT_EQ(phantom::labelValue(outside), 0);
    EXPECT_EQ(phantom::ctValue(outside), -1000.0f);
    EXPECT_EQ(phantom::mrValue(centre), 190.0f);  // white matter
    // The hot spot peaks in the right frontal lobe, inside label 3.
    const openvdb::Vec3d hot(-25, -40, 20);
    EXPECT_EQ(phantom::labelValue(hot), 3);
    EXPECT_GT(phantom::petValue(hot), 0.8f);
    EXPECT_LT(phantom::petValue(left), 0.2f);
    PhantomOptions bad;
    bad.voxelScale = 0.0;
    EXPECT_THROW(makePhantom(bad), ValueError);
}
