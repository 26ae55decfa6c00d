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
# One library: the generated types (not held to the project's warning flags) and the
# participant/profile plumbing of dds.h.
set_source_files_properties(${LOCUS_IDL_GEN}/idl/locus.cxx ${LOCUS_IDL_GEN}/idl/locusPubSubTypes.cxx
                            PROPERTIES COMPILE_OPTIONS "-w")
add_library(locus_idl STATIC dds.cc shm_housekeeping.cc ${LOCUS_IDL_GEN}/idl/locus.cxx ${LOCUS_IDL_GEN}/idl/locusPubSubTypes.cxx)
locus_warnings(locus_idl)
target_include_directories(locus_idl SYSTEM PUBLIC ${LOCUS_IDL_GEN})
# The QoS and transport profiles; LOCUS_DDS_PROFILES or --dds-profiles point elsewhere.
target_compile_definitions(locus_idl PRIVATE
  LOCUS_DDS_PROFILES_DEFAULT="${PROJECT_SOURCE_DIR}/deploy/dds/locus_profiles.xml")
# Consumers include "idl/locus.h", "idl/locusPubSubTypes.h" and "idl/topics.h".
target_include_directories(locus_idl PUBLIC ${PROJECT_SOURCE_DIR})
find_package(OpenSSL REQUIRED)  # the security files' checks (Fast DDS links it too)
target_link_libraries(locus_idl PUBLIC fastrtps fastcdr locus_common PRIVATE OpenSSL::Crypto)
