#include "hdif/colorize.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "hdif/validate.hpp"

namespace hdif {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

bool finite3(const float* p) { return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]); }

// The depth gradient per pixel at a return from its neighbours along one image axis: `ahead` and
// `behind` are the one-sided differences (depth change per pixel towards +axis) to the nearest
// return on each side, `has_*` whether there is one. Where both sides agree (same sign, within a
// factor of 3) the surface is smooth there and the steeper side is taken: a ground plane's depth
// grows faster on its far side. Otherwise one side is a jump to another surface (an edge) and the
// gentler side is the return's own surface. No neighbour: flat.
template <typename T>
T pickSlope(T ahead, bool has_ahead, T behind, bool has_behind) {
  if (!has_ahead) return has_behind ? behind : T(0);
  if (!has_behind) return ahead;
  const T a = std::abs(ahead), b = std::abs(behind);
  if (ahead * behind > 0 && std::max(a, b) < 3 * std::min(a, b)) return a > b ? ahead : behind;
  return a < b ? ahead : behind;
}

// pickSlope's inputs from a per-pixel image of return depths (inf where none), along (step_u,
// step_v) from pixel (iu, iv) whose return has depth z, looking at most `reach` pixels each way.
template <typename T>
T slopeAlong(const T* image, int w, int h, int iu, int iv, T z, int step_u, int step_v, int reach) {
  T side[2] = {0, 0};
  bool has[2] = {false, false};
  for (int s = 0; s < 2; ++s) {
    const int sign = s == 0 ? 1 : -1;
    for (int k = 1; k <= reach; ++k) {
      const int uu = iu + sign * k * step_u, vv = iv + sign * k * step_v;
      if (uu < 0 || vv < 0 || uu >= w || vv >= h) break;
      const T d = image[static_cast<std::size_t>(vv) * w + uu];
      if (d < std::numeric_limits<T>::infinity()) {
        side[s] = sign * (d - z) / static_cast<T>(k);
        has[s] = true;
        break;
      }
    }
  }
  return pickSlope(side[0], has[0], side[1], has[1]);
}

// slopeAlong on one line of return depths: `line[0 .. len)`, the return at `pos`. The fast path
// keeps a row-major and a column-major image so that both searches read memory in order.
float slopeOnLine(const float* line, int len, int pos, float z, int reach) {
  float side[2] = {0, 0};
  bool has[2] = {false, false};
  const int hi = std::min(len - 1, pos + reach), lo = std::max(0, pos - reach);
  for (int k = pos + 1; k <= hi; ++k)
    if (line[k] < kInf) {
      side[0] = (line[k] - z) / static_cast<float>(k - pos);
      has[0] = true;
      break;
    }
  for (int k = pos - 1; k >= lo; --k)
    if (line[k] < kInf) {
      side[1] = (z - line[k]) / static_cast<float>(pos - k);
      has[1] = true;
      break;
    }
  return pickSlope(side[0], has[0], side[1], has[1]);
}

}  // namespace

bool parseOcclusionSplat(const std::string& name, OcclusionSplat* out) {
  if (name == "flat") {
    *out = OcclusionSplat::kFlat;
    return true;
  }
  if (name == "sloped") {
    *out = OcclusionSplat::kSloped;
    return true;
  }
  return false;
}

const char* occlusionSplatName(OcclusionSplat s) { return s == OcclusionSplat::kSloped ? "sloped" : "flat"; }

PinholeCamera::PinholeCamera(int width, int height, double fx, double fy, double cx, double cy,
                             const std::array<double, 5>& plumb_bob)
    : width_(width), height_(height), fx_(fx), fy_(fy), cx_(cx), cy_(cy), d_(plumb_bob) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("camera: image size must be positive, got " + std::to_string(width) + " x " +
                                std::to_string(height));
  if (!(std::isfinite(fx) && std::isfinite(fy) && fx > 0 && fy > 0))
    throw std::invalid_argument("camera: focal lengths must be finite and > 0, got fx=" + std::to_string(fx) +
                                " fy=" + std::to_string(fy));
  if (!(std::isfinite(cx) && std::isfinite(cy))) throw std::invalid_argument("camera: principal point must be finite");
  for (double k : d_)
    if (!std::isfinite(k)) throw std::invalid_argument("camera: distortion coefficients must be finite");
  distorted_ = std::any_of(d_.begin(), d_.end(), [](double k) { return k != 0.0; });
  // Field-of-view bound: the radius up to which the radial polynomial r * (1 + k1 r^2 + ...) still
  // grows. Beyond its first turning point distorted radii come back down and far-off points would
  // be folded into the image.
  max_r2_ = std::numeric_limits<float>::infinity();
  if (distorted_) {
    double prev = 0.0;
    for (double r = 1e-3; r < 10.0; r += 1e-3) {
      const double r2 = r * r;
      const double rd = r * (1.0 + r2 * (d_[0] + r2 * (d_[1] + r2 * d_[4])));
      if (rd <= prev) {
        max_r2_ = static_cast<float>(r2);
        break;
      }
      prev = rd;
    }
  }
}

