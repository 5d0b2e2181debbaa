/// @file ModelCache.h
/// @brief A cache of intermediate models keyed by exactly what each depends on, bounded by a
/// memory budget (least recently used out), and the fingerprints its keys are made of.
#pragma once

#include <sparse/Camera.h>
#include <sparse/Fusion.h>
#include <sparse/Lighting.h>
#include <sparse/Scene.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <limits>
#include <list>
#include <memory>
#include <string>
#include <type_traits>
#include <unordered_map>
#include <vector>

namespace sparse {

/// FNV-1a over bytes: the fingerprints of model keys.
class Fingerprint
{
public:
    Fingerprint& bytes(const void* data, size_t n)
    {
        const auto* p = static_cast<const unsigned char*>(data);
        for (size_t i = 0; i < n; ++i) mHash = (mHash ^ p[i]) * 1099511628211ull;
        return *this;
    }
    template<typename T>
    Fingerprint& add(const T& v)
    {
        static_assert(std::is_trivially_copyable_v<T>);
        return bytes(&v, sizeof(T));
    }
    template<typename T>
    Fingerprint& add(const std::vector<T>& v)
    {
        add(v.size());
        for (const T& x : v) add(x);
        return *this;
    }
    std::uint64_t value() const { return mHash; }

private:
    std::uint64_t mHash = 14695981039346656037ull;
};

/// What a classification does (its tables), whatever scene text produced it.
std::uint64_t fingerprint(const Classifier& classifier);
std::uint64_t fingerprint(const WeightFunction& weights);
std::uint64_t fingerprint(const Lighting& lighting);
std::uint64_t fingerprint(const Camera& camera);

/// @brief Models by key, least recently used evicted to stay within a budget of bytes.
///
/// A model is held by shared pointer, so one evicted while a render still reads it lives
/// until that render lets go. A model larger than the whole budget is returned but not kept.
/// Not thread safe: one session, one thread.
class ModelCache
{
public:
    /// What one get() did.
    struct Event
    {
        std::string key;
        bool hit = false;
        double seconds = 0.0;  ///< build time (0 for a hit)
        size_t bytes = 0;
    };

    explicit ModelCache(size_t budgetBytes = std::numeric_limits<size_t>::max()) : mBudget(budgetBytes) {}

    /// @brief The model under @a key, built by @a build (then sized by @a sizeOf) if absent.
    template<typename T>
    std::shared_ptr<const T> get(const std::string& key, const std::function<std::shared_ptr<const T>()>& build,
                                 const std::function<size_t(const T&)>& sizeOf)
    {
        if (auto it = mIndex.find(key); it != mIndex.end()) {
            mLru.splice(mLru.begin(), mLru, it->second);
            mEvents.push_back(Event{key, true, 0.0, it->second->bytes});
            return std::static_pointer_cast<const T>(it->second->model);
        }
        const auto start = std::chrono::steady_clock::now();
        std::shared_ptr<const T> model = build();
        const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const size_t bytes = sizeOf(*model);
        mEvents.push_back(Event{key, false, seconds, bytes});
        insert(key, model, bytes);
        return model;
    }

    bool contains(const std::string& key) const { return mIndex.count(key) != 0; }
    /// Drop the model under @a key, if any (a render still holding it keeps it alive).
    void erase(const std::string& key);
    size_t size() const { return mLru.size(); }
    size_t bytes() const { return mBytes; }
    size_t budget() const { return mBudget; }
    /// Keys, most recently used first.
    std::vector<std::string> keys() const;
    /// The events since the last call.
    std::vector<Event> takeEvents();
    void clear();

private:
    struct Entry
    {
        std::string key;
        std::shared_ptr<const void> model;
        size_t bytes = 0;
    };
    void insert(const std::string& key, std::shared_ptr<const void> model, size_t bytes);

    size_t mBudget, mBytes = 0;
    std::list<Entry> mLru;  ///< most recently used first
    std::unordered_map<std::string, std::list<Entry>::iterator> mIndex;
    std::vector<Event> mEvents;
};

} // namespace sparse
