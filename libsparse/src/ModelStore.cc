#include <sparse/ModelStore.h>

#include <sparse/Exceptions.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <system_error>

namespace sparse {

namespace {

namespace fs = std::filesystem;

constexpr std::uint64_t kPrime1 = 0x9E3779B185EBCA87ull, kPrime2 = 0xC2B2AE3D27D4EB4Full;

inline std::uint64_t rotl(std::uint64_t x, int r) { return (x << r) | (x >> (64 - r)); }
inline std::uint64_t mix(std::uint64_t h)
{
    h ^= h >> 33;
    h *= kPrime2;
    h ^= h >> 29;
    h *= kPrime1;
    return h ^ (h >> 32);
}

/// One chunk: four lanes of 8-byte words, then the tail byte by byte.
std::uint64_t hashChunk(const unsigned char* p, size_t n, std::uint64_t seed)
{
    std::uint64_t lane[4] = {seed + kPrime1, seed ^ kPrime2, seed - kPrime1, ~seed};
    size_t i = 0;
    for (; i + 32 <= n; i += 32) {
        for (int k = 0; k < 4; ++k) {
            std::uint64_t w;
            std::memcpy(&w, p + i + 8 * k, 8);
            lane[k] = rotl(lane[k] ^ (w * kPrime2), 31) * kPrime1;
        }
    }
    std::uint64_t h = rotl(lane[0], 1) + rotl(lane[1], 7) + rotl(lane[2], 12) + rotl(lane[3], 18) + n;
    for (; i < n; ++i) h = (h ^ p[i]) * kPrime1;
    return mix(h);
}

/// Version 2: 128 bytes, then the entry's ModelKey, then the payload. Version 1 (an entry of an
/// older sparse, still the store's own: cleared, evicted, rebuilt) was these fields alone,
/// 64 bytes, without the ModelKey.
struct Header
{
    char magic[8];
    std::uint32_t version, headerSize;
    std::uint64_t key, payloadSize, payloadHash;
    char kind[24];
    std::uint64_t keySize;  ///< the ModelKey's bytes, right after the header
    char reserved[56];
};
static_assert(sizeof(Header) == 128);
constexpr char kMagic[8] = {'S', 'P', 'A', 'R', 'S', 'E', 'M', 'D'};
constexpr std::uint32_t kVersion = 2;
constexpr size_t kHeaderV1 = 64;
constexpr size_t kAlign = 64;
/// More than any ModelKey a builder makes (a few fingerprints and parameters).
constexpr std::uint64_t kMaxKeySize = std::uint64_t(1) << 20;

constexpr size_t aligned(size_t n) { return (n + kAlign - 1) & ~(kAlign - 1); }

std::string kindOf(const Header& h) { return std::string(h.kind, strnlen(h.kind, sizeof h.kind)); }

/// Whether @a h (of a file of @a size bytes) is a header the store wrote for @a kind: the
/// magic, a version it knows and that version's header size.
bool ownHeader(const Header& h, std::uint64_t size, const std::string& kind)
{
    if (std::memcmp(h.magic, kMagic, 8) != 0 || kindOf(h) != kind) return false;
    if (h.version == 1) return h.headerSize == kHeaderV1 && size >= kHeaderV1;
    return h.version == kVersion && h.headerSize == sizeof(Header) && size >= sizeof(Header);
}

/// The kind named by a file name of the store's pattern, KIND-16 hex digits.model (KIND one
/// of ModelStore::kinds()); empty for any other name.
std::string entryKind(const std::string& name)
{
    constexpr size_t kHex = 16;
    const std::string ext = ".model";
    if (name.size() < kHex + 1 + ext.size() + 1 || name.compare(name.size() - ext.size(), ext.size(), ext) != 0) return {};
    const size_t hexAt = name.size() - ext.size() - kHex;
    if (name[hexAt - 1] != '-') return {};
    for (size_t i = hexAt; i < hexAt + kHex; ++i) {
        const char c = name[i];
        if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return {};
    }
    const std::string kind = name.substr(0, hexAt - 1);
    const auto& kinds = ModelStore::kinds();
    return std::find(kinds.begin(), kinds.end(), kind) != kinds.end() ? kind : std::string();
}

/// A file under an entry's name, opened without blocking (a FIFO) or following a link.
struct EntryFile
{
    int fd = -1;
    struct stat st{};
    int error = 0;  ///< errno of the open, when fd < 0
    explicit EntryFile(const std::string& path)
    {
        fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOFOLLOW | O_NOCTTY);
        if (fd < 0) {
            error = errno;
        } else if (::fstat(fd, &st) != 0) {
            error = errno;
            ::close(fd);
            fd = -1;
        }
    }
    ~EntryFile()
    {
        if (fd >= 0) ::close(fd);
    }
    EntryFile(const EntryFile&) = delete;
    EntryFile& operator=(const EntryFile&) = delete;
    /// Nothing under the name (or no directory yet).
    bool absent() const { return fd < 0 && (error == ENOENT || error == ENOTDIR); }
    bool regular() const { return fd >= 0 && S_ISREG(st.st_mode); }
    /// The header, if the file is regular and long enough to hold one.
    bool readHeader(Header& h) const
    {
        h = Header{};
        if (!regular() || st.st_size < off_t(kHeaderV1)) return false;
        const size_t n = std::min(sizeof h, size_t(st.st_size));
        return ::pread(fd, &h, n, 0) == ssize_t(n);
    }
    /// Whether it is the store's own entry of @a kind.
    bool own(const std::string& kind) const
    {
        Header h;
        return readHeader(h) && ownHeader(h, std::uint64_t(st.st_size), kind);
    }
};

/// What a file of @a st is, in words, when it is not a regular file.
std::string fileType(const struct stat& st)
{
    if (S_ISFIFO(st.st_mode)) return "a FIFO";
    if (S_ISDIR(st.st_mode)) return "a directory";
    if (S_ISCHR(st.st_mode) || S_ISBLK(st.st_mode)) return "a device";
    if (S_ISSOCK(st.st_mode)) return "a socket";
    return "not a regular file";
}

void checkKind(const std::string& kind)
{
    const auto& kinds = ModelStore::kinds();
    if (std::find(kinds.begin(), kinds.end(), kind) != kinds.end()) return;
    std::string names;
    for (const std::string& k : kinds) names += (names.empty() ? "" : ", ") + k;
    throw ValueError("model store: kind '" + kind + "': expected one of " + names);
}

double since(std::chrono::steady_clock::time_point t)
{
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

template<typename GridT>
std::uint64_t gridFingerprint(const GridT& grid)
{
    using TreeT = typename GridT::TreeType;
    using LeafT = typename TreeT::LeafNodeType;
    std::vector<const LeafT*> leaves;
    leaves.reserve(grid.tree().leafCount());
    for (auto leaf = grid.tree().cbeginLeaf(); leaf; ++leaf) leaves.push_back(leaf.getLeaf());
    // One hash per leaf (origin, mask, values), then a hash of those in leaf order.
    std::vector<std::uint64_t> perLeaf(leaves.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, leaves.size(), 256), [&](const tbb::blocked_range<size_t>& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const LeafT& leaf = *leaves[i];
            std::uint64_t h = hashChunk(reinterpret_cast<const unsigned char*>(&leaf.origin()), sizeof(openvdb::Coord), 1);
            openvdb::Index64 words[LeafT::NodeMaskType::WORD_COUNT];
            for (openvdb::Index w = 0; w < LeafT::NodeMaskType::WORD_COUNT; ++w) {
                words[w] = leaf.getValueMask().template getWord<openvdb::Index64>(w);
            }
            h = hashChunk(reinterpret_cast<const unsigned char*>(words), sizeof words, h);
            h = hashChunk(reinterpret_cast<const unsigned char*>(leaf.buffer().data()),
                          LeafT::SIZE * sizeof(typename GridT::ValueType), h);
            perLeaf[i] = h;
        }
    });
    std::uint64_t h = hashChunk(reinterpret_cast<const unsigned char*>(perLeaf.data()), perLeaf.size() * 8, 2);
    auto add = [&](const void* p, size_t n) { h = hashChunk(static_cast<const unsigned char*>(p), n, h); };
    const std::string type = grid.valueType();
    add(type.data(), type.size());
    const openvdb::Mat4d m = grid.transform().baseMap()->getAffineMap()->getMat4();
    add(m.asPointer(), 16 * sizeof(double));
    const auto background = grid.background();
    add(&background, sizeof(background));
    auto tiles = grid.tree().cbeginValueAll();
    tiles.setMaxDepth(TreeT::ValueAllCIter::LEAF_DEPTH - 1);
    for (; tiles; ++tiles) {
        const openvdb::Coord c = tiles.getCoord();
        const auto v = *tiles;
        const unsigned level = tiles.getLevel(), on = tiles.isValueOn();
        add(&c, sizeof(c));
        add(&v, sizeof(v));
        add(&level, sizeof(level));
        add(&on, sizeof(on));
    }
    return h;
}

} // namespace

