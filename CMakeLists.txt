# locus: distributed actor-learner MADRL for radiation source localization.
cmake_minimum_required(VERSION 3.25)
project(locus VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(LOCUS_BUILD_TESTS "Build the GoogleTest suites and benchmarks" ON)
option(LOCUS_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(LOCUS_NATIVE "Tune for the build machine (-march=native); off for portable binaries" ON)

# Warnings for our own targets only (generated code is compiled without them).
set(LOCUS_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast
    -Wcast-align -Woverloaded-virtual -Wnull-dereference -Wformat=2)
if(LOCUS_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()
if(LOCUS_NATIVE)
  # Eigen's AVX-512 kernels measured 1.4-1.6x faster than AVX2 here (locus-bench nn). GCC 12
  # raises false -Wmaybe-uninitialized inside its AVX-512 intrinsics (GCC PR 105593), silenced.
  add_compile_options(-march=native -Wno-maybe-uninitialized)
endif()

find_package(Threads REQUIRED)
find_package(OpenMP REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Protobuf 3.21 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.11 REQUIRED)
# Fast DDS 2.9 as packaged: imported targets `fastrtps` and `fastcdr` (no namespaced ones).
find_package(fastcdr REQUIRED)
find_package(fastrtps 2.9 REQUIRED)
find_program(FASTDDSGEN fastddsgen REQUIRED)

# locus_warnings(TARGET): the project's warnings on one of its own targets.
function(locus_warnings target)
  target_compile_options(${target} PRIVATE ${LOCUS_WARNINGS})
endfunction()

add_subdirectory(common)
add_subdirectory(idl)
add_subdirectory(env)
add_subdirectory(learner)
add_subdirectory(actor)

if(LOCUS_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  find_package(benchmark REQUIRED)
  add_subdirectory(tests)
endif()
