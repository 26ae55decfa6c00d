#include "env/grid.h"

#include <cstdlib>

#include "common/check.h"

namespace locus::env {

bool GridView::CanMove(int x, int y, int move) const {
  const int nx = x + kMoveDx[move];
  const int ny = y + kMoveDy[move];
  if (!inside(nx, ny) || blocked(nx, ny)) return false;
  if (kMoveDx[move] != 0 && kMoveDy[move] != 0) {
    // Both orthogonal neighbours are on the grid because the target cell is.
    if (blocked(nx, y) && blocked(x, ny)) return false;
  }
  return true;
}

void BfsDistances(const GridView& grid, Cell from, std::vector<int>& dist,
                  std::vector<int>& queue) {
  const int w = grid.width();
  const size_t n = static_cast<size_t>(grid.height()) * w;
  dist.assign(n, kUnreachable);
  queue.resize(n);
  if (!grid.inside(from.x, from.y) || grid.blocked(from.x, from.y)) return;
  size_t head = 0, tail = 0;
  const int start = from.y * w + from.x;
  dist[start] = 0;
  queue[tail++] = start;
  while (head < tail) {
    const int cur = queue[head++];
    const int x = cur % w, y = cur / w;
    for (int m = 0; m < kNumMoves; ++m) {
      if (!grid.CanMove(x, y, m)) continue;
      const int next = (y + kMoveDy[m]) * w + (x + kMoveDx[m]);
      if (dist[next] != kUnreachable) continue;
      dist[next] = dist[cur] + 1;
      queue[tail++] = next;
    }
  }
}

void ConnectedComponents(const GridView& grid, std::vector<int>& label, std::vector<int>& sizes,
                         std::vector<int>& stack) {
  const int w = grid.width();
  const int n = grid.height() * w;
  label.assign(n, -1);
  sizes.clear();
  sizes.reserve(n);
  stack.clear();
  stack.reserve(n);
  for (int start = 0; start < n; ++start) {
    if (label[start] != -1 || grid.blocked(start % w, start / w)) continue;
    const int id = static_cast<int>(sizes.size());
    int count = 0;
    label[start] = id;
    stack.push_back(start);
    while (!stack.empty()) {
      const int cur = stack.back();
      stack.pop_back();
      ++count;
      const int x = cur % w, y = cur / w;
      for (int m = 0; m < kNumMoves; ++m) {
        if (!grid.CanMove(x, y, m)) continue;
        const int next = (y + kMoveDy[m]) * w + (x + kMoveDx[m]);
        if (label[next] != -1) continue;
        label[next] = id;
        stack.push_back(next);
      }
    }
    sizes.push_back(count);
  }
}

int PocketMap(const GridView& grid, std::span<float> out, std::vector<int>& label,
              std::vector<int>& sizes, std::vector<int>& stack) {
  const int n = grid.height() * grid.width();
  LOCUS_CHECK(out.size() == static_cast<size_t>(n));
  ConnectedComponents(grid, label, sizes, stack);
  int largest = -1;
  for (int c = 0; c < static_cast<int>(sizes.size()); ++c)
    if (largest < 0 || sizes[c] > sizes[largest]) largest = c;
  int pockets = 0;
  for (int i = 0; i < n; ++i) {
    const bool pocket = label[i] >= 0 && label[i] != largest;
    out[i] = pocket ? 1.0f : 0.0f;
    pockets += pocket ? 1 : 0;
  }
  return pockets;
}

int ObstaclesOnSegment(const GridView& grid, Cell a, Cell b) {
  // Integer grid traversal between cell centres (all cells whose interior the segment crosses).
  int x = a.x, y = a.y;
  const int dx = std::abs(b.x - a.x), dy = std::abs(b.y - a.y);
  const int x_inc = b.x > a.x ? 1 : -1, y_inc = b.y > a.y ? 1 : -1;
  int error = dx - dy;
  int remaining = 1 + dx + dy;
  int count = 0;
  while (remaining > 0) {
    count += grid.blocked(x, y) ? 1 : 0;
    if (error > 0) {
      x += x_inc;
      error -= 2 * dy;
    } else if (error < 0) {
      y += y_inc;
      error += 2 * dx;
    } else {  // exactly through a vertex: step diagonally, skipping both side cells
      x += x_inc;
      y += y_inc;
      error += 2 * dx - 2 * dy;
      --remaining;
    }
    --remaining;
  }
  return count;
}

}  // namespace locus::env
