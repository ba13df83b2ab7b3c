#include "hdif/cost_volume.hpp"

#include <cmath>
#include <stdexcept>

namespace hdif {

CostVolume::CostVolume(const GridGeometry& geometry, const std::vector<double>& speeds,
                       const std::vector<const Grid::Layer*>& layers, const Grid::Layer* lethal, float unknown_cost,
                       bool hold_edge, const std::vector<float>* outside)
    : geom_(geometry), unknown_(unknown_cost), hold_edge_(hold_edge) {
  if (!std::isfinite(unknown_cost)) throw std::invalid_argument("CostVolume: unknown_cost must be finite");
  if (!(geometry.resolution > 0.0) || !std::isfinite(geometry.resolution))
    throw std::invalid_argument("CostVolume: resolution must be finite and > 0");
  if (geometry.rows < 2 || geometry.cols < 2)
    throw std::invalid_argument("CostVolume: grid must be at least 2x2 cells, got " + std::to_string(geometry.rows) +
                                "x" + std::to_string(geometry.cols));
  if (speeds.empty() || speeds.size() != layers.size())
    throw std::invalid_argument("CostVolume: need one layer per speed and at least one speed");
  for (size_t i = 0; i < speeds.size(); ++i) {
    if (!std::isfinite(speeds[i])) throw std::invalid_argument("CostVolume: speeds must be finite");
    if (i > 0 && !(speeds[i] > speeds[i - 1]))
      throw std::invalid_argument("CostVolume: speeds must be strictly increasing");
    if (!layers[i] || layers[i]->rows() != geometry.rows || layers[i]->cols() != geometry.cols)
      throw std::invalid_argument("CostVolume: layer for speed " + std::to_string(speeds[i]) + " is missing or not " +
                                  std::to_string(geometry.rows) + "x" + std::to_string(geometry.cols));
  }
  if (outside) {
    if (outside->size() != speeds.size())
      throw std::invalid_argument("CostVolume: " + std::to_string(outside->size()) + " outside costs for " +
                                  std::to_string(speeds.size()) + " speeds");
    for (float o : *outside)
      if (!std::isfinite(o)) throw std::invalid_argument("CostVolume: outside costs must be finite");
  }
  if (lethal && (lethal->rows() != geometry.rows || lethal->cols() != geometry.cols))
    throw std::invalid_argument("CostVolume: lethal layer is not " + std::to_string(geometry.rows) + "x" +
                                std::to_string(geometry.cols));

  rows_ = geometry.rows;
  cols_ = geometry.cols;
  speeds_ = speeds;
  // A single layer is stored twice (speeds s and s + 1) so the hot loop always has a pair to blend.
  std::vector<const Grid::Layer*> src = layers;
  std::vector<double> knots = speeds;
  if (src.size() == 1) {
    src.push_back(src[0]);
    knots.push_back(knots[0] + 1.0);
  }
  nspeeds_ = static_cast<int>(src.size());
  last_segment_ = nspeeds_ - 2;
  for (int s = 0; s < nspeeds_; ++s) speeds_f_.push_back(static_cast<float>(knots[s]));
  if (outside) {
    outside_by_speed_ = true;
    outside_ = *outside;
    if (outside_.size() == 1) outside_.push_back(outside_[0]);
  }
  for (int s = 0; s + 1 < nspeeds_; ++s) inv_speed_step_.push_back(static_cast<float>(1.0 / (knots[s + 1] - knots[s])));
  col_stride_ = static_cast<size_t>(rows_) * nspeeds_;
  row_limit_ = rows_ - 0.5f;
  col_limit_ = cols_ - 0.5f;
  max_row_ = static_cast<float>(rows_ - 1);
  max_col_ = static_cast<float>(cols_ - 1);

  data_.resize(static_cast<size_t>(rows_) * cols_ * nspeeds_);
  lethal_.assign(static_cast<size_t>(rows_) * cols_, 0);
  for (int c = 0; c < cols_; ++c)
    for (int r = 0; r < rows_; ++r) {
      const size_t cell = static_cast<size_t>(c) * rows_ + r;
      for (int s = 0; s < nspeeds_; ++s) {
        const float v = (*src[s])(r, c);
        data_[cell * nspeeds_ + s] = std::isfinite(v) ? v : unknown_;
      }
      if (lethal) {
        const float l = (*lethal)(r, c);
        lethal_[cell] = (l >= 0.5f) ? 1 : 0;  // NaN compares false: unknown is not lethal
      }
    }
}

std::shared_ptr<const CostVolume> CostVolume::fromFused(const Grid& fused, float unknown_cost, bool hold_edge,
                                                        const OutsideCosts* outside) {
  const std::vector<SpeedLayer> layers = findSpeedLayers(fused, "fused_v");
  std::vector<double> speeds;
  std::vector<const Grid::Layer*> ptrs;
  std::vector<float> beyond;
  const auto outsideOf = [&](const std::string& name) {
    const auto it = outside->find(name);
    return it != outside->end() ? it->second : unknown_cost;
  };
  for (const SpeedLayer& l : layers) {
    speeds.push_back(l.speed);
    ptrs.push_back(&fused.at(l.name));
    if (outside) beyond.push_back(outsideOf(l.name));
  }
  if (layers.empty()) {
    if (!fused.has("fused"))
      throw std::invalid_argument("CostVolume::fromFused: grid has neither 'fused_v<speed>' nor 'fused'");
    speeds.push_back(0.0);
    ptrs.push_back(&fused.at("fused"));
    if (outside) beyond.push_back(outsideOf("fused"));
  }
  const Grid::Layer* lethal = fused.has("lethal") ? &fused.at("lethal") : nullptr;
  const bool by_speed = outside && !outside->empty();
  return std::make_shared<const CostVolume>(fused.geometry(), speeds, ptrs, lethal, unknown_cost, hold_edge,
                                            by_speed ? &beyond : nullptr);
}

}  // namespace hdif
