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
  c = {};
  c.sloped_margin_ratio = -0.1;
  EXPECT_THROW(c.validate(), std::invalid_argument);
  c = {};
  c.slope_search_px = 0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
  OcclusionSplat s = OcclusionSplat::kFlat;
  EXPECT_TRUE(parseOcclusionSplat("sloped", &s));
  EXPECT_EQ(s, OcclusionSplat::kSloped);
  EXPECT_STREQ(occlusionSplatName(s), "sloped");
  EXPECT_FALSE(parseOcclusionSplat("tilted", &s));
  EXPECT_EQ(s, OcclusionSplat::kSloped) << "an unknown name leaves the value as it was";
  EXPECT_EQ(ColorizeConfig{}.splat, OcclusionSplat::kFlat) << "flat footprints stay the default";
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

// Lidar-like returns (0.4 deg x 1.3 deg, from 1.8 m) on the plane n . p = d (n a unit normal),
// within 30 m and the camera's rough view ahead.
std::vector<float> planeScan(const Eigen::Vector3d& n, double d) {
  std::vector<float> xyz;
  const Eigen::Vector3d origin(0, 0, 1.8);
  for (int a = -120; a <= 120; ++a)
    for (int b = 0; b < 32; ++b) {
      const double az = a * 0.4 * M_PI / 180, el = (-25.0 + b * 40.0 / 31) * M_PI / 180;
      const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      const double den = n.dot(dir);
      if (std::abs(den) < 1e-9) continue;
      const double t = (d - n.dot(origin)) / den;
      if (t <= 0.5 || t > 30) continue;
      const Eigen::Vector3d p = origin + t * dir;
      xyz.insert(xyz.end(), {static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())});
    }
  return xyz;
}

// The share of a scan's points in view that are taken as occluded, for one camera.
double occludedShare(const ColorizeConfig& c, const std::vector<float>& xyz, const Eigen::Isometry3f& T) {
  const std::size_t n = xyz.size() / 3;
  const Image img(320, 240, 90, 80, 60);
  std::vector<CameraFrame> frames{{camera(), T, img.view()}};
  std::vector<std::uint8_t> rgb(3 * n);
  std::vector<PointColour> state(n);
  Colorizer col(c);
  const ColorizeStats st = col.colorize(xyz.data(), n, 3, frames, rgb.data(), state.data());
  EXPECT_GT(st.coloured + st.occluded, 300u);
  return static_cast<double>(st.occluded) / std::max<std::size_t>(1, st.coloured + st.occluded);
}

ColorizeConfig sloped(double margin, double ratio) {
  ColorizeConfig c;
  c.splat = OcclusionSplat::kSloped;
  c.sloped_margin_m = margin;
  c.sloped_margin_ratio = ratio;
  return c;
}

ColorizeConfig flatWithMargin(double margin, double ratio) {
  ColorizeConfig c;
  c.margin_m = margin;
  c.margin_ratio = ratio;
  return c;
}

TEST(SlopedSplat, GrazingGroundStaysPaintedWithATightMargin) {
  // Flat ground seen by a level camera at 0.7 m: with a tight margin (0.1 m + 2 %) flat footprints
  // hide most of the ground from itself (76 %); sloped ones keep it (3.0 % occluded), and with
  // 0.2 m + 5 % fewer are lost (0.6 %) than with the wide flat default (3.0 %).
  const std::vector<float> ground = planeScan(Eigen::Vector3d::UnitZ(), 0.0);
  const Eigen::Isometry3f low = forwardCamera(0.7f);
  EXPECT_GT(occludedShare(flatWithMargin(0.1, 0.02), ground, low), 0.5);
  EXPECT_LT(occludedShare(sloped(0.1, 0.02), ground, low), 0.05);
  const double sloped_mid = occludedShare(sloped(0.2, 0.05), ground, low);
  EXPECT_LT(sloped_mid, 0.01);
  EXPECT_LT(sloped_mid, occludedShare(ColorizeConfig{}, ground, low));
  ColorizeConfig sloped_defaults;  // 0.2 m + 8 %: wider still
  sloped_defaults.splat = OcclusionSplat::kSloped;
  EXPECT_LE(occludedShare(sloped_defaults, ground, low), sloped_mid);
  // The roof mount: hardly any.
  Eigen::Isometry3f roof = forwardCamera(1.75f);
  roof = Eigen::AngleAxisf(static_cast<float>(10 * M_PI / 180), Eigen::Vector3f::UnitX()) * roof;
  EXPECT_LT(occludedShare(sloped(0.2, 0.05), ground, roof), 0.01);
}

