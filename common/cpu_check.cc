#include "common/cpu_check.h"

#include <cpuid.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#ifndef LOCUS_ARCH
#define LOCUS_ARCH "unknown"
#endif

// Everything the start-up check runs is compiled for plain x86-64, whatever the build's -march:
// on a CPU that lacks the build's extensions it must get as far as saying so.
#define LOCUS_BASELINE __attribute__((target("arch=x86-64")))

namespace locus {
namespace {

struct Feature {
  const char* name;
  int (*has)();
};

// __builtin_cpu_supports takes a string literal, so one function per feature (those the build
// does not require go unused).
#define LOCUS_FEATURE(id, name) \
  [[maybe_unused]] LOCUS_BASELINE int Has_##id() { return __builtin_cpu_supports(name); }
LOCUS_FEATURE(sse3, "sse3")
LOCUS_FEATURE(ssse3, "ssse3")
LOCUS_FEATURE(sse4_1, "sse4.1")
LOCUS_FEATURE(sse4_2, "sse4.2")
LOCUS_FEATURE(popcnt, "popcnt")
LOCUS_FEATURE(aes, "aes")
LOCUS_FEATURE(pclmul, "pclmul")
LOCUS_FEATURE(avx, "avx")
LOCUS_FEATURE(avx2, "avx2")
LOCUS_FEATURE(fma, "fma")
// Four that clang 14's __builtin_cpu_supports does not know: read from CPUID instead (leaf 1
// ECX bits 29, 22 and 26; leaf 0x80000001 ECX bit 5, ABM), with either compiler.
#define LOCUS_CPUID_FEATURE(id, leaf, bit)                      \
  [[maybe_unused]] LOCUS_BASELINE int Has_##id() {              \
    unsigned a = 0, b = 0, c = 0, d = 0;                        \
    return __get_cpuid(leaf, &a, &b, &c, &d) && (c >> bit) & 1; \
  }
LOCUS_CPUID_FEATURE(f16c, 1, 29)
LOCUS_FEATURE(bmi, "bmi")
LOCUS_FEATURE(bmi2, "bmi2")
LOCUS_CPUID_FEATURE(lzcnt, 0x80000001, 5)
LOCUS_CPUID_FEATURE(movbe, 1, 22)
LOCUS_CPUID_FEATURE(xsave, 1, 26)
#undef LOCUS_CPUID_FEATURE
LOCUS_FEATURE(gfni, "gfni")
LOCUS_FEATURE(vpclmulqdq, "vpclmulqdq")
LOCUS_FEATURE(avx512f, "avx512f")
LOCUS_FEATURE(avx512cd, "avx512cd")
LOCUS_FEATURE(avx512vl, "avx512vl")
LOCUS_FEATURE(avx512bw, "avx512bw")
LOCUS_FEATURE(avx512dq, "avx512dq")
LOCUS_FEATURE(avx512ifma, "avx512ifma")
LOCUS_FEATURE(avx512vbmi, "avx512vbmi")
LOCUS_FEATURE(avx512vbmi2, "avx512vbmi2")
LOCUS_FEATURE(avx512vnni, "avx512vnni")
LOCUS_FEATURE(avx512bitalg, "avx512bitalg")
LOCUS_FEATURE(avx512vpopcntdq, "avx512vpopcntdq")
LOCUS_FEATURE(avx512bf16, "avx512bf16")
#undef LOCUS_FEATURE

// The extensions the compiler may use in this build, from its predefined macros (the same
// -march compiles every target of the project). Ends with a null entry.
constexpr Feature kFeatures[] = {
#ifdef __SSE3__
    {"sse3", &Has_sse3},
#endif
#ifdef __SSSE3__
    {"ssse3", &Has_ssse3},
#endif
#ifdef __SSE4_1__
    {"sse4.1", &Has_sse4_1},
#endif
#ifdef __SSE4_2__
    {"sse4.2", &Has_sse4_2},
#endif
#ifdef __POPCNT__
    {"popcnt", &Has_popcnt},
#endif
#ifdef __AES__
    {"aes", &Has_aes},
#endif
#ifdef __PCLMUL__
    {"pclmul", &Has_pclmul},
#endif
#ifdef __AVX__
    {"avx", &Has_avx},
#endif
#ifdef __AVX2__
    {"avx2", &Has_avx2},
#endif
#ifdef __FMA__
    {"fma", &Has_fma},
#endif
#ifdef __F16C__
    {"f16c", &Has_f16c},
#endif
#ifdef __BMI__
    {"bmi", &Has_bmi},
#endif
#ifdef __BMI2__
    {"bmi2", &Has_bmi2},
#endif
#ifdef __LZCNT__
    {"lzcnt", &Has_lzcnt},
#endif
#ifdef __MOVBE__
    {"movbe", &Has_movbe},
#endif
#ifdef __XSAVE__
    {"xsave", &Has_xsave},
#endif
#ifdef __GFNI__
    {"gfni", &Has_gfni},
#endif
#ifdef __VPCLMULQDQ__
    {"vpclmulqdq", &Has_vpclmulqdq},
#endif
#ifdef __AVX512F__
    {"avx512f", &Has_avx512f},
#endif
#ifdef __AVX512CD__
    {"avx512cd", &Has_avx512cd},
#endif
#ifdef __AVX512VL__
    {"avx512vl", &Has_avx512vl},
#endif
#ifdef __AVX512BW__
    {"avx512bw", &Has_avx512bw},
#endif
#ifdef __AVX512DQ__
    {"avx512dq", &Has_avx512dq},
#endif
#ifdef __AVX512IFMA__
    {"avx512ifma", &Has_avx512ifma},
#endif
#ifdef __AVX512VBMI__
    {"avx512vbmi", &Has_avx512vbmi},
#endif
#ifdef __AVX512VBMI2__
    {"avx512vbmi2", &Has_avx512vbmi2},
#endif
#ifdef __AVX512VNNI__
    {"avx512vnni", &Has_avx512vnni},
#endif
#ifdef __AVX512BITALG__
    {"avx512bitalg", &Has_avx512bitalg},
#endif
#ifdef __AVX512VPOPCNTDQ__
    {"avx512vpopcntdq", &Has_avx512vpopcntdq},
#endif
#ifdef __AVX512BF16__
    {"avx512bf16", &Has_avx512bf16},
#endif
    {nullptr, nullptr},
};

// Runs before the program's other static initialisers (priority 101, the first the toolchain
// leaves to programs): on a CPU without the build's extensions the program stops here with the
// missing ones named, instead of dying of SIGILL somewhere inside.
LOCUS_BASELINE __attribute__((constructor(101))) void CheckCpuAtStart() {
  __builtin_cpu_init();
  char missing[256] = "";
  for (const Feature* f = kFeatures; f->name != nullptr; ++f) {
    if (f->has()) continue;
    if (missing[0] != '\0') std::strncat(missing, " ", sizeof(missing) - std::strlen(missing) - 1);
    std::strncat(missing, f->name, sizeof(missing) - std::strlen(missing) - 1);
  }
  if (missing[0] == '\0') return;
  std::fprintf(stderr,
               "%s: this build of locus is compiled for %s (CMake LOCUS_ARCH) and uses CPU "
               "extensions this CPU lacks: %s. Use a build for a lower level (cmake "
               "-DLOCUS_ARCH=x86-64-v2 or x86-64; docs/NN.md, \"Instruction set\").\n",
               program_invocation_short_name, LOCUS_ARCH, missing);
  std::_Exit(1);
}

}  // namespace

const char* BuildArch() { return LOCUS_ARCH; }

std::vector<std::string> RequiredCpuFeatures() {
  std::vector<std::string> names;
  for (const Feature* f = kFeatures; f->name != nullptr; ++f) names.emplace_back(f->name);
  return names;
}

std::vector<std::string> MissingCpuFeatures(bool (*has)(const char* feature)) {
  std::vector<std::string> missing;
  for (const Feature* f = kFeatures; f->name != nullptr; ++f) {
    if (!has(f->name)) missing.emplace_back(f->name);
  }
  return missing;
}

bool CpuHas(const char* feature) {
  for (const Feature* f = kFeatures; f->name != nullptr; ++f) {
    if (std::strcmp(f->name, feature) == 0) return f->has() != 0;
  }
  return false;
}

}  // namespace locus
