// Colourising core: pinhole + plumb-bob projection, the depth-buffer occlusion rule, out-of-view
// and multi-camera handling, and the fast implementation against the plain reference.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "hdif/colorize.hpp"

namespace hdif {
namespace {

// A 320 x 240 camera with a 90 deg horizontal field of view.
PinholeCamera camera(const std::array<double, 5>& d = {0, 0, 0, 0, 0}) {
  return PinholeCamera(320, 240, 160.0, 160.0, 160.0, 120.0, d);
}

// Cloud frame x forward, y left, z up; optical frame z forward, x right, y down; camera at `height`.
Eigen::Isometry3f forwardCamera(float height) {
  Eigen::Matrix3f R;
  R << 0, -1, 0,  //
      0, 0, -1,   //
      1, 0, 0;
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() = R;
  T.translation() = R * Eigen::Vector3f(0, 0, -height);
  return T;
}

struct Image {
  std::vector<std::uint8_t> data;
  int w, h;
  Image(int w_, int h_, std::uint8_t r, std::uint8_t g, std::uint8_t b) : data(3 * w_ * h_), w(w_), h(h_) {
    for (int i = 0; i < w * h; ++i) {
      data[3 * i] = r;
      data[3 * i + 1] = g;
      data[3 * i + 2] = b;
    }
  }
  RgbImageView view() const { return {data.data(), w, h, 3 * w}; }
};

TEST(PinholeCamera, ProjectsWithoutDistortion) {
  const PinholeCamera cam = camera();
  float u, v;
  ASSERT_TRUE(cam.project({0, 0, 5}, 0.1f, &u, &v));
  EXPECT_FLOAT_EQ(u, 160.0f);
  EXPECT_FLOAT_EQ(v, 120.0f);
  ASSERT_TRUE(cam.project({1, -0.5, 2}, 0.1f, &u, &v));
  EXPECT_FLOAT_EQ(u, 160.0f + 160.0f * 0.5f);
  EXPECT_FLOAT_EQ(v, 120.0f - 160.0f * 0.25f);
  EXPECT_FALSE(cam.project({0, 0, -5}, 0.1f, &u, &v)) << "behind the camera";
  EXPECT_FALSE(cam.project({0, 0, 0.05f}, 0.1f, &u, &v)) << "closer than min_depth";
  EXPECT_FALSE(cam.project({3, 0, 2}, 0.1f, &u, &v)) << "right of the image";
  EXPECT_FALSE(cam.project({0, 2, 2}, 0.1f, &u, &v)) << "below the image";
  EXPECT_FALSE(cam.project({std::numeric_limits<float>::quiet_NaN(), 0, 2}, 0.1f, &u, &v));
}

TEST(PinholeCamera, PlumbBobMatchesTheFormulaAndInverts) {
  const std::array<double, 5> d{-0.28, 0.07, 0.001, -0.0005, -0.01};
  const PinholeCamera cam = camera(d);
  const double x = 0.3, y = -0.2;
  const double r2 = x * x + y * y;
  const double radial = 1 + d[0] * r2 + d[1] * r2 * r2 + d[4] * r2 * r2 * r2;
  double xd, yd;
  cam.distort(x, y, &xd, &yd);
  EXPECT_NEAR(xd, x * radial + 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x), 1e-12);
  EXPECT_NEAR(yd, y * radial + d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y, 1e-12);
  double ux, uy;
  cam.undistort(xd, yd, &ux, &uy);
  EXPECT_NEAR(ux, x, 1e-9);
  EXPECT_NEAR(uy, y, 1e-9);
  float u, v;
  ASSERT_TRUE(cam.project({static_cast<float>(x * 4), static_cast<float>(y * 4), 4}, 0.1f, &u, &v));
  EXPECT_NEAR(u, 160.0 * xd + 160.0, 1e-3);
  EXPECT_NEAR(v, 160.0 * yd + 120.0, 1e-3);
}

TEST(PinholeCamera, StrongBarrelDistortionDoesNotFoldFarPointsIn) {
  // With k1 < 0 the polynomial turns back beyond some radius: a point at 80 deg off-axis would land
  // inside the image. The field-of-view bound rejects it.
  const PinholeCamera cam = camera({-0.35, 0.0, 0, 0, 0});
  double xd, yd;
  cam.distort(1.9, 0.0, &xd, &yd);
  ASSERT_LT(std::abs(160.0 * xd), 160.0) << "the model folds this point into the image";
  float u, v;
  EXPECT_FALSE(cam.project({1.9f, 0.0f, 1.0f}, 0.1f, &u, &v));
}

TEST(PinholeCamera, RejectsBadIntrinsics) {
  EXPECT_THROW(PinholeCamera(0, 240, 160, 160, 160, 120), std::invalid_argument);
  EXPECT_THROW(PinholeCamera(320, 240, 0, 160, 160, 120), std::invalid_argument);
  EXPECT_THROW(PinholeCamera(320, 240, 160, std::nan(""), 160, 120), std::invalid_argument);
  EXPECT_THROW(PinholeCamera(320, 240, 160, 160, 160, 120, {std::nan(""), 0, 0, 0, 0}), std::invalid_argument);
}

TEST(ColorizeConfig, ValidateNamesTheParameter) {
  ColorizeConfig c;
  c.cell_px = 0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
  c = {};
  c.margin_m = -1;
  EXPECT_THROW(Colorizer{c}, std::invalid_argument);
  c = {};
  c.min_depth_m = 0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
}

// A wall (x = 5 m, |y| < 1 m, 0..2 m high) in front of a far plane (x = 15 m): the far points
// behind the wall are occluded, the ones beside it are coloured, with lidar-like spacing.
struct WallScene {
  std::vector<float> xyz;
  std::vector<bool> far, behind;
  WallScene() {
    const double az_step = 0.4 * M_PI / 180, el_step = 1.3 * M_PI / 180;
    for (int a = -100; a <= 100; ++a)
      for (int e = -12; e <= 12; ++e) {
        const double az = a * az_step, el = e * el_step;
        const double dx = std::cos(el) * std::cos(az), dy = std::cos(el) * std::sin(az), dz = std::sin(el);
        // Ray from the sensor at 1 m height.
        const double t_wall = 5.0 / dx;
        const double wy = t_wall * dy, wz = 1.0 + t_wall * dz;
        const bool hits_wall = std::abs(wy) < 1.0 && wz > 0.0 && wz < 2.0;
        const double t_far = 15.0 / dx;
        if (hits_wall) push(5.0, wy, wz, false, false);
        // The far point along the same ray, as a lidar never sees it; and beside the ray (as another
        // sensor or an earlier scan would): the one behind the wall must not take the wall's colour.
        push(15.0, t_far * dy, 1.0 + t_far * dz, true, hits_wall);
      }
  }
  void push(double x, double y, double z, bool is_far, bool is_behind) {
    xyz.insert(xyz.end(), {static_cast<float>(x), static_cast<float>(y), static_cast<float>(z)});
    far.push_back(is_far);
    behind.push_back(is_behind);
  }
  std::size_t size() const { return far.size(); }
};

TEST(Colorizer, FarSideOfAnOccluderIsNotPainted) {
  const WallScene s;
  const Image img(320, 240, 10, 200, 30);
  std::vector<CameraFrame> frames{{camera(), forwardCamera(1.0f), img.view()}};
  std::vector<std::uint8_t> rgb(3 * s.size(), 0);
  std::vector<PointColour> state(s.size());
  Colorizer col;
  const ColorizeStats st = col.colorize(s.xyz.data(), s.size(), 3, frames, rgb.data(), state.data());
  std::size_t behind = 0, behind_occluded = 0, other = 0, other_coloured = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s.behind[i]) {
      ++behind;
      behind_occluded += state[i] == PointColour::kOccluded;
    } else if (state[i] != PointColour::kOutOfView) {
      ++other;
      other_coloured += state[i] == PointColour::kColoured;
    }
  }
  ASSERT_GT(behind, 100u);
  EXPECT_EQ(behind_occluded, behind) << "every point behind the wall is occluded";
  ASSERT_GT(other, 1000u);
  // Far points just beside the wall's edges share its border cells; all others are coloured.
  EXPECT_GT(static_cast<double>(other_coloured) / other, 0.97);
  EXPECT_EQ(st.coloured + st.occluded + st.out_of_view + st.invalid, s.size());
  EXPECT_EQ(st.occluded, behind_occluded + (other - other_coloured));
  for (std::size_t i = 0; i < s.size(); ++i)
    if (state[i] == PointColour::kColoured) {
      EXPECT_EQ(rgb[3 * i], 10);
      EXPECT_EQ(rgb[3 * i + 1], 200);
      EXPECT_EQ(rgb[3 * i + 2], 30);
    }

  ColorizeConfig off;
  off.occlusion = false;
  Colorizer plain(off);
  const ColorizeStats st_off = plain.colorize(s.xyz.data(), s.size(), 3, frames, rgb.data(), state.data());
  EXPECT_EQ(st_off.occluded, 0u);
  for (std::size_t i = 0; i < s.size(); ++i)
    if (s.behind[i]) {
      EXPECT_EQ(state[i], PointColour::kColoured) << "without the check the far side is painted";
    }
}

