// The fused costmap laid out for the MPPI hot loop: one contiguous float array with the speed
// layers interleaved per cell (cell-major, speed-minor), so one bilinear lookup at a rollout's own
// speed reads 4 cells x 2 adjacent speeds from 4 short contiguous runs; plus a byte mask of lethal
// cells. NaN never reaches the hot loop: it is replaced by the unknown cost when the volume is
// built. Built once per costmap update; immutable afterwards, so solver threads share it freely.
#pragma once

#include <algorithm>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hdif/fusion.hpp"
#include "hdif/grid.hpp"

namespace hdif {

class CostVolume {
 public:
  // Index arithmetic for positions relative to a local origin (x0, y0): rollouts run in float
  // around the vehicle so that odom coordinates kilometres from the origin keep cm precision.
  struct Frame {
    float row_offset = 0.f, col_offset = 0.f;  // continuous index of the local origin
    float inv_resolution = 1.f;
  };

  // `layers[i]` is the cost at `speeds[i]` (strictly increasing); `lethal` may be null (no
  // lethal cells); a lethal cell is one with value >= 0.5. Beyond the map a lookup costs
  // `unknown_cost` (the paper's way), or with `hold_edge` what the nearest edge cell costs (the
  // ground beyond the view taken to be like its edge; never lethal either way). `outside`
  // (optional, one finite value per speed) replaces the single unknown cost beyond the map by a
  // cost per speed layer, interpolated in speed like the map (the expected unknown model); the
  // edge hold still wins. Throws std::invalid_argument on mismatched sizes, unsorted speeds, or a
  // grid smaller than 2 x 2.
  CostVolume(const GridGeometry& geometry, const std::vector<double>& speeds,
             const std::vector<const Grid::Layer*>& layers, const Grid::Layer* lethal, float unknown_cost,
             bool hold_edge = false, const std::vector<float>* outside = nullptr);

  // From the output of fuseCostmaps: "fused_v<speed>" layers (or the single "fused" layer)
  // and "lethal"; `outside` as fuseCostmaps filled it (layers it does not name: unknown_cost).
  static std::shared_ptr<const CostVolume> fromFused(const Grid& fused, float unknown_cost, bool hold_edge = false,
                                                     const OutsideCosts* outside = nullptr);

  const GridGeometry& geometry() const { return geom_; }
  const std::vector<double>& speeds() const { return speeds_; }
  float unknownCost() const { return unknown_; }
  bool holdsEdge() const { return hold_edge_; }
  bool outsideBySpeed() const { return outside_by_speed_; }

  Frame frameAt(double x0, double y0) const {
    const double inv = 1.0 / geom_.resolution;
    Frame f;
    f.inv_resolution = static_cast<float>(inv);
    f.row_offset = static_cast<float>((geom_.center.x() + 0.5 * geom_.lengthX() - x0) * inv - 0.5);
    f.col_offset = static_cast<float>((geom_.center.y() + 0.5 * geom_.lengthY() - y0) * inv - 0.5);
    return f;
  }

  // Cost at local position (x, y) and speed v; sets `lethal` for the cell containing the point.
  // Outside the map: not lethal, and the unknown cost (or the edge's, with hold_edge).
  inline float lookup(const Frame& f, float x, float y, float v, bool& lethal) const {
    float r = f.row_offset - x * f.inv_resolution;
    float c = f.col_offset - y * f.inv_resolution;
    if (!(r >= -0.5f && c >= -0.5f && r < row_limit_ && c < col_limit_)) {
      lethal = false;
      if (!hold_edge_) {
        if (!outside_by_speed_) return unknown_;
        int s;
        const float ws = speedSegment(v, s);
        return outside_[s] + ws * (outside_[s + 1] - outside_[s]);
      }
    } else {
      const int rn = static_cast<int>(r + 0.5f), cn = static_cast<int>(c + 0.5f);
      lethal = lethal_[static_cast<size_t>(cn) * rows_ + rn] != 0;
    }
    r = std::min(std::max(r, 0.f), max_row_);
    c = std::min(std::max(c, 0.f), max_col_);
    const int r0 = std::min(static_cast<int>(r), rows_ - 2);
    const int c0 = std::min(static_cast<int>(c), cols_ - 2);
    const float wr = r - r0, wc = c - c0;
    int s;
    const float ws = speedSegment(v, s);
    const float* p00 = data_.data() + (static_cast<size_t>(c0) * rows_ + r0) * nspeeds_ + s;
    const float* p10 = p00 + nspeeds_;
    const float* p01 = p00 + col_stride_;
    const float* p11 = p01 + nspeeds_;
    const float a00 = p00[0] + ws * (p00[1] - p00[0]);
    const float a10 = p10[0] + ws * (p10[1] - p10[0]);
    const float a01 = p01[0] + ws * (p01[1] - p01[0]);
    const float a11 = p11[0] + ws * (p11[1] - p11[0]);
    const float top = a00 + wr * (a10 - a00);
    const float bottom = a01 + wr * (a11 - a01);
    return top + wc * (bottom - top);
  }

  // Speed segment s (knots s, s + 1) of speed v and the weight of knot s + 1, clamped to [0, 1].
  // Few layers, so it counts the inner knots below v (branch-free: a rollout's speed wanders
  // across knots, a data-dependent branch would mispredict).
  inline float speedSegment(float v, int& s) const {
    s = 0;
    for (int k = 1; k <= last_segment_; ++k) s += v > speeds_f_[k];
    const float ws = (v - speeds_f_[s]) * inv_speed_step_[s];
    return std::min(std::max(ws, 0.f), 1.f);
  }

  // The raw layout, for vectorised lookups that replicate lookup() lane by lane.
  struct Raw {
    const float* data;
    const uint8_t* lethal;
    const float* knots;     // nspeeds speeds (a single layer is stored twice)
    const float* inv_step;  // 1 / (knots[s+1] - knots[s])
    const float* outside;   // nspeeds costs beyond the map, or null: `unknown` there
    int rows, cols, nspeeds, last_segment;
    float row_limit, col_limit, max_row, max_col, unknown;
    bool hold_edge;
  };
  Raw raw() const {
    return Raw{data_.data(),
               lethal_.data(),
               speeds_f_.data(),
               inv_speed_step_.data(),
               outside_by_speed_ ? outside_.data() : nullptr,
               rows_,
               cols_,
               nspeeds_,
               last_segment_,
               row_limit_,
               col_limit_,
               max_row_,
               max_col_,
               unknown_,
               hold_edge_};
  }

  // Double-precision convenience for callers outside the hot loop (absolute position).
  float costAt(double x, double y, double v) const {
    bool l;
    return lookup(frameAt(x, y), 0.f, 0.f, static_cast<float>(v), l);
  }
  bool lethalAt(double x, double y) const {
    bool l;
    lookup(frameAt(x, y), 0.f, 0.f, 0.f, l);
    return l;
  }

 private:
  GridGeometry geom_;
  int rows_ = 0, cols_ = 0, nspeeds_ = 0, last_segment_ = 0;
  size_t col_stride_ = 0;
  float row_limit_ = 0, col_limit_ = 0, max_row_ = 0, max_col_ = 0;
  float unknown_ = 0.5f;
  bool hold_edge_ = false;
  bool outside_by_speed_ = false;
  std::vector<float> outside_;  // nspeeds_ costs beyond the map (with outside_by_speed_)
  std::vector<double> speeds_;
  std::vector<float> speeds_f_, inv_speed_step_;
  std::vector<float> data_;
  std::vector<uint8_t> lethal_;
};

}  // namespace hdif
