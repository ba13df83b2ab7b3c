#include "hdif/lethal.hpp"

#include <limits>
#include <stdexcept>
#include <vector>

#include "hdif/validate.hpp"

namespace hdif {

void LethalConfig::validate() const {
  requireFinite(height_threshold, "LethalConfig: height_threshold");
  requireFiniteNonNegative(inflation_radius, "LethalConfig: inflation_radius");
  requireFiniteNonNegative(ground_window, "LethalConfig: ground_window");
  requireNamed(height_max_layer, "LethalConfig: height_max_layer");
  requireNamed(ground_layer, "LethalConfig: ground_layer");
}

namespace {

// Sliding minimum of n values read at src[i*stride], written to dst[i*stride]; NaN ignored.
// `queue` is scratch of size >= n (indices, monotonic increasing values).
void slidingMin1d(const float* src, float* dst, int n, long stride, int half, std::vector<int>& queue) {
  int head = 0, tail = 0;  // queue[head, tail)
  int next = 0;            // next index to push
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int i = 0; i < n; ++i) {
    const int hi = std::min(n - 1, i + half);
    for (; next <= hi; ++next) {
      const float v = src[next * stride];
      if (std::isnan(v)) continue;
      while (tail > head && src[queue[tail - 1] * stride] >= v) --tail;
      queue[tail++] = next;
    }
    while (tail > head && queue[head] < i - half) ++head;
    dst[i * stride] = tail > head ? src[queue[head] * stride] : nan;
  }
}

// 1-D squared distance transform of f (lower envelope of parabolas), in place via scratch.
void distance1d(const double* f, double* d, int n, std::vector<int>& v, std::vector<double>& z) {
  const double inf = std::numeric_limits<double>::infinity();
  int k = -1;
  for (int q = 0; q < n; ++q) {
    if (f[q] == inf) continue;
    if (k < 0) {
      k = 0;
      v[0] = q;
      z[0] = -inf;
      z[1] = inf;
      continue;
    }
    double s;
    while (true) {
      const int p = v[k];
      s = ((f[q] + double(q) * q) - (f[p] + double(p) * p)) / (2.0 * (q - p));
      if (s <= z[k] && k > 0) {
        --k;
      } else {
        break;
      }
    }
    if (s <= z[k]) {  // k == 0 and the new parabola dominates everywhere
      v[0] = q;
      z[0] = -inf;
      z[1] = inf;
      continue;
    }
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = inf;
  }
  if (k < 0) {
    for (int q = 0; q < n; ++q) d[q] = inf;
    return;
  }
  int j = 0;
  for (int q = 0; q < n; ++q) {
    while (z[j + 1] < q) ++j;
    const double diff = q - v[j];
    d[q] = diff * diff + f[v[j]];
  }
}

}  // namespace

Grid::Layer slidingMinimum(const Grid::Layer& layer, int half_window) {
  if (half_window < 0) throw std::invalid_argument("slidingMinimum: half_window must be >= 0");
  const int rows = static_cast<int>(layer.rows()), cols = static_cast<int>(layer.cols());
  Grid::Layer tmp(rows, cols), out(rows, cols);
  std::vector<int> queue(std::max(rows, cols) + 1);
  // Along the rows axis: each column is contiguous (column-major).
  for (int c = 0; c < cols; ++c)
    slidingMin1d(layer.data() + static_cast<long>(c) * rows, tmp.data() + static_cast<long>(c) * rows, rows, 1,
                 half_window, queue);
  // Along the columns axis: stride = rows.
  for (int r = 0; r < rows; ++r) slidingMin1d(tmp.data() + r, out.data() + r, cols, rows, half_window, queue);
  return out;
}

Eigen::MatrixXd squaredDistanceTransform(const Eigen::Matrix<unsigned char, Eigen::Dynamic, Eigen::Dynamic>& mask) {
  const int rows = static_cast<int>(mask.rows()), cols = static_cast<int>(mask.cols());
  const double inf = std::numeric_limits<double>::infinity();
  Eigen::MatrixXd f(rows, cols), g(rows, cols);
  for (int c = 0; c < cols; ++c)
    for (int r = 0; r < rows; ++r) f(r, c) = mask(r, c) ? 0.0 : inf;
  const int n = std::max(rows, cols);
  std::vector<int> v(n + 1);
  std::vector<double> z(n + 2), line_in(n), line_out(n);
  for (int c = 0; c < cols; ++c)
    distance1d(f.data() + static_cast<long>(c) * rows, g.data() + static_cast<long>(c) * rows, rows, v, z);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) line_in[c] = g(r, c);
    distance1d(line_in.data(), line_out.data(), cols, v, z);
    for (int c = 0; c < cols; ++c) f(r, c) = line_out[c];
  }
  return f;
}

Grid::Layer lethalLayer(const Grid& local_map, const LethalConfig& config) {
  config.validate();
  if (!local_map.has(config.height_max_layer))
    throw std::invalid_argument("lethalLayer: local map has no layer '" + config.height_max_layer + "'");
  if (!local_map.has(config.ground_layer))
    throw std::invalid_argument("lethalLayer: local map has no layer '" + config.ground_layer + "'");
  const Grid::Layer& hmax = local_map.at(config.height_max_layer);
  const double res = local_map.resolution();
  const int half = static_cast<int>(std::lround(config.ground_window / res));
  const Grid::Layer ground = slidingMinimum(local_map.at(config.ground_layer), half);
  const int rows = local_map.rows(), cols = local_map.cols();

  Eigen::Matrix<unsigned char, Eigen::Dynamic, Eigen::Dynamic> lethal(rows, cols);
  bool any = false;
  for (int c = 0; c < cols; ++c)
    for (int r = 0; r < rows; ++r) {
      const float h = hmax(r, c);
      // A cell with a height but no ground in its window cannot happen when both layers come from
      // the same points; if it does, the cell's own height_max is the only ground reference.
      const float g = std::isnan(ground(r, c)) ? h : ground(r, c);
      const bool is_lethal = !std::isnan(h) && (h - g) > config.height_threshold;
      lethal(r, c) = is_lethal;
      any = any || is_lethal;
    }

  Grid::Layer out(rows, cols);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  if (!any) {
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) out(r, c) = std::isnan(hmax(r, c)) ? nan : 0.0f;
    return out;
  }
  const Eigen::MatrixXd d2 = squaredDistanceTransform(lethal);
  const double radius_cells = config.inflation_radius / res;
  // Tiny slack so a cell exactly at the radius counts despite rounding.
  const double r2 = radius_cells * radius_cells * (1.0 + 1e-9);
  for (int c = 0; c < cols; ++c)
    for (int r = 0; r < rows; ++r) {
      if (d2(r, c) <= r2)
        out(r, c) = 1.0f;
      else
        out(r, c) = std::isnan(hmax(r, c)) ? nan : 0.0f;
    }
  return out;
}

}  // namespace hdif