std::uint64_t hashBytes(const void* data, size_t size, bool threaded)
{
    constexpr size_t kChunk = size_t(1) << 20;
    const auto* p = static_cast<const unsigned char*>(data);
    if (size <= kChunk) return hashChunk(p, size, 0);
    const size_t chunks = (size + kChunk - 1) / kChunk;
    std::vector<std::uint64_t> each(chunks);
    auto run = [&](size_t a, size_t b) {
        for (size_t c = a; c != b; ++c) each[c] = hashChunk(p + c * kChunk, std::min(kChunk, size - c * kChunk), c);
    };
    if (threaded) {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, chunks), [&](const tbb::blocked_range<size_t>& r) { run(r.begin(), r.end()); });
    } else {
        run(0, chunks);
    }
    return hashChunk(reinterpret_cast<const unsigned char*>(each.data()), chunks * 8, size);
}

std::uint64_t fingerprint(const openvdb::GridBase& grid)
{
    if (auto g = dynamic_cast<const openvdb::FloatGrid*>(&grid)) return gridFingerprint(*g);
    if (auto g = dynamic_cast<const openvdb::DoubleGrid*>(&grid)) return gridFingerprint(*g);
    if (auto g = dynamic_cast<const openvdb::Int32Grid*>(&grid)) return gridFingerprint(*g);
    if (auto g = dynamic_cast<const openvdb::Vec3SGrid*>(&grid)) return gridFingerprint(*g);
    throw ValueError("fingerprint: grid '" + grid.getName() + "' holds " + grid.valueType() +
                     "; expected float, double, int32 or vec3s");
}

