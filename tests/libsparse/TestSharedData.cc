// Readers checked against real scans in ../shared/data and /usr/share/mricron/templates.
// Expected numbers come from nibabel (tests/scripts/shared_data_expected.py), converted to
// LPS; tests skip, saying so, when a file is absent.
#include "TestUtil.h"

#include <sparse/Registration.h>
#include <sparse/Study.h>
#include <sparse/io/ScanReader.h>

#include <array>

using namespace sparse;
using namespace sparse::io;
namespace fs = std::filesystem;

namespace {

const std::string kMricron = "/usr/share/mricron/templates";

struct Expected
{
    const char* key;
    const char* path;  // absolute, or relative to the shared data folder
    bool label;
    std::array<int, 3> dims;
    std::array<double, 3> voxel;
    std::array<std::array<double, 4>, 3> lps;  // index-to-world rows, LPS mm
    double sum;                               // of all voxels, after scl_slope/scl_inter
};

/// Lets gtest name the case in listings instead of dumping its bytes.
void PrintTo(const Expected& e, std::ostream* os) { *os << e.key; }

const Expected kFiles[] = {
    {"ch2", "/usr/share/mricron/templates/ch2.nii.gz", false, {181, 217, 181}, {1, 1, 1},
     {{{-1, 0, 0, 90}, {0, -1, 0, 125}, {0, 0, 1, -71}}}, 317151210.0},
    {"HarvardOxford_LAS", "/usr/share/mricron/templates/HarvardOxford-cort-maxprob-thr0-1mm.nii.gz",
     true, {182, 218, 182}, {1, 1, 1}, {{{1, 0, 0, -90}, {0, -1, 0, 126}, {0, 0, 1, -72}}}, 32581128.0},
    {"JHU_2mm", "/usr/share/mricron/templates/JHU-WhiteMatter-labels-2mm.nii.gz", true,
     {91, 109, 91}, {2, 2, 2}, {{{-2, 0, 0, 90}, {0, -2, 0, 126}, {0, 0, 2, -72}}}, 420763.0},
    {"SPECT_bigendian", "mni_pet_spect_fmri/spm12_OldNorm_SPECT.nii.gz", false, {91, 109, 91},
     {2, 2, 2}, {{{-2, 0, 0, 90}, {0, -2, 0, 126}, {0, 0, 2, -72}}}, 402133015.0},
    {"PET_slope", "mni_pet_spect_fmri/spm12_OldNorm_PET.nii.gz", false, {91, 109, 91}, {2, 2, 2},
     {{{2, 0, 0, -90}, {0, -2, 0, 126}, {0, 0, 2, -72}}}, 245901.528268},
    {"Neuromorphometrics_1p5mm", "mni_pet_spect_fmri/spm12_labels_Neuromorphometrics.nii.gz", true,
     {121, 145, 121}, {1.5, 1.5, 1.5}, {{{1.5, 0, 0, -90}, {0, -1.5, 0, 126}, {0, 0, 1.5, -72}}},
     48848420.0},
    {"chris_PD_oblique", "chris_mr_mra/chris_PD.nii.gz", false, {191, 256, 54},
     {0.8578751087188721, 0.8593749403953552, 2.3999972343444824},
     {{{-0.857854, 0.005199, -0.008434, 80.831123}, {-0.004684, -0.849813, -0.356777, 131.494125},
       {-0.003753, -0.127733, 2.373315, -30.349937}}}, 125243884.0},
    {"CT_pitch_tilted", "ct_head_pitch/CT_pitch.nii.gz", false, {175, 248, 58},
     {0.8125, 0.8125, 2.3970494270324707},
     {{{-0.8125, 0, 0, 69.020760}, {0, -0.779041, -0.680799, 134.385605},
       {0, -0.230762, 2.298338, -13.568821}}}, 95678796.0},
    {"porcine_CT_ds2", "mridir_porcine_ct_mr/ct_ds2.nii.gz", false, {256, 256, 204},
     {0.78125, 0.78125, 1.25},
     {{{0.78125, 0, 0, -99.804688}, {0, -0.78125, 0, 99.414062}, {0, 0, 1.25, -121.9375}}},
     -10538830275.0},
    {"porcine_MR", "mridir_porcine_ct_mr/mr_T2.nii.gz", false, {512, 512, 94}, {0.5, 0.5, 2.5},
     {{{0.5, 0, 0, -129.25}, {0, -0.5, 0, 144.550003}, {0, 0, 2.5, -129.350006}}}, 4966556201.0},
};

/// The full path of a test file, or empty (after a skip message) if it is absent.
std::string locate(const std::string& rel)
{
    std::string path = rel;
    if (rel[0] != '/') {
        const std::string dir = test::sharedDataDir();
        if (dir.empty()) return "";
        path = dir + "/" + rel;
    }
    std::error_code ec;
    return fs::exists(path, ec) ? path : "";
}

#define LOCATE_OR_SKIP(var, rel)                                                             \
    const std::string var = locate(rel);                                                     \
    if (var.empty()) GTEST_SKIP() << "skipped: " << (rel) << " is absent (install mricron-data " \
                                     "or put ../shared/data beside the clone)"

Modality read(const std::string& path, bool label)
{
    ConversionOptions o;
    if (label) o.kind = ModalityKind::Label;
    return readScan(path, o);
}

double sumOf(const Modality& m)
{
    if (m.voxelClass() == VoxelClass::Label) return test::voxelSum(*m.gridAs<openvdb::Int32Grid>(), m.indexBBox());
    return test::voxelSum(*m.gridAs<openvdb::FloatGrid>(), m.indexBBox());
}

/// World centroid (LPS) of the voxels for which pred(value) holds.
template<typename GridT, typename Pred>
openvdb::Vec3d centroid(const GridT& grid, Pred pred)
{
    openvdb::Vec3d s(0.0);
    double n = 0;
    for (auto it = grid.cbeginValueOn(); it; ++it) {
        if (!it.isVoxelValue() || !pred(*it)) continue;
        s += grid.transform().indexToWorld(it.getCoord());
        n += 1;
    }
    return n > 0 ? s / n : s;
}

} // namespace