struct Mount {
  float height, pitch_deg;
  double max_occluded;  // share of the ground points wrongly taken as occluded
};

class FlatGround : public ::testing::TestWithParam<Mount> {};

TEST_P(FlatGround, AtGrazingAnglesDoesNotHideItself) {
  // A 32-beam lidar at 1.8 m over flat ground; the camera at the given height and downward pitch.
  const float cam_height = GetParam().height, pitch_deg = GetParam().pitch_deg;
  std::vector<float> xyz;
  for (int a = -120; a <= 120; ++a)
    for (int b = 0; b < 32; ++b) {
      const double az = a * 0.4 * M_PI / 180, el = (-25.0 + b * 40.0 / 31) * M_PI / 180;
      if (el >= -0.01) continue;
      const double r = 1.8 / -std::tan(el);
      if (r > 35) continue;
      xyz.insert(xyz.end(), {static_cast<float>(r * std::cos(az)), static_cast<float>(r * std::sin(az)), 0.0f});
    }
  const std::size_t n = xyz.size() / 3;
  Eigen::Isometry3f T = forwardCamera(cam_height);
  T = Eigen::AngleAxisf(static_cast<float>(pitch_deg * M_PI / 180), Eigen::Vector3f::UnitX()) * T;
  const Image img(320, 240, 90, 80, 60);
  std::vector<CameraFrame> frames{{camera(), T, img.view()}};
  std::vector<std::uint8_t> rgb(3 * n);
  std::vector<PointColour> state(n);
  Colorizer col;
  const ColorizeStats st = col.colorize(xyz.data(), n, 3, frames, rgb.data(), state.data());
  ASSERT_GT(st.coloured, 1000u);
  EXPECT_LT(static_cast<double>(st.occluded) / (st.coloured + st.occluded), GetParam().max_occluded);
}

