/// @file raycast/lanes/Dispatch.cc
/// @brief Picks the lane kernel once per process (baseline code: no AVX here).
#include "Setup.h"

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
    if (&k == &kAvx512) {
        return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("popcnt");
    }
    if (&k == &kAvx2) return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt");
    return true;  // x86-64 has SSE2
}

const Kernel* pick()
{
    __builtin_cpu_init();
    const char* forced = std::getenv("SPARSE_ISA");
    // Measured (docs/performance.md): eight AVX2 lanes beat sixteen AVX-512 ones (a ray's
    // samples in one brick fill eight, not sixteen), and the scalar loop, whose trilinear
    // step is already SSE over the four channels, beats four SSE2 lanes.
    if (!forced || !*forced) return runs(kAvx2) ? &kAvx2 : nullptr;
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

void setLights(const ShadingLights& lights, std::vector<Light>& storage, Lights& out)
{
    storage.clear();
    for (const ShadingLights::Entry& e : lights.lights) {
        Light l;
        l.point = e.point;
        for (int k = 0; k < 3; ++k) {
            l.vector[k] = e.vector[k];
            l.radiance[k] = e.radiance[k];
        }
        storage.push_back(l);
    }
    for (int k = 0; k < 3; ++k) out.ambient[k] = lights.ambient[k];
    out.lights = {storage.data(), storage.data() + storage.size()};
}

const Kernel* kernel()
{
    static const Kernel* const picked = pick();
    return picked;
}

} // namespace sparse::raycast::lanes
