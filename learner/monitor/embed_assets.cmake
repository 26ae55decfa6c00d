# Writes OUT, a C++ source defining MonitorScript() and ChartJs() (learner/monitor/page.h) from
# the files SCRIPT and CHART, as byte arrays: the monitor serves its page's scripts from memory,
# with no file to find at run time. Run by learner/monitor/CMakeLists.txt at build time.
function(locus_bytes file var)
  file(READ "${file}" hex HEX)
  string(LENGTH "${hex}" n)
  math(EXPR size "${n} / 2")
  string(REGEX REPLACE "([0-9a-f][0-9a-f])" "'\\\\x\\1'," body "${hex}")
  string(REGEX REPLACE "(('\\\\x[0-9a-f][0-9a-f]',){32})" "\\1\n" body "${body}")
  set(${var} "const char ${var}[] = {\n${body}'\\0'};\nconstexpr size_t ${var}_size = ${size};\n"
      PARENT_SCOPE)
endfunction()
locus_bytes("${SCRIPT}" kMonitorScript)
locus_bytes("${CHART}" kChartJs)
file(WRITE "${OUT}.tmp" "// Generated from ${SCRIPT} and ${CHART} by embed_assets.cmake: not edited.
#include <cstddef>
#include <string_view>

namespace locus::monitor {
namespace {
${kMonitorScript}${kChartJs}}  // namespace
std::string_view MonitorScript() { return {kMonitorScript, kMonitorScript_size}; }
std::string_view ChartJs() { return {kChartJs, kChartJs_size}; }
}  // namespace locus::monitor
")
file(RENAME "${OUT}.tmp" "${OUT}")
