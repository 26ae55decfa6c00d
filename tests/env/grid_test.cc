// Grid geometry: legal moves, BFS path lengths, connected components, line-of-sight counts.
#include "env/grid.h"

#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/rng.h"
#include "env/types.h"

namespace locus::env {
namespace {

// An obstacle map drawn as rows ('#' obstacle, anything else free); row 0 first.
struct Drawn {
  int height = 0;
  int width = 0;
  std::vector<uint8_t> obstacle;
  GridView view() const { return GridView(height, width, obstacle); }
};

Drawn Draw(const std::vector<std::string>& rows) {
  Drawn d;
  d.height = static_cast<int>(rows.size());
  d.width = static_cast<int>(rows[0].size());
  for (const std::string& row : rows) {
    EXPECT_EQ(static_cast<int>(row.size()), d.width);
    for (char ch : row) d.obstacle.push_back(ch == '#' ? 1 : 0);
  }
  return d;
}

// Move index of direction (dx, dy).
int MoveOf(int dx, int dy) {
  for (int m = 0; m < kNumMoves; ++m)
    if (kMoveDx[m] == dx && kMoveDy[m] == dy) return m;
  ADD_FAILURE() << "no move (" << dx << ", " << dy << ")";
  return 0;
}

TEST(MoveTableTest, DirectionsFollowTheta) {
  // theta = 2 pi d / 8 with x to the right and y down the rows.
  EXPECT_EQ(MoveOf(1, 0), 0);
  EXPECT_EQ(MoveOf(1, 1), 1);
  EXPECT_EQ(MoveOf(0, 1), 2);
  EXPECT_EQ(MoveOf(-1, 1), 3);
  EXPECT_EQ(MoveOf(-1, 0), 4);
  EXPECT_EQ(MoveOf(-1, -1), 5);
  EXPECT_EQ(MoveOf(0, -1), 6);
  EXPECT_EQ(MoveOf(1, -1), 7);
}

TEST(CanMoveTest, OpenGridCentreAllowsAllMoves) {
  const Drawn d = Draw({"...", "...", "..."});
  for (int m = 0; m < kNumMoves; ++m) EXPECT_TRUE(d.view().CanMove(1, 1, m)) << "move " << m;
}

TEST(CanMoveTest, OffGridIsIllegal) {
  const Drawn d = Draw({"...", "...", "..."});
  const GridView g = d.view();
  // Corner (0, 0): only +x, +x+y, +y stay on the grid.
  for (int m = 0; m < kNumMoves; ++m) {
    const bool expected = m == MoveOf(1, 0) || m == MoveOf(1, 1) || m == MoveOf(0, 1);
    EXPECT_EQ(g.CanMove(0, 0, m), expected) << "move " << m;
  }
  // Corner (2, 2): only -x, -x-y, -y.
  for (int m = 0; m < kNumMoves; ++m) {
    const bool expected = m == MoveOf(-1, 0) || m == MoveOf(-1, -1) || m == MoveOf(0, -1);
    EXPECT_EQ(g.CanMove(2, 2, m), expected) << "move " << m;
  }
  // Edge (2, 1): nothing with dx = +1.
  for (int m = 0; m < kNumMoves; ++m) EXPECT_EQ(g.CanMove(2, 1, m), kMoveDx[m] != 1) << m;
}

TEST(CanMoveTest, OneByOneGridHasNoMoves) {
  std::vector<uint8_t> free_cell = {0};
  const GridView g(1, 1, free_cell);
  for (int m = 0; m < kNumMoves; ++m) EXPECT_FALSE(g.CanMove(0, 0, m));
}

TEST(CanMoveTest, IntoObstacleIsIllegal) {
  const Drawn d = Draw({"...", "..#", "..."});
  const GridView g = d.view();
  EXPECT_FALSE(g.CanMove(1, 1, MoveOf(1, 0)));
  EXPECT_FALSE(g.CanMove(2, 0, MoveOf(0, 1)));
  EXPECT_FALSE(g.CanMove(2, 2, MoveOf(0, -1)));
  EXPECT_FALSE(g.CanMove(1, 0, MoveOf(1, 1)));
  EXPECT_FALSE(g.CanMove(1, 2, MoveOf(1, -1)));
  EXPECT_TRUE(g.CanMove(1, 1, MoveOf(-1, 0)));
}

TEST(CanMoveTest, DiagonalBetweenTwoObstaclesIsACornerCut) {
  // From (1, 1) to (2, 2): both cells passed between, (2, 1) and (1, 2), are obstacles.
  const Drawn d = Draw({"...", "..#", ".#."});
  const GridView g = d.view();
  EXPECT_FALSE(g.CanMove(1, 1, MoveOf(1, 1)));
  EXPECT_FALSE(g.CanMove(2, 2, MoveOf(-1, -1)));  // and back
  EXPECT_TRUE(g.CanMove(1, 1, MoveOf(-1, 1)));    // (0, 2) past one obstacle (1, 2)
  EXPECT_TRUE(g.CanMove(1, 1, MoveOf(1, -1)));    // (2, 0) past one obstacle (2, 1)
}

TEST(CanMoveTest, DiagonalPastOneObstacleIsLegal) {
  for (const auto& rows : {std::vector<std::string>{"...", "..#", "..."},
                           std::vector<std::string>{"...", "...", ".#."}}) {
    const Drawn d = Draw(rows);
    EXPECT_TRUE(d.view().CanMove(1, 1, MoveOf(1, 1)));
    EXPECT_TRUE(d.view().CanMove(2, 2, MoveOf(-1, -1)));
  }
}

TEST(CanMoveTest, CornerCutRuleInAllFourDiagonals) {
  // Centre (1, 1) of a plus of obstacles: every orthogonal neighbour is blocked, so every
  // diagonal passes between two obstacles, and no move at all is legal.
  const Drawn plus = Draw({".#.", "#.#", ".#."});
  for (int m = 0; m < kNumMoves; ++m) EXPECT_FALSE(plus.view().CanMove(1, 1, m)) << m;
  // From each corner of the plus, the diagonal to the centre is a corner cut too.
  EXPECT_FALSE(plus.view().CanMove(0, 0, MoveOf(1, 1)));
  EXPECT_FALSE(plus.view().CanMove(2, 0, MoveOf(-1, 1)));
  EXPECT_FALSE(plus.view().CanMove(0, 2, MoveOf(1, -1)));
  EXPECT_FALSE(plus.view().CanMove(2, 2, MoveOf(-1, -1)));
}

TEST(BfsTest, OpenGridIsChebyshevDistance) {
  const Drawn d = Draw({".....", ".....", ".....", "....."});
  std::vector<int> dist, queue;
  BfsDistances(d.view(), {1, 2}, dist, queue);
  ASSERT_EQ(dist.size(), 20u);
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 5; ++x)
      EXPECT_EQ(dist[y * 5 + x], std::max(std::abs(x - 1), std::abs(y - 2))) << x << "," << y;
}

TEST(BfsTest, WallForcesDetour) {
  const Drawn d = Draw({".....", "####.", "....."});
  std::vector<int> dist, queue;
  BfsDistances(d.view(), {0, 0}, dist, queue);
  const int U = kUnreachable;
  // (3,0) -> (4,1) passes the single obstacle (3,1): legal; (4,1) -> (3,2) likewise.
  const std::vector<int> expected = {0, 1, 2, 3, 4, U, U, U, U, 4, 8, 7, 6, 5, 5};
  EXPECT_EQ(dist, expected);
}

TEST(BfsTest, CornerCuttingIsForbidden) {
  const Drawn d = Draw({"..#", ".#.", "..."});
  std::vector<int> dist, queue;
  BfsDistances(d.view(), {1, 0}, dist, queue);
  const int U = kUnreachable;
  // (1,0) -> (2,1) directly would cut the corner between (2,0) and (1,1): the path goes round.
  const std::vector<int> expected = {1, 0, U, 1, U, 3, 2, 2, 3};
  EXPECT_EQ(dist, expected);
}

TEST(BfsTest, CellSealedByDiagonalObstaclesIsUnreachable) {
  const Drawn d = Draw({".#..", "#...", "...."});
  std::vector<int> dist, queue;
  BfsDistances(d.view(), {3, 2}, dist, queue);
  EXPECT_EQ(dist[0], kUnreachable);  // (0,0): its only exit is a corner cut
  EXPECT_EQ(dist[1], kUnreachable);  // obstacle
  EXPECT_EQ(dist[4], kUnreachable);  // obstacle
  EXPECT_EQ(dist[2 * 4 + 3], 0);
  EXPECT_EQ(dist[1 * 4 + 1], 2);  // (1,1)
  EXPECT_EQ(dist[0 * 4 + 2], 2);  // (2,0)

  BfsDistances(d.view(), {0, 0}, dist, queue);
  for (int i = 1; i < 12; ++i) EXPECT_EQ(dist[i], kUnreachable) << i;
  EXPECT_EQ(dist[0], 0);
}

TEST(BfsTest, EnclosedRegionIsUnreachable) {
  const Drawn d = Draw({"......", ".###..", ".#.#..", ".###..", "......"});
  std::vector<int> dist, queue;
  BfsDistances(d.view(), {0, 0}, dist, queue);
  EXPECT_EQ(dist[2 * 6 + 2], kUnreachable);
  EXPECT_EQ(dist[4 * 6 + 5], 7);  // (5,4): round the ring by (3,0) (4,1) (4,2) (4,3)
  BfsDistances(d.view(), {2, 2}, dist, queue);
  int reached = 0;
  for (int v : dist) reached += v != kUnreachable ? 1 : 0;
  EXPECT_EQ(reached, 1);
}

TEST(BfsTest, FromObstacleReachesNothing) {
  const Drawn d = Draw({"...", ".#.", "..."});
  std::vector<int> dist, queue;
  BfsDistances(d.view(), {1, 1}, dist, queue);
  for (int v : dist) EXPECT_EQ(v, kUnreachable);
}

TEST(BfsTest, SymmetricOnRandomGrids) {
  Rng rng(3);
  std::vector<int> from_a, from_b, queue;
  for (int trial = 0; trial < 50; ++trial) {
    Drawn d;
    d.height = 8;
    d.width = 9;
    for (int i = 0; i < 72; ++i) d.obstacle.push_back(rng.Bernoulli(0.3) ? 1 : 0);
    const Cell a{static_cast<int>(rng.UniformInt(uint64_t{9})),
                 static_cast<int>(rng.UniformInt(uint64_t{8}))};
    const Cell b{static_cast<int>(rng.UniformInt(uint64_t{9})),
                 static_cast<int>(rng.UniformInt(uint64_t{8}))};
    d.obstacle[a.y * 9 + a.x] = 0;
    d.obstacle[b.y * 9 + b.x] = 0;
    BfsDistances(d.view(), a, from_a, queue);
    BfsDistances(d.view(), b, from_b, queue);
    EXPECT_EQ(from_a[b.y * 9 + b.x], from_b[a.y * 9 + a.x]) << "trial " << trial;
    // Never shorter than the Chebyshev distance.
    if (from_a[b.y * 9 + b.x] != kUnreachable) {
      EXPECT_GE(from_a[b.y * 9 + b.x], std::max(std::abs(a.x - b.x), std::abs(a.y - b.y)));
    }
  }
}

TEST(ComponentsTest, LabelsInScanOrderWithSizes) {
  const Drawn d = Draw({"..#..", "..#..", "#####", ".#..."});
  std::vector<int> label, sizes, stack;
  ConnectedComponents(d.view(), label, sizes, stack);
  const std::vector<int> expected_labels = {0,  0,  -1, 1,  1,  0, 0,  -1, 1, 1,
                                            -1, -1, -1, -1, -1, 2, -1, 3,  3, 3};
  EXPECT_EQ(label, expected_labels);
  EXPECT_EQ(sizes, (std::vector<int>{4, 4, 1, 3}));
}

TEST(ComponentsTest, CornerCutSeparatesAndSingleObstacleDoesNot) {
  std::vector<int> label, sizes, stack;
  const Drawn cut = Draw({".#", "#."});
  ConnectedComponents(cut.view(), label, sizes, stack);
  EXPECT_EQ(label, (std::vector<int>{0, -1, -1, 1}));
  EXPECT_EQ(sizes, (std::vector<int>{1, 1}));

  const Drawn pass = Draw({".#", ".."});
  ConnectedComponents(pass.view(), label, sizes, stack);
  EXPECT_EQ(label, (std::vector<int>{0, -1, 0, 0}));
  EXPECT_EQ(sizes, (std::vector<int>{3}));
}

TEST(ComponentsTest, AgreesWithBfsReachability) {
  Rng rng(4);
  std::vector<int> label, sizes, stack, dist, queue;
  for (int trial = 0; trial < 30; ++trial) {
    Drawn d;
    d.height = 7;
    d.width = 10;
    for (int i = 0; i < 70; ++i) d.obstacle.push_back(rng.Bernoulli(0.35) ? 1 : 0);
    ConnectedComponents(d.view(), label, sizes, stack);
    int total = 0;
    for (int s : sizes) total += s;
    int free_cells = 0;
    for (uint8_t o : d.obstacle) free_cells += o ? 0 : 1;
    EXPECT_EQ(total, free_cells);
    for (int start = 0; start < 70; ++start) {
      if (d.obstacle[start]) continue;
      BfsDistances(d.view(), {start % 10, start / 10}, dist, queue);
      int reached = 0;
      for (int i = 0; i < 70; ++i) {
        const bool same = label[i] == label[start];
        EXPECT_EQ(dist[i] != kUnreachable, same) << "trial " << trial << " " << start << "->" << i;
        reached += dist[i] != kUnreachable ? 1 : 0;
      }
      EXPECT_EQ(reached, sizes[label[start]]);
    }
  }
}

TEST(PocketMapTest, MarksWhatAClosedRingShutsInAndNothingForAnOpenOne) {
  std::vector<int> label, sizes, stack;
  const Drawn closed = Draw({"#######", "#..#...", "#..#...", "####...", "......."});
  std::vector<float> map(closed.height * closed.width, -1.0f);
  EXPECT_EQ(PocketMap(closed.view(), map, label, sizes, stack), 4);
  for (int y = 0; y < closed.height; ++y)
    for (int x = 0; x < closed.width; ++x) {
      const bool inside = x >= 1 && x <= 2 && y >= 1 && y <= 2;
      EXPECT_EQ(map[y * closed.width + x], inside ? 1.0f : 0.0f) << x << "," << y;
    }
  // The same room with a one-cell door, and a solid block: no pocket at all.
  const Drawn door = Draw({"#######", "#..#...", "#......", "####...", "......."});
  EXPECT_EQ(PocketMap(door.view(), map, label, sizes, stack), 0);
  for (float v : map) EXPECT_EQ(v, 0.0f);
  const Drawn block = Draw({".....", ".###.", ".###.", "....."});
  map.assign(block.height * block.width, -1.0f);
  EXPECT_EQ(PocketMap(block.view(), map, label, sizes, stack), 0);
  for (float v : map) EXPECT_EQ(v, 0.0f);
}

TEST(PocketMapTest, ACellSealedByDiagonalObstaclesIsAPocket) {
  std::vector<int> label, sizes, stack;
  const Drawn d = Draw({".#...", "#....", "....."});
  std::vector<float> map(d.height * d.width);
  EXPECT_EQ(PocketMap(d.view(), map, label, sizes, stack), 1);
  EXPECT_EQ(map[0], 1.0f);  // (0, 0): both ways out cut a corner
}

TEST(SegmentTest, SameCellCountsItself) {
  const Drawn d = Draw({"#.", ".."});
  EXPECT_EQ(ObstaclesOnSegment(d.view(), {0, 0}, {0, 0}), 1);
  EXPECT_EQ(ObstaclesOnSegment(d.view(), {1, 1}, {1, 1}), 0);
}

TEST(SegmentTest, Horizontal) {
  const Drawn d = Draw({"......", "..##.#", "..#..."});
  const GridView g = d.view();
  EXPECT_EQ(ObstaclesOnSegment(g, {0, 1}, {4, 1}), 2);
  EXPECT_EQ(ObstaclesOnSegment(g, {4, 1}, {0, 1}), 2);
  EXPECT_EQ(ObstaclesOnSegment(g, {0, 1}, {5, 1}), 3);  // endpoint included
  EXPECT_EQ(ObstaclesOnSegment(g, {0, 0}, {5, 0}), 0);
  EXPECT_EQ(ObstaclesOnSegment(g, {0, 2}, {5, 2}), 1);
}

TEST(SegmentTest, Vertical) {
  const Drawn d = Draw({"...", ".#.", "##.", ".#.", "..."});
  const GridView g = d.view();
  EXPECT_EQ(ObstaclesOnSegment(g, {1, 0}, {1, 4}), 3);
  EXPECT_EQ(ObstaclesOnSegment(g, {1, 4}, {1, 0}), 3);
  EXPECT_EQ(ObstaclesOnSegment(g, {0, 0}, {0, 4}), 1);
  EXPECT_EQ(ObstaclesOnSegment(g, {2, 0}, {2, 4}), 0);
}

TEST(SegmentTest, DiagonalThroughVerticesSkipsSideCells) {
  // Every cell beside the main diagonal is an obstacle; the diagonal itself is free.
  const Drawn sides = Draw({".#..", "#.#.", ".#.#", "..#."});
  EXPECT_EQ(ObstaclesOnSegment(sides.view(), {0, 0}, {3, 3}), 0);
  EXPECT_EQ(ObstaclesOnSegment(sides.view(), {3, 3}, {0, 0}), 0);
  // Cells on the diagonal count.
  const Drawn on = Draw({"....", ".#..", "..#.", "...."});
  EXPECT_EQ(ObstaclesOnSegment(on.view(), {0, 0}, {3, 3}), 2);
  EXPECT_EQ(ObstaclesOnSegment(on.view(), {3, 3}, {0, 0}), 2);
  // The anti-diagonal (3,0)-(0,3) passes (2,1) and (1,2), which are free here, but...
  EXPECT_EQ(ObstaclesOnSegment(on.view(), {3, 0}, {0, 3}), 0);
  // ...crosses both of them in this one.
  const Drawn anti = Draw({"....", "..#.", ".#..", "...."});
  EXPECT_EQ(ObstaclesOnSegment(anti.view(), {3, 0}, {0, 3}), 2);
  EXPECT_EQ(ObstaclesOnSegment(anti.view(), {0, 3}, {3, 0}), 2);
  EXPECT_EQ(ObstaclesOnSegment(anti.view(), {0, 0}, {3, 3}), 0);
}

TEST(SegmentTest, TwoToOneSlope) {
  // Centres (0.5, 0.5) -> (4.5, 2.5): y = 0.5 + (x - 0.5) / 2, which never meets a vertex.
  // It crosses x = 1, 2, 3, 4 at y = 0.75, 1.25, 1.75, 2.25 and y = 1, 2 at x = 1.5, 3.5, so it
  // visits (0,0) (1,0) (1,1) (2,1) (3,1) (3,2) (4,2).
  const std::vector<Cell> crossed = {{0, 0}, {1, 0}, {1, 1}, {2, 1}, {3, 1}, {3, 2}, {4, 2}};
  Drawn d = Draw({".....", ".....", "....."});
  // All 15 cells, one at a time.
  for (int y = 0; y < 3; ++y) {
    for (int x = 0; x < 5; ++x) {
      std::fill(d.obstacle.begin(), d.obstacle.end(), 0);
      d.obstacle[y * 5 + x] = 1;
      bool on_line = false;
      for (Cell c : crossed) on_line |= c == Cell{x, y};
      EXPECT_EQ(ObstaclesOnSegment(d.view(), {0, 0}, {4, 2}), on_line ? 1 : 0)
          << "obstacle at " << x << "," << y;
      EXPECT_EQ(ObstaclesOnSegment(d.view(), {4, 2}, {0, 0}), on_line ? 1 : 0)
          << "reverse, obstacle at " << x << "," << y;
    }
  }
  std::fill(d.obstacle.begin(), d.obstacle.end(), 1);
  EXPECT_EQ(ObstaclesOnSegment(d.view(), {0, 0}, {4, 2}), 7);
}

TEST(SegmentTest, SteepLineThroughOneVertex) {
  // Centres (0.5, 0.5) -> (1.5, 3.5) pass the vertex (1, 2) at mid-way: the cells are
  // (0,0) (0,1) (1,2) (1,3), and the two side cells (1,1) and (0,2) are skipped.
  const Drawn sides = Draw({"..", ".#", "#.", ".."});
  EXPECT_EQ(ObstaclesOnSegment(sides.view(), {0, 0}, {1, 3}), 0);
  EXPECT_EQ(ObstaclesOnSegment(sides.view(), {1, 3}, {0, 0}), 0);
  const Drawn on = Draw({"..", "#.", ".#", ".."});
  EXPECT_EQ(ObstaclesOnSegment(on.view(), {0, 0}, {1, 3}), 2);
  EXPECT_EQ(ObstaclesOnSegment(on.view(), {1, 3}, {0, 0}), 2);
}

TEST(SegmentTest, SymmetricOnRandomGrids) {
  Rng rng(8);
  for (int trial = 0; trial < 500; ++trial) {
    Drawn d;
    d.height = 9;
    d.width = 11;
    for (int i = 0; i < 99; ++i) d.obstacle.push_back(rng.Bernoulli(0.4) ? 1 : 0);
    const Cell a{static_cast<int>(rng.UniformInt(uint64_t{11})),
                 static_cast<int>(rng.UniformInt(uint64_t{9}))};
    const Cell b{static_cast<int>(rng.UniformInt(uint64_t{11})),
                 static_cast<int>(rng.UniformInt(uint64_t{9}))};
    const int ab = ObstaclesOnSegment(d.view(), a, b);
    EXPECT_EQ(ab, ObstaclesOnSegment(d.view(), b, a)) << "trial " << trial;
    EXPECT_GE(ab, 0);
    EXPECT_LE(ab, 1 + std::abs(a.x - b.x) + std::abs(a.y - b.y));
  }
}

}  // namespace
}  // namespace locus::env