// The roof mount (camera beside the lidar, pitched 10 deg down) and a level bumper camera at 0.7 m,
// which sees the lidar's far ground rings a pixel or two apart, their depths metres apart: a few
// per cent of them are taken as occluded (2.8 % with the defaults).
INSTANTIATE_TEST_SUITE_P(Mounts, FlatGround, ::testing::Values(Mount{1.75f, 10.0f, 0.01}, Mount{0.7f, 0.0f, 0.05}));

TEST(Colorizer, FirstCameraWinsAndOutOfViewStaysUnpainted) {
  // Two cameras looking forward and backward; points ahead, behind and straight up.
  const std::vector<float> xyz{5, 0, 1, -5, 0, 1, 0, 0, 10, std::nanf(""), 0, 0};
  const Image red(320, 240, 255, 0, 0), blue(320, 240, 0, 0, 255), green(320, 240, 0, 255, 0);
  Eigen::Isometry3f back = forwardCamera(1.0f) * Eigen::AngleAxisf(static_cast<float>(M_PI), Eigen::Vector3f::UnitZ());
  std::vector<CameraFrame> frames{{camera(), forwardCamera(1.0f), red.view()},
                                  {camera(), back, blue.view()},
                                  {camera(), forwardCamera(1.0f), green.view()}};
  std::vector<std::uint8_t> rgb(12, 7);
  std::vector<PointColour> state(4);
  Colorizer col;
  const ColorizeStats st = col.colorize(xyz.data(), 4, 3, frames, rgb.data(), state.data());
  EXPECT_EQ(state[0], PointColour::kColoured);
  EXPECT_EQ(rgb[0], 255);  // the first forward camera, not the third
  EXPECT_EQ(rgb[1], 0);
  EXPECT_EQ(state[1], PointColour::kColoured);
  EXPECT_EQ(rgb[5], 255);  // blue, from the backward camera
  EXPECT_EQ(state[2], PointColour::kOutOfView);
  EXPECT_EQ(rgb[6], 7) << "an out-of-view point's colour is left untouched";
  EXPECT_EQ(state[3], PointColour::kInvalid);
  EXPECT_EQ(st.coloured, 2u);
  EXPECT_EQ(st.out_of_view, 1u);
  EXPECT_EQ(st.invalid, 1u);
}