class SharedScan : public ::testing::TestWithParam<Expected> {};

TEST_P(SharedScan, GeometryAndVoxelSumMatchNibabel)
{
    const Expected& e = GetParam();
    LOCATE_OR_SKIP(path, e.path);
    const Modality m = read(path, e.label);
    EXPECT_EQ(m.indexDims(), openvdb::Coord(e.dims[0], e.dims[1], e.dims[2]));
    const openvdb::Vec3d vs = m.voxelSize();
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(vs[a], e.voxel[a], 1e-5) << "axis " << a;
    const openvdb::Mat4d a = m.indexToWorld();
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 4; ++c) EXPECT_NEAR(a(r, c), e.lps[r][c], 1e-4) << "row " << r << " col " << c;
    }
    EXPECT_NEAR(sumOf(m), e.sum, std::abs(e.sum) * 1e-7 + 1e-3);
    EXPECT_EQ(m.voxelClass(), e.label ? VoxelClass::Label : VoxelClass::Scalar);
}

INSTANTIATE_TEST_SUITE_P(Real, SharedScan, ::testing::ValuesIn(kFiles),
                         [](const auto& info) { return std::string(info.param.key); });

TEST(SharedData, MniGroupSharesOneWorldFrame)
{
    // MNI (RAS) point -> expected voxel in each file, from the files' own sforms. LPS flips x, y.
    struct Case { const char* path; openvdb::Vec3d ras; openvdb::Coord ijk; };
    const Case cases[] = {
        {"/usr/share/mricron/templates/ch2.nii.gz", {0, 0, 0}, {90, 125, 71}},
        {"/usr/share/mricron/templates/HarvardOxford-cort-maxprob-thr0-1mm.nii.gz", {0, 0, 0}, {90, 126, 72}},
        {"/usr/share/mricron/templates/HarvardOxford-cort-maxprob-thr0-1mm.nii.gz", {-40, 20, 10}, {130, 146, 82}},
        {"/usr/share/mricron/templates/JHU-WhiteMatter-labels-2mm.nii.gz", {-40, 20, 10}, {25, 73, 41}},
        {"mni_pet_spect_fmri/spm12_OldNorm_SPECT.nii.gz", {-40, 20, 10}, {25, 73, 41}},
        {"mni_pet_spect_fmri/spm12_OldNorm_PET.nii.gz", {-40, 20, 10}, {65, 73, 41}},
        {"mni_pet_spect_fmri/spm12_labels_Neuromorphometrics.nii.gz", {-39, 21, 9}, {86, 98, 54}},
        {"mni_pet_spect_fmri/spm12_labels_Neuromorphometrics.nii.gz", {0, 0, 0}, {60, 84, 48}},
    };
    for (const Case& c : cases) {
        LOCATE_OR_SKIP(path, c.path);
        const Modality m = read(path, false);
        const openvdb::Vec3d lps(-c.ras.x(), -c.ras.y(), c.ras.z());
        const openvdb::Vec3d ijk = m.grid()->transform().worldToIndex(lps);
        for (int a = 0; a < 3; ++a) EXPECT_NEAR(ijk[a], c.ijk[a], 1e-4) << c.path << " axis " << a;
    }
}

