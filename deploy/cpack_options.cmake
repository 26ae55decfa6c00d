# Read by cpack (CPACK_PROJECT_CONFIG_FILE in CMakeLists.txt) when it makes the package.
if(CPACK_LOCUS_ARCH STREQUAL "native")
  message(WARNING "this build is LOCUS_ARCH=native: its package runs only on CPUs with the build "
                  "machine's extensions. For other machines use deploy/package.sh [x86-64-v3 | "
                  "x86-64-v4 | x86-64-v2 | x86-64], which builds for a stated x86-64 level.")
endif()
# The package's Depends is dpkg-shlibdeps' (CPACK_DEBIAN_PACKAGE_SHLIBDEPS). Without it CPack
# would quietly make a package that depends on nothing: stop instead.
if(CPACK_DEBIAN_PACKAGE_SHLIBDEPS)
  find_program(LOCUS_DPKG_SHLIBDEPS dpkg-shlibdeps)
  if(NOT LOCUS_DPKG_SHLIBDEPS)
    message(FATAL_ERROR "dpkg-shlibdeps is not installed: the package's dependencies come from it "
                        "(`sudo apt-get install dpkg-dev`, or deploy/install-deps.sh --main)")
  endif()
endif()