const void* StoredModel::next(size_t n, size_t each)
{
    const size_t at = (mOffset + kAlign - 1) & ~(kAlign - 1);
    if (n != 0 && each > (mSize - std::min(at, mSize)) / n) {
        throw FormatError("stored model: a section of " + std::to_string(n) + " x " + std::to_string(each) +
                          " bytes at offset " + std::to_string(at) + " runs past its end (" + std::to_string(mSize) + " bytes)");
    }
    if (at > mSize) throw FormatError("stored model: read past its end");
    mOffset = at + n * each;
    return mData + at;
}

void ModelWriter::add(const void* data, size_t size)
{
    mSize = (mSize + kAlign - 1) & ~(kAlign - 1);
    mPieces.push_back(Piece{data, size});
    mSize += size;
}

ModelStore::ModelStore(std::string directory, std::uint64_t budgetBytes)
    : mDirectory(std::move(directory)), mBudget(budgetBytes)
{
    if (mDirectory.empty()) throw ValueError("model store: expected a directory, got an empty path");
}

std::string ModelStore::defaultDirectory()
{
    if (const char* d = std::getenv("SPARSE_MODEL_STORE"); d && *d) return d;
    if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return std::string(x) + "/sparse/models";
    if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/sparse/models";
    return "/tmp/sparse-models";
}

