#include <sparse/Exceptions.h>
#include <sparse/Resources.h>

#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <new>

namespace sparse {

namespace {

std::atomic<std::uint64_t> gBudget{0};  // 0: not set, use the default

std::uint64_t cgroupLimit()
{
    for (const char* path : {"/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"}) {
        std::ifstream in(path);
        std::uint64_t v = 0;
        if (in >> v && v > 0) return v;  // "max" does not parse: no limit
    }
    return std::numeric_limits<std::uint64_t>::max();
}

} // namespace

std::uint64_t availableMemory()
{
    const long pages = ::sysconf(_SC_PHYS_PAGES), pageSize = ::sysconf(_SC_PAGESIZE);
    const std::uint64_t physical = pages > 0 && pageSize > 0 ? std::uint64_t(pages) * std::uint64_t(pageSize)
                                                             : (std::uint64_t(4) << 30);
    return std::min(physical, cgroupLimit());
}

std::uint64_t memoryBudget()
{
    const std::uint64_t b = gBudget.load();
    return b ? b : availableMemory() / 4 * 3;
}

void setMemoryBudget(std::uint64_t bytes)
{
    if (bytes == 0) throw ValueError("memory budget: expected a size > 0 bytes");
    gBudget.store(bytes);
}

std::uint64_t parseMemorySize(const std::string& text)
{
    auto fail = [&]() -> std::uint64_t {
        throw ValueError("memory size: expected a size such as 512M, 8G, 1.5GiB, 1048576 (bytes) or 50%, got '"
            + text + "'");
    };
    size_t used = 0;
    double v = 0.0;
    try {
        v = std::stod(text, &used);
    } catch (const std::exception&) {
        return fail();
    }
    std::string unit;
    for (size_t i = used; i < text.size(); ++i) unit += char(std::tolower(static_cast<unsigned char>(text[i])));
    double scale = 1.0;
    if (unit == "%") scale = double(availableMemory()) / 100.0;
    else if (unit.empty() || unit == "b") scale = 1.0;
    else if (unit == "k" || unit == "kb" || unit == "kib") scale = 1024.0;
    else if (unit == "m" || unit == "mb" || unit == "mib") scale = 1024.0 * 1024.0;
    else if (unit == "g" || unit == "gb" || unit == "gib") scale = 1024.0 * 1024.0 * 1024.0;
    else if (unit == "t" || unit == "tb" || unit == "tib") scale = 1024.0 * 1024.0 * 1024.0 * 1024.0;
    else return fail();
    const double bytes = v * scale;
    if (!std::isfinite(bytes) || !(bytes >= 1.0) || bytes >= 1.8e19) return fail();
    return std::uint64_t(bytes);
}

std::uint64_t saturatingMul(std::uint64_t a, std::uint64_t b)
{
    std::uint64_t r = 0;
    return __builtin_mul_overflow(a, b, &r) ? std::numeric_limits<std::uint64_t>::max() : r;
}

std::uint64_t saturatingAdd(std::uint64_t a, std::uint64_t b)
{
    std::uint64_t r = 0;
    return __builtin_add_overflow(a, b, &r) ? std::numeric_limits<std::uint64_t>::max() : r;
}

std::shared_ptr<void> allocatePages(size_t bytes)
{
    if (bytes == 0) return nullptr;
    // Huge pages must be aligned to their size: map one more and start on a boundary.
    constexpr size_t kHuge = size_t(2) << 20;
    const size_t mapped = bytes + kHuge;
    void* p = ::mmap(nullptr, mapped, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw std::bad_alloc();
    char* start = reinterpret_cast<char*>((reinterpret_cast<std::uintptr_t>(p) + kHuge - 1) & ~std::uintptr_t(kHuge - 1));
#ifdef MADV_HUGEPAGE
    ::madvise(start, bytes, MADV_HUGEPAGE);  // advice only: without it the pages are 4 KiB
#endif
    return std::shared_ptr<void>(start, [p, mapped](void*) { ::munmap(p, mapped); });
}

std::string formatBytes(std::uint64_t bytes)
{
    if (bytes == std::numeric_limits<std::uint64_t>::max()) return "more than 16 EiB";
    const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
    double v = double(bytes);
    int u = 0;
    while (v >= 1024.0 && u < 6) {
        v /= 1024.0;
        ++u;
    }
    char buf[32];
    std::snprintf(buf, sizeof buf, u == 0 ? "%.0f %s" : "%.1f %s", v, units[u]);
    return buf;
}

void checkMemory(const std::string& what, std::uint64_t bytes)
{
    const std::uint64_t budget = memoryBudget();
    if (bytes <= budget) return;
    throw ResourceError(what + " needs " + formatBytes(bytes) + ", more than the memory budget of "
        + formatBytes(budget) + " (raise it with --memory-limit)");
}

} // namespace sparse
