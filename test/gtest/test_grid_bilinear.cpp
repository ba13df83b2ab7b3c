// Bilinear lookup on a Grid layer, hand-computed, with grid_map's index conventions; out-of-map
// and NaN cells give the caller's unknown value.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "hdif/grid.hpp"

namespace hdif {
namespace {

// 4 x 3 cells of 1 m centred at the origin: x spans [-2, 2], y spans [-1.5, 1.5].
// Cell (r, c) centre = (1.5 - r, 1.0 - c); value = 10 r + c.
Grid smallGrid() {
  GridGeometry g;
  g.resolution = 1.0;
  g.rows = 4;
  g.cols = 3;
  Grid grid(g);
  Grid::Layer& l = grid.add("v", 0.0f);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 3; ++c) l(r, c) = 10.0f * r + c;
  return grid;
}

TEST(GridBilinear, CellCentresReturnCellValues) {
  const Grid g = smallGrid();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 3; ++c) {
      const Eigen::Vector2d p = g.position(r, c);
      EXPECT_FLOAT_EQ(g.interpolate("v", p.x(), p.y(), -1.0f), 10.0f * r + c);
    }
  // (0, 0) is the (+x, +y) corner.
  EXPECT_DOUBLE_EQ(g.position(0, 0).x(), 1.5);
  EXPECT_DOUBLE_EQ(g.position(0, 0).y(), 1.0);
}

TEST(GridBilinear, HandComputedBetweenCentres) {
  const Grid g = smallGrid();
  // (x, y) = (1.25, 0.5): row 0.25 between rows 0 and 1, col 0.5 between cols 0 and 1.
  // values: (0,0)=0 (1,0)=10 (0,1)=1 (1,1)=11 -> 0.75*0.5*0 + 0.25*0.5*10 + 0.75*0.5*1 + 0.25*0.5*11
  EXPECT_FLOAT_EQ(g.interpolate("v", 1.25, 0.5, -1.0f), 0.125f * 10 + 0.375f * 1 + 0.125f * 11);
  // Linear layer: bilinear is exact anywhere inside the centres' hull.
  EXPECT_NEAR(g.interpolate("v", -0.3, -0.2, -1.0f), 10.0 * (1.5 + 0.3) + (1.0 + 0.2), 1e-5);
}

TEST(GridBilinear, HoldsEdgeValueWithinOuterHalfCell) {
  const Grid g = smallGrid();
  // x = 1.8 is inside the map (edge at 2.0) but beyond the first centre (1.5): row value held.
  EXPECT_FLOAT_EQ(g.interpolate("v", 1.8, 1.0, -1.0f), 0.0f);
  EXPECT_FLOAT_EQ(g.interpolate("v", -1.9, -1.4, -1.0f), 32.0f);
}

TEST(GridBilinear, OutsideMapGivesUnknown) {
  const Grid g = smallGrid();
  EXPECT_EQ(g.interpolate("v", 2.01, 0.0, 0.5f), 0.5f);
  EXPECT_EQ(g.interpolate("v", 0.0, -1.51, 0.5f), 0.5f);
  EXPECT_EQ(g.interpolate("v", std::nan(""), 0.0, 0.5f), 0.5f);
  EXPECT_EQ(g.interpolate("v", 1e30, 0.0, 0.5f), 0.5f);
}

TEST(GridBilinear, NanNeighbourCountsAsUnknown) {
  Grid g = smallGrid();
  g.at("v")(1, 0) = std::numeric_limits<float>::quiet_NaN();
  // Same point as the hand-computed case, with the (1,0) value replaced by unknown = 2.
  EXPECT_FLOAT_EQ(g.interpolate("v", 1.25, 0.5, 2.0f), 0.125f * 2 + 0.375f * 1 + 0.125f * 11);
  // At a centre next to the NaN cell the NaN has zero weight and does not leak.
  EXPECT_FLOAT_EQ(g.interpolate("v", 1.5, 1.0, 2.0f), 0.0f);
  EXPECT_FLOAT_EQ(g.interpolate("v", 0.5, 1.0, 2.0f), 2.0f);
}

TEST(GridBilinear, MissingLayerThrows) {
  const Grid g = smallGrid();
  EXPECT_THROW(g.interpolate("nope", 0.0, 0.0, 0.0f), std::out_of_range);
}

TEST(GridBilinear, SingleRowOrColumnGrid) {
  GridGeometry geom;
  geom.resolution = 0.5;
  geom.rows = 1;
  geom.cols = 2;
  Grid g(geom);
  g.add("v", 0.0f);
  g.at("v")(0, 0) = 1.0f;
  g.at("v")(0, 1) = 3.0f;
  EXPECT_FLOAT_EQ(g.interpolate("v", 0.1, 0.0, -1.0f), 2.0f);
  EXPECT_EQ(g.interpolate("v", 0.3, 0.0, -1.0f), -1.0f);
}

}  // namespace
}  // namespace hdif
