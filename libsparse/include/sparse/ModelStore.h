/// @file ModelStore.h
/// @brief A persistent store of renderer models on disk, so that the next process rendering
/// the same grids does not build them again.
///
/// An entry is one file, `KIND-KEY.model`, in the store's directory (KIND one of kinds(), KEY
/// 16 lowercase hex digits): a 128-byte header (magic "SPARSEMD", version, kind, key, the
/// sizes of what follows and a 64-bit hash of the payload), then the entry's ModelKey whole
/// (what the model was built from: the grid's content, fingerprint(const openvdb::GridBase&),
/// not its file or name, and the builder's parameters and version), then the payload, each
/// 64-byte aligned. KEY is the hash of the ModelKey. find() opens an entry without blocking
/// and without following links, maps it read-only and checks all of it (header, sizes,
/// ModelKey byte for byte, payload hash) before handing it out: a stale key simply misses,
/// and an entry that fails a check is removed and reported, never trusted.
///
/// The store touches only its own entries: a file that is named like one and is a regular
/// file carrying a header the store wrote (magic, a version it knows, its kind). Anything
/// else in the directory, another program's `weights.model` or a FIFO or a headerless file
/// under an entry's name, is never removed, evicted, counted, replaced or read as a model
/// (one under an entry's name is reported and the model is built without the store).
///
/// put() writes an unnamed or temporary file and renames it into place, so concurrent
/// processes never see half an entry; place() makes such a file at its final size and maps it,
/// for a builder to fill in place before it is named. The store keeps its entries within a byte budget,
/// least recently used out (a hit refreshes an entry's time). Failures to write (a read-only
/// or full disk) are counted and reported, never thrown: the store only ever saves work.
#pragma once

#include <sparse/Exceptions.h>

#include <openvdb/openvdb.h>

#include <cstdint>
#include <cstring>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

namespace sparse {

/// @brief A 64-bit hash of @a size bytes at memory speed (four independent multiply-xor
/// lanes over 8-byte words), in 1 MiB chunks over worker threads when @a threaded (the
/// value does not depend on it). Not cryptographic: it detects corruption and change.
std::uint64_t hashBytes(const void* data, size_t size, bool threaded = true);

/// @brief A fingerprint of a grid's content: value type, transform, background, every
/// leaf's origin, value mask and values, every tile (level, origin, value, state), leaf-
/// parallel. Two grids with equal fingerprints render alike whatever their names or files.
/// FloatGrid, DoubleGrid, Int32Grid and Vec3SGrid; @throw ValueError for others.
std::uint64_t fingerprint(const openvdb::GridBase& grid);

/// @brief What a stored model was built from, whole: the fingerprints of its grids and the
/// builder's parameters and version, as the bytes added in order. value() (a hash of them)
/// names the entry; the entry holds the bytes, and ModelStore::find() takes an entry only
/// when they equal the caller's, so neither a 64-bit collision nor an entry under another
/// entry's name or key is mistaken for the model.
class ModelKey
{
public:
    ModelKey& bytes(const void* data, size_t n)
    {
        mBytes.append(static_cast<const char*>(data), n);
        return *this;
    }
    template<typename T>
    ModelKey& add(const T& v)
    {
        static_assert(std::is_trivially_copyable_v<T>);
        return bytes(&v, sizeof(T));
    }
    /// Its size, then its elements.
    template<typename T>
    ModelKey& add(const std::vector<T>& v)
    {
        static_assert(std::is_trivially_copyable_v<T>);
        add(std::uint64_t(v.size()));
        return bytes(v.data(), v.size() * sizeof(T));
    }
    /// Whether nothing was added (no key: the model is not stored).
    bool empty() const { return mBytes.empty(); }
    /// The hash that names the entry.
    std::uint64_t value() const { return hashBytes(mBytes.data(), mBytes.size(), false); }
    const std::string& data() const { return mBytes; }

private:
    std::string mBytes;
};

/// A read-only view of a stored payload (the mapping lives as long as the view).
class StoredModel
{
public:
    StoredModel(std::shared_ptr<const void> mapping, const char* data, size_t size)
        : mMapping(std::move(mapping)), mData(data), mSize(size) {}
    size_t size() const { return mSize; }
    const std::shared_ptr<const void>& mapping() const { return mMapping; }

