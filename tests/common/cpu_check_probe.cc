// A program that does nothing but start: tests/CMakeLists.txt builds it for x86-64-v4, so that
// CpuCheckTest sees the start-up check stop it on a CPU without AVX-512.
#include <cstdio>

int main() {
  std::puts("started");
  return 0;
}
