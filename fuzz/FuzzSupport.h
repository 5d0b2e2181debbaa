// Shared by the libFuzzer targets: a per-process scratch file for readers that take paths.
#pragma once

#include <sparse/Exceptions.h>
#include <sparse/Resources.h>

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>

namespace sparse::fuzz {

/// A scratch path with extension @a ext, in /dev/shm when it exists (no disk wear).
inline std::string scratchPath(const std::string& ext)
{
    const char* dir = std::filesystem::is_directory("/dev/shm") ? "/dev/shm" : "/tmp";
    return std::string(dir) + "/sparse_fuzz_" + std::to_string(::getpid()) + ext;
}

/// Write @a size bytes to @a path (replacing it).
inline void writeScratch(const std::string& path, const std::uint8_t* data, size_t size)
{
    std::FILE* f = std::fopen(path.c_str(), "wb");
    if (!f) std::abort();
    if (size) std::fwrite(data, 1, size, f);
    std::fclose(f);
}

/// Budget for every target: a claim past it must be refused, not allocated.
inline void setFuzzBudget() { setMemoryBudget(std::uint64_t(256) << 20); }

} // namespace sparse::fuzz