// A fronto-parallel wall (x = `wall_x`, |y| < 2, 0..2.5 m high) and, along each lidar ray that hits
// it, a point `gap` m behind it. Returns {wall points coloured, behind points (inside the wall's
// silhouette by a margin of 0.15 m) occluded, behind points counted} as shares / count.
struct FrontResult {
  double wall_coloured, behind_occluded;
  std::size_t behind;
};
FrontResult wallWithPointsBehind(const ColorizeConfig& c, double wall_x, double gap, double tilt_rad = 0.0) {
  std::vector<float> xyz;
  std::vector<int> kind;  // 0 wall, 1 behind (inside), 2 behind (near an edge: not judged)
  const Eigen::Vector3d origin(0, 0, 1.8);
  // The wall's plane through (wall_x, 0, *) turned by tilt_rad about the vertical axis.
  const Eigen::Vector3d normal(std::cos(tilt_rad), std::sin(tilt_rad), 0);
  for (int a = -120; a <= 120; ++a)
    for (int b = 0; b < 32; ++b) {
      const double az = a * 0.4 * M_PI / 180, el = (-25.0 + b * 40.0 / 31) * M_PI / 180;
      const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      const double t = (wall_x * normal.x() - normal.dot(origin)) / normal.dot(dir);
      const Eigen::Vector3d p = origin + t * dir;
      const Eigen::Vector3d along(-normal.y(), normal.x(), 0);
      const double s = along.dot(p - Eigen::Vector3d(wall_x, 0, 0));
      if (!(t > 0 && std::abs(s) < 2.0 && p.z() > 0 && p.z() < 2.5)) continue;
      const Eigen::Vector3d q = p + gap * dir / dir.dot(normal);  // gap m behind, along the ray
      const bool inside = std::abs(s) < 1.85 && p.z() > 0.15 && p.z() < 2.35;
      for (const auto& [pt, k] : {std::pair<Eigen::Vector3d, int>{p, 0}, {q, inside ? 1 : 2}}) {
        xyz.insert(xyz.end(), {static_cast<float>(pt.x()), static_cast<float>(pt.y()), static_cast<float>(pt.z())});
        kind.push_back(k);
      }
    }
  const std::size_t n = kind.size();
  const Image img(320, 240, 40, 40, 40);
  std::vector<CameraFrame> frames{{camera(), forwardCamera(1.75f), img.view()}};
  std::vector<std::uint8_t> rgb(3 * n);
  std::vector<PointColour> state(n);
  Colorizer col(c);
  col.colorize(xyz.data(), n, 3, frames, rgb.data(), state.data());
  std::size_t wall = 0, wall_col = 0, behind = 0, behind_occ = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (state[i] == PointColour::kOutOfView) continue;
    if (kind[i] == 0) {
      ++wall;
      wall_col += state[i] == PointColour::kColoured;
    } else if (kind[i] == 1) {
      ++behind;
      behind_occ += state[i] == PointColour::kOccluded;
    }
  }
  return {static_cast<double>(wall_col) / std::max<std::size_t>(1, wall),
          static_cast<double>(behind_occ) / std::max<std::size_t>(1, behind), behind};
}

TEST(SlopedSplat, APointJustBehindAVerticalFrontIsOccluded) {
  // 0.2 m behind a front 3 m away: within the flat default's margin (0.3 m + 15 %: 0.78 m), so
  // painted; sloped footprints keep the front flat, and the tight margin that leaves grazing
  // ground painted (0.1 m + 2 %, above) catches it.
  const FrontResult flat = wallWithPointsBehind(ColorizeConfig{}, 3.0, 0.2);
  const FrontResult tight = wallWithPointsBehind(sloped(0.1, 0.02), 3.0, 0.2);
  ASSERT_GT(tight.behind, 200u);
  EXPECT_LT(flat.behind_occluded, 0.05);
  EXPECT_EQ(tight.behind_occluded, 1.0);
  EXPECT_EQ(tight.wall_coloured, 1.0);
  // With 0.2 m + 5 %, 0.5 m behind the front is caught; the flat default does not catch it.
  EXPECT_EQ(wallWithPointsBehind(sloped(0.2, 0.05), 4.0, 0.5).behind_occluded, 1.0);
  EXPECT_LT(wallWithPointsBehind(ColorizeConfig{}, 4.0, 0.5).behind_occluded, 0.05);
}

TEST(SlopedSplat, RandomLayoutsKeepSurfacesAndHideWhatIsBehindFronts) {
  // Property-style: random ground planes (tilted up to 10 deg, the camera 0.7 or 1.75 m up) stay
  // painted, and random fronts (3-12 m away, turned up to 35 deg) hide every return behind them by
  // more than the margin plus the depth change across a footprint, and keep their own.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> tilt(-10 * M_PI / 180, 10 * M_PI / 180), dist(3, 12),
      turn(-35 * M_PI / 180, 35 * M_PI / 180), heading(0, 2 * M_PI);
  const ColorizeConfig c = sloped(0.2, 0.05);
  for (int trial = 0; trial < 12; ++trial) {
    const double tx = tilt(rng), h = heading(rng);
    const Eigen::Vector3d n(std::sin(tx) * std::cos(h), std::sin(tx) * std::sin(h), std::cos(tx));
    const float cam_h = trial % 2 ? 0.7f : 1.75f;
    Eigen::Isometry3f T = forwardCamera(cam_h);
    if (trial % 2 == 0) T = Eigen::AngleAxisf(static_cast<float>(10 * M_PI / 180), Eigen::Vector3f::UnitX()) * T;
    EXPECT_LT(occludedShare(c, planeScan(n, 0.0), T), trial % 2 ? 0.04 : 0.01) << "trial " << trial;
    const double x = dist(rng), a = turn(rng);
    // Margin at depth x + gap, plus the slope of a front turned by `a` across a 4 px footprint.
    const double gap = (0.2 + 0.05 * (x + 1.0) + 4 * std::tan(std::abs(a)) * x / 160.0) / 0.95 + 0.05;
    const FrontResult f = wallWithPointsBehind(c, x, gap, a);
    ASSERT_GT(f.behind, 50u) << "trial " << trial;
    EXPECT_EQ(f.behind_occluded, 1.0) << "trial " << trial << ": front at " << x << " m turned " << a;
    EXPECT_EQ(f.wall_coloured, 1.0) << "trial " << trial;
  }
}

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

class AgreesWithThePlainReference : public ::testing::TestWithParam<OcclusionSplat> {};

TEST_P(AgreesWithThePlainReference, OnRandomScenes) {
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
  ColorizeConfig c;
  c.splat = GetParam();
  Colorizer col(c);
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

INSTANTIATE_TEST_SUITE_P(Splats, AgreesWithThePlainReference,
                         ::testing::Values(OcclusionSplat::kFlat, OcclusionSplat::kSloped));

}  // namespace
}  // namespace hdif
