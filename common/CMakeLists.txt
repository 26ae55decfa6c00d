# locus_common: status, RNG, config schema and loading (and, later, the NN library).

# locus_protobuf(OUT_SRCS proto...): compiles protos (paths relative to the project root) into
# ${PROJECT_BINARY_DIR}, so that includes read "common/proto/x.pb.h" from both trees.
function(locus_protobuf out_srcs)
  set(srcs)
  foreach(proto ${ARGN})
    get_filename_component(stem ${proto} NAME_WE)
    get_filename_component(dir ${proto} DIRECTORY)
    set(cc ${PROJECT_BINARY_DIR}/${dir}/${stem}.pb.cc)
    set(h ${PROJECT_BINARY_DIR}/${dir}/${stem}.pb.h)
    add_custom_command(OUTPUT ${cc} ${h}
      COMMAND protobuf::protoc --cpp_out=${PROJECT_BINARY_DIR} -I ${PROJECT_SOURCE_DIR}
              ${PROJECT_SOURCE_DIR}/${proto}
      DEPENDS ${PROJECT_SOURCE_DIR}/${proto} protobuf::protoc
      COMMENT "protoc ${proto}" VERBATIM)
    # Generated code is not held to the project's warning flags.
    set_source_files_properties(${cc} PROPERTIES COMPILE_OPTIONS "-w")
    list(APPEND srcs ${cc})
  endforeach()
  set(${out_srcs} ${srcs} PARENT_SCOPE)
endfunction()

locus_protobuf(LOCUS_COMMON_PROTO_SRCS common/proto/config.proto common/proto/model.proto)

add_library(locus_common STATIC
  status.cc
  rng.cc
  config.cc
  file_util.cc
  stop_signal.cc
  running_stats.cc
  nn/layers.cc
  nn/sequential.cc
  nn/models.cc
  nn/losses.cc
  nn/optim.cc
  nn/threads.cc
  nn/onednn.cc
  nn/model_io.cc
  nn/model_bundle.cc
  ${LOCUS_COMMON_PROTO_SRCS})
locus_warnings(locus_common)
# The start-up check of the CPU's extensions against the build's -march (cpu_check.h): an object
# library, so that every program that links it runs its constructor.
add_library(locus_cpu_check OBJECT cpu_check.cc)
locus_warnings(locus_cpu_check)
target_include_directories(locus_cpu_check PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(locus_cpu_check PRIVATE LOCUS_ARCH="${LOCUS_ARCH}")
# Eigen's GEMM takes its packing buffers from the stack up to this size (default 128 KiB) and
# from the heap above it; 1 MiB keeps every product of the SPEC networks off the heap, so a
# warmed-up forward/backward pass allocates nothing.
target_compile_definitions(locus_common PUBLIC EIGEN_STACK_ALLOCATION_LIMIT=1048576)
target_include_directories(locus_common PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
target_link_libraries(locus_common PUBLIC protobuf::libprotobuf spdlog::spdlog fmt::fmt
  Eigen3::Eigen OpenMP::OpenMP_CXX ZLIB::ZLIB Threads::Threads)
# The float32 Conv2d / Linear kernels on oneDNN (common/nn/onednn.h); without it onednn.cc
# builds a stub and every layer runs on Eigen.
if(LOCUS_ONEDNN)
  set_source_files_properties(nn/onednn.cc PROPERTIES COMPILE_DEFINITIONS LOCUS_ONEDNN=1)
  target_link_libraries(locus_common PRIVATE locus::dnnl)
endif()
