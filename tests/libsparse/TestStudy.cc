#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/Phantom.h>
#include <sparse/Study.h>

#include <fstream>
#include <set>

using namespace sparse;
namespace fs = std::filesystem;

namespace {

Modality scalar(const std::string& name, float value, const openvdb::Vec3d& offset = {0, 0, 0})
{
    openvdb::initialize();
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName(name);
    auto xform = openvdb::math::Transform::createLinearTransform(1.0);
    xform->postTranslate(offset);
    grid->setTransform(xform);
    grid->fill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(9)), value, true);
    Modality m(grid);
    m.setIndexDims(openvdb::Coord(10));
    return m;
}

/// Metadata whose serialisation fails after it has begun: a write that breaks half-way.
class FailingMetadata : public openvdb::Metadata
{
public:
    openvdb::Name typeName() const override { return "sparse_test_failing"; }
    openvdb::Metadata::Ptr copy() const override { return std::make_shared<FailingMetadata>(); }
    void copy(const openvdb::Metadata&) override {}
    std::string str() const override { return "fails"; }
    bool asBool() const override { return true; }
    openvdb::Index32 size() const override { return 4; }

protected:
    void readValue(std::istream&, openvdb::Index32) override {}
    void writeValue(std::ostream& os) const override
    {
        os.write("half", 2);
        throw std::runtime_error("the disk went away");
    }
};

const PhantomOptions kSmall = [] { PhantomOptions o; o.voxelScale = 3.0; return o; }();

/// The names of the files in @a dir.
std::set<std::string> fileNames(const fs::path& dir)
{
    std::set<std::string> names;
    for (const auto& entry : fs::directory_iterator(dir)) names.insert(entry.path().filename().string());
    return names;
}

/// A study of one modality "a" (value 1) saved at @a path, hard-linked at @a link.
void saveLinkedStudy(const std::string& path, const std::string& link)
{
    Study s;
    s.add(scalar("a", 1));
    s.save(path);
    fs::create_hard_link(path, link);
}

/// Voxel (1, 1, 1) of modality @a name of @a s.
float valueOf(const Study& s, const std::string& name)
{
    return s.at(name).gridAs<openvdb::FloatGrid>()->tree().getValue(openvdb::Coord(1));
}

} // namespace

TEST(Study, AddReplaceRemoveKeepOrder)
{
    Study s;
    s.add(scalar("b", 1));
    s.add(scalar("a", 2));
    s.add(scalar("c", 3));
    EXPECT_EQ(s.names(), (std::vector<std::string>{"b", "a", "c"}));
    EXPECT_THROW(s.add(scalar("a", 9)), ValueError);
    s.replace(scalar("a", 5));
    EXPECT_EQ(s.names(), (std::vector<std::string>{"b", "a", "c"}));
    EXPECT_EQ(s.at("a").gridAs<openvdb::FloatGrid>()->tree().getValue(openvdb::Coord(1)), 5.0f);
    EXPECT_THROW(s.replace(scalar("zz", 1)), KeyError);
    s.remove("b");
    EXPECT_EQ(s.names(), (std::vector<std::string>{"a", "c"}));
    try {
        s.remove("nope");
        FAIL();
    } catch (const KeyError& e) {
        EXPECT_NE(std::string(e.what()).find("a, c"), std::string::npos) << e.what();
    }
}

