// Issue 34: bad input, round 3 (this file's part of it): the model store of sparse_render
// touches only its own entries, never waits on a FIFO, takes no entry built from another
// grid, reads its size bound strictly, and keeps visible cells per transfer function.
#include "ToolRun.h"

#include <sys/stat.h>

#include <cstring>
#include <map>

using namespace sparse;
using namespace sparse::test;

namespace {

/// The one file in @a store whose name starts with @a kind (e.g. "raycast-bricks-").
std::string onlyEntry(const std::string& store, const std::string& kind)
{
    std::string found;
    int n = 0;
    for (const auto& e : fs::directory_iterator(store)) {
        const std::string name = e.path().filename().string();
        if (name.compare(0, kind.size(), kind) == 0) {
            found = e.path().string();
            ++n;
        }
    }
    EXPECT_EQ(n, 1) << kind << " in " << store;
    return found;
}

/// The key in an entry's name, KIND-KEY.model.
std::uint64_t keyOf(const std::string& entry)
{
    const std::string name = fs::path(entry).stem().string();
    return std::stoull(name.substr(name.size() - 16), nullptr, 16);
}

void writeText(const std::string& path, const std::string& text) { std::ofstream(path, std::ios::binary) << text; }

/// A phantom study, small enough for quick renders, in @a dir.
std::string smallPhantom(const TempDir& dir)
{
    const std::string study = dir.file("p.vdb");
    EXPECT_EQ(convert(dir, "-q --phantom --phantom-scale 3 -o " + study).rc, 0);
    return study;
}

} // namespace

TEST(BadInputStore, TheStoreRemovesAndEvictsOnlyItsOwnEntries)
{
    // The store in the study's own folder, beside a user's .model files and a headerless file
    // named like an entry: neither --clear-model-store nor the size bound touches them.
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    const std::string study = smallPhantom(dir);
    const std::map<std::string, std::string> theirs = {
        {d + "brain_segmentation.model", "a user's segmentation model"},
        {d + "weights.model", std::string(2000000, 'w')},  // larger than the bound below
        {d + "keep.model", "keep"},
        {d + "raycast-bricks-0123456789abcdef.model", "named like an entry, without its header"},
    };
    for (const auto& [path, text] : theirs) writeText(path, text);
    const std::string args = study + " -m CT --size 32x32 --model-store " + d + " -v --force -o " + d;
    const Result first = render(dir, args + "a.png");
    ASSERT_EQ(first.rc, 0) << first.err;
    EXPECT_NE(first.err.find("3 built and stored"), std::string::npos) << first.err;
    const Result cleared = render(dir, args + "a.png --clear-model-store");
    ASSERT_EQ(cleared.rc, 0) << cleared.err;
    EXPECT_NE(cleared.err.find("cleared 3 entries"), std::string::npos) << cleared.err;
    for (const auto& [path, text] : theirs) EXPECT_EQ(slurp(path), text) << path << " changed by --clear-model-store";
    // Another modality's entries stored under a bound that the user's files alone exceed:
    // the store's older entries go, theirs stay.
    const Result bounded = render(dir, study + " -m MR --size 32x32 --model-store " + d + " -v -o " + d + "mr.png --model-store-mb 1");
    ASSERT_EQ(bounded.rc, 0) << bounded.err;
    EXPECT_NE(bounded.err.find("of 1 MiB"), std::string::npos) << bounded.err;
    for (const auto& [path, text] : theirs) EXPECT_EQ(slurp(path), text) << path << " changed by the size bound";
    std::uint64_t own = 0;
    for (const auto& e : fs::directory_iterator(d)) {
        if (e.path().filename().string().compare(0, 8, "raycast-") == 0 && !theirs.count(e.path().string())) own += e.file_size();
    }
    EXPECT_GT(own, 0u);
    EXPECT_LE(own, std::uint64_t(1) << 20);
}

TEST(BadInputStore, AFifoNamedLikeAnEntryDoesNotBlockTheRender)
{
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    const std::string study = smallPhantom(dir);
    const std::string store = d + "store";
    const std::string args = study + " -m CT --size 32x32 -v -o " + d;
    ASSERT_EQ(render(dir, args + "plain.png --model-store off").rc, 0);
    ASSERT_EQ(render(dir, args + "first.png --model-store " + store).rc, 0);
    const std::string bricks = onlyEntry(store, "raycast-bricks-");
    ASSERT_FALSE(bricks.empty());
    fs::remove(bricks);
    ASSERT_EQ(::mkfifo(bricks.c_str(), 0644), 0);
    // Should the store wait for a writer, timeout ends the render (and the test fails).
    const Result r = run(dir, std::string("timeout 20 ") + SPARSE_RENDER_EXE, args + "fifo.png --model-store " + store);
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_NE(r.err.find("not an entry of the store"), std::string::npos) << r.err;
    EXPECT_TRUE(fs::is_fifo(fs::symlink_status(bricks))) << "the FIFO was removed or replaced";
    EXPECT_EQ(slurp(d + "fifo.png"), slurp(d + "plain.png"));
    // Cleared: the FIFO stays.
    const Result c = run(dir, std::string("timeout 20 ") + SPARSE_RENDER_EXE,
                         args + "cleared.png --model-store " + store + " --clear-model-store");
    ASSERT_EQ(c.rc, 0) << c.err;
    EXPECT_TRUE(fs::is_fifo(fs::symlink_status(bricks)));
}

