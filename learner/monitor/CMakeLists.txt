# locus_monitor: what locus-monitor knows and shows, apart from any participant or server: the
# RunBook (run_book.h: status samples and heartbeats in, bounded history, runs, curves and
# actors out) and the pages and JSON API (page.h: escaping, HTML, the page's script and
# Chart.js embedded). Links locus_idl for the status types only; no participant.
# locus_monitor_transport: the monitor's DDS role (monitor_transport.h).
# Chart.js is Debian's libjs-chart.js (3.9), embedded at build time with the page's own script.
find_file(LOCUS_CHART_JS chart.min.js PATHS /usr/share/javascript/chart.js NO_DEFAULT_PATH)
if(NOT LOCUS_CHART_JS)
  message(FATAL_ERROR "Chart.js was not found (/usr/share/javascript/chart.js/chart.min.js): "
                      "install it with `sudo apt-get install libjs-chart.js` (or run "
                      "deploy/install-deps.sh)")
endif()
set(LOCUS_MONITOR_ASSETS ${CMAKE_CURRENT_BINARY_DIR}/monitor_assets.cc)
add_custom_command(
  OUTPUT ${LOCUS_MONITOR_ASSETS}
  COMMAND ${CMAKE_COMMAND} -DSCRIPT=${CMAKE_CURRENT_SOURCE_DIR}/monitor.js
          -DCHART=${LOCUS_CHART_JS} -DOUT=${LOCUS_MONITOR_ASSETS}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/monitor.js ${LOCUS_CHART_JS}
          ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  COMMENT "embedding the monitor's scripts" VERBATIM)
set_source_files_properties(${LOCUS_MONITOR_ASSETS} PROPERTIES COMPILE_OPTIONS "-w"
                            SKIP_UNITY_BUILD_INCLUSION ON)
add_library(locus_monitor STATIC run_book.cc page.cc ${LOCUS_MONITOR_ASSETS})
locus_warnings(locus_monitor)
target_link_libraries(locus_monitor PUBLIC locus_idl locus_env locus_common
                      nlohmann_json::nlohmann_json)

add_library(locus_monitor_transport STATIC monitor_transport.cc)
locus_warnings(locus_monitor_transport)
target_link_libraries(locus_monitor_transport PUBLIC locus_monitor locus_idl)

# The HTTP side: Debian's cpp-httplib (libcpp-httplib-dev; found in the top-level CMakeLists.txt).
add_executable(locus-monitor main_monitor.cc)
locus_warnings(locus-monitor)
target_link_libraries(locus-monitor PRIVATE locus_monitor_transport locus_cpu_check CLI11::CLI11
                                            PkgConfig::HTTPLIB)