TEST(Study, SaveLoadIsIdentical)
{
    test::TempDir dir;
    const Study study = makePhantom(kSmall);
    const std::string path = dir.file("phantom.vdb");
    study.save(path);
    const Study back = Study::load(path);
    ASSERT_EQ(back.names(), study.names());
    for (size_t i = 0; i < study.size(); ++i) {
        const Modality& a = study[i];
        const Modality& b = back[i];
        EXPECT_EQ(a.grid()->type(), b.grid()->type());
        EXPECT_EQ(a.kind(), b.kind());
        EXPECT_EQ(a.units(), b.units());
        EXPECT_EQ(a.sourceFile(), b.sourceFile());
        EXPECT_EQ(a.valueRange(), b.valueRange());
        EXPECT_EQ(a.indexDims(), b.indexDims());
        EXPECT_TRUE(a.indexToWorld().eq(b.indexToWorld(), 0.0));
        EXPECT_TRUE(a.registration().eq(b.registration(), 0.0));
        // Every metadata entry survives, not only those with accessors.
        for (auto it = a.grid()->beginMeta(); it != a.grid()->endMeta(); ++it) {
            auto other = (*b.grid())[it->first];
            ASSERT_TRUE(other) << "metadata '" << it->first << "' lost";
            EXPECT_EQ(other->str(), it->second->str()) << it->first;
        }
        if (a.voxelClass() == VoxelClass::Label) {
            test::expectGridsEqual(*a.gridAs<openvdb::Int32Grid>(), *b.gridAs<openvdb::Int32Grid>());
        } else {
            test::expectGridsEqual(*a.gridAs<openvdb::FloatGrid>(), *b.gridAs<openvdb::FloatGrid>());
        }
    }
    // Only the study file is left in the folder: no temporary files.
    size_t files = 0;
    for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir.path())) ++files;
    EXPECT_EQ(files, 1u);
}

TEST(Study, HalfFloatStorageShrinksTheFile)
{
    // Noisy values (as in a real scan) so that compression does not hide the storage type.
    test::TempDir dir;
    auto grid = openvdb::FloatGrid::create(0.0f);
    grid->setName("noise");
    grid->denseFill(openvdb::CoordBBox(openvdb::Coord(0), openvdb::Coord(63)), 1.0f, true);
    Modality noisy(grid);
    unsigned state = 12345;
    for (auto it = grid->beginValueOn(); it; ++it) {
        state = state * 1664525u + 1013904223u;
        it.setValue(float(state >> 8) / float(1 << 24) * 1000.0f);
    }
    Study full;
    full.add(noisy);
    full.save(dir.file("full.vdb"));
    Study half;
    half.add(Modality(grid->deepCopyGrid()));
    half[0].grid()->setSaveFloatAsHalf(true);
    half.save(dir.file("half.vdb"));
    EXPECT_LT(fs::file_size(dir.file("half.vdb")), 0.75 * fs::file_size(dir.file("full.vdb")));
    const Study back = Study::load(dir.file("half.vdb"));
    EXPECT_TRUE(back[0].grid()->saveFloatAsHalf());
    auto acc = back[0].gridAs<openvdb::FloatGrid>()->getConstAccessor();
    float worst = 0.0f;
    for (auto it = grid->cbeginValueOn(); it; ++it) {
        worst = std::max(worst, std::abs(acc.getValue(it.getCoord()) - *it) / std::max(1.0f, std::abs(*it)));
    }
    EXPECT_LT(worst, 1e-3f);  // half precision: 11 significant bits
}

TEST(Study, SaveRefusesToOverwriteWithoutPermission)
{
    test::TempDir dir;
    const std::string path = dir.file("s.vdb");
    Study s;
    s.add(scalar("a", 1));
    s.save(path);
    EXPECT_THROW(s.save(path), IoError);
    s.add(scalar("b", 2));
    s.save(path, /*overwrite=*/true);
    EXPECT_EQ(Study::load(path).size(), 2u);
    EXPECT_THROW(Study().save(dir.file("empty.vdb")), ValueError);
    EXPECT_FALSE(fs::exists(dir.file("empty.vdb")));
}

TEST(Study, SaveFailureLeavesNothingBehind)
{
    // A write that breaks half-way over an existing study: the old study and a hard link to
    // it are whole (still the one file), and no temporary is left beside them.
    test::TempDir dir;
    const std::string path = dir.file("s.vdb"), keep = dir.file("keep.vdb");
    saveLinkedStudy(path, keep);
    const auto before = fs::file_size(path);

    // The second grid's metadata breaks the write after the first grid is out.
    Study broken;
    broken.add(scalar("a", 2));
    Modality b = scalar("b", 3);
    b.grid()->insertMeta("breaks", FailingMetadata());
    broken.add(b);
    EXPECT_THROW(broken.save(path, true), IoError);
    for (const std::string& p : {path, keep}) {
        SCOPED_TRACE(p);
        EXPECT_EQ(fs::file_size(p), before);
        const Study reread = Study::load(p);
        ASSERT_EQ(reread.size(), 1u);
        EXPECT_EQ(valueOf(reread, "a"), 1.0f);
    }
    EXPECT_EQ(fs::hard_link_count(path), 2u);
    EXPECT_EQ(fileNames(dir.path()), (std::set<std::string>{"keep.vdb", "s.vdb"})) << "left behind";
    // A directory that does not exist: nothing written anywhere.
    EXPECT_THROW(broken.save("/nonexistent-dir/x/s.vdb"), IoError);
}

