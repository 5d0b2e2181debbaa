/// @file Resources.h
/// @brief The memory budget: what a conversion, a load or a render may allocate.
///
/// Every allocation whose size comes from an input (dims in a header, active tiles in a
/// grid, an image size, a model) is checked against the budget before it is made, so a
/// header of a few hundred bytes cannot claim gigabytes. The budget defaults to 3/4 of the
/// memory this process may use (physical memory, or the cgroup's limit when lower).
#pragma once

#include <cstdint>
#include <string>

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

} // namespace sparse
