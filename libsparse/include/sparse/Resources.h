/// @file Resources.h
/// @brief The memory budget: what a conversion, a load or a render may allocate.
///
/// Every allocation whose size comes from an input (dims in a header, active tiles in a
/// grid, an image size, a model) is checked against the budget before it is made, so a
/// header of a few hundred bytes cannot claim gigabytes. The budget defaults to 3/4 of the
/// memory this process may use (physical memory, or the cgroup's limit when lower).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <type_traits>
#include <utility>

namespace sparse {

/// Physical memory of the machine, or the cgroup's memory limit when it is lower (bytes).
std::uint64_t availableMemory();

/// The budget in bytes (default: 3/4 of availableMemory()).
std::uint64_t memoryBudget();

/// Set the budget (bytes, > 0). @throw ValueError for 0.
void setMemoryBudget(std::uint64_t bytes);

/// @brief Parse a memory size: "512M", "8G", "1.5GiB", "1048576" (bytes) or "50%" (of
/// availableMemory()). @throw ValueError for anything else, zero or a negative size.
std::uint64_t parseMemorySize(const std::string& text);

/// @brief @throw ResourceError "WHAT needs BYTES, more than the memory budget of LIMIT
/// (--memory-limit)" when @a bytes exceed the budget.
void checkMemory(const std::string& what, std::uint64_t bytes);

/// @a a * @a b, or UINT64_MAX when the product overflows (sizes that cannot fit anything).
std::uint64_t saturatingMul(std::uint64_t a, std::uint64_t b);
/// @a a + @a b, or UINT64_MAX when the sum overflows.
std::uint64_t saturatingAdd(std::uint64_t a, std::uint64_t b);

/// "12.3 MiB" style sizes.
std::string formatBytes(std::uint64_t bytes);

/// @brief Raw memory for large arrays filled in parallel: whole pages, advised as
/// transparent huge pages, untouched until written. The first write to a page is a page
/// fault, and on the virtual machines here a fault costs about 10 us, i.e. 2.5 s for a
/// GiB of 4 KiB pages written by one thread: filling from worker threads into huge pages
/// takes a fraction of it. @a bytes of 0 gives a null pointer.
std::shared_ptr<void> allocatePages(size_t bytes);

/// @brief @a n objects of a trivially destructible type in allocatePages() memory, left
/// unconstructed: the caller writes every element (in parallel) before reading it.
template<typename T>
class PageArray
{
    static_assert(std::is_trivially_destructible_v<T>);

public:
    PageArray() = default;
    explicit PageArray(size_t n) : mMemory(allocatePages(n * sizeof(T))), mData(static_cast<T*>(mMemory.get())), mSize(n) {}
    /// @brief A view of @a n objects at @a data inside @a memory (e.g. a read-only mapping of
    /// a stored model: then it must not be written), which it keeps alive.
    PageArray(std::shared_ptr<const void> memory, const T* data, size_t n)
        : mMemory(std::const_pointer_cast<void>(std::move(memory))), mData(const_cast<T*>(data)), mSize(n) {}
    PageArray(PageArray&& o) noexcept { *this = std::move(o); }
    PageArray& operator=(PageArray&& o) noexcept
    {
        mMemory = std::move(o.mMemory);
        mData = std::exchange(o.mData, nullptr);
        mSize = std::exchange(o.mSize, 0);
        return *this;
    }
    size_t size() const { return mSize; }
    bool empty() const { return mSize == 0; }
    T* data() { return mData; }
    const T* data() const { return mData; }
    T& operator[](size_t i) { return mData[i]; }
    const T& operator[](size_t i) const { return mData[i]; }

private:
    std::shared_ptr<void> mMemory;
    T* mData = nullptr;
    size_t mSize = 0;
};

} // namespace sparse