TEST(Study, OverwriteReplacesTheNameNotTheFile)
{
    // A save writes a new file and renames it over the old name: a hard link to the old file
    // still reads the old study, byte for byte, and no temporary stays beside either.
    test::TempDir dir;
    const std::string path = dir.file("s.vdb"), keep = dir.file("keep.vdb");
    saveLinkedStudy(path, keep);
    const auto bytes = [](const std::string& p) {
        std::ifstream in(p, std::ios::binary);
        return std::string(std::istreambuf_iterator<char>(in), {});
    };
    const std::string before = bytes(keep);
    Study second;
    second.add(scalar("b", 2));
    second.add(scalar("c", 3));
    second.save(path, true);
    EXPECT_EQ(bytes(keep), before);
    const Study old = Study::load(keep), now = Study::load(path);
    ASSERT_EQ(old.size(), 1u);
    EXPECT_EQ(valueOf(old, "a"), 1.0f);
    ASSERT_EQ(now.size(), 2u);
    EXPECT_EQ(valueOf(now, "c"), 3.0f);
    EXPECT_EQ(fs::hard_link_count(keep), 1u) << "the new study is a new file";
    EXPECT_EQ(fileNames(dir.path()), (std::set<std::string>{"keep.vdb", "s.vdb"}));
}

TEST(Study, LoadReportsBadFiles)
{
    test::TempDir dir;
    EXPECT_THROW(Study::load(dir.file("missing.vdb")), IoError);
    const std::string junk = dir.file("junk.vdb");
    std::ofstream(junk) << "not a vdb file at all";
    EXPECT_THROW(Study::load(junk), FormatError);
}

TEST(Study, WorldBBoxAndOverlap)
{
    Study s;
    s.add(scalar("a", 1));                         // centres 0..9
    s.add(scalar("b", 1, openvdb::Vec3d(5, 0, 0)));  // centres 5..14 in x
    s.add(scalar("c", 1, openvdb::Vec3d(100, 0, 0)));
    const openvdb::BBoxd box = s.worldBBox();
    EXPECT_EQ(box.min(), openvdb::Vec3d(0, 0, 0));
    EXPECT_EQ(box.max(), openvdb::Vec3d(109, 9, 9));

    const Overlap ab = computeOverlap(s[0], s[1]);
    EXPECT_NEAR(ab.bboxVolume, 4.0 * 9.0 * 9.0, 1e-9);  // boxes of centres: [5,9] x [0,9]^2
    EXPECT_NEAR(ab.bboxFractionA, 4.0 / 9.0, 1e-9);
    EXPECT_NEAR(ab.activeInFieldA, 0.5, 1e-12);  // x = 5..9 of 0..9
    EXPECT_NEAR(ab.activeOnActiveA, 0.5, 1e-12);
    EXPECT_NEAR(ab.activeInFieldB, 0.5, 1e-12);
    const Overlap ac = computeOverlap(s[0], s[2]);
    EXPECT_EQ(ac.bboxVolume, 0.0);
    EXPECT_EQ(ac.activeInFieldA, 0.0);
}

TEST(Study, PhantomModalitiesOverlapAlmostFully)
{
    const Study s = makePhantom(kSmall);
    const Overlap o = computeOverlap(s.at("MR"), s.at("labels"));
    // Every labelled (brain) voxel lies inside the MR field of view and on active MR voxels.
    EXPECT_GT(o.activeInFieldB, 0.999);
    EXPECT_GT(o.activeOnActiveB, 0.99);
}