    /// @brief The next @a n objects of type T (64-byte aligned in the payload, as
    /// ModelWriter put them). @throw FormatError past the end.
    template<typename T>
    const T* read(size_t n = 1)
    {
        static_assert(std::is_trivially_copyable_v<T>);
        return static_cast<const T*>(next(n, sizeof(T)));
    }
    /// @brief A vector of T written by ModelWriter::vector().
    template<typename T>
    std::vector<T> vector()
    {
        const std::uint64_t n = *read<std::uint64_t>();
        const T* p = read<T>(size_t(n));
        return std::vector<T>(p, p + n);
    }
    /// Whether every byte was read.
    bool atEnd() const { return mOffset == mSize; }

private:
    const void* next(size_t n, size_t each);
    std::shared_ptr<const void> mMapping;
    const char* mData = nullptr;
    size_t mSize = 0, mOffset = 0;
};

/// @brief A payload in pieces (no copy of large arrays): sections 64-byte aligned.
class ModelWriter
{
public:
    /// @a n objects at @a data, which must stay valid until the store has written them.
    template<typename T>
    void write(const T* data, size_t n = 1)
    {
        static_assert(std::is_trivially_copyable_v<T>);
        add(data, n * sizeof(T));
    }
    /// A copy of one value (for small fields).
    template<typename T>
    void value(const T& v)
    {
        static_assert(std::is_trivially_copyable_v<T>);
        mOwned.emplace_back(sizeof(T));
        std::memcpy(mOwned.back().data(), &v, sizeof(T));
        add(mOwned.back().data(), sizeof(T));
    }
    /// @brief Room for @a n objects of type T that ModelStore::place() leaves for its caller
    /// to fill (PlacedModel::piece() of the index returned).
    template<typename T>
    size_t reserve(size_t n)
    {
        static_assert(std::is_trivially_copyable_v<T>);
        add(nullptr, n * sizeof(T));
        return mPieces.size() - 1;
    }
    /// A vector (its size, then its elements).
    template<typename T>
    void vector(const std::vector<T>& v)
    {
        value(std::uint64_t(v.size()));
        write(v.data(), v.size());
    }

    struct Piece
    {
        const void* data;
        size_t size;
    };
    const std::vector<Piece>& pieces() const { return mPieces; }
    /// The payload's size, padding included.
    size_t size() const { return mSize; }

private:
    void add(const void* data, size_t size);
    std::vector<Piece> mPieces;
    std::vector<std::vector<char>> mOwned;
    size_t mSize = 0;
};

class ModelStore;

/// @brief An entry written in place (ModelStore::place()): a file of the store's, its blocks
/// reserved and its payload mapped writable, so that a large model is built straight into it
/// instead of in memory and then copied out. Until commit() it is unnamed (nothing is left of
/// it if the process dies); the mapping outlives the entry's file, whatever becomes of it.
class PlacedModel
{
public:
    PlacedModel(const PlacedModel&) = delete;
    ~PlacedModel();
    /// Where piece @a i of the layout lies: the layout's own data were copied there; a
    /// reserved piece is the caller's to fill before commit().
    void* piece(size_t i) const { return mPieces[i]; }
    /// The mapping, which whoever reads the model keeps alive.
    const std::shared_ptr<const void>& mapping() const { return mMapping; }
    /// @brief Hash the payload, write the header and name the entry, then evict to the budget.
    /// Failures are counted in the store's stats, never thrown; the mapping stays valid.
    void commit();

private:
    friend class ModelStore;
    struct File;
    PlacedModel(ModelStore& store, std::string kind, ModelKey key);
    ModelStore& mStore;
    std::string mKind;
    ModelKey mKey;
    std::unique_ptr<File> mFile;  ///< until commit()
    std::shared_ptr<const void> mMapping;
    size_t mPayloadAt = 0, mPayloadSize = 0;
    std::vector<void*> mPieces;
};

class ModelStore
{
public:
    /// What the store did since it was made.
    struct Stats
    {
        size_t hits = 0, misses = 0, written = 0;
        size_t rejected = 0;      ///< entries that failed a check (removed), and foreign ones
        size_t foreign = 0;       ///< files under an entry's name that are not the store's (left alone)
        size_t writeFailures = 0;  ///< entries that could not be written (a foreign file in the way too)
        size_t evicted = 0;
        std::uint64_t bytesRead = 0, bytesWritten = 0;
        double seconds = 0.0;     ///< spent finding, checking and writing entries
        std::string lastProblem;  ///< the last rejection or write failure, in words
    };