TEST(BadInputStore, AnEntryOfAnotherGridIsRejectedAndRebuilt)
{
    // The CT's bricks copied over the MR's bricks entry, with the MR's key written into the
    // header (the payload hash still holds): the entry names the CT's grid inside, so the MR
    // render rejects it, builds its own and draws what it draws without a store.
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    const std::string study = smallPhantom(dir);
    const std::string ctStore = d + "ct", mrStore = d + "mr";
    const std::string args = study + " --size 32x32 -v -o " + d;
    ASSERT_EQ(render(dir, args + "ct.png -m CT --model-store " + ctStore).rc, 0);
    ASSERT_EQ(render(dir, args + "mr.png -m MR --model-store " + mrStore).rc, 0);
    ASSERT_EQ(render(dir, args + "plain.png -m MR --model-store off").rc, 0);
    const std::string ct = onlyEntry(ctStore, "raycast-bricks-"), mr = onlyEntry(mrStore, "raycast-bricks-");
    ASSERT_FALSE(ct.empty());
    ASSERT_FALSE(mr.empty());
    fs::copy_file(ct, mr, fs::copy_options::overwrite_existing);
    {
        const std::uint64_t key = keyOf(mr);
        std::fstream f(mr, std::ios::in | std::ios::out | std::ios::binary);
        f.seekp(16);  // the header's key: after the magic, the version and the header size
        f.write(reinterpret_cast<const char*>(&key), 8);
    }
    const Result r = render(dir, args + "forged.png -m MR --model-store " + mrStore);
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_NE(r.err.find("1 rejected"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("another grid or other parameters"), std::string::npos) << r.err;
    EXPECT_EQ(slurp(d + "forged.png"), slurp(d + "plain.png"));
    EXPECT_EQ(slurp(d + "mr.png"), slurp(d + "plain.png"));
}

TEST(BadInputStore, ModelStoreMbIsAFiniteSizeThatFits)
{
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    const std::string study = smallPhantom(dir);
    const std::string args = study + " -m CT --size 16x16 --model-store " + d + "store -o " + d + "x.png --model-store-mb ";
    for (const char* bad : {"nan", "-1", "0", "1e30", "inf", "17592186044416", "lots"}) {
        expectFailure(dir, args + bad, 2, {"--model-store-mb", "at most 17592186044415", std::string("got '") + bad + "'"},
                      SPARSE_RENDER_EXE);
    }
    // The largest bound is a bound, not zero: entries are stored.
    const Result r = render(dir, args + "17592186044415 -v");
    ASSERT_EQ(r.rc, 0) << r.err;
    EXPECT_NE(r.err.find("3 built and stored"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("of 17592186044415 MiB"), std::string::npos) << r.err;
}

TEST(BadInputStore, ANewTransferFunctionDoesNotReuseTheStoredCellsOfTheOld)
{
    // The visible cells and the camera fit's box are stored per grid and per visibility
    // threshold: rendered with one preset, then another from the same store, the second
    // draws (and frames) what it draws without one.
    TempDir dir;
    const std::string d = dir.path().string() + "/";
    const std::string study = smallPhantom(dir);
    const std::string store = " --model-store " + d + "store";
    const std::string args = study + " -m CT --size 32x32 -o " + d;
    ASSERT_EQ(render(dir, args + "bone.png --tf ct-bone" + store).rc, 0);
    const Result skin = render(dir, args + "skin.png --tf ct-skin -v" + store);
    ASSERT_EQ(skin.rc, 0) << skin.err;
    EXPECT_NE(skin.err.find("1 found"), std::string::npos) << "the bricks come from the store\n" << skin.err;
    ASSERT_EQ(render(dir, args + "plain.png --tf ct-skin --model-store off").rc, 0);
    ASSERT_EQ(render(dir, args + "plainbone.png --tf ct-bone --model-store off").rc, 0);
    ASSERT_NE(slurp(d + "plain.png"), slurp(d + "plainbone.png")) << "the presets draw alike: the test shows nothing";
    EXPECT_EQ(slurp(d + "skin.png"), slurp(d + "plain.png"));
    EXPECT_EQ(slurp(d + "bone.png"), slurp(d + "plainbone.png"));
}
