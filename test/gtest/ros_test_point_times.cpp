// Per-point time fields (include/hdif/ros/point_times.hpp): accepted names, types and units, any
// layout (padding, field order, organised clouds with row padding), and one-line refusals.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <hdif/ros/point_times.hpp>
#include <random>
#include <string>
#include <vector>

namespace {

using sensor_msgs::PointField;

// A cloud of `width` x `height` points: x, y, z float32 at `xyz_offset`, one time field (`name`,
// `datatype`) at `time_offset`, `point_step` bytes a point and `row_pad` extra bytes a row.
sensor_msgs::PointCloud2 cloud(const std::vector<double>& times, const std::string& name, std::uint8_t datatype,
                               std::uint32_t width, std::uint32_t height, std::uint32_t time_offset,
                               std::uint32_t xyz_offset, std::uint32_t point_step, std::uint32_t row_pad) {
  sensor_msgs::PointCloud2 m;
  m.width = width;
  m.height = height;
  m.point_step = point_step;
  m.row_step = width * point_step + row_pad;
  m.data.assign(static_cast<std::size_t>(m.row_step) * height, 0xAB);
  const char* xyz[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    PointField f;
    f.name = xyz[k];
    f.offset = xyz_offset + 4 * k;
    f.datatype = PointField::FLOAT32;
    f.count = 1;
    m.fields.push_back(f);
  }
  PointField t;
  t.name = name;
  t.offset = time_offset;
  t.datatype = datatype;
  t.count = 1;
  m.fields.push_back(t);
  for (std::uint32_t r = 0, i = 0; r < height; ++r)
    for (std::uint32_t c = 0; c < width; ++c, ++i) {
      std::uint8_t* p = m.data.data() + r * m.row_step + c * point_step + time_offset;
      if (datatype == PointField::FLOAT32) {
        const float v = static_cast<float>(times[i]);
        std::memcpy(p, &v, 4);
      } else if (datatype == PointField::FLOAT64) {
        std::memcpy(p, &times[i], 8);
      } else if (datatype == PointField::UINT32) {
        const std::uint32_t ns = static_cast<std::uint32_t>(std::llround(times[i] * 1e9));
        std::memcpy(p, &ns, 4);
      }
    }
  return m;
}

// Random layouts and the three accepted types: every time comes back in seconds, row by row.
TEST(PointTimes, RandomLayoutsAndTypes) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const std::uint8_t types[3] = {PointField::FLOAT32, PointField::FLOAT64, PointField::UINT32};
  for (int trial = 0; trial < 300; ++trial) {
    const std::uint8_t type = types[trial % 3];
    const std::string name = (trial / 3) % 2 ? "t" : "time";
    const std::uint32_t width = 1 + rng() % 40, height = 1 + rng() % 4;
    const bool time_first = rng() % 2;
    const std::uint32_t tsize = type == PointField::FLOAT64 ? 8 : 4, pad = rng() % 9;
    const std::uint32_t time_offset = time_first ? pad : 12 + pad, xyz_offset = time_first ? pad + tsize : 0;
    const std::uint32_t point_step = 12 + tsize + pad + rng() % 5;
    std::vector<double> times(width * height);
    for (double& t : times) t = type == PointField::UINT32 ? 0.1 * u(rng) : 0.2 * u(rng) - 0.1;
    const sensor_msgs::PointCloud2 m =
        cloud(times, name, type, width, height, time_offset, xyz_offset, point_step, rng() % 7);
    std::vector<float> got;
    std::string why;
    ASSERT_TRUE(hdif::glue::readPointTimes(m, &got, &why)) << trial << ": " << why;
    ASSERT_EQ(got.size(), times.size());
    for (std::size_t i = 0; i < times.size(); ++i) ASSERT_NEAR(got[i], times[i], 1e-8) << trial << " " << i;
  }
}

TEST(PointTimes, UnitsAndNames) {
  std::vector<float> got;
  std::string why;
  // Ouster: uint32 nanoseconds.
  ASSERT_TRUE(
      hdif::glue::readPointTimes(cloud({0.0, 0.05, 0.1}, "t", PointField::UINT32, 3, 1, 12, 0, 16, 0), &got, &why));
  EXPECT_FLOAT_EQ(got[2], 0.1f);
  // `time` wins over `t` when both are there.
  sensor_msgs::PointCloud2 m = cloud({0.02}, "t", PointField::FLOAT32, 1, 1, 12, 0, 20, 0);
  PointField time;
  time.name = "time";
  time.offset = 16;
  time.datatype = PointField::FLOAT32;
  time.count = 1;
  m.fields.push_back(time);
  const float v = -0.03f;
  std::memcpy(m.data.data() + 16, &v, 4);
  ASSERT_TRUE(hdif::glue::readPointTimes(m, &got, &why));
  EXPECT_FLOAT_EQ(got[0], -0.03f);
  // A NaN is passed on (the core drops the point).
  ASSERT_TRUE(
      hdif::glue::readPointTimes(cloud({std::nan("")}, "time", PointField::FLOAT32, 1, 1, 12, 0, 16, 0), &got, &why));
  EXPECT_TRUE(std::isnan(got[0]));
}

TEST(PointTimes, Refusals) {
  std::vector<float> got;
  std::string why;
  EXPECT_FALSE(hdif::glue::readPointTimes(cloud({0.0}, "stamp", PointField::FLOAT32, 1, 1, 12, 0, 16, 0), &got, &why));
  EXPECT_NE(why.find("no per-point time field"), std::string::npos) << why;
  EXPECT_FALSE(hdif::glue::readPointTimes(cloud({0.0}, "t", PointField::INT8, 1, 1, 12, 0, 16, 0), &got, &why));
  EXPECT_NE(why.find("datatype"), std::string::npos) << why;
  EXPECT_FALSE(hdif::glue::readPointTimes(cloud({0.0}, "time", PointField::FLOAT64, 1, 1, 12, 0, 16, 0), &got, &why));
  EXPECT_NE(why.find("overruns"), std::string::npos) << why;
  sensor_msgs::PointCloud2 m = cloud({0.0, 0.1}, "time", PointField::FLOAT32, 2, 1, 12, 0, 16, 0);
  m.data.resize(20);
  EXPECT_FALSE(hdif::glue::readPointTimes(m, &got, &why));
  EXPECT_NE(why.find("data size"), std::string::npos) << why;
  m = cloud({0.0}, "time", PointField::FLOAT32, 1, 1, 12, 0, 16, 0);
  m.is_bigendian = true;
  EXPECT_FALSE(hdif::glue::readPointTimes(m, &got, &why));
  m = cloud({0.0}, "time", PointField::FLOAT32, 1, 1, 12, 0, 16, 0);
  m.fields.back().count = 2;
  EXPECT_FALSE(hdif::glue::readPointTimes(m, &got, &why));
  EXPECT_NE(why.find("count"), std::string::npos) << why;
}

}  // namespace
