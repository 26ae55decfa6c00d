# The Python module `locus` (docs in deploy/python/README.md): the C++ extension `locus._locus`
# (pybind11) and the pure-Python package around it, laid out in ${PROJECT_BINARY_DIR}/python/locus
# so that `PYTHONPATH=build/release/python python3 -c "import locus"` works from the build tree.
# Debian's interpreter (/usr/bin/python3, with Debian's pybind11 and numpy) is preferred to any
# other python3 on PATH; -DPython_EXECUTABLE=... chooses another.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
set(PYBIND11_FINDPYTHON ON)
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.6 CONFIG)
if(NOT pybind11_FOUND)
  message(FATAL_ERROR "LOCUS_PYTHON is ON but pybind11 was not found: install it with `sudo "
                      "apt-get install pybind11-dev python3-numpy` (or run deploy/install-deps.sh), "
                      "or configure with -DLOCUS_PYTHON=OFF")
endif()
# The package's python3 range (the extension is built for one minor version), in the top-level
# CPack settings.
math(EXPR LOCUS_PYTHON_NEXT_MINOR "${Python_VERSION_MINOR} + 1")
set(LOCUS_PYTHON_NEXT_MINOR ${LOCUS_PYTHON_NEXT_MINOR} PARENT_SCOPE)
set(Python_VERSION_MAJOR ${Python_VERSION_MAJOR} PARENT_SCOPE)
set(Python_VERSION_MINOR ${Python_VERSION_MINOR} PARENT_SCOPE)
message(STATUS "Python module for ${Python_EXECUTABLE} (${Python_VERSION}), pybind11 ${pybind11_VERSION}")

# The static libraries the extension links, compiled position-independent (-fPIC rather than the
# toolchain's default -fPIE; the programs that link them are unchanged).
set_target_properties(locus_common locus_env locus_eval PROPERTIES POSITION_INDEPENDENT_CODE ON)

set(LOCUS_PYTHON_DIR ${PROJECT_BINARY_DIR}/python/locus)
pybind11_add_module(locus_python MODULE NO_EXTRAS module.cc env_bindings.cc policy_bindings.cc)
locus_warnings(locus_python)
set_target_properties(locus_python PROPERTIES OUTPUT_NAME _locus
                      LIBRARY_OUTPUT_DIRECTORY ${LOCUS_PYTHON_DIR}
                      CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_link_libraries(locus_python PRIVATE locus_eval locus_env locus_common)

# The pure-Python part of the package, copied beside the extension whenever it changes.
set(LOCUS_PYTHON_SOURCES __init__.py pettingzoo.py)
set(copied)
foreach(file ${LOCUS_PYTHON_SOURCES})
  add_custom_command(OUTPUT ${LOCUS_PYTHON_DIR}/${file}
                     COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/locus/${file}
                             ${LOCUS_PYTHON_DIR}/${file}
                     DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/locus/${file} VERBATIM)
  list(APPEND copied ${LOCUS_PYTHON_DIR}/${file})
endforeach()
add_custom_target(locus_python_package ALL DEPENDS ${copied})
add_dependencies(locus_python locus_python_package)

# Installed where Debian's python3 finds packages: /usr/lib/python3/dist-packages for the .deb
# (prefix /usr); other prefixes set LOCUS_PYTHON_INSTALL_DIR (relative to the prefix) as needed.
set(LOCUS_PYTHON_INSTALL_DIR "lib/python3/dist-packages" CACHE STRING
    "Where the Python package `locus` is installed, relative to the install prefix")
install(TARGETS locus_python LIBRARY DESTINATION ${LOCUS_PYTHON_INSTALL_DIR}/locus)
install(FILES ${copied} DESTINATION ${LOCUS_PYTHON_INSTALL_DIR}/locus)
