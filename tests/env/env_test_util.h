// Helpers of the environment tests: a game, a board from a drawing and a state on it, each
// failing the test (not aborting) on an error.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "common/proto/config.pb.h"
#include "common/status.h"
#include "env/ascii.h"
#include "env/game.h"
#include "env/state.h"
#include "env/types.h"

namespace locus::env::test_util {

inline std::shared_ptr<const Game> MustGame(const config::EnvConfig& cfg) {
  StatusOr<std::shared_ptr<const Game>> game = Game::Create(cfg);
  EXPECT_TRUE(game.ok()) << game.status().ToString();
  return game.ok() ? game.value() : nullptr;
}

inline Board MustBoard(const std::string& drawing, Scenario scenario, double strength) {
  StatusOr<Board> board = BoardFromAscii(drawing, scenario, strength);
  EXPECT_TRUE(board.ok()) << board.status().ToString();
  return board.ok() ? *board : Board();
}

inline std::unique_ptr<State> MustState(const config::EnvConfig& cfg, const Board& board,
                                        uint64_t seed = 1) {
  auto state = std::make_unique<State>(MustGame(cfg));
  const Status s = state->ResetFromBoard(board, seed);
  EXPECT_TRUE(s.ok()) << s.ToString();
  return state;
}

}  // namespace locus::env::test_util