void PinholeCamera::distort(double x, double y, double* xd, double* yd) const {
  const double k1 = d_[0], k2 = d_[1], p1 = d_[2], p2 = d_[3], k3 = d_[4];
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  *xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
  *yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
}

void PinholeCamera::undistort(double xd, double yd, double* x, double* y) const {
  double ux = xd, uy = yd;
  if (distorted_) {
    // x = (xd - tangential(x)) / radial(x), iterated from x = xd (converges for calibrations
    // whose distortion is a correction, as any usable one is within the image).
    for (int i = 0; i < 50; ++i) {
      const double k1 = d_[0], k2 = d_[1], p1 = d_[2], p2 = d_[3], k3 = d_[4];
      const double r2 = ux * ux + uy * uy;
      const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
      const double dx = 2.0 * p1 * ux * uy + p2 * (r2 + 2.0 * ux * ux);
      const double dy = p1 * (r2 + 2.0 * uy * uy) + 2.0 * p2 * ux * uy;
      ux = (xd - dx) / radial;
      uy = (yd - dy) / radial;
    }
  }
  *x = ux;
  *y = uy;
}

bool PinholeCamera::project(const Eigen::Vector3f& p, float min_depth, float* u, float* v) const {
  if (!(p.z() >= min_depth)) return false;
  const float inv = 1.0f / p.z();
  float x = p.x() * inv, y = p.y() * inv;
  if (x * x + y * y > max_r2_) return false;
  if (distorted_) {
    const float k1 = static_cast<float>(d_[0]), k2 = static_cast<float>(d_[1]), p1 = static_cast<float>(d_[2]),
                p2 = static_cast<float>(d_[3]), k3 = static_cast<float>(d_[4]);
    const float r2 = x * x + y * y;
    const float radial = 1.0f + r2 * (k1 + r2 * (k2 + r2 * k3));
    const float xd = x * radial + 2.0f * p1 * x * y + p2 * (r2 + 2.0f * x * x);
    const float yd = y * radial + p1 * (r2 + 2.0f * y * y) + 2.0f * p2 * x * y;
    x = xd;
    y = yd;
  }
  const float uu = static_cast<float>(fx_) * x + static_cast<float>(cx_);
  const float vv = static_cast<float>(fy_) * y + static_cast<float>(cy_);
  if (!(uu >= 0.0f && vv >= 0.0f && uu < static_cast<float>(width_) && vv < static_cast<float>(height_))) return false;
  *u = uu;
  *v = vv;
  return true;
}

void ColorizeConfig::validate() const {
  if (cell_px < 1) throw std::invalid_argument("colorize: occlusion_cell_px must be >= 1");
  requireFiniteNonNegative(point_radius_m, "colorize: occlusion_point_radius");
  if (max_splat_px < 0) throw std::invalid_argument("colorize: occlusion_max_splat_px must be >= 0");
  requireFiniteNonNegative(margin_m, "colorize: occlusion_margin");
  requireFiniteNonNegative(margin_ratio, "colorize: occlusion_margin_ratio");
  if (!(min_depth_m > 0.0 && std::isfinite(min_depth_m)))
    throw std::invalid_argument("colorize: min_depth must be finite and > 0");
  if (splat != OcclusionSplat::kFlat && splat != OcclusionSplat::kSloped)
    throw std::invalid_argument("colorize: occlusion_splat must be flat or sloped");
  requireFiniteNonNegative(sloped_margin_m, "colorize: occlusion_sloped_margin");
  requireFiniteNonNegative(sloped_margin_ratio, "colorize: occlusion_sloped_margin_ratio");
  if (slope_search_px < 1 || slope_search_px > 256)
    throw std::invalid_argument("colorize: occlusion_slope_search_px must be 1..256");
}

