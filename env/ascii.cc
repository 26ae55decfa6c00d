#include "env/ascii.h"

#include <string>
#include <vector>

#include <fmt/format.h>

namespace locus::env {

StatusOr<Board> BoardFromAscii(std::string_view drawing, Scenario scenario, double strength) {
  std::vector<std::string> rows;
  size_t pos = 0;
  while (pos <= drawing.size()) {
    size_t end = drawing.find('\n', pos);
    if (end == std::string_view::npos) end = drawing.size();
    std::string_view line = drawing.substr(pos, end - pos);
    while (!line.empty() && (line.front() == ' ' || line.front() == '\t')) line.remove_prefix(1);
    while (!line.empty() && (line.back() == ' ' || line.back() == '\r')) line.remove_suffix(1);
    if (!line.empty()) rows.emplace_back(line);
    pos = end + 1;
  }
  if (rows.empty()) return InvalidArgument("ASCII board is empty");
  Board board;
  board.height = static_cast<int>(rows.size());
  board.width = static_cast<int>(rows[0].size());
  board.scenario = scenario;
  board.strength = scenario == Scenario::kAbsent ? 0.0 : strength;
  board.obstacle.assign(static_cast<size_t>(board.height) * board.width, 0);
  std::vector<int> agent_index(36, -1);
  int sources = 0, agents = 0;
  for (int y = 0; y < board.height; ++y) {
    if (static_cast<int>(rows[y].size()) != board.width)
      return InvalidArgument(fmt::format("ASCII board row {} has {} cells, row 0 has {}", y,
                                         rows[y].size(), board.width));
    for (int x = 0; x < board.width; ++x) {
      const char ch = rows[y][x];
      if (ch == '#') {
        board.obstacle[y * board.width + x] = 1;
      } else if (ch == 'S') {
        board.source = {x, y};
        ++sources;
      } else if (ch >= '0' && ch <= '9') {
        if (agent_index[ch - '0'] != -1)
          return InvalidArgument(fmt::format("ASCII board: agent {} appears twice", ch));
        agent_index[ch - '0'] = y * board.width + x;
        ++agents;
      } else if (ch != '.') {
        return InvalidArgument(fmt::format("ASCII board: unknown cell '{}' at ({}, {})", ch, x, y));
      }
    }
  }
  for (int a = 0; a < agents; ++a) {
    if (agent_index[a] < 0)
      return InvalidArgument(fmt::format("ASCII board: agents must be numbered 0..{}", agents - 1));
    board.agents.push_back({agent_index[a] % board.width, agent_index[a] / board.width});
  }
  if (scenario == Scenario::kAbsent && sources != 0)
    return InvalidArgument("ASCII board: an absent scenario has no 'S'");
  if (scenario != Scenario::kAbsent && sources != 1)
    return InvalidArgument(fmt::format("ASCII board: expected one 'S', found {}", sources));
  return board;
}

}  // namespace locus::env