const std::vector<std::string>& ModelStore::kinds()
{
    static const std::vector<std::string> kinds = {"raycast-bricks", "raycast-cells", "raycast-spans", "raycast-boxes"};
    return kinds;
}

std::string ModelStore::path(const std::string& kind, const ModelKey& key) const
{
    char hex[17];
    std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(key.value()));
    return mDirectory + "/" + kind + "-" + hex + ".model";
}

std::unique_ptr<StoredModel> ModelStore::find(const std::string& kind, const ModelKey& key)
{
    checkKind(kind);
    const auto start = std::chrono::steady_clock::now();
    const std::string file = path(kind, key);
    auto done = [&](std::unique_ptr<StoredModel> m) {
        mStats.seconds += since(start);
        return m;
    };
    // The store's own entry, which failed a check: removed.
    auto reject = [&](const std::string& why) {
        ++mStats.rejected;
        mStats.lastProblem = file + ": " + why + "; removed, the model is built again";
        std::error_code ec;
        fs::remove(file, ec);
        return done(nullptr);
    };
    // Something else under the entry's name: left alone, and never replaced by put().
    auto foreign = [&](const std::string& why) {
        ++mStats.rejected;
        ++mStats.foreign;
        mStats.lastProblem = file + ": " + why + ", not an entry of the store; left alone, the model is built without the store";
        return done(nullptr);
    };
    const EntryFile entry(file);
    if (entry.absent()) {
        ++mStats.misses;
        return done(nullptr);
    }
    if (entry.fd < 0) {
        if (entry.error == ELOOP) return foreign("a symbolic link");
        return foreign(std::string("cannot be opened (") + std::strerror(entry.error) + ")");
    }
    if (!entry.regular()) return foreign(fileType(entry.st));
    Header h;
    if (!entry.readHeader(h) || !ownHeader(h, std::uint64_t(entry.st.st_size), kind)) {
        return foreign("no header of the store's (magic " + std::string(kMagic, 8) + ", version 1 to " + std::to_string(kVersion) +
                       ", kind " + kind + ")");
    }
    if (h.version != kVersion) return reject("version " + std::to_string(h.version) + ", expected " + std::to_string(kVersion));
    const size_t size = size_t(entry.st.st_size);
    if (h.key != key.value()) return reject("header names another model");
    if (h.keySize != key.data().size()) {
        return reject("built from another grid or other parameters (a key of " + std::to_string(h.keySize) + " bytes, expected " +
                      std::to_string(key.data().size()) + ")");
    }
    const size_t payloadAt = sizeof(Header) + aligned(size_t(std::min(h.keySize, kMaxKeySize)));
    if (h.keySize > kMaxKeySize || payloadAt > size || h.payloadSize != size - payloadAt) {
        return reject("payload of " + std::to_string(size - std::min(payloadAt, size)) + " bytes, the header says " +
                      std::to_string(h.payloadSize));
    }
    void* map = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE | MAP_POPULATE, entry.fd, 0);
    if (map == MAP_FAILED) return reject("cannot be mapped");
    std::shared_ptr<const void> mapping(map, [size](const void* p) { ::munmap(const_cast<void*>(p), size); });
    const char* stored = static_cast<const char*>(map) + sizeof(Header);
    if (std::memcmp(stored, key.data().data(), key.data().size()) != 0) {
        return reject("built from another grid or other parameters (its key differs)");
    }
    const char* payload = static_cast<const char*>(map) + payloadAt;
    if (hashBytes(payload, size_t(h.payloadSize)) != h.payloadHash) return reject("payload hash mismatch (corrupt)");
    ::futimens(entry.fd, nullptr);  // most recently used
    ++mStats.hits;
    mStats.bytesRead += size;
    return done(std::make_unique<StoredModel>(std::move(mapping), payload, size_t(h.payloadSize)));
}