Colorizer::Colorizer(const ColorizeConfig& config) : config_(config) { config_.validate(); }

namespace {

// The tally of what happened to each point.
ColorizeStats countStates(const PointColour* state, std::size_t n) {
  ColorizeStats st;
  st.points = n;
  for (std::size_t i = 0; i < n; ++i) {
    switch (state[i]) {
      case PointColour::kColoured:
        ++st.coloured;
        break;
      case PointColour::kOutOfView:
        ++st.out_of_view;
        break;
      case PointColour::kOccluded:
        ++st.occluded;
        break;
      case PointColour::kInvalid:
        ++st.invalid;
        break;
    }
  }
  return st;
}

}  // namespace

void Colorizer::projectPoints(const CameraFrame& f, const float* xyz, std::size_t n, std::size_t stride,
                              const PointColour* state) {
  const float min_depth = static_cast<float>(config_.min_depth_m);
  const Eigen::Matrix3f R = f.cloud_to_optical.linear();
  const Eigen::Vector3f t = f.cloud_to_optical.translation();
  projected_.clear();
  for (std::size_t i = 0; i < n; ++i) {
    // Points coloured by an earlier camera are done, but they still occlude in this one.
    if (state[i] == PointColour::kInvalid) continue;
    const float* p = xyz + i * stride;
    const Eigen::Vector3f q = R * Eigen::Vector3f(p[0], p[1], p[2]) + t;
    float u, v;
    if (!f.camera.project(q, min_depth, &u, &v)) continue;
    projected_.push_back({static_cast<std::uint32_t>(i), u, v, q.z()});
  }
}

void Colorizer::computeSlopes(const PinholeCamera& cam) {
  // Each return's depth at its own pixel (row- and column-major), then its gradient from the
  // returns around it. The images stay all-inf between calls: only the pixels written are reset.
  const int w = cam.width(), h = cam.height();
  const std::size_t pixels = static_cast<std::size_t>(w) * h;
  if (point_depth_.size() != pixels) point_depth_.assign(pixels, kInf);
  if (point_depth_t_.size() != pixels) point_depth_t_.assign(pixels, kInf);
  for (const Projected& p : projected_) {
    const std::size_t iu = static_cast<std::size_t>(p.u), iv = static_cast<std::size_t>(p.v);
    float& d = point_depth_[iv * w + iu];
    d = std::min(d, p.depth);
    point_depth_t_[iu * h + iv] = d;
  }
  const int reach = config_.slope_search_px;
  for (Projected& p : projected_) {
    const int iu = static_cast<int>(p.u), iv = static_cast<int>(p.v);
    p.du = slopeOnLine(point_depth_.data() + static_cast<std::size_t>(iv) * w, w, iu, p.depth, reach);
    p.dv = slopeOnLine(point_depth_t_.data() + static_cast<std::size_t>(iu) * h, h, iv, p.depth, reach);
  }
  for (const Projected& p : projected_) {
    const std::size_t iu = static_cast<std::size_t>(p.u), iv = static_cast<std::size_t>(p.v);
    point_depth_[iv * w + iu] = kInf;
    point_depth_t_[iu * h + iv] = kInf;
  }
}

void Colorizer::fillDepthBuffer(const PinholeCamera& cam, int gw, int gh) {
  const bool sloped = config_.splat == OcclusionSplat::kSloped;
  const int cell = config_.cell_px;
  depth_.assign(static_cast<std::size_t>(gw) * gh, kInf);
  const float focal = static_cast<float>(std::max(cam.fx(), cam.fy()) * config_.point_radius_m);
  const float cap = static_cast<float>(config_.max_splat_px);
  const float half = 0.5f * static_cast<float>(cell);
  for (const Projected& p : projected_) {
    const float r = std::min(focal / p.depth, cap);
    const int c0 = std::max(0, static_cast<int>((p.u - r) / cell));
    const int c1 = std::min(gw - 1, static_cast<int>((p.u + r) / cell));
    const int r0 = std::max(0, static_cast<int>((p.v - r) / cell));
    const int r1 = std::min(gh - 1, static_cast<int>((p.v + r) / cell));
    if (!sloped) {
      for (int rr = r0; rr <= r1; ++rr) {
        float* row = depth_.data() + static_cast<std::size_t>(rr) * gw;
        for (int cc = c0; cc <= c1; ++cc) row[cc] = std::min(row[cc], p.depth);
      }
      continue;
    }
    // The surface patch: depth rises along the gradient from the return (cell centres), and is
    // never written nearer than the return itself (the near side stays as a flat footprint).
    const float rise_c0 = p.du * (static_cast<float>(c0 * cell) + half - p.u), step = p.du * cell;
    for (int rr = r0; rr <= r1; ++rr) {
      float* row = depth_.data() + static_cast<std::size_t>(rr) * gw;
      const float rise_row = rise_c0 + p.dv * (static_cast<float>(rr * cell) + half - p.v);
      for (int cc = c0; cc <= c1; ++cc) {
        const float rise = rise_row + step * static_cast<float>(cc - c0);
        row[cc] = std::min(row[cc], p.depth + std::max(0.0f, rise));
      }
    }
  }
}

