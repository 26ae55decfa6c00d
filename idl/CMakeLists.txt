# locus_idl: the DDS topic types, generated from locus.idl by fastddsgen at build time (the
# generated sources live in the build tree and are never edited), plus topics.h.
set(LOCUS_IDL_GEN ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(LOCUS_IDL_OUTPUTS ${LOCUS_IDL_GEN}/idl/locus.cxx ${LOCUS_IDL_GEN}/idl/locusPubSubTypes.cxx
                      ${LOCUS_IDL_GEN}/idl/locus.h ${LOCUS_IDL_GEN}/idl/locusPubSubTypes.h)
add_custom_command(
  OUTPUT ${LOCUS_IDL_OUTPUTS}
  # fastddsgen 2.3 refuses a missing output directory and, without -replace, keeps stale files.
  COMMAND ${CMAKE_COMMAND} -E make_directory ${LOCUS_IDL_GEN}/idl
  COMMAND ${FASTDDSGEN} -replace -d ${LOCUS_IDL_GEN}/idl ${CMAKE_CURRENT_SOURCE_DIR}/locus.idl
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/locus.idl
  COMMENT "fastddsgen idl/locus.idl"
  VERBATIM)
add_library(locus_idl STATIC ${LOCUS_IDL_GEN}/idl/locus.cxx ${LOCUS_IDL_GEN}/idl/locusPubSubTypes.cxx)
# Generated code: no project warnings on it.
target_compile_options(locus_idl PRIVATE -w)
# Consumers include "idl/locus.h", "idl/locusPubSubTypes.h" and "idl/topics.h".
target_include_directories(locus_idl SYSTEM PUBLIC ${LOCUS_IDL_GEN})
target_include_directories(locus_idl PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(locus_idl PUBLIC fastrtps fastcdr)