TEST(Colorizer, StrideSkipsExtraFields) {
  // x, y, z, intensity per point.
  const std::vector<float> xyzi{5, 0, 1, 0.5f, 5, 0.5f, 1, 0.7f};
  const Image img(320, 240, 1, 2, 3);
  std::vector<CameraFrame> frames{{camera(), forwardCamera(1.0f), img.view()}};
  std::vector<std::uint8_t> rgb(6);
  std::vector<PointColour> state(2);
  Colorizer col;
  EXPECT_EQ(col.colorize(xyzi.data(), 2, 4, frames, rgb.data(), state.data()).coloured, 2u);
}

TEST(Colorizer, AgreesWithThePlainReference) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> ux(-2, 30), uy(-20, 20), uz(-1, 4);
  std::vector<float> xyz;
  for (int i = 0; i < 3000; ++i) xyz.insert(xyz.end(), {ux(rng), uy(rng), uz(rng)});
  Image img(320, 240, 0, 0, 0);
  for (std::size_t i = 0; i < img.data.size(); ++i) img.data[i] = static_cast<std::uint8_t>(i * 31 % 251);
  Eigen::Isometry3f side = forwardCamera(1.5f) * Eigen::AngleAxisf(1.2f, Eigen::Vector3f::UnitZ());
  std::vector<CameraFrame> frames{{camera({-0.1, 0.01, 0, 0, 0}), forwardCamera(1.5f), img.view()},
                                  {camera(), side, img.view()}};
  const std::size_t n = xyz.size() / 3;
  std::vector<std::uint8_t> rgb_a(3 * n, 0), rgb_b(3 * n, 0);
  std::vector<PointColour> sa(n), sb(n);
  Colorizer col;
  const ColorizeStats a = col.colorize(xyz.data(), n, 3, frames, rgb_a.data(), sa.data());
  const ColorizeStats b = colorizeNaive(col.config(), xyz.data(), n, 3, frames, rgb_b.data(), sb.data());
  std::size_t same = 0;
  for (std::size_t i = 0; i < n; ++i)
    same += sa[i] == sb[i] &&
            (sa[i] != PointColour::kColoured || (rgb_a[3 * i] == rgb_b[3 * i] && rgb_a[3 * i + 1] == rgb_b[3 * i + 1]));
  // Float against double may flip a point exactly on a cell border or on the margin.
  EXPECT_GE(same, n - 3);
  EXPECT_GT(a.occluded, 10u);
  EXPECT_GT(a.coloured, 300u);
  EXPECT_NEAR(static_cast<double>(a.coloured), static_cast<double>(b.coloured), 3.0);
}

}  // namespace
}  // namespace hdif
