// The flat pair kernel (ForcesFlat.inc) once per x86-64 ISA level, and the run-time choice
// between them (Kernel.h). A portable build compiles the rest of the engine for baseline
// x86-64; only these functions carry AVX2 / AVX-512 code, behind a CPU check. Helpers they
// inline from headers (Vec3, the walls) are compiled without a target attribute, so any
// out-of-line copy the linker keeps is baseline code and safe on every CPU.
#include "drumdem/Kernel.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <mutex>
#include <stdexcept>

#include "drumdem/Walls.h"

namespace drumdem {
namespace kernel {
namespace {

#if defined(DRUMDEM_NATIVE_BUILD)
#define DRUMDEM_KERNEL_TARGET
#define DRUMDEM_KERNEL_NAME flatNative
#include "ForcesFlat.inc"
#undef DRUMDEM_KERNEL_TARGET
#undef DRUMDEM_KERNEL_NAME
#else
// x86-64-v4's AVX-512 subset (and v3 under it); 512-bit vectors preferred, as -march=native
// on this project's AVX-512 machine gives.
#define DRUMDEM_KERNEL_TARGET                                                                  \
    __attribute__((target("avx512f,avx512vl,avx512bw,avx512dq,avx512cd,avx2,avx,fma,bmi,bmi2," \
                          "f16c,lzcnt,popcnt,movbe,prefer-vector-width=512")))
#define DRUMDEM_KERNEL_NAME flatAvx512
#include "ForcesFlat.inc"
#undef DRUMDEM_KERNEL_TARGET
#undef DRUMDEM_KERNEL_NAME
// x86-64-v3
#define DRUMDEM_KERNEL_TARGET \
    __attribute__((target("avx2,avx,fma,bmi,bmi2,f16c,lzcnt,popcnt,movbe")))
#define DRUMDEM_KERNEL_NAME flatAvx2
#include "ForcesFlat.inc"
#undef DRUMDEM_KERNEL_TARGET
#undef DRUMDEM_KERNEL_NAME
// baseline x86-64 (SSE2)
#define DRUMDEM_KERNEL_TARGET
#define DRUMDEM_KERNEL_NAME flatDefault
#include "ForcesFlat.inc"
#undef DRUMDEM_KERNEL_TARGET
#undef DRUMDEM_KERNEL_NAME
#endif

template <void (*Periodic)(FlatArgs&), void (*Closed)(FlatArgs&)>
void dispatch(FlatArgs& a) { a.periodic ? Periodic(a) : Closed(a); }

struct Path {
    const char* name;
    FlatFn fn;
    bool (*runs)();
};

const Path kPaths[] = {
#if defined(DRUMDEM_NATIVE_BUILD)
    {"native", &dispatch<&flatNative<true>, &flatNative<false>>, [] { return true; }},
#else
    {"avx512", &dispatch<&flatAvx512<true>, &flatAvx512<false>>,
     [] {
         __builtin_cpu_init();
         return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
                __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq") &&
                __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("avx2") &&
                __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi2");
     }},
    {"avx2", &dispatch<&flatAvx2<true>, &flatAvx2<false>>,
     [] {
         __builtin_cpu_init();
         return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("avx") &&
                __builtin_cpu_supports("fma") && __builtin_cpu_supports("bmi") &&
                __builtin_cpu_supports("bmi2") && __builtin_cpu_supports("f16c") &&
                __builtin_cpu_supports("popcnt");
     }},
    {"default", &dispatch<&flatDefault<true>, &flatDefault<false>>, [] { return true; }},
#endif
};

std::mutex gMutex;
const Path* gChosen = nullptr;

const Path* byName(const std::string& name) {
    for (const Path& p : kPaths)
        if (name == p.name) {
            if (!p.runs()) throw std::invalid_argument("kernel ISA '" + name + "' does not run on this CPU");
            return &p;
        }
    std::string known;
    for (const Path& p : kPaths) known += std::string(known.empty() ? "" : ", ") + p.name;
    throw std::invalid_argument("unknown kernel ISA '" + name + "' (this build has: " + known + ")");
}

const Path* chosen() {
    std::lock_guard<std::mutex> lock(gMutex);
    if (!gChosen) {
        const char* env = std::getenv("DRUMDEM_ISA");
        if (env && *env) gChosen = byName(env);
        else
            for (const Path& p : kPaths)
                if (p.runs()) { gChosen = &p; break; }
    }
    return gChosen;
}

}  // namespace

FlatFn flatKernel() { return chosen()->fn; }
std::string kernelIsa() { return chosen()->name; }
std::vector<std::string> availableIsas() {
    std::vector<std::string> out;
    for (const Path& p : kPaths)
        if (p.runs()) out.push_back(p.name);
    return out;
}
void setKernelIsa(const std::string& name) {
    const Path* p = byName(name);
    std::lock_guard<std::mutex> lock(gMutex);
    gChosen = p;
}
std::string buildIsa() {
#if defined(DRUMDEM_NATIVE_BUILD)
    return "native";
#else
    return "x86-64";
#endif
}

}  // namespace kernel
}  // namespace drumdem
