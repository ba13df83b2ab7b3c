// Colourising a lidar cloud from camera images: pinhole projection with plumb-bob distortion, a
// coarse per-camera depth buffer for occlusion, nearest-pixel colour lookup. ROS-free (Eigen only),
// so the projection and occlusion rules are tested without a ROS graph; the nodelet
// (src/nodelets/colorize_nodelet.cpp) only turns CameraInfo, Image and tf into these types.
//
// Occlusion: a lidar cloud is far sparser than an image (0.4 deg x 1.3 deg between returns against
// ~0.15 deg per pixel), so points behind a trunk rarely land on the very pixel of a trunk point. Each
// point therefore writes its depth into every cell of a depth buffer (cells of `cell_px` pixels,
// one pixel by default: coarser cells merge far ground rings that are a few pixels apart) that its
// footprint covers: a square of half-width `point_radius_m * f / depth` pixels (a fixed
// physical size: near points cover many pixels, far ones few), at most `max_splat_px`. A point is
// occluded when the nearest depth in its own cell is closer than its depth by more than
// `margin_m + margin_ratio * depth`; the margin keeps ground points at grazing angles, whose depth
// grows fast from one pixel row to the next, from hiding each other.
//
// Sloped footprints (`splat = OcclusionSplat::kSloped`, an option; flat is the default): a wide
// fixed margin also lets points a little behind a steep surface (a rock face, a grass front) through.
// With sloped footprints each return's footprint is a patch of the surface around it rather than a
// square facing the camera: its depth rises across the footprint along the depth gradient that the
// neighbouring returns in the image show (per image axis, the nearest return within
// `slope_search_px` on either side; the gentler side where the two disagree, so a return on an edge
// takes the slope of its own surface, not the jump to the background). Ground at a grazing angle
// then writes the far part of its footprint farther away and no longer hides the ground just
// behind it, while a steep front keeps a flat footprint, so a tighter margin
// (`sloped_margin_m + sloped_margin_ratio * depth`) can be used.
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace hdif {

// A pinhole camera on the raw (distorted) image: K = [fx 0 cx; 0 fy cy; 0 0 1] and the plumb-bob
// coefficients (k1, k2, p1, p2, k3) of sensor_msgs/CameraInfo. Points are in the optical frame
// (z forward, x right, y down).
class PinholeCamera {
 public:
  PinholeCamera() = default;
  // Throws std::invalid_argument naming what is wrong (size, focal length, distortion model).
  PinholeCamera(int width, int height, double fx, double fy, double cx, double cy,
                const std::array<double, 5>& plumb_bob = {0, 0, 0, 0, 0});

  int width() const { return width_; }
  int height() const { return height_; }
  double fx() const { return fx_; }
  double fy() const { return fy_; }

  // Pixel coordinates (u right, v down; pixel (i, j) covers [i, i+1) x [j, j+1)) of a point in the
  // optical frame. False when it is closer than `min_depth` along z, outside the distortion
  // model's valid field of view, or outside the image.
  bool project(const Eigen::Vector3f& p, float min_depth, float* u, float* v) const;

  // Distorted normalised coordinates of undistorted ones (x/z, y/z): the plumb-bob model.
  void distort(double x, double y, double* xd, double* yd) const;
  // The inverse, by fixed-point iteration (inside the monotonic range).
  void undistort(double xd, double yd, double* x, double* y) const;

 private:
  int width_ = 0, height_ = 0;
  double fx_ = 1, fy_ = 1, cx_ = 0, cy_ = 0;
  std::array<double, 5> d_{{0, 0, 0, 0, 0}};
  bool distorted_ = false;
  // Squared undistorted normalised radius up to which the radial polynomial is monotonic; beyond
  // it a strong radial term folds far-off points back into the image.
  float max_r2_ = 0;
};

// One RGB8 image, row-major, `step` bytes per row; not owned.
struct RgbImageView {
  const std::uint8_t* data = nullptr;
  int width = 0, height = 0;
  int step = 0;
};

struct CameraFrame {
  PinholeCamera camera;
  Eigen::Isometry3f cloud_to_optical = Eigen::Isometry3f::Identity();
  RgbImageView image;
};

// Shape of a return's footprint in the depth buffer (see the top of this file).
enum class OcclusionSplat : std::uint8_t { kFlat = 0, kSloped = 1 };

// "flat" / "sloped"; false for any other name.
bool parseOcclusionSplat(const std::string& name, OcclusionSplat* out);
const char* occlusionSplatName(OcclusionSplat s);

struct ColorizeConfig {
  bool occlusion = true;
  OcclusionSplat splat = OcclusionSplat::kFlat;
  int cell_px = 1;               // depth-buffer cell size in pixels
  double point_radius_m = 0.07;  // footprint half-width of a lidar return, for the depth buffer
  int max_splat_px = 4;          // cap on the footprint half-width in pixels
  double margin_m = 0.3;         // occluded when farther than the cell's nearest by this ...
  double margin_ratio = 0.15;    // ... plus this fraction of the point's depth
  double min_depth_m = 0.1;      // points closer than this along the optical axis are out of view
  // Sloped footprints only: the margin used instead of margin_m / margin_ratio, and how far (pixels)
  // to look along each image axis for the neighbouring returns that give the slope.
  double sloped_margin_m = 0.2;
  double sloped_margin_ratio = 0.08;
  int slope_search_px = 16;

  void validate() const;  // throws std::invalid_argument naming the bad parameter
};

// What happened to each point.
enum class PointColour : std::uint8_t { kColoured = 0, kOutOfView = 1, kOccluded = 2, kInvalid = 3 };

struct ColorizeStats {
  std::size_t points = 0;
  std::size_t coloured = 0;
  std::size_t out_of_view = 0;  // in no camera's image
  std::size_t occluded = 0;     // in at least one image, occluded in every image that has it
  std::size_t invalid = 0;      // non-finite coordinates
};

// Colourises clouds; keeps its scratch buffers between calls (one instance per thread).
class Colorizer {
 public:
  explicit Colorizer(const ColorizeConfig& config = {});
  const ColorizeConfig& config() const { return config_; }

  // `xyz` holds n points, point i at xyz[i * stride_floats + 0..2] in the cloud frame. Writes
  // rgb[3 i .. 3 i + 2] for coloured points (others untouched) and state[i]. A point seen unoccluded
  // by several cameras takes the colour of the first of them in `frames`.
  ColorizeStats colorize(const float* xyz, std::size_t n, std::size_t stride_floats,
                         const std::vector<CameraFrame>& frames, std::uint8_t* rgb, PointColour* state);

 private:
  struct Projected {
    std::uint32_t index;
    float u, v, depth;
    float du = 0, dv = 0;  // sloped footprints: depth gradient per pixel along u and v
  };
  // The steps of colorize() for one camera: project the cloud's points into its image, give each
  // return its depth slope (sloped footprints), splat the returns into the depth buffer, paint.
  void projectPoints(const CameraFrame& f, const float* xyz, std::size_t n, std::size_t stride,
                     const PointColour* state);
  void computeSlopes(const PinholeCamera& cam);
  void fillDepthBuffer(const PinholeCamera& cam, int gw, int gh);
  void paintVisible(const CameraFrame& f, int gw, std::uint8_t* rgb, PointColour* state) const;

  ColorizeConfig config_;
  std::vector<Projected> projected_;
  std::vector<float> depth_;
  // Sloped footprints: each return's depth at its own pixel, row-major and column-major.
  std::vector<float> point_depth_, point_depth_t_;
};

// The reference the benchmark and the tests compare against: the same rules written plainly (double
// precision, Eigen transforms per point, buffers allocated per call, one pass per camera per point).
ColorizeStats colorizeNaive(const ColorizeConfig& config, const float* xyz, std::size_t n, std::size_t stride_floats,
                            const std::vector<CameraFrame>& frames, std::uint8_t* rgb, PointColour* state);

}  // namespace hdif