void ModelStore::discard(const std::string& kind, const ModelKey& key, const std::string& why)
{
    const std::string file = path(kind, key);
    if (EntryFile(file).own(kind)) {
        std::error_code ec;
        fs::remove(file, ec);
    }
    --mStats.hits;
    ++mStats.rejected;
    mStats.lastProblem = file + ": " + why + "; removed, the model is built again";
}

namespace {

/// @brief An entry being written: a file in the store's directory, unnamed where the file
/// system can (nothing is left if the process dies), else under a temporary name, until
/// name() moves it over @a file. Not synced: the store is a cache, and an entry torn by a
/// crash fails its hash and is built again. Removed unless named.
struct Draft
{
    std::string file, temporary;  ///< temporary: set only once this process made it
    int fd = -1;
    bool named = false;           ///< it has the temporary name

    Draft(const std::string& directory, const std::string& kind, std::string entry) : file(std::move(entry))
    {
        {
            // Never replace what is not the store's own (a user's file, a FIFO).
            const EntryFile existing(file);
            if (existing.fd < 0 && !existing.absent()) {
                throw IoError(file + ": cannot be opened (" + std::strerror(existing.error) + "); left alone, the model is not stored");
            }
            if (!existing.absent() && !existing.own(kind)) {
                throw IoError(file + ": exists and is not an entry of the store; left alone, the model is not stored");
            }
        }
        std::error_code ec;
        fs::create_directories(directory, ec);
        if (ec) throw IoError("model store " + directory + ": cannot create it: " + ec.message());
        fd = ::open(directory.c_str(), O_TMPFILE | O_RDWR | O_CLOEXEC, 0644);
        if (fd < 0) {
            const std::string tmpName = file + ".tmp." + std::to_string(::getpid());
            fd = ::open(tmpName.c_str(), O_CREAT | O_EXCL | O_RDWR | O_CLOEXEC | O_NOFOLLOW, 0644);
            if (fd >= 0) {
                temporary = tmpName;
                named = true;
            }
        }
        if (fd < 0) throw IoError("model store " + directory + ": cannot write in it: " + std::strerror(errno));
    }
    Draft(const Draft&) = delete;
    ~Draft()
    {
        if (fd >= 0) ::close(fd);
        if (!temporary.empty()) ::unlink(temporary.c_str());
    }

    /// Write the header of an entry of @a kind under @a key whose payload (@a payloadSize
    /// bytes) hashes to @a hash, then move the file into place.
    void name(const std::string& kind, const ModelKey& key, std::uint64_t payloadSize, std::uint64_t hash)
    {
        Header h{};
        std::memcpy(h.magic, kMagic, 8);
        h.version = kVersion;
        h.headerSize = sizeof(Header);
        h.key = key.value();
        h.payloadSize = payloadSize;
        h.payloadHash = hash;
        std::strncpy(h.kind, kind.c_str(), sizeof h.kind - 1);
        h.keySize = key.data().size();
        if (::pwrite(fd, &h, sizeof h, 0) != ssize_t(sizeof h)) throw IoError(file + ": cannot write its header: " + std::strerror(errno));
        if (!named) {
            // Named under a temporary name, then moved over any older entry.
            const std::string tmpName = file + ".tmp." + std::to_string(::getpid());
            const std::string self = "/proc/self/fd/" + std::to_string(fd);
            if (::linkat(AT_FDCWD, self.c_str(), AT_FDCWD, tmpName.c_str(), AT_SYMLINK_FOLLOW) != 0) {
                throw IoError(file + ": cannot name it: " + std::strerror(errno));
            }
            temporary = tmpName;
        }
        ::close(fd);
        fd = -1;
        if (::rename(temporary.c_str(), file.c_str()) != 0) throw IoError(file + ": cannot move it into place: " + std::strerror(errno));
        temporary.clear();
    }
};

/// Where the payload starts in an entry under @a key.
size_t payloadOffset(const ModelKey& key) { return sizeof(Header) + aligned(key.data().size()); }

/// Whether the store takes an entry under @a key with @a payload bytes within @a budget.
bool fits(const ModelKey& key, std::uint64_t payload, std::uint64_t budget)
{
    return payloadOffset(key) + payload <= budget && key.data().size() <= kMaxKeySize;
}

} // namespace

