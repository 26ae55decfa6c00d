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
# No test runs locus-bench: the sanitizer preset leaves it out.
option(LOCUS_BUILD_BENCHMARKS "Build locus-bench (with LOCUS_BUILD_TESTS)" ON)
option(LOCUS_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
# The instruction set of every target (-march): the build machine's own (native), or a stated
# x86-64 level for binaries that run on other machines (a package, a cluster's image).
set(LOCUS_ARCH "native" CACHE STRING
    "-march of the build: native, x86-64, x86-64-v2, x86-64-v3 (AVX2, FMA) or x86-64-v4 (AVX-512)")
set(LOCUS_ARCHES native x86-64 x86-64-v2 x86-64-v3 x86-64-v4)
set_property(CACHE LOCUS_ARCH PROPERTY STRINGS ${LOCUS_ARCHES})
if(DEFINED LOCUS_NATIVE AND NOT LOCUS_NATIVE AND LOCUS_ARCH STREQUAL "native")
  # The option before LOCUS_ARCH: OFF meant plain x86-64.
  message(WARNING "LOCUS_NATIVE=OFF is now LOCUS_ARCH=x86-64; building for x86-64")
  set(LOCUS_ARCH x86-64 CACHE STRING "" FORCE)
endif()
if(NOT LOCUS_ARCH IN_LIST LOCUS_ARCHES)
  message(FATAL_ERROR "LOCUS_ARCH is '${LOCUS_ARCH}'; it must be one of: ${LOCUS_ARCHES}")
endif()
option(LOCUS_MPI "Data-parallel learner ranks over MPI (libopenmpi-dev); off: one learner process"
       ON)
option(LOCUS_ONEDNN "Run the float32 Conv2d and Linear kernels on oneDNN (libdnnl-dev); off: Eigen"
       ON)
# The Python module (deploy/python: `import locus`, pybind11 and numpy). It links the static
# libraries of the env and the policies into a shared object, so those are compiled with -fPIC
# (deploy/python/CMakeLists.txt). The sanitizer preset leaves it out: an ASan-instrumented
# extension needs the ASan runtime preloaded into the interpreter, which a test of what users
# import should not need.
if(LOCUS_SANITIZE OR LOCUS_FUZZ)
  set(LOCUS_PYTHON_DEFAULT OFF)
else()
  set(LOCUS_PYTHON_DEFAULT ON)
endif()
option(LOCUS_PYTHON "Build the Python module (pybind11-dev, python3-numpy)" ${LOCUS_PYTHON_DEFAULT})

# Warnings for our own targets only (generated code is compiled without them).
set(LOCUS_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast
    -Wcast-align -Woverloaded-virtual -Wnull-dereference -Wformat=2)
if(LOCUS_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()
# Every program checks at start that the CPU has the extensions of its -march (locus_cpu_check,
# common/cpu_check.h). Eigen's AVX-512 kernels once measured 1.4-1.6x faster than AVX2 (docs/NN.md,
# "Instruction set"). GCC 12 raises false -Wmaybe-uninitialized inside its AVX-512 intrinsics
# (GCC PR 105593), silenced.
add_compile_options(-march=${LOCUS_ARCH})
if(NOT LOCUS_ARCH STREQUAL "x86-64")
  add_compile_options(-Wno-maybe-uninitialized)
endif()
message(STATUS "LOCUS_ARCH: -march=${LOCUS_ARCH}")

find_package(Threads REQUIRED)
find_package(OpenMP REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Protobuf 3.21 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.11 REQUIRED)
# Episode replays (learner/replay.h): cairo draws them and writes the PNG, giflib the GIF.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
# locus-monitor's HTTP server (and its test's client): Debian's cpp-httplib.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)
find_package(GIF 5 REQUIRED)
# Fast DDS 2.9 as packaged: imported targets `fastrtps` and `fastcdr` (no namespaced ones).
find_package(fastcdr REQUIRED)
find_package(fastrtps 2.9 REQUIRED)
find_program(FASTDDSGEN fastddsgen REQUIRED)
if(LOCUS_MPI)
  set(MPI_CXX_SKIP_MPICXX ON)  # the C API only: no deprecated C++ bindings
  find_package(MPI COMPONENTS CXX)
  if(NOT MPI_CXX_FOUND)
    message(FATAL_ERROR "LOCUS_MPI is ON but MPI was not found: install it with `sudo apt-get "
                        "install libopenmpi-dev openmpi-bin` (or run deploy/install-deps.sh), or "
                        "configure with -DLOCUS_MPI=OFF for a learner of one process")
  endif()
endif()
# oneDNN 2.x as packaged (libdnnl-dev, OpenMP runtime). Found by header and library rather than
# its CMake package, which also requires the OpenCL headers (only recommended by libdnnl-dev,
# and its GPU engine is not used here).
if(LOCUS_ONEDNN)
  find_path(DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
  find_library(DNNL_LIBRARY dnnl)
  if(NOT DNNL_INCLUDE_DIR OR NOT DNNL_LIBRARY)
    message(FATAL_ERROR "LOCUS_ONEDNN is ON but oneDNN (oneapi/dnnl/dnnl.hpp, libdnnl) was not "
                        "found: install it with `sudo apt-get install libdnnl-dev` (or run "
                        "deploy/install-deps.sh), or configure with -DLOCUS_ONEDNN=OFF to use the "
                        "Eigen kernels only")
  endif()
  add_library(locus::dnnl UNKNOWN IMPORTED)
  set_target_properties(locus::dnnl PROPERTIES IMPORTED_LOCATION ${DNNL_LIBRARY}
                                               INTERFACE_INCLUDE_DIRECTORIES ${DNNL_INCLUDE_DIR})
  message(STATUS "oneDNN: ${DNNL_LIBRARY}")
endif()

# locus_warnings(TARGET): the project's warnings on one of its own targets.
function(locus_warnings target)
  target_compile_options(${target} PRIVATE "$<$<COMPILE_LANGUAGE:CXX>:${LOCUS_WARNINGS}>")
endfunction()

# Unity builds: both presets set CMAKE_UNITY_BUILD, so each target compiles its sources in
# batches of 8 per translation unit and parses the heavy headers (Fast DDS, Protobuf, Eigen,
# GoogleTest) once per batch instead of once per file. On the 2-core CI machine's kind, from
# scratch: the release build 419 s -> 265 s, the sanitizer build 654 s -> 400 s. So a source's
# file-local names (anonymous namespaces) must not clash with another source's of the same
# target; helpers shared by tests live in headers (tests/process_util.h, tests/env/...).
# -DCMAKE_UNITY_BUILD=OFF compiles file by file (faster to rebuild one changed file).
# Precompiled headers: CLI11, nlohmann/json, Eigen, spdlog, fmt, the standard library and the
# generated config schema cost 1-10 s each to parse. One precompiled header of them serves the
# programs (the mains and locus-bench) and one, with GoogleTest, the learner and distributed test
# binaries; measured on the release build, each saves 3-20 s per file that uses it. The other
# targets read fewer of these headers and compile faster without (loading a precompiled header
# costs seconds too). Each is made by a target of one empty source (locus_pch_programs,
# locus_pch_tests) with the flags of its users; -Winvalid-pch says so should a user's flags ever
# stop matching. -DLOCUS_PCH=OFF builds without.
option(LOCUS_PCH "Precompile the heavy headers of the programs and the larger tests" ON)
set(LOCUS_PCH_HEADERS <algorithm> <array> <atomic> <chrono> <cmath> <cstdint> <cstdio> <cstring>
    <filesystem> <fstream> <functional> <map> <memory> <mutex> <optional> <set> <sstream>
    <string> <thread> <unordered_map> <utility> <vector> <Eigen/Core> <spdlog/spdlog.h>
    <fmt/format.h> <CLI/CLI.hpp> <nlohmann/json.hpp> [["common/proto/config.pb.h"]])
# locus_pch(TARGET programs|tests): TARGET uses that precompiled header.
function(locus_pch target kind)
  if(NOT LOCUS_PCH)
    return()
  endif()
  set(owner locus_pch_${kind})
  if(NOT TARGET ${owner})
    set(source ${PROJECT_BINARY_DIR}/${owner}.cc)
    file(CONFIGURE OUTPUT ${source} CONTENT "// Empty: its target makes a precompiled header.\n")
    add_library(${owner} OBJECT ${source})
    locus_warnings(${owner})
    target_link_libraries(${owner} PRIVATE locus_common CLI11::CLI11 nlohmann_json::nlohmann_json)
    if(kind STREQUAL "tests")
      target_link_libraries(${owner} PRIVATE GTest::gtest GTest::gmock)
      target_precompile_headers(${owner} PRIVATE ${LOCUS_PCH_HEADERS} <gtest/gtest.h> <gmock/gmock.h>)
    else()
      target_precompile_headers(${owner} PRIVATE ${LOCUS_PCH_HEADERS})
    endif()
  endif()
  target_precompile_headers(${target} REUSE_FROM ${owner})
  target_compile_options(${target} PRIVATE -Winvalid-pch)
endfunction()

add_subdirectory(common)
add_subdirectory(idl)
add_subdirectory(env)
add_subdirectory(actor)
add_subdirectory(learner)
if(LOCUS_PYTHON)
  add_subdirectory(deploy/python)
endif()

# The layering rule (docs/ARCHITECTURE.md): dependencies run common <- env <- the acting side
# (actor/) <- the learner, and idl/ (DDS) sits beside env/. Checked on every build: a source file
# that includes a header its folder may not see fails the build, naming the file and line.
set(LOCUS_LAYERING_SCRIPT ${PROJECT_BINARY_DIR}/check_layering.cmake)
file(WRITE ${LOCUS_LAYERING_SCRIPT} [=[
# folder|the include prefixes (and system headers) it may not use|the headers under those
# prefixes it may still include. Inside learner/, each library's folder sees only the folders
# it builds on (learner/CMakeLists.txt), and only dist/ and the programs see Fast DDS.
set(L "learner")
set(rules
  "common|learner/ actor/ env/ idl/ fastdds/ fastrtps/ fastcdr/"
  "env|learner/ actor/ idl/ common/nn/ fastdds/ fastrtps/ fastcdr/"
  "idl|learner/ actor/"
  "actor|learner/"
  "${L}/eval|${L}/ actor/ idl/ fastdds/ fastrtps/|${L}/eval/"
  "${L}/replay|${L}/ actor/ idl/ fastdds/ fastrtps/|${L}/replay/"
  "${L}/pretrain|${L}/ actor/ idl/ fastdds/ fastrtps/|${L}/pretrain/ ${L}/eval/"
  "${L}/training|${L}/ idl/ fastdds/ fastrtps/|${L}/training/ ${L}/pretrain/ ${L}/eval/"
  "${L}/ddqn|${L}/ idl/ fastdds/ fastrtps/|${L}/ddqn/ ${L}/training/ ${L}/pretrain/ ${L}/eval/"
  "${L}/report|${L}/ idl/ fastdds/ fastrtps/|${L}/report/ ${L}/training/ ${L}/pretrain/ ${L}/eval/ ${L}/replay/"
  "${L}/dist|${L}/|${L}/dist/ ${L}/training/ ${L}/pretrain/ ${L}/eval/"
  "${L}/mpi|${L}/ idl/ fastdds/ fastrtps/|${L}/mpi/ ${L}/training/collective.h"
  "${L}/monitor|${L}/ fastrtps/|${L}/monitor/ ${L}/dist/chunk_ingest.h")
set(broken 0)
foreach(rule ${rules})
  string(REPLACE "|" ";" parts "${rule}")
  list(GET parts 0 dir)
  list(GET parts 1 banned)
  string(REPLACE " " ";" banned "${banned}")
  set(allowed "")
  list(LENGTH parts nparts)
  if(nparts GREATER 2)
    list(GET parts 2 allowed)
    string(REPLACE " " ";" allowed "${allowed}")
  endif()
  file(GLOB_RECURSE sources "${SOURCE_DIR}/${dir}/*.h" "${SOURCE_DIR}/${dir}/*.cc")
  foreach(source ${sources})
    file(STRINGS "${source}" lines REGEX "^[ \t]*#[ \t]*include")
    foreach(line ${lines})
      foreach(prefix ${banned})
        set(exempt 0)
        foreach(ok ${allowed})
          if(line MATCHES "#[ \t]*include[ \t]*[<\"]${ok}")
            set(exempt 1)
          endif()
        endforeach()
        if(NOT exempt AND line MATCHES "#[ \t]*include[ \t]*[<\"]${prefix}")
          file(RELATIVE_PATH rel "${SOURCE_DIR}" "${source}")
          message(SEND_ERROR "layering: ${rel}: '${line}': ${dir}/ may not include ${prefix}")
          set(broken 1)
        endif()
      endforeach()
    endforeach()
  endforeach()
endforeach()
if(broken)
  message(FATAL_ERROR "layering: dependencies must run common <- env <- actor <- learner, and "
                      "inside learner/ as learner/CMakeLists.txt orders its libraries "
                      "(docs/ARCHITECTURE.md)")
endif()
]=])
add_custom_target(locus_layering ALL
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -P ${LOCUS_LAYERING_SCRIPT}
  COMMENT "layering check (common <- env <- actor <- learner)" VERBATIM)

# The libFuzzer targets of tests/fuzz (clang only; deploy/fuzz.sh configures build/fuzz).
option(LOCUS_FUZZ "Build the libFuzzer targets (tests/fuzz); needs clang" OFF)
if(LOCUS_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

if(LOCUS_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  find_package(benchmark REQUIRED)
  add_subdirectory(tests)
endif()

# Installation (`cmake --install build/release --prefix /usr/local`, or the .deb of
# `cpack -G DEB` in the build directory): the four programs, the DDS profiles (an installed
# binary finds PREFIX/share/locus/dds/locus_profiles.xml without the source tree), the configs,
# the set-up-free scripts and the trained models.
include(GNUInstallDirs)
install(TARGETS locus-learner locus-actor locus-agent locus-eval locus-report locus-monitor
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES deploy/dds/locus_profiles.xml DESTINATION ${CMAKE_INSTALL_DATADIR}/locus/dds)
install(DIRECTORY deploy/configs/ DESTINATION ${CMAKE_INSTALL_DATADIR}/locus/configs
        FILES_MATCHING PATTERN "*.textproto")
install(PROGRAMS deploy/security/make-certs.sh deploy/plot_run.sh deploy/locus_model.py
        DESTINATION ${CMAKE_INSTALL_DATADIR}/locus/scripts)
install(DIRECTORY common/proto/ DESTINATION ${CMAKE_INSTALL_DATADIR}/locus/proto/common/proto
        FILES_MATCHING PATTERN "*.proto")
install(FILES idl/locus.idl DESTINATION ${CMAKE_INSTALL_DATADIR}/locus/idl)
install(DIRECTORY models/ DESTINATION ${CMAKE_INSTALL_DATADIR}/locus/models
        FILES_MATCHING PATTERN "policy.pb" PATTERN "eval.json" PATTERN "README.md"
        PATTERN "wip" EXCLUDE)

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME locus)
set(CPACK_PACKAGE_CONTACT "locus developers <locus@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
    "Distributed actor-learner MADRL for radioactive source localization (Fast DDS)")
# Depends comes from the binaries themselves: dpkg-shlibdeps (dpkg-dev, with build-essential)
# reads the shared libraries that each shipped program and module links (Fast DDS, Protobuf,
# oneDNN, Open MPI where LOCUS_MPI is on, cairo, ...) and names the Debian packages that hold
# them, with their minimal versions; no hand-kept list. CleanRootTest (tests/install) installs
# the package into a fresh Debian 12 root with apt and runs every program it ships.
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
# What no binary links: locus-report draws its figures with gnuplot, and the Python module
# (`import locus`, built for the build machine's python3 minor version) needs numpy; everything
# else runs without them. Suggested: mpirun for the learner ranks, openssl for make-certs.sh, and
# protobuf for Python and protoc for the model reader scripts/locus_model.py (with numpy).
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "gnuplot-nox")
if(LOCUS_PYTHON)
  set(CPACK_DEBIAN_PACKAGE_RECOMMENDS
      "gnuplot-nox, python3 (>= ${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}), python3 (<< ${Python_VERSION_MAJOR}.${LOCUS_PYTHON_NEXT_MINOR}), python3-numpy")
endif()
set(CPACK_DEBIAN_PACKAGE_SUGGESTS "openssl, python3-protobuf, protobuf-compiler")
if(NOT LOCUS_PYTHON)
  string(APPEND CPACK_DEBIAN_PACKAGE_SUGGESTS ", python3-numpy")
endif()
if(LOCUS_MPI)
  string(PREPEND CPACK_DEBIAN_PACKAGE_SUGGESTS "openmpi-bin, ")
endif()
# The package states the instruction set it was built for (LOCUS_ARCH) in its file name and
# description; deploy/package.sh builds one for a stated x86-64 level. A package of a native
# build runs only on CPUs like the build machine's: cpack warns (deploy/cpack_options.cmake).
set(CPACK_PACKAGE_DESCRIPTION
    "Built for ${LOCUS_ARCH} (CMake LOCUS_ARCH); its programs check at start that the CPU has it.")
set(CPACK_DEBIAN_FILE_NAME "locus_${PROJECT_VERSION}_amd64-${LOCUS_ARCH}.deb")
set(CPACK_LOCUS_ARCH ${LOCUS_ARCH})
set(CPACK_PROJECT_CONFIG_FILE ${PROJECT_SOURCE_DIR}/deploy/cpack_options.cmake)
include(CPack)
