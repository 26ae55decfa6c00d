// The instruction set a build was compiled for, and the check that the CPU has it: every program
// links locus_cpu_check, which refuses to start on a CPU without the build's extensions, naming
// them, before any of the program's own code runs (docs/NN.md, "Instruction set").
#pragma once

#include <string>
#include <vector>

namespace locus {

// The -march the build used (CMake's LOCUS_ARCH): "native" or an x86-64 level such as
// "x86-64-v3".
const char* BuildArch();

// The CPU extensions this build's code may use, by GCC's __builtin_cpu_supports names: every one
// the compiler's -march enabled beyond x86-64's SSE2, in a fixed order (empty for -march=x86-64).
std::vector<std::string> RequiredCpuFeatures();

// Those of RequiredCpuFeatures() for which has(name) is false.
std::vector<std::string> MissingCpuFeatures(bool (*has)(const char* feature));

// Whether this CPU has `feature`, one of RequiredCpuFeatures() (false for any other name).
bool CpuHas(const char* feature);

}  // namespace locus