    /// @brief The store in @a directory (made when first written), kept within
    /// @a budgetBytes on disk.
    ModelStore(std::string directory, std::uint64_t budgetBytes);

    /// $SPARSE_MODEL_STORE, else $XDG_CACHE_HOME/sparse/models, else ~/.cache/sparse/models.
    static std::string defaultDirectory();
    /// 4 GiB.
    static constexpr std::uint64_t kDefaultBudget = std::uint64_t(4) << 30;
    /// @brief The kinds of model the store holds (a builder that stores a new kind adds it
    /// here): only files named after these are ever the store's.
    static const std::vector<std::string>& kinds();

    /// @brief The entry of @a kind under @a key, checked; null when absent or rejected.
    /// Never blocks on a FIFO or device under the entry's name. @throw ValueError for a kind
    /// not in kinds().
    std::unique_ptr<StoredModel> find(const std::string& kind, const ModelKey& key);
    /// @brief Store @a payload as the entry of @a kind under @a key (replacing the store's own
    /// entry, never a foreign file), then evict to the budget. A payload larger than the
    /// budget is not stored. @throw ValueError for a kind not in kinds(), or a payload with
    /// a reserved piece.
    void put(const std::string& kind, const ModelKey& key, const ModelWriter& payload);
    /// @brief An entry of @a kind under @a key laid out as @a layout, to be filled in place
    /// and committed (PlacedModel); null where the store cannot place it (over the budget, a
    /// foreign file in its way, a file system without reserved blocks): then put() the model
    /// built in memory, which reports why. @throw ValueError for a kind not in kinds().
    std::unique_ptr<PlacedModel> place(const std::string& kind, const ModelKey& key, const ModelWriter& layout);
    /// @brief Remove the entry of @a kind under @a key, which find() returned but whose
    /// payload its reader refused (@a why), and count it as rejected.
    void discard(const std::string& kind, const ModelKey& key, const std::string& why);
    /// Remove every entry of the store's own (nothing else in the directory); returns how many.
    size_t clear();

    const std::string& directory() const { return mDirectory; }
    std::uint64_t budget() const { return mBudget; }
    /// Bytes of the store's own entries on disk now.
    std::uint64_t bytesOnDisk() const;
    /// The store's own entries on disk now.
    size_t entries() const;
    /// The file that holds (or would hold) the entry of @a kind under @a key.
    std::string path(const std::string& kind, const ModelKey& key) const;
    const Stats& stats() const { return mStats; }

private:
    friend class PlacedModel;
    void evict();
    std::string mDirectory;
    std::uint64_t mBudget;
    Stats mStats;
};

/// @brief The model of @a kind under @a key: read from @a store by @a read(StoredModel&) when
/// it holds it, else made by @a build() and kept there through @a write(const T&,
/// ModelWriter&). An entry that @a read refuses (FormatError) is discarded and built again.
/// Without a store, build() alone.
template<typename T, typename ReadFn, typename BuildFn, typename WriteFn>
T findOrBuild(ModelStore* store, const std::string& kind, const ModelKey& key, const ReadFn& read, const BuildFn& build,
              const WriteFn& write)
{
    if (!store) return build();
    if (std::unique_ptr<StoredModel> stored = store->find(kind, key)) {
        try {
            return read(*stored);
        } catch (const FormatError& e) {
            store->discard(kind, key, e.what());
        }
    }
    T model = build();
    ModelWriter out;
    write(model, out);
    store->put(kind, key, out);
    return model;
}

} // namespace sparse
