// Grid geometry used by the environment, its generator and the scripted baselines: legal moves,
// BFS path lengths, connected components, and obstacle counts along a line of sight.
//
// Movement is 8-connected; a diagonal move is a "corner cut" (illegal) when both orthogonal
// neighbours it passes between are obstacles. BFS, components and the action mask all use this
// one rule, so "reachable" means exactly "reachable by legal moves".
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "env/types.h"

namespace locus::env {

// A read-only view of an obstacle map (row-major, 1 = obstacle).
class GridView {
 public:
  GridView(int height, int width, std::span<const uint8_t> obstacle)
      : height_(height), width_(width), obstacle_(obstacle) {}
  int height() const { return height_; }
  int width() const { return width_; }
  bool inside(int x, int y) const { return x >= 0 && y >= 0 && x < width_ && y < height_; }
  bool blocked(int x, int y) const { return obstacle_[y * width_ + x] != 0; }
  // True if moving from free cell (x, y) in direction `move` (0..7) is legal: stays on the
  // grid, does not enter an obstacle, and does not cut a corner between two obstacles.
  bool CanMove(int x, int y, int move) const;

 private:
  int height_;
  int width_;
  std::span<const uint8_t> obstacle_;
};

inline constexpr int kUnreachable = -1;

// Writes into `dist` (height * width) the number of legal moves from `from` to every cell, or
// kUnreachable. `queue` is scratch space (resized as needed; reuse it to avoid allocation).
void BfsDistances(const GridView& grid, Cell from, std::vector<int>& dist, std::vector<int>& queue);

// Labels the connected free cells: label[i] = component id (0, 1, ...), -1 for obstacles, and
// writes the number of cells of each component into `sizes`. `stack` is scratch space.
void ConnectedComponents(const GridView& grid, std::vector<int>& label, std::vector<int>& sizes,
                         std::vector<int>& stack);

// Marks the free cells outside the largest connected free region ("pockets": what an enclosure
// shuts in, the team starting in the largest region) with 1, every other cell with 0. The
// actor observes it with env.observe_pockets, and the layout autoencoder's decoder can learn
// to predict it (model.autoencoder.decode_pockets). Returns the number of pocket cells.
// `label`, `sizes` and `stack` are scratch space, as for ConnectedComponents.
int PocketMap(const GridView& grid, std::span<float> out, std::vector<int>& label,
              std::vector<int>& sizes, std::vector<int>& stack);

// Number of obstacle cells whose interior the segment between the centres of `a` and `b`
// crosses (endpoints included). A segment through a grid vertex passes diagonally and touches
// neither side cell.
int ObstaclesOnSegment(const GridView& grid, Cell a, Cell b);

}  // namespace locus::env
