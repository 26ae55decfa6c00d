// Boards drawn as ASCII, for scenario tests and documentation.
//
//   #####.....      '#' obstacle, '.' free, 'S' the source,
//   #S..#..0..      '0'..'9' the start cell of agent 0..9.
//   #####..1..      Row 0 is the first line; x is the column.
#pragma once

#include <string_view>

#include "common/status.h"
#include "env/types.h"

namespace locus::env {

// Parses `drawing` (lines of equal length; blank leading/trailing lines and leading spaces are
// ignored). Agents must be numbered 0..N-1 without gaps. `strength` is ignored for kAbsent, which
// must have no 'S'; the other scenarios need exactly one.
StatusOr<Board> BoardFromAscii(std::string_view drawing, Scenario scenario, double strength);

}  // namespace locus::env
