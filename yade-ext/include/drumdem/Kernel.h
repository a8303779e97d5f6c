#pragma once
// The flat (SIMD) pair kernel of the paper's law, compiled once per x86-64 ISA level in one
// translation unit (src/Kernels.cpp includes src/ForcesFlat.inc under three GCC target
// attributes) and chosen at run time from the CPU (__builtin_cpu_supports), so one portable
// binary runs on any x86-64 and still uses AVX-512 where there is one. Every path computes
// the same IEEE operations in the same order (-ffp-contract=off, no fast-math: no FMA, no
// reassociation), so the results are bit-identical whatever the path (tests/test_isa.py).
//
// DRUMDEM_ISA=avx512|avx2|default in the environment forces a path (one the CPU lacks is
// refused at the first force evaluation); setKernelIsa() does the same from code.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "drumdem/ContactLaw.h"
#include "drumdem/Simulation.h"
#include "drumdem/Walls.h"

namespace drumdem {
namespace kernel {

/// Everything one evaluation of the flat path reads and writes.
struct FlatArgs {
    std::size_t n = 0, nslot = 0;
    int threads = 1;
    bool periodic = false, clip = true;
    double L = 0, halfL = 0, gx = 0, gy = 0, gz = 0;
    double KN[3], GN[3], GT[3], MU[3];  // per pair kind, γ_t after the slip cap
    const SimParams* params = nullptr;
    const walls::WallList* walls = nullptr;
    const ContactParams (*wallP)[2] = nullptr;
    const PosRad* P = nullptr;
    const Motion* M = nullptr;
    const std::int32_t *ROW = nullptr, *NBR = nullptr, *START = nullptr, *INSTART = nullptr,
                       *INSLOT = nullptr;
    const double* MASS = nullptr;
    PairResult* PR = nullptr;
    double *FX = nullptr, *FY = nullptr, *FZ = nullptr, *TX = nullptr, *TY = nullptr, *TZ = nullptr;
    // out: the deepest wall overlap and the deepest pair overlap of this evaluation
    double worstWalls = 0.0, worstPairs = 0.0;
};

using FlatFn = void (*)(FlatArgs&);

/// The path in use (chosen on first call: DRUMDEM_ISA, else the best the CPU runs).
FlatFn flatKernel();
/// Its name: "avx512", "avx2", "default" (portable build) or "native" (-march=native build).
std::string kernelIsa();
/// The paths this binary holds that this CPU can run, best first.
std::vector<std::string> availableIsas();
/// Force a path by name (std::invalid_argument if unknown or not runnable here).
void setKernelIsa(const std::string& name);
/// What the rest of the engine was compiled for: "x86-64" (portable) or "native".
std::string buildIsa();

}  // namespace kernel
}  // namespace drumdem