TEST(SharedData, MniGroupAnatomyAgrees)
{
    LOCATE_OR_SKIP(aalPath, kMricron + "/aal.nii.gz");
    LOCATE_OR_SKIP(betPath, kMricron + "/ch2bet.nii.gz");
    LOCATE_OR_SKIP(spectPath, "mni_pet_spect_fmri/spm12_OldNorm_SPECT.nii.gz");
    LOCATE_OR_SKIP(petPath, "mni_pet_spect_fmri/spm12_OldNorm_PET.nii.gz");
    LOCATE_OR_SKIP(nmPath, "mni_pet_spect_fmri/spm12_labels_Neuromorphometrics.nii.gz");
    // AAL label 1 is Precentral_L, 2 Precentral_R: the patient's left is +x in LPS.
    const Modality aal = read(aalPath, true);
    const auto aalGrid = aal.gridAs<openvdb::Int32Grid>();
    EXPECT_GT(centroid(*aalGrid, [](int v) { return v == 1; }).x(), 20.0);
    EXPECT_LT(centroid(*aalGrid, [](int v) { return v == 2; }).x(), -20.0);
    // The brain sits in the same place in files of 1, 1.5 and 2 mm, LAS and RAS.
    const openvdb::Vec3d ref = centroid(*aalGrid, [](int v) { return v > 0; });
    auto brainCentroid = [](const Modality& m, float threshold) {
        return centroid(*m.gridAs<openvdb::FloatGrid>(), [&](float v) { return v > threshold; });
    };
    const openvdb::Vec3d bet = brainCentroid(read(betPath, false), 0.0f);
    const openvdb::Vec3d spect = brainCentroid(read(spectPath, false), 0.3f * 1929.0f);
    const openvdb::Vec3d pet = brainCentroid(read(petPath, false), 0.3f);
    const openvdb::Vec3d nm = centroid(*read(nmPath, true).gridAs<openvdb::Int32Grid>(), [](int v) { return v > 0; });
    for (const auto& [name, c] : {std::pair{"ch2bet", bet}, {"SPECT", spect}, {"PET", pet}, {"Neuromorphometrics", nm}}) {
        // Thresholded functional templates leave out some low-uptake brain, which moves their
        // centroid by up to ~9 mm (PET); a flipped or misplaced axis moves it by far more.
        EXPECT_LT((c - ref).length(), 12.0) << name << " brain centroid " << c << " vs AAL " << ref;
    }
}

TEST(SharedData, PorcineMrRegistersOntoTheCt)
{
    LOCATE_OR_SKIP(ctPath, "mridir_porcine_ct_mr/ct_ds2.nii.gz");
    LOCATE_OR_SKIP(mrPath, "mridir_porcine_ct_mr/mr_T2.nii.gz");
    LOCATE_OR_SKIP(matPath, "mridir_porcine_ct_mr/T_mrworld_to_ctworld.txt");
    const openvdb::Mat4d ras = readMatrixFile(matPath);
    EXPECT_NEAR(ras(0, 0), -0.99726490, 1e-9);
    EXPECT_NEAR(ras(2, 3), -17.29973141, 1e-9);
    ConversionOptions o;
    o.background = -1024;
    o.tolerance = 300;
    o.window = std::make_pair(-1024.0, 3071.0);
    const Modality ct = readScan(ctPath, o);
    ConversionOptions mrOptions;
    mrOptions.tolerance = 200;  // T2 noise floor: below ~200 is air and background
    Modality mr = readScan(mrPath, mrOptions);
    const openvdb::Mat4d before = mr.indexToWorld();
    mr.applyRegistration(toLps(ras, WorldFrame::RAS));
    // The composed transform is T @ A_mr in RAS, i.e. F T F F A = F T A in LPS.
    openvdb::Mat4d flip = openvdb::Mat4d::identity();
    flip(0, 0) = flip(1, 1) = -1.0;
    const openvdb::Mat4d expected = flip * ras * (flip * before);
    EXPECT_TRUE(mr.indexToWorld().eq(expected, 1e-9));
    // The phantom lay rotated ~178 deg between the scans: the overlap of the active tissue
    // improves markedly once registered.
    Modality unregistered = readScan(mrPath, mrOptions);
    const Overlap after = computeOverlap(mr, ct);
    const Overlap raw = computeOverlap(unregistered, ct);
    EXPECT_GT(after.activeOnActiveA, 0.8) << "registered MR tissue on CT tissue";
    EXPECT_GT(after.activeOnActiveA, raw.activeOnActiveA + 0.1);
}
