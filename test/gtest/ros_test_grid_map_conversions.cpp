// hdif/GridMap <-> hdif::Grid: the grid_map index convention pinned by a hand-computed example
// (the same one as test/unit/test_conversions.py), start indices, round trips and bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <hdif/ros/grid_map_conversions.hpp>
#include <random>

namespace {

hdif::Grid handExample() {
  // 3 rows (x) by 2 cols (y), 1 m cells, centre (10, 20); value = 2 * row + col.
  hdif::GridGeometry g;
  g.resolution = 1.0;
  g.rows = 3;
  g.cols = 2;
  g.center = {10.0, 20.0};
  g.frame_id = "odom";
  hdif::Grid grid(g);
  auto& v = grid.add("v", 0.0f);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 2; ++c) v(r, c) = 2.0f * r + c;
  return grid;
}

TEST(GridMapConversions, HandComputedConvention) {
  hdif::Grid grid = handExample();
  EXPECT_DOUBLE_EQ(grid.position(0, 0).x(), 11.0);  // (0,0) is the (+x,+y) corner
  EXPECT_DOUBLE_EQ(grid.position(0, 0).y(), 20.5);
  EXPECT_DOUBLE_EQ(grid.position(2, 1).x(), 9.0);
  EXPECT_DOUBLE_EQ(grid.position(2, 1).y(), 19.5);
  int r = -1, c = -1;
  ASSERT_TRUE(grid.index(11.4, 19.1, r, c));
  EXPECT_EQ(r, 0);
  EXPECT_EQ(c, 1);
  EXPECT_FALSE(grid.inside(11.6, 20.0));

  hdif::GridMap msg;
  hdif::toMessage(grid, msg);
  ASSERT_EQ(msg.data.size(), 1u);
  const auto& d = msg.data[0];
  EXPECT_EQ(d.layout.dim[0].label, "column_index");
  EXPECT_EQ(d.layout.dim[0].size, 2u);
  EXPECT_EQ(d.layout.dim[0].stride, 6u);
  EXPECT_EQ(d.layout.dim[1].label, "row_index");
  EXPECT_EQ(d.layout.dim[1].size, 3u);
  EXPECT_EQ(d.layout.dim[1].stride, 3u);
  const std::vector<float> expected{0, 2, 4, 1, 3, 5};  // column-major
  EXPECT_EQ(d.data, expected);
  EXPECT_DOUBLE_EQ(msg.info.length_x, 3.0);
  EXPECT_DOUBLE_EQ(msg.info.length_y, 2.0);
  EXPECT_DOUBLE_EQ(msg.info.pose.position.x, 10.0);
  EXPECT_DOUBLE_EQ(msg.info.pose.orientation.w, 1.0);
  EXPECT_EQ(msg.outer_start_index, 0);
  EXPECT_EQ(msg.inner_start_index, 0);
}

TEST(GridMapConversions, StartIndexUnrolled) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-5.f, 5.f);
  for (int rows = 1; rows <= 5; ++rows)
    for (int cols = 1; cols <= 5; ++cols)
      for (int outer = 0; outer < rows; ++outer)
        for (int inner = 0; inner < cols; ++inner) {
          hdif::GridGeometry g;
          g.resolution = 0.5;
          g.rows = rows;
          g.cols = cols;
          hdif::Grid logical(g);
          auto& l = logical.add("a", 0.0f);
          for (int i = 0; i < l.size(); ++i) l.data()[i] = u(rng);
          // Storage (i + outer, j + inner) mod size holds logical (i, j).
          hdif::Grid storage(g);
          auto& s = storage.add("a", 0.0f);
          for (int i = 0; i < rows; ++i)
            for (int j = 0; j < cols; ++j) s((i + outer) % rows, (j + inner) % cols) = l(i, j);
          hdif::GridMap msg;
          hdif::toMessage(storage, msg);
          msg.outer_start_index = outer;
          msg.inner_start_index = inner;
          hdif::Grid back = hdif::fromMessage(msg);
          ASSERT_TRUE(back.at("a").isApprox(l, 0.0f)) << rows << "x" << cols << " start " << outer << "," << inner;
        }
}

TEST(GridMapConversions, RoundTripKeepsNaNAndOrder) {
  hdif::Grid grid = handExample();
  grid.add("nan");
  hdif::GridMap msg;
  hdif::toMessage(grid, msg, {}, {"v"});
  hdif::Grid back = hdif::fromMessage(msg);
  EXPECT_EQ(back.layers(), (std::vector<std::string>{"v", "nan"}));
  EXPECT_TRUE(back.at("v").isApprox(grid.at("v")));
  EXPECT_TRUE(back.at("nan").array().isNaN().all());
  EXPECT_EQ(back.geometry().frame_id, "odom");
  EXPECT_DOUBLE_EQ(back.geometry().center.y(), 20.0);
  // Selecting layers.
  hdif::Grid only = hdif::fromMessage(msg, {"nan"});
  EXPECT_FALSE(only.has("v"));
  EXPECT_THROW(hdif::fromMessage(msg, {"missing"}), hdif::MessageFormatError);
}

TEST(GridMapConversions, BadInputNamesTheProblem) {
  hdif::Grid grid = handExample();
  hdif::GridMap good;
  hdif::toMessage(grid, good);
  auto expectError = [](const hdif::GridMap& m, const std::string& needle) {
    try {
      hdif::fromMessage(m);
      ADD_FAILURE() << "no exception, expected: " << needle;
    } catch (const hdif::MessageFormatError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  hdif::GridMap m = good;
  m.data[0].data.pop_back();
  expectError(m, "has 5 values, dims say 6");
  m = good;
  m.info.length_x = 4.0;
  expectError(m, "disagree");
  m = good;
  m.layers.push_back("v");
  m.data.push_back(m.data[0]);
  expectError(m, "'v' is repeated");
  m = good;
  m.data.clear();
  expectError(m, "1 layer names but 0 data arrays");
  m = good;
  m.data[0].layout.dim[0].label = "row_index";
  expectError(m, "not column-major");
  m = good;
  m.inner_start_index = 2;
  expectError(m, "start index");
  m = good;
  m.info.resolution = std::nan("");
  expectError(m, "resolution");
}

}  // namespace