void Colorizer::paintVisible(const CameraFrame& f, int gw, std::uint8_t* rgb, PointColour* state) const {
  const bool sloped = config_.splat == OcclusionSplat::kSloped;
  const float margin = static_cast<float>(sloped ? config_.sloped_margin_m : config_.margin_m);
  const float ratio = static_cast<float>(sloped ? config_.sloped_margin_ratio : config_.margin_ratio);
  const int cell = config_.cell_px;
  for (const Projected& p : projected_) {
    PointColour& s = state[p.index];
    if (s == PointColour::kColoured) continue;
    const int iu = static_cast<int>(p.u), iv = static_cast<int>(p.v);
    if (config_.occlusion) {
      const float nearest = depth_[static_cast<std::size_t>(iv / cell) * gw + iu / cell];
      if (p.depth > nearest + margin + ratio * p.depth) {
        s = PointColour::kOccluded;
        continue;
      }
    }
    const std::uint8_t* px = f.image.data + static_cast<std::size_t>(iv) * f.image.step + 3 * iu;
    rgb[3 * p.index] = px[0];
    rgb[3 * p.index + 1] = px[1];
    rgb[3 * p.index + 2] = px[2];
    s = PointColour::kColoured;
  }
}

ColorizeStats Colorizer::colorize(const float* xyz, std::size_t n, std::size_t stride,
                                  const std::vector<CameraFrame>& frames, std::uint8_t* rgb, PointColour* state) {
  for (std::size_t i = 0; i < n; ++i)
    state[i] = finite3(xyz + i * stride) ? PointColour::kOutOfView : PointColour::kInvalid;
  const int cell = config_.cell_px;
  for (const CameraFrame& f : frames) {
    projectPoints(f, xyz, n, stride, state);
    const int gw = (f.camera.width() + cell - 1) / cell, gh = (f.camera.height() + cell - 1) / cell;
    if (config_.occlusion && config_.splat == OcclusionSplat::kSloped) computeSlopes(f.camera);
    if (config_.occlusion) fillDepthBuffer(f.camera, gw, gh);
    paintVisible(f, gw, rgb, state);
  }
  return countStates(state, n);
}