void ModelStore::put(const std::string& kind, const ModelKey& key, const ModelWriter& payload)
{
    checkKind(kind);
    for (const ModelWriter::Piece& p : payload.pieces()) {
        if (!p.data && p.size > 0) throw ValueError("model store: put() of a payload with a reserved piece; place() fills those");
    }
    const auto start = std::chrono::steady_clock::now();
    if (!fits(key, payload.size(), mBudget)) {
        mStats.seconds += since(start);
        return;
    }
    try {
        Draft draft(mDirectory, kind, path(kind, key));
        auto writeAll = [&](const void* data, size_t n) {
            const char* p = static_cast<const char*>(data);
            while (n > 0) {
                const ssize_t w = ::write(draft.fd, p, n);
                if (w < 0 && errno == EINTR) continue;
                if (w <= 0) throw IoError(draft.file + ": cannot write: " + std::strerror(errno));
                p += w;
                n -= size_t(w);
            }
        };
        static const char zeros[kAlign] = {};
        const Header blank{};
        writeAll(&blank, sizeof blank);  // replaced once the payload's hash is known
        writeAll(key.data().data(), key.data().size());
        const size_t payloadAt = payloadOffset(key);
        writeAll(zeros, payloadAt - sizeof(Header) - key.data().size());
        size_t at = 0;
        for (const ModelWriter::Piece& p : payload.pieces()) {
            const size_t pad = aligned(at) - at;
            writeAll(zeros, pad);
            writeAll(p.data, p.size);
            at += pad + p.size;
        }
        // The payload's hash, read back through the page cache (no copy of it in memory).
        void* map = ::mmap(nullptr, payloadAt + at, PROT_READ, MAP_SHARED, draft.fd, 0);
        if (map == MAP_FAILED) throw IoError(draft.file + ": cannot map what was written: " + std::strerror(errno));
        const std::uint64_t hash = hashBytes(static_cast<const char*>(map) + payloadAt, at);
        ::munmap(map, payloadAt + at);
        draft.name(kind, key, at, hash);
        ++mStats.written;
        mStats.bytesWritten += payloadAt + at;
    } catch (const std::exception& e) {
        ++mStats.writeFailures;
        mStats.lastProblem = e.what();
    }
    evict();
    mStats.seconds += since(start);
}

struct PlacedModel::File : Draft
{
    using Draft::Draft;
};

PlacedModel::PlacedModel(ModelStore& store, std::string kind, ModelKey key) : mStore(store), mKind(std::move(kind)), mKey(std::move(key)) {}

PlacedModel::~PlacedModel() = default;

void PlacedModel::commit()
{
    if (!mFile) return;
    const auto start = std::chrono::steady_clock::now();
    ModelStore::Stats& stats = mStore.mStats;
    try {
        const char* payload = static_cast<const char*>(mMapping.get()) + mPayloadAt;
        mFile->name(mKind, mKey, mPayloadSize, hashBytes(payload, mPayloadSize));
        ++stats.written;
        stats.bytesWritten += mPayloadAt + mPayloadSize;
    } catch (const std::exception& e) {
        ++stats.writeFailures;
        stats.lastProblem = e.what();
    }
    mFile.reset();
    mStore.evict();
    stats.seconds += since(start);
}

