/// @file raycast/lanes/Dispatch.cc
/// @brief Picks the lane kernel once per process (baseline code: no AVX here).
#include "March.h"

#include <sparse/Exceptions.h>

#include <cstdlib>
#include <string>

namespace sparse::raycast::lanes {

namespace {

const Kernel kSse2{"sse2", 4, &marchSse2};
const Kernel kAvx2{"avx2", 8, &marchAvx2};
const Kernel kAvx512{"avx512", 16, &marchAvx512};

bool runs(const Kernel& k)
{
    if (&k == &kAvx512) return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq");
    if (&k == &kAvx2) return __builtin_cpu_supports("avx2");
    return true;  // x86-64 has SSE2
}

const Kernel* pick()
{
    __builtin_cpu_init();
    const char* forced = std::getenv("SPARSE_ISA");
    if (!forced || !*forced) {
        if (runs(kAvx512)) return &kAvx512;
        if (runs(kAvx2)) return &kAvx2;
        return &kSse2;
    }
    const std::string isa(forced);
    if (isa == "scalar") return nullptr;
    for (const Kernel* k : {&kSse2, &kAvx2, &kAvx512}) {
        if (isa != k->isa) continue;
        if (!runs(*k)) {
            throw ValueError("SPARSE_ISA=" + isa + ": this CPU cannot run " + isa + " (it runs " +
                             (runs(kAvx2) ? "scalar, sse2, avx2" : "scalar, sse2") + ")");
        }
        return k;
    }
    throw ValueError("SPARSE_ISA=" + isa + ": unknown instruction set; expected scalar, sse2, avx2 or avx512");
}

} // namespace

const Kernel* kernel()
{
    static const Kernel* const picked = pick();
    return picked;
}

} // namespace sparse::raycast::lanes
