# Read by cpack (CPACK_PROJECT_CONFIG_FILE in CMakeLists.txt) when it makes the package.
if(CPACK_LOCUS_ARCH STREQUAL "native")
  message(WARNING "this build is LOCUS_ARCH=native: its package runs only on CPUs with the build "
                  "machine's extensions. For other machines use deploy/package.sh [x86-64-v3 | "
                  "x86-64-v4 | x86-64-v2 | x86-64], which builds for a stated x86-64 level.")
endif()