namespace {

// The reference's projection of the cloud into one camera: which points are in its image, where,
// and at what depth.
struct NaiveProjection {
  std::vector<double> us, vs, zs;
  std::vector<bool> in;
};

NaiveProjection projectNaive(const ColorizeConfig& config, const CameraFrame& f, const float* xyz, std::size_t n,
                             std::size_t stride) {
  NaiveProjection pr{std::vector<double>(n), std::vector<double>(n), std::vector<double>(n),
                     std::vector<bool>(n, false)};
  const Eigen::Isometry3d T = f.cloud_to_optical.cast<double>();
  for (std::size_t i = 0; i < n; ++i) {
    const float* p = xyz + i * stride;
    if (!finite3(p)) continue;
    const Eigen::Vector3d q = T * Eigen::Vector3d(p[0], p[1], p[2]);
    float u, v;
    if (!f.camera.project(q.cast<float>(), static_cast<float>(config.min_depth_m), &u, &v)) continue;
    pr.in[i] = true;
    pr.us[i] = u;
    pr.vs[i] = v;
    pr.zs[i] = q.z();
  }
  return pr;
}

// The reference's depth buffer: every return's footprint, flat or sloped along its neighbours' slope.
std::vector<double> depthBufferNaive(const ColorizeConfig& config, const PinholeCamera& cam, const NaiveProjection& pr,
                                     int gw, int gh) {
  const std::size_t n = pr.in.size();
  const int cell = config.cell_px;
  std::vector<double> zbuf(static_cast<std::size_t>(gw) * gh, std::numeric_limits<double>::infinity());
  const bool sloped = config.splat == OcclusionSplat::kSloped;
  std::vector<double> grad_u(n, 0.0), grad_v(n, 0.0);
  if (sloped) {
    std::vector<double> pixel(static_cast<std::size_t>(cam.width()) * cam.height(),
                              std::numeric_limits<double>::infinity());
    for (std::size_t i = 0; i < n; ++i)
      if (pr.in[i]) {
        double& d = pixel[static_cast<std::size_t>(pr.vs[i]) * cam.width() + static_cast<std::size_t>(pr.us[i])];
        d = std::min(d, pr.zs[i]);
      }
    for (std::size_t i = 0; i < n; ++i)
      if (pr.in[i]) {
        const int iu = static_cast<int>(pr.us[i]), iv = static_cast<int>(pr.vs[i]);
        grad_u[i] = slopeAlong(pixel.data(), cam.width(), cam.height(), iu, iv, pr.zs[i], 1, 0, config.slope_search_px);
        grad_v[i] = slopeAlong(pixel.data(), cam.width(), cam.height(), iu, iv, pr.zs[i], 0, 1, config.slope_search_px);
      }
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!pr.in[i]) continue;
    const double u = pr.us[i], v = pr.vs[i];
    const double r = std::min(std::max(cam.fx(), cam.fy()) * config.point_radius_m / pr.zs[i],
                              static_cast<double>(config.max_splat_px));
    // Cell (rr, cc) is covered when the footprint square [u - r, u + r] x [v - r, v + r] overlaps it.
    const int rlo = std::max(0, static_cast<int>(std::floor((v - r) / cell)));
    const int rhi = std::min(gh - 1, static_cast<int>(std::floor((v + r) / cell)));
    const int clo = std::max(0, static_cast<int>(std::floor((u - r) / cell)));
    const int chi = std::min(gw - 1, static_cast<int>(std::floor((u + r) / cell)));
    for (int rr = rlo; rr <= rhi; ++rr)
      for (int cc = clo; cc <= chi; ++cc) {
        double d = pr.zs[i];
        if (sloped) d += std::max(0.0, grad_u[i] * ((cc + 0.5) * cell - u) + grad_v[i] * ((rr + 0.5) * cell - v));
        zbuf[rr * gw + cc] = std::min(zbuf[rr * gw + cc], d);
      }
  }
  return zbuf;
}

}  // namespace

ColorizeStats colorizeNaive(const ColorizeConfig& config, const float* xyz, std::size_t n, std::size_t stride,
                            const std::vector<CameraFrame>& frames, std::uint8_t* rgb, PointColour* state) {
  config.validate();
  ColorizeStats st;
  st.points = n;
  std::vector<bool> done(n, false), seen(n, false);
  const bool sloped = config.splat == OcclusionSplat::kSloped;
  const double margin = sloped ? config.sloped_margin_m : config.margin_m;
  const double ratio = sloped ? config.sloped_margin_ratio : config.margin_ratio;
  for (const CameraFrame& f : frames) {
    const int cell = config.cell_px;
    const int gw = (f.camera.width() + cell - 1) / cell, gh = (f.camera.height() + cell - 1) / cell;
    const NaiveProjection pr = projectNaive(config, f, xyz, n, stride);
    const std::vector<double> zbuf = depthBufferNaive(config, f.camera, pr, gw, gh);
    for (std::size_t i = 0; i < n; ++i) {
      if (!pr.in[i] || done[i]) continue;
      seen[i] = true;
      const int iu = static_cast<int>(pr.us[i]), iv = static_cast<int>(pr.vs[i]);
      if (config.occlusion && pr.zs[i] > zbuf[(iv / cell) * gw + iu / cell] + margin + ratio * pr.zs[i]) continue;
      const std::uint8_t* px = f.image.data + static_cast<std::size_t>(iv) * f.image.step + 3 * iu;
      for (int c = 0; c < 3; ++c) rgb[3 * i + c] = px[c];
      done[i] = true;
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!finite3(xyz + i * stride)) {
      state[i] = PointColour::kInvalid;
      ++st.invalid;
    } else if (done[i]) {
      state[i] = PointColour::kColoured;
      ++st.coloured;
    } else if (seen[i]) {
      state[i] = PointColour::kOccluded;
      ++st.occluded;
    } else {
      state[i] = PointColour::kOutOfView;
      ++st.out_of_view;
    }
  }
  return st;
}

}  // namespace hdif
