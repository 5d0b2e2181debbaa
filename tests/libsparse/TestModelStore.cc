// The persistent model store: hashes, grid fingerprints, entries written, found, checked,
// rejected when corrupt or built from something else, evicted to the budget and cleared,
// and every file that is not the store's own left alone.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/ModelStore.h>

#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <cstring>
#include <fstream>
#include <future>
#include <map>
#include <numeric>

using namespace sparse;
namespace fs = std::filesystem;

namespace {

/// The kind the tests store under (the store holds only kinds it knows).
const std::string kKind = "raycast-cells";

/// A key made of one number.
ModelKey key(std::uint64_t n) { return ModelKey().add(n); }

std::vector<std::int32_t> ramp(size_t n, int from)
{
    std::vector<std::int32_t> v(n);
    std::iota(v.begin(), v.end(), from);
    return v;
}

/// A payload of a header value and @a n ints.
void putRamp(ModelStore& store, std::uint64_t k, size_t n, int from)
{
    const std::vector<std::int32_t> v = ramp(n, from);
    ModelWriter w;
    w.value(std::uint32_t(7));
    w.vector(v);
    store.put(kKind, key(k), w);
}

std::string entryPath(const ModelStore& store, std::uint64_t k) { return store.path(kKind, key(k)); }

void writeText(const std::string& path, const std::string& text) { std::ofstream(path, std::ios::binary) << text; }

std::string readText(const std::string& path)
{
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

/// Overwrite the 8 bytes at @a offset of @a path with @a value.
void patch(const std::string& path, std::streamoff offset, std::uint64_t value)
{
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(offset);
    f.write(reinterpret_cast<const char*>(&value), 8);
}

/// The header's key field (after the magic, the version and the header size).
constexpr std::streamoff kKeyOffset = 16;
/// Where the payload of an entry under a one-number key starts: the 128-byte header, then
/// the key's 8 bytes padded to 64.
constexpr std::streamoff kPayloadOffset = 192;

} // namespace

TEST(ModelStore, HashBytesIsThreadIndependentAndSeesEveryByte)
{
    std::vector<unsigned char> data(3 * (size_t(1) << 20) + 77);
    for (size_t i = 0; i < data.size(); ++i) data[i] = static_cast<unsigned char>(i * 2654435761u >> 13);
    const std::uint64_t h = hashBytes(data.data(), data.size(), true);
    EXPECT_EQ(h, hashBytes(data.data(), data.size(), false));
    for (size_t at : {size_t(0), size_t(31), data.size() / 2, data.size() - 1}) {
        data[at] ^= 1;
        EXPECT_NE(h, hashBytes(data.data(), data.size())) << "flipped byte " << at;
        data[at] ^= 1;
    }
    EXPECT_NE(hashBytes(data.data(), 100), hashBytes(data.data(), 101));
}

TEST(ModelStore, GridFingerprintFollowsContentNotName)
{
    auto a = openvdb::FloatGrid::create(0.0f);
    openvdb::FloatGrid::Accessor acc = a->getAccessor();
    for (int i = 0; i < 40; ++i) acc.setValue(openvdb::Coord(i, i / 2, -i), float(i));
    a->tree().addTile(1, openvdb::Coord(256, 0, 0), 3.0f, true);
    auto b = a->deepCopy();
    b->setName("another name");
    EXPECT_EQ(fingerprint(*a), fingerprint(*b));
    b->tree().setValue(openvdb::Coord(5, 2, -5), 5.5f);
    EXPECT_NE(fingerprint(*a), fingerprint(*b));
    auto c = a->deepCopy();
    c->tree().setValueOff(openvdb::Coord(3, 1, -3));
    EXPECT_NE(fingerprint(*a), fingerprint(*c)) << "the active state counts";
    auto d = a->deepCopy();
    d->setTransform(openvdb::math::Transform::createLinearTransform(0.5));
    EXPECT_NE(fingerprint(*a), fingerprint(*d)) << "the transform counts";
    auto e = a->deepCopy();
    e->tree().addTile(1, openvdb::Coord(256, 0, 0), 4.0f, true);
    EXPECT_NE(fingerprint(*a), fingerprint(*e)) << "tiles count";
    EXPECT_THROW(fingerprint(*openvdb::BoolGrid::create()), ValueError);
}

TEST(ModelStore, GridFingerprintSeesTheBackground)
{
    // Two grids that differ in their background alone (the leaves were filled alike): the
    // background is what a sample outside every leaf and tile reads, so they render apart.
    auto a = openvdb::FloatGrid::create(0.0f);
    for (int i = 0; i < 20; ++i) a->tree().setValue(openvdb::Coord(i, 0, 0), float(i));
    auto b = a->deepCopy();
    b->tree().root().setBackground(2.5f, /*updateChildNodes=*/false);
    ASSERT_EQ(b->background(), 2.5f);
    ASSERT_EQ(a->tree().leafCount(), b->tree().leafCount());
    EXPECT_NE(fingerprint(*a), fingerprint(*b));
    // So the store keeps their models apart.
    test::TempDir dir;
    ModelStore store(dir.file("store"), 1 << 20);
    ModelWriter w;
    w.value(std::uint32_t(1));
    store.put(kKind, ModelKey().add(fingerprint(*a)), w);
    EXPECT_EQ(store.find(kKind, ModelKey().add(fingerprint(*b))), nullptr);
    EXPECT_NE(store.find(kKind, ModelKey().add(fingerprint(*a))), nullptr);
}

TEST(ModelStore, EntriesPersistAcrossStoresAndReadBackExactly)
{
    test::TempDir dir;
    const std::string where = dir.file("store");
    {
        ModelStore store(where, 1 << 20);
        EXPECT_EQ(store.find(kKind, key(42)), nullptr);
        EXPECT_EQ(store.stats().misses, 1u);
        putRamp(store, 42, 1000, 5);
        EXPECT_EQ(store.stats().written, 1u);
        EXPECT_EQ(store.entries(), 1u);
    }
    ModelStore again(where, 1 << 20);  // another process, as far as the store can tell
    std::unique_ptr<StoredModel> m = again.find(kKind, key(42));
    ASSERT_NE(m, nullptr);
    EXPECT_EQ(*m->read<std::uint32_t>(), 7u);
    EXPECT_EQ(m->vector<std::int32_t>(), ramp(1000, 5));
    EXPECT_TRUE(m->atEnd());
    EXPECT_THROW(m->read<std::uint64_t>(), FormatError);
    EXPECT_EQ(again.stats().hits, 1u);
    EXPECT_EQ(again.find(kKind, key(43)), nullptr) << "another key";
    EXPECT_EQ(again.find("raycast-bricks", key(42)), nullptr) << "another kind";
    EXPECT_THROW(again.find("test", key(42)), ValueError) << "a kind the store does not hold";
    EXPECT_THROW(again.put("weights", key(42), ModelWriter()), ValueError);
}

TEST(ModelStore, CorruptTruncatedOrMisnamedEntriesAreRejectedAndRemoved)
{
    test::TempDir dir;
    ModelStore store(dir.file("store"), 1 << 20);
    // A flipped payload byte.
    putRamp(store, 1, 500, 0);
    {
        std::fstream f(entryPath(store, 1), std::ios::in | std::ios::out | std::ios::binary);
        f.seekp(kPayloadOffset + 300);
        f.put('\x5a');
    }
    EXPECT_EQ(store.find(kKind, key(1)), nullptr);
    EXPECT_EQ(store.stats().rejected, 1u);
    EXPECT_NE(store.stats().lastProblem.find("hash"), std::string::npos) << store.stats().lastProblem;
    EXPECT_FALSE(fs::exists(entryPath(store, 1)));
    // Truncated.
    putRamp(store, 2, 500, 0);
    fs::resize_file(entryPath(store, 2), kPayloadOffset + 100);
    EXPECT_EQ(store.find(kKind, key(2)), nullptr);
    EXPECT_EQ(store.stats().rejected, 2u);
    EXPECT_FALSE(fs::exists(entryPath(store, 2)));
    // Shorter than a header: not the store's, so rejected but left alone.
    writeText(entryPath(store, 3), "junk");
    EXPECT_EQ(store.find(kKind, key(3)), nullptr);
    EXPECT_EQ(store.stats().rejected, 3u);
    EXPECT_EQ(store.stats().foreign, 1u);
    EXPECT_TRUE(fs::exists(entryPath(store, 3)));
    // An entry renamed to another key: its header names the first.
    putRamp(store, 4, 10, 0);
    fs::rename(entryPath(store, 4), entryPath(store, 5));
    EXPECT_EQ(store.find(kKind, key(5)), nullptr);
    EXPECT_EQ(store.stats().rejected, 4u);
    EXPECT_NE(store.stats().lastProblem.find("another model"), std::string::npos) << store.stats().lastProblem;
    // A payload its reader refuses.
    putRamp(store, 6, 10, 0);
    ASSERT_NE(store.find(kKind, key(6)), nullptr);
    store.discard(kKind, key(6), "inconsistent");
    EXPECT_EQ(store.stats().rejected, 5u);
    EXPECT_FALSE(fs::exists(entryPath(store, 6)));
    EXPECT_EQ(store.stats().foreign, 1u);
}

TEST(ModelStore, AnEntryBuiltFromAnotherGridIsRejectedWhateverItsNameAndKey)
{
    // Two grids' entries; the first one's file copied over the second's name with the key in
    // its header made the second's (its payload hash still holds): the entry carries what it
    // was built from, which is not what the second is built from.
    test::TempDir dir;
    ModelStore store(dir.file("store"), 1 << 20);
    const ModelKey a = ModelKey().add(std::uint64_t(0x1111)).add(2.5), b = ModelKey().add(std::uint64_t(0x2222)).add(2.5);
    ModelWriter wa, wb;
    wa.value(std::uint32_t(0xaaaa));
    wb.value(std::uint32_t(0xbbbb));
    store.put(kKind, a, wa);
    store.put(kKind, b, wb);
    ASSERT_EQ(store.stats().written, 2u);
    fs::copy_file(store.path(kKind, a), store.path(kKind, b), fs::copy_options::overwrite_existing);
    patch(store.path(kKind, b), kKeyOffset, b.value());
    EXPECT_EQ(store.find(kKind, b), nullptr);
    EXPECT_EQ(store.stats().rejected, 1u);
    EXPECT_NE(store.stats().lastProblem.find("another grid or other parameters"), std::string::npos) << store.stats().lastProblem;
    EXPECT_FALSE(fs::exists(store.path(kKind, b)));
    // The same with keys of different lengths.
    const ModelKey c = ModelKey().add(std::uint64_t(0x3333));
    store.put(kKind, b, wb);
    fs::copy_file(store.path(kKind, b), store.path(kKind, c));
    patch(store.path(kKind, c), kKeyOffset, c.value());
    EXPECT_EQ(store.find(kKind, c), nullptr);
    EXPECT_EQ(store.stats().rejected, 2u);
    // The first is still found, and reads back as written.
    std::unique_ptr<StoredModel> m = store.find(kKind, a);
    ASSERT_NE(m, nullptr);
    EXPECT_EQ(*m->read<std::uint32_t>(), 0xaaaau);
}

TEST(ModelStore, EntriesOfAnOlderFormatAreTheStoresOwnAndRebuilt)
{
    // Version 1: a 64-byte header (magic, version, header size, key, payload size and hash,
    // kind) and the payload, without the key's bytes.
    test::TempDir dir;
    ModelStore store(dir.file("store"), 1 << 20);
    fs::create_directories(store.directory());
    std::string v1(64, '\0');
    std::memcpy(&v1[0], "SPARSEMD", 8);
    const std::uint32_t version = 1, headerSize = 64;
    std::memcpy(&v1[8], &version, 4);
    std::memcpy(&v1[12], &headerSize, 4);
    const std::uint64_t k = key(8).value();
    std::memcpy(&v1[16], &k, 8);
    std::memcpy(&v1[40], kKind.data(), kKind.size());
    writeText(entryPath(store, 8), v1);
    writeText(entryPath(store, 9), v1);
    EXPECT_EQ(store.entries(), 2u);
    EXPECT_EQ(store.find(kKind, key(8)), nullptr);
    EXPECT_EQ(store.stats().rejected, 1u);
    EXPECT_EQ(store.stats().foreign, 0u);
    EXPECT_NE(store.stats().lastProblem.find("version 1, expected 2"), std::string::npos) << store.stats().lastProblem;
    EXPECT_FALSE(fs::exists(entryPath(store, 8)));
    EXPECT_EQ(store.clear(), 1u);
    EXPECT_FALSE(fs::exists(entryPath(store, 9)));
}

TEST(ModelStore, TheBudgetEvictsTheLeastRecentlyUsed)
{
    test::TempDir dir;
    const std::string where = dir.file("store");
    std::uint64_t entry = 0;
    {
        ModelStore measure(where, 1 << 20);
        putRamp(measure, 0, 1000, 0);
        entry = fs::file_size(entryPath(measure, 0));
        measure.clear();
    }
    // Two entries fit, three do not.
    ModelStore store(where, 3 * entry - 1);
    putRamp(store, 1, 1000, 0);
    putRamp(store, 2, 1000, 0);
    // Entry 1 older than entry 2, then used: now 2 is the least recently used.
    const auto now = fs::file_time_type::clock::now();
    fs::last_write_time(entryPath(store, 1), now - std::chrono::hours(2));
    fs::last_write_time(entryPath(store, 2), now - std::chrono::hours(1));
    ASSERT_NE(store.find(kKind, key(1)), nullptr);
    putRamp(store, 3, 1000, 0);
    EXPECT_EQ(store.stats().evicted, 1u);
    EXPECT_TRUE(fs::exists(entryPath(store, 1)));
    EXPECT_FALSE(fs::exists(entryPath(store, 2)));
    EXPECT_TRUE(fs::exists(entryPath(store, 3)));
    EXPECT_LE(store.bytesOnDisk(), store.budget());
    // A payload larger than the whole budget is not stored.
    putRamp(store, 9, 100000, 0);
    EXPECT_FALSE(fs::exists(entryPath(store, 9)));
    EXPECT_EQ(store.clear(), 2u);
    EXPECT_EQ(store.entries(), 0u);
}

TEST(ModelStore, AnEvictedEntrysBytesNoLongerCount)
{
    // Newest first: a small entry, a large one, a small one. The budget holds the two small
    // ones but not the large: the large one goes, and the older small one stays, since what
    // is evicted no longer takes any of the budget.
    test::TempDir dir;
    const std::string where = dir.file("store");
    ModelStore unbounded(where, 1 << 24);
    putRamp(unbounded, 1, 100, 0);    // small, oldest
    putRamp(unbounded, 2, 20000, 0);  // large
    const std::uint64_t small = fs::file_size(entryPath(unbounded, 1)), large = fs::file_size(entryPath(unbounded, 2));
    ASSERT_GT(large, 10 * small);
    const auto now = fs::file_time_type::clock::now();
    fs::last_write_time(entryPath(unbounded, 1), now - std::chrono::hours(2));
    fs::last_write_time(entryPath(unbounded, 2), now - std::chrono::hours(1));
    ModelStore store(where, 2 * small + 100);
    putRamp(store, 3, 100, 0);  // small, newest
    EXPECT_EQ(store.stats().evicted, 1u);
    EXPECT_TRUE(fs::exists(entryPath(store, 3)));
    EXPECT_FALSE(fs::exists(entryPath(store, 2)));
    EXPECT_TRUE(fs::exists(entryPath(store, 1))) << "evicted though it fits the budget";
    EXPECT_EQ(store.bytesOnDisk(), 2 * small);
}

TEST(ModelStore, ClearAndEvictionTouchOnlyTheStoresOwnEntries)
{
    // Other programs' .model files, a headerless file and one of another kind named like
    // entries, and a file with the store's header under a name not in its pattern, beside
    // the store's own entries: clear() and eviction remove the entries alone.
    test::TempDir dir;
    ModelStore store(dir.file("store"), 3 * 4096);
    fs::create_directories(store.directory());
    const std::string d = store.directory() + "/";
    putRamp(store, 1, 10, 0);
    const std::string headerless = store.path("raycast-bricks", key(77));
    const std::map<std::string, std::string> theirs = {
        {d + "brain_segmentation.model", "labels " + std::string(5000, 'x')},
        {d + "weights.model", std::string(40000, 'w')},  // larger than the whole budget
        {d + "keep.model", "keep"},
        {headerless, std::string(300, 'h')},
        {d + "raycast-cells-0123456789ABCDEF.model", readText(entryPath(store, 1))},  // upper-case hex
        {d + "splat-0123456789abcdef.model", readText(entryPath(store, 1))},          // a kind it does not hold
        {d + "raycast-cells-0123456789abcdef.model.bak", readText(entryPath(store, 1))},
    };
    for (const auto& [path, text] : theirs) writeText(path, text);
    EXPECT_EQ(store.entries(), 1u);
    EXPECT_EQ(store.bytesOnDisk(), fs::file_size(entryPath(store, 1)));
    // Eviction: enough entries to overflow the budget several times over.
    for (std::uint64_t k = 2; k <= 12; ++k) putRamp(store, k, 300, int(k));
    EXPECT_GT(store.stats().evicted, 0u);
    EXPECT_LE(store.bytesOnDisk(), store.budget());
    for (const auto& [path, text] : theirs) EXPECT_EQ(readText(path), text) << path << " was touched by eviction";
    // The headerless file under an entry's name is neither read nor replaced.
    EXPECT_EQ(store.find("raycast-bricks", key(77)), nullptr);
    EXPECT_EQ(store.stats().foreign, 1u);
    ModelWriter w;
    w.value(std::uint32_t(3));
    const size_t failures = store.stats().writeFailures;
    store.put("raycast-bricks", key(77), w);
    EXPECT_EQ(store.stats().writeFailures, failures + 1);
    EXPECT_NE(store.stats().lastProblem.find("not an entry of the store"), std::string::npos) << store.stats().lastProblem;
    const size_t own = store.entries();
    EXPECT_GT(own, 0u);
    EXPECT_EQ(store.clear(), own);
    EXPECT_EQ(store.entries(), 0u);
    for (const auto& [path, text] : theirs) EXPECT_EQ(readText(path), text) << path << " was touched by clear()";
    size_t left = 0;
    for (const auto& e : fs::directory_iterator(store.directory())) left += e.is_regular_file();
    EXPECT_EQ(left, theirs.size());
}

TEST(ModelStore, AFifoOrLinkUnderAnEntrysNameIsNeitherWaitedOnNorRemoved)
{
    test::TempDir dir;
    ModelStore store(dir.file("store"), 1 << 20);
    fs::create_directories(store.directory());
    const std::string fifo = entryPath(store, 1);
    ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
    // Opening a FIFO for reading waits for a writer: should the store do so, a writer is
    // opened after a while so that the test fails instead of hanging.
    auto found = std::async(std::launch::async, [&] { return store.find(kKind, key(1)) != nullptr; });
    if (found.wait_for(std::chrono::seconds(10)) != std::future_status::ready) {
        const int w = ::open(fifo.c_str(), O_WRONLY | O_NONBLOCK);
        if (w >= 0) ::close(w);
        found.wait();
        FAIL() << "find() blocks on a FIFO";  // the rest would block too
    }
    EXPECT_FALSE(found.get());
    EXPECT_EQ(store.stats().foreign, 1u);
    EXPECT_NE(store.stats().lastProblem.find("a FIFO"), std::string::npos) << store.stats().lastProblem;
    // Not replaced, not cleared, not counted.
    putRamp(store, 1, 10, 0);
    EXPECT_EQ(store.stats().written, 0u);
    EXPECT_EQ(store.stats().writeFailures, 1u);
    // A link to another file, under an entry's name: not followed.
    const std::string target = dir.file("mine.dat");
    putRamp(store, 2, 10, 0);
    fs::rename(entryPath(store, 2), target);  // a genuine entry's bytes, elsewhere
    fs::create_symlink(target, entryPath(store, 2));
    EXPECT_EQ(store.find(kKind, key(2)), nullptr);
    EXPECT_EQ(store.stats().foreign, 2u);
    EXPECT_NE(store.stats().lastProblem.find("symbolic link"), std::string::npos) << store.stats().lastProblem;
    EXPECT_EQ(store.entries(), 0u);
    EXPECT_EQ(store.clear(), 0u);
    EXPECT_TRUE(fs::is_fifo(fs::symlink_status(fifo)));
    EXPECT_TRUE(fs::is_symlink(fs::symlink_status(entryPath(store, 2))));
    EXPECT_TRUE(fs::exists(target));
}

TEST(ModelStore, AStoreThatCannotBeWrittenOnlyCountsTheFailure)
{
    test::TempDir dir;
    { std::ofstream(dir.file("file")) << "x"; }
    ModelStore store(dir.file("file") + "/store", 1 << 20);  // under a regular file
    EXPECT_NO_THROW(putRamp(store, 1, 10, 0));
    EXPECT_EQ(store.stats().writeFailures, 1u);
    EXPECT_FALSE(store.stats().lastProblem.empty());
    EXPECT_EQ(store.find(kKind, key(1)), nullptr);
    EXPECT_EQ(store.entries(), 0u);
}

TEST(ModelStore, APlacedEntryIsFilledInPlaceAndReadsBackAsIfPut)
{
    test::TempDir dir;
    const std::string where = dir.file("store");
    const std::vector<std::int32_t> tables = ramp(100, -50);
    {
        ModelStore store(where, 1 << 20);
        ModelWriter layout;
        layout.value(std::uint32_t(7));
        layout.vector(tables);
        const size_t piece = layout.reserve<std::int32_t>(1000);
        std::unique_ptr<PlacedModel> placed = store.place(kKind, key(5), layout);
        ASSERT_NE(placed, nullptr);
        EXPECT_EQ(store.entries(), 0u) << "not named before commit()";
        EXPECT_EQ(reinterpret_cast<std::uintptr_t>(placed->piece(piece)) % 64, 0u);
        auto* out = static_cast<std::int32_t*>(placed->piece(piece));
        const std::vector<std::int32_t> want = ramp(1000, 3);
        std::copy(want.begin(), want.end(), out);
        placed->commit();
        EXPECT_EQ(store.stats().written, 1u);
        EXPECT_EQ(store.entries(), 1u);
        // The mapping outlives the entry's file.
        std::shared_ptr<const void> mapping = placed->mapping();
        placed.reset();
        EXPECT_EQ(store.clear(), 1u);
        EXPECT_EQ(out[999], 1002);
    }
    {
        // The same payload put, for comparison, then placed again over it.
        ModelStore store(where, 1 << 20);
        ModelWriter layout;
        layout.value(std::uint32_t(7));
        layout.vector(tables);
        const std::vector<std::int32_t> bricks = ramp(1000, 3);
        layout.write(bricks.data(), bricks.size());
        store.put(kKind, key(6), layout);
        EXPECT_THROW(store.put(kKind, key(7), [] {
            ModelWriter w;
            w.reserve<std::int32_t>(4);
            return w;
        }()), ValueError) << "a reserved piece has nothing to write";
        ModelWriter l2;
        l2.value(std::uint32_t(7));
        l2.vector(tables);
        const size_t piece = l2.reserve<std::int32_t>(1000);
        std::unique_ptr<PlacedModel> placed = store.place(kKind, key(5), l2);
        ASSERT_NE(placed, nullptr);
        std::copy(bricks.begin(), bricks.end(), static_cast<std::int32_t*>(placed->piece(piece)));
        placed->commit();
        EXPECT_EQ(readText(entryPath(store, 5)).substr(128 + 64), readText(entryPath(store, 6)).substr(128 + 64))
            << "the payload as put() writes it";
    }
    ModelStore again(where, 1 << 20);
    std::unique_ptr<StoredModel> m = again.find(kKind, key(5));
    ASSERT_NE(m, nullptr);
    EXPECT_EQ(*m->read<std::uint32_t>(), 7u);
    EXPECT_EQ(m->vector<std::int32_t>(), tables);
    const std::int32_t* v = m->read<std::int32_t>(1000);
    EXPECT_EQ(std::vector<std::int32_t>(v, v + 1000), ramp(1000, 3));
    EXPECT_TRUE(m->atEnd());
}

TEST(ModelStore, APlacedEntryNotCommittedLeavesNothing)
{
    test::TempDir dir;
    const std::string where = dir.file("store");
    ModelStore store(where, 1 << 20);
    {
        ModelWriter layout;
        layout.reserve<std::int32_t>(1000);
        std::unique_ptr<PlacedModel> placed = store.place(kKind, key(1), layout);
        ASSERT_NE(placed, nullptr);
    }  // the builder threw, say
    EXPECT_EQ(store.entries(), 0u);
    EXPECT_TRUE(fs::is_empty(where)) << "no temporary file left";
    EXPECT_EQ(store.stats().written, 0u);
    EXPECT_EQ(store.stats().writeFailures, 0u);
}

TEST(ModelStore, AnEntryThatCannotBePlacedIsLeftToPut)
{
    test::TempDir dir;
    ModelStore store(dir.file("store"), 4096);
    ModelWriter big;
    big.reserve<std::int32_t>(4096);
    EXPECT_EQ(store.place(kKind, key(1), big), nullptr) << "over the budget";
    // A foreign file under the entry's name is left alone.
    fs::create_directories(dir.file("store"));
    writeText(entryPath(store, 2), "not an entry");
    ModelWriter small;
    small.reserve<std::int32_t>(16);
    EXPECT_EQ(store.place(kKind, key(2), small), nullptr);
    EXPECT_EQ(readText(entryPath(store, 2)), "not an entry");
    { std::ofstream(dir.file("file")) << "x"; }
    ModelStore unwritable(dir.file("file") + "/store", 1 << 20);
    EXPECT_EQ(unwritable.place(kKind, key(3), small), nullptr);
    EXPECT_EQ(store.stats().writeFailures + unwritable.stats().writeFailures, 0u) << "put() reports why";
}
