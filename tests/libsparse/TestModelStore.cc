// The persistent model store: hashes, grid fingerprints, entries written, found, checked,
// rejected when corrupt, evicted to the budget and cleared.
#include "TestUtil.h"

#include <sparse/Exceptions.h>
#include <sparse/ModelStore.h>

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <numeric>

using namespace sparse;
namespace fs = std::filesystem;

namespace {

std::vector<std::int32_t> ramp(size_t n, int from)
{
    std::vector<std::int32_t> v(n);
    std::iota(v.begin(), v.end(), from);
    return v;
}

/// A payload of a header value and @a n ints.
void putRamp(ModelStore& store, std::uint64_t key, size_t n, int from)
{
    const std::vector<std::int32_t> v = ramp(n, from);
    ModelWriter w;
    w.value(std::uint32_t(7));
    w.vector(v);
    store.put("test", key, w);
}

std::string entryPath(const ModelStore& store, std::uint64_t key)
{
    char hex[17];
    std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(key));
    return store.directory() + "/test-" + hex + ".model";
}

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

TEST(ModelStore, EntriesPersistAcrossStoresAndReadBackExactly)
{
    test::TempDir dir;
    const std::string where = dir.file("store");
    {
        ModelStore store(where, 1 << 20);
        EXPECT_EQ(store.find("test", 42), nullptr);
        EXPECT_EQ(store.stats().misses, 1u);
        putRamp(store, 42, 1000, 5);
        EXPECT_EQ(store.stats().written, 1u);
        EXPECT_EQ(store.entries(), 1u);
    }
    ModelStore again(where, 1 << 20);  // another process, as far as the store can tell
    std::unique_ptr<StoredModel> m = again.find("test", 42);
    ASSERT_NE(m, nullptr);
    EXPECT_EQ(*m->read<std::uint32_t>(), 7u);
    EXPECT_EQ(m->vector<std::int32_t>(), ramp(1000, 5));
    EXPECT_TRUE(m->atEnd());
    EXPECT_THROW(m->read<std::uint64_t>(), FormatError);
    EXPECT_EQ(again.stats().hits, 1u);
    EXPECT_EQ(again.find("test", 43), nullptr) << "another key";
    EXPECT_EQ(again.find("other", 42), nullptr) << "another kind";
}

TEST(ModelStore, CorruptTruncatedOrMisnamedEntriesAreRejectedAndRemoved)
{
    test::TempDir dir;
    ModelStore store(dir.file("store"), 1 << 20);
    // A flipped payload byte.
    putRamp(store, 1, 500, 0);
    {
        std::fstream f(entryPath(store, 1), std::ios::in | std::ios::out | std::ios::binary);
        f.seekp(64 + 200);
        f.put('\x5a');
    }
    EXPECT_EQ(store.find("test", 1), nullptr);
    EXPECT_EQ(store.stats().rejected, 1u);
    EXPECT_NE(store.stats().lastProblem.find("hash"), std::string::npos) << store.stats().lastProblem;
    EXPECT_FALSE(fs::exists(entryPath(store, 1)));
    // Truncated.
    putRamp(store, 2, 500, 0);
    fs::resize_file(entryPath(store, 2), 64 + 100);
    EXPECT_EQ(store.find("test", 2), nullptr);
    EXPECT_EQ(store.stats().rejected, 2u);
    // Shorter than a header.
    { std::ofstream(entryPath(store, 3)) << "junk"; }
    EXPECT_EQ(store.find("test", 3), nullptr);
    EXPECT_EQ(store.stats().rejected, 3u);
    // An entry renamed to another key: its header names the first.
    putRamp(store, 4, 10, 0);
    fs::rename(entryPath(store, 4), entryPath(store, 5));
    EXPECT_EQ(store.find("test", 5), nullptr);
    EXPECT_EQ(store.stats().rejected, 4u);
    // A payload its reader refuses.
    putRamp(store, 6, 10, 0);
    ASSERT_NE(store.find("test", 6), nullptr);
    store.discard("test", 6, "inconsistent");
    EXPECT_EQ(store.stats().rejected, 5u);
    EXPECT_FALSE(fs::exists(entryPath(store, 6)));
}

TEST(ModelStore, TheBudgetEvictsTheLeastRecentlyUsed)
{
    test::TempDir dir;
    // Each entry is a 64-byte header and a payload of 4128 bytes (4, padded to 64; 8, padded
    // to 64; 4000): two fit, three do not.
    ModelStore store(dir.file("store"), 3 * 4192 - 1);
    putRamp(store, 1, 1000, 0);
    putRamp(store, 2, 1000, 0);
    // Entry 1 older than entry 2, then used: now 2 is the least recently used.
    const auto now = fs::file_time_type::clock::now();
    fs::last_write_time(entryPath(store, 1), now - std::chrono::hours(2));
    fs::last_write_time(entryPath(store, 2), now - std::chrono::hours(1));
    ASSERT_NE(store.find("test", 1), nullptr);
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

TEST(ModelStore, AStoreThatCannotBeWrittenOnlyCountsTheFailure)
{
    test::TempDir dir;
    { std::ofstream(dir.file("file")) << "x"; }
    ModelStore store(dir.file("file") + "/store", 1 << 20);  // under a regular file
    EXPECT_NO_THROW(putRamp(store, 1, 10, 0));
    EXPECT_EQ(store.stats().writeFailures, 1u);
    EXPECT_FALSE(store.stats().lastProblem.empty());
    EXPECT_EQ(store.find("test", 1), nullptr);
    EXPECT_EQ(store.entries(), 0u);
}