std::unique_ptr<PlacedModel> ModelStore::place(const std::string& kind, const ModelKey& key, const ModelWriter& layout)
{
    checkKind(kind);
    const auto start = std::chrono::steady_clock::now();
    if (!fits(key, layout.size(), mBudget)) return nullptr;
    auto placed = std::unique_ptr<PlacedModel>(new PlacedModel(*this, kind, key));
    try {
        placed->mFile = std::make_unique<PlacedModel::File>(mDirectory, kind, path(kind, key));
        const int fd = placed->mFile->fd;
        const size_t payloadAt = payloadOffset(key), total = payloadAt + layout.size();
        // Blocks reserved now: a write through the mapping can never find the disk full.
        if (const int err = ::posix_fallocate(fd, 0, off_t(total)); err != 0) {
            throw IoError(placed->mFile->file + ": cannot reserve " + std::to_string(total) + " bytes: " + std::strerror(err));
        }
        void* map = ::mmap(nullptr, total, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
        if (map == MAP_FAILED) throw IoError(placed->mFile->file + ": cannot map it: " + std::strerror(errno));
        placed->mMapping = std::shared_ptr<const void>(map, [total](const void* m) { ::munmap(const_cast<void*>(m), total); });
        // Large page-cache folios, as write() makes: in 4 KiB ones the next process's
        // find() and render of the entry were 0.04-0.15 s slower (porcine bricks, 790 MiB).
        ::madvise(map, total, MADV_HUGEPAGE);  // advice only
        char* base = static_cast<char*>(map);
        std::memcpy(base + sizeof(Header), key.data().data(), key.data().size());
        placed->mPayloadAt = payloadAt;
        placed->mPayloadSize = layout.size();
        size_t at = 0;
        for (const ModelWriter::Piece& p : layout.pieces()) {
            at = aligned(at);
            placed->mPieces.push_back(base + payloadAt + at);
            if (p.data) std::memcpy(base + payloadAt + at, p.data, p.size);
            at += p.size;
        }
    } catch (const std::exception&) {
        // put() takes over where an entry cannot be placed (and reports what stops it).
        placed.reset();
    }
    mStats.seconds += since(start);
    return placed;
}

namespace {

struct Entry
{
    fs::path path;
    std::uint64_t bytes;
    std::int64_t time;  ///< last modification, ns
};

/// The store's own entries in @a dir: named in its pattern, regular files, with its header.
std::vector<Entry> listEntries(const std::string& dir)
{
    std::vector<Entry> out;
    std::error_code ec;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
        const std::string kind = entryKind(it->path().filename().string());
        if (kind.empty()) continue;
        const EntryFile entry(it->path().string());
        if (!entry.own(kind)) continue;
        const std::int64_t time = std::int64_t(entry.st.st_mtim.tv_sec) * 1000000000 + entry.st.st_mtim.tv_nsec;
        out.push_back(Entry{it->path(), std::uint64_t(entry.st.st_size), time});
    }
    return out;
}

} // namespace

void ModelStore::evict()
{
    std::vector<Entry> all = listEntries(mDirectory);
    std::sort(all.begin(), all.end(), [](const Entry& a, const Entry& b) { return a.time > b.time; });
    std::uint64_t kept = 0;
    for (const Entry& e : all) {
        kept += e.bytes;
        if (kept <= mBudget) continue;
        std::error_code ec;
        if (fs::remove(e.path, ec)) ++mStats.evicted;
        kept -= e.bytes;
    }
}

size_t ModelStore::clear()
{
    size_t n = 0;
    for (const Entry& e : listEntries(mDirectory)) {
        std::error_code ec;
        n += fs::remove(e.path, ec) ? 1 : 0;
    }
    return n;
}

std::uint64_t ModelStore::bytesOnDisk() const
{
    std::uint64_t n = 0;
    for (const Entry& e : listEntries(mDirectory)) n += e.bytes;
    return n;
}

size_t ModelStore::entries() const { return listEntries(mDirectory).size(); }

} // namespace sparse
