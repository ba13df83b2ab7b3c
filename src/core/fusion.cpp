#include "hdif/fusion.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <vector>

#include "hdif/validate.hpp"

namespace hdif {

std::vector<SpeedLayer> findSpeedLayers(const Grid& grid, const std::string& prefix) {
  std::vector<SpeedLayer> out;
  for (const std::string& name : grid.layers()) {
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    SpeedLayer layer;
    layer.name = name;
    layer.suffix = name.substr(prefix.size());
    const char* begin = layer.suffix.c_str();
    char* end = nullptr;
    errno = 0;
    layer.speed = std::strtod(begin, &end);
    if (end == begin || *end != '\0' || errno != 0 || !std::isfinite(layer.speed))
      throw std::invalid_argument("findSpeedLayers: layer '" + name + "' has prefix '" + prefix + "' but '" +
                                  layer.suffix + "' is not a speed");
    out.push_back(layer);
  }
  std::sort(out.begin(), out.end(), [](const SpeedLayer& a, const SpeedLayer& b) { return a.speed < b.speed; });
  for (size_t i = 1; i < out.size(); ++i)
    if (out[i].speed == out[i - 1].speed)
      throw std::invalid_argument("findSpeedLayers: layers '" + out[i - 1].name + "' and '" + out[i].name +
                                  "' have the same speed");
  return out;
}

void bracketSpeed(const std::vector<double>& speeds, double speed, int& i0, int& i1, double& w) {
  if (speeds.empty()) throw std::invalid_argument("bracketSpeed: no speeds");
  const int n = static_cast<int>(speeds.size());
  if (!(speed > speeds.front())) {  // also NaN speed: the slowest layer
    i0 = i1 = 0;
    w = 0.0;
    return;
  }
  if (speed >= speeds.back()) {
    i0 = i1 = n - 1;
    w = 0.0;
    return;
  }
  int i = 0;
  while (speeds[i + 1] < speed) ++i;
  i0 = i;
  i1 = i + 1;
  w = (speed - speeds[i]) / (speeds[i + 1] - speeds[i]);
}

SpeedCostLookup::SpeedCostLookup(const Grid& grid, const std::string& prefix, const std::string& fallback)
    : grid_(&grid), layers_(findSpeedLayers(grid, prefix)), fallback_(fallback) {
  for (const SpeedLayer& l : layers_) speeds_.push_back(l.speed);
  if (layers_.empty() && !grid.has(fallback))
    throw std::invalid_argument("SpeedCostLookup: grid has neither '" + prefix + "<speed>' layers nor a '" + fallback +
                                "' layer");
}

float SpeedCostLookup::at(double x, double y, double speed, float unknown) const {
  if (layers_.empty()) return grid_->interpolate(fallback_, x, y, unknown);
  int i0, i1;
  double w;
  bracketSpeed(speeds_, speed, i0, i1, w);
  const float a = grid_->interpolate(layers_[i0].name, x, y, unknown);
  if (i1 == i0 || w == 0.0) return a;
  const float b = grid_->interpolate(layers_[i1].name, x, y, unknown);
  return static_cast<float>((1.0 - w) * a + w * b);
}

void OccupancyGrid::validate() const {
  if (!(resolution > 0.0) || !std::isfinite(resolution))
    throw std::invalid_argument("OccupancyGrid: resolution must be finite and > 0");
  if (width < 0 || height < 0) throw std::invalid_argument("OccupancyGrid: width and height must be >= 0");
  if (!std::isfinite(origin_x) || !std::isfinite(origin_y) || !std::isfinite(origin_yaw))
    throw std::invalid_argument("OccupancyGrid: origin must be finite");
  if (data.size() != static_cast<size_t>(width) * static_cast<size_t>(height))
    throw std::invalid_argument("OccupancyGrid: data has " + std::to_string(data.size()) +
                                " cells, width x height is " + std::to_string(width) + "x" + std::to_string(height));
  for (int8_t v : data)
    if (v < -1 || v > 100)
      throw std::invalid_argument("OccupancyGrid: value " + std::to_string(int(v)) + " outside 0..100 and -1");
}

int OccupancyGrid::valueAt(double x, double y) const {
  const double dx = x - origin_x, dy = y - origin_y;
  const double c = std::cos(origin_yaw), s = std::sin(origin_yaw);
  const double gx = (c * dx + s * dy) / resolution;  // into the grid's own frame
  const double gy = (-s * dx + c * dy) / resolution;
  if (!(gx >= 0.0 && gy >= 0.0 && gx < width && gy < height)) return -1;
  return data[static_cast<size_t>(gx) + static_cast<size_t>(gy) * width];
}

const char* toString(UnknownModel model) {
  switch (model) {
    case UnknownModel::kConstant:
      return "constant";
    case UnknownModel::kExpected:
      return "expected";
    case UnknownModel::kRay:
      return "ray";
  }
  return "unknown";
}

UnknownModel parseUnknownModel(const std::string& name) {
  if (name == "constant") return UnknownModel::kConstant;
  if (name == "expected") return UnknownModel::kExpected;
  if (name == "ray") return UnknownModel::kRay;
  throw std::invalid_argument("unknown_model must be constant, expected or ray; got '" + name + "'");
}

const char* toString(LearnedFloor floor) {
  switch (floor) {
    case LearnedFloor::kNone:
      return "none";
    case LearnedFloor::kQuantile:
      return "quantile";
  }
  return "unknown";
}

LearnedFloor parseLearnedFloor(const std::string& name) {
  if (name == "none") return LearnedFloor::kNone;
  if (name == "quantile") return LearnedFloor::kQuantile;
  throw std::invalid_argument("learned_floor must be none or quantile; got '" + name + "'");
}

int fillAlongRays(Grid::Layer& layer, const Grid::Layer* lethal, int origin_row, int origin_col, float margin) {
  const int rows = static_cast<int>(layer.rows()), cols = static_cast<int>(layer.cols());
  if (lethal && (lethal->rows() != rows || lethal->cols() != cols))
    throw std::invalid_argument("fillAlongRays: lethal layer is not the layer's size");
  if (origin_row < 0 || origin_col < 0 || origin_row >= rows || origin_col >= cols)
    throw std::invalid_argument("fillAlongRays: origin outside the layer");
  // carry(cell) = the value of the last usable cell on the ray from the origin up to and including
  // the cell (NaN: none yet). Each ring only reads the ring inside it, which is complete by then.
  Grid::Layer carry = Grid::Layer::Constant(rows, cols, std::numeric_limits<float>::quiet_NaN());
  auto usable = [&](int r, int c) { return std::isfinite(layer(r, c)) && !(lethal && (*lethal)(r, c) >= 0.5f); };
  int filled = 0;
  auto visit = [&](int r, int c, int k) {
    if (r < 0 || c < 0 || r >= rows || c >= cols) return;
    const double shrink = static_cast<double>(k - 1) / k;
    const int pr = origin_row + static_cast<int>(std::lround((r - origin_row) * shrink));
    const int pc = origin_col + static_cast<int>(std::lround((c - origin_col) * shrink));
    carry(r, c) = usable(r, c) ? layer(r, c) : carry(pr, pc);
    if (!std::isfinite(layer(r, c)) && std::isfinite(carry(r, c))) {
      layer(r, c) = carry(r, c) + margin;
      ++filled;
    }
  };
  if (usable(origin_row, origin_col)) carry(origin_row, origin_col) = layer(origin_row, origin_col);
  const int rings = std::max(std::max(origin_row, rows - 1 - origin_row), std::max(origin_col, cols - 1 - origin_col));
  for (int k = 1; k <= rings; ++k) {
    for (int c = origin_col - k; c <= origin_col + k; ++c) {
      visit(origin_row - k, c, k);
      visit(origin_row + k, c, k);
    }
    for (int r = origin_row - k + 1; r <= origin_row + k - 1; ++r) {
      visit(r, origin_col - k, k);
      visit(r, origin_col + k, k);
    }
  }
  return filled;
}

Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic> uncertainUnknown(const Grid::Layer& uncertainty, double above) {
  // Compared in double, so "above" is above the configured value itself, not its float rounding;
  // written as "not at or below" so that a NaN, which compares false, is unknown too.
  return !(uncertainty.array().cast<double>() <= above) || uncertainty.array().isInf();
}

float subtractFloor(Grid::Layer& layer, const Grid::Layer* lethal, double quantile) {
  if (!(quantile >= 0.0 && quantile <= 1.0)) throw std::invalid_argument("subtractFloor: quantile must be in [0, 1]");
  if (lethal && (lethal->rows() != layer.rows() || lethal->cols() != layer.cols()))
    throw std::invalid_argument("subtractFloor: lethal layer is not the layer's size");
  const Eigen::Index n_cells = layer.size();
  std::vector<float> usable;
  usable.reserve(static_cast<size_t>(n_cells));
  const float* v = layer.data();
  const float* l = lethal ? lethal->data() : nullptr;
  for (Eigen::Index i = 0; i < n_cells; ++i)
    if (std::isfinite(v[i]) && !(l && l[i] >= 0.5f)) usable.push_back(v[i]);
  if (usable.empty()) return std::numeric_limits<float>::quiet_NaN();
  // nth_element is O(n); the rank is fixed by the count alone, so the floor is exact and repeatable.
  const size_t rank = static_cast<size_t>(std::floor(quantile * static_cast<double>(usable.size() - 1)));
  std::nth_element(usable.begin(), usable.begin() + static_cast<std::ptrdiff_t>(rank), usable.end());
  const float floor = usable[rank];
  float* out = layer.data();
  for (Eigen::Index i = 0; i < n_cells; ++i)
    if (std::isfinite(out[i])) out[i] = std::max(out[i] - floor, 0.0f);
  return floor;
}

float fillExpected(Grid::Layer& layer, const Grid::Layer* lethal, int radius_cells, float margin) {
  const int rows = static_cast<int>(layer.rows()), cols = static_cast<int>(layer.cols());
  if (lethal && (lethal->rows() != rows || lethal->cols() != cols))
    throw std::invalid_argument("fillExpected: lethal layer is not the layer's size");
  if (radius_cells < 0) throw std::invalid_argument("fillExpected: radius must be >= 0");
  // Integral images of the usable values and of their count, (rows + 1) x (cols + 1) column-major,
  // built column by column from a running sum down the column; in double so the box sums of a
  // large map do not lose the small differences.
  const size_t R = static_cast<size_t>(rows) + 1;
  std::vector<double> sum(R * (cols + 1), 0.0), count(R * (cols + 1), 0.0);
  bool any_unknown = false;
  for (int c = 0; c < cols; ++c) {
    const float* v = layer.data() + static_cast<size_t>(c) * rows;
    const float* l = lethal ? lethal->data() + static_cast<size_t>(c) * rows : nullptr;
    const double *s_prev = &sum[c * R], *n_prev = &count[c * R];
    double *s_out = &sum[(c + 1) * R], *n_out = &count[(c + 1) * R];
    double run_s = 0.0, run_n = 0.0;
    for (int r = 0; r < rows; ++r) {
      const bool known = std::isfinite(v[r]);
      any_unknown |= !known;
      const bool usable = known && !(l && l[r] >= 0.5f);
      run_s += usable ? v[r] : 0.0f;
      run_n += usable ? 1.0 : 0.0;
      s_out[r + 1] = s_prev[r + 1] + run_s;
      n_out[r + 1] = n_prev[r + 1] + run_n;
    }
  }
  const double total = count[cols * R + rows];
  if (total == 0.0) return std::numeric_limits<float>::quiet_NaN();
  const double global = sum[cols * R + rows] / total;
  if (!any_unknown) return static_cast<float>(global + margin);
  for (int c = 0; c < cols; ++c) {
    const size_t c0 = static_cast<size_t>(std::max(c - radius_cells, 0)) * R;
    const size_t c1 = static_cast<size_t>(std::min(c + radius_cells + 1, cols)) * R;
    float* v = layer.data() + static_cast<size_t>(c) * rows;
    for (int r = 0; r < rows; ++r) {
      if (std::isfinite(v[r])) continue;
      const size_t r0 = static_cast<size_t>(std::max(r - radius_cells, 0));
      const size_t r1 = static_cast<size_t>(std::min(r + radius_cells + 1, rows));
      // n counts cells, so it is an exact integer; a box sum is subject to rounding only.
      const double n = count[c1 + r1] - count[c0 + r1] - count[c1 + r0] + count[c0 + r0];
      const double mean = n > 0.5 ? (sum[c1 + r1] - sum[c0 + r1] - sum[c1 + r0] + sum[c0 + r0]) / n : global;
      v[r] = static_cast<float>(mean + margin);
    }
  }
  return static_cast<float>(global + margin);
}

void FusionConfig::validate() const {
  requireFinite(unknown_cost, "FusionConfig: unknown_cost");
  requireFiniteNonNegative(lethal_cost, "FusionConfig: lethal_cost");
  requireFiniteNonNegative(external_weight, "FusionConfig: external_weight");
  if (external_lethal_threshold < 0 || external_lethal_threshold > 101)
    throw std::invalid_argument("FusionConfig: external_lethal_threshold must be in 0..101");
  requireFiniteNonNegative(learned_weight, "FusionConfig: learned_weight");
  requireNamed(learned_prefix, "FusionConfig: learned_prefix");
  if (unknown_model != UnknownModel::kConstant && unknown_model != UnknownModel::kExpected &&
      unknown_model != UnknownModel::kRay)
    throw std::invalid_argument("FusionConfig: unknown_model is not an UnknownModel");
  requireFiniteNonNegative(unknown_radius, "FusionConfig: unknown_radius");
  requireFiniteNonNegative(unknown_margin, "FusionConfig: unknown_margin");
  if (learned_floor != LearnedFloor::kNone && learned_floor != LearnedFloor::kQuantile)
    throw std::invalid_argument("FusionConfig: learned_floor is not a LearnedFloor");
  if (!(learned_floor_quantile >= 0.0 && learned_floor_quantile <= 1.0))
    throw std::invalid_argument("FusionConfig: learned_floor_quantile must be in [0, 1]");
  if (passable_cost_cap > 0.0) requireFinite(passable_cost_cap, "FusionConfig: passable_cost_cap");  // NaN, <= 0: off
  if (uncertainty_unknown_above > 0.0) {  // NaN and <= 0 are off
    requireFinite(uncertainty_unknown_above, "FusionConfig: uncertainty_unknown_above");
    requireNamed(uncertainty_layer, "FusionConfig: uncertainty_layer");
  }
}

double FusionConfig::effectiveUnknownCost() const {
  const double unknown = unknownCostBeforeBound();
  if (!boundsPassableCost()) return unknown;
  // Through the same float function as the fused cells, so the map's unknown cells and the planner's
  // cost beyond the map agree bit for bit.
  return boundPassableCost(static_cast<float>(unknown), static_cast<float>(passable_cost_cap));
}

namespace {
void requireSameGeometry(const GridGeometry& a, const GridGeometry& b, const char* what) {
  const double tol = 1e-6 * a.resolution;
  if (a.rows != b.rows || a.cols != b.cols || std::abs(a.resolution - b.resolution) > 1e-9 ||
      std::abs(a.center.x() - b.center.x()) > tol || std::abs(a.center.y() - b.center.y()) > tol)
    throw std::invalid_argument(std::string("fuseCostmaps: ") + what + " is " + std::to_string(b.rows) + "x" +
                                std::to_string(b.cols) + " at " + std::to_string(b.resolution) + " m centred (" +
                                std::to_string(b.center.x()) + ", " + std::to_string(b.center.y()) + "), expected " +
                                std::to_string(a.rows) + "x" + std::to_string(a.cols) + " at " +
                                std::to_string(a.resolution) + " m centred (" + std::to_string(a.center.x()) + ", " +
                                std::to_string(a.center.y()) + ")");
  if (!a.frame_id.empty() && !b.frame_id.empty() && a.frame_id != b.frame_id)
    throw std::invalid_argument(std::string("fuseCostmaps: ") + what + " is in frame '" + b.frame_id + "', expected '" +
                                a.frame_id + "'");
}
}  // namespace

namespace {

// Which learned layers become which fused layers: (learned layer, fused layer) pairs, one
// ("", "fused") without the learned cost.
std::vector<std::pair<std::string, std::string>> fusedSources(const GridGeometry& geometry, const Grid* learned,
                                                              const FusionConfig& config) {
  std::vector<std::pair<std::string, std::string>> sources;
  if (!config.use_learned) {
    sources.emplace_back(std::string(), "fused");
    return sources;
  }
  if (!learned) throw std::invalid_argument("fuseCostmaps: use_learned is set but no learned costmap given");
  requireSameGeometry(geometry, learned->geometry(), "learned costmap");
  if (!config.use_speed_layers && !learned->has(config.learned_fallback))
    throw std::invalid_argument("fuseCostmaps: use_speed_layers is off but the learned costmap has no '" +
                                config.learned_fallback + "' layer");
  const std::vector<SpeedLayer> speeds =
      config.use_speed_layers ? findSpeedLayers(*learned, config.learned_prefix) : std::vector<SpeedLayer>{};
  for (const SpeedLayer& s : speeds) sources.emplace_back(s.name, "fused_v" + s.suffix);
  if (learned->has(config.learned_fallback))
    sources.emplace_back(config.learned_fallback, "fused");
  else if (!speeds.empty())
    sources.emplace_back(speeds.front().name, "fused");
  else
    throw std::invalid_argument("fuseCostmaps: learned costmap has neither '" + config.learned_prefix +
                                "<speed>' layers nor a '" + config.learned_fallback + "' layer");
  return sources;
}

// The external occupancy sampled at every cell of `out`: its "external" layer (0..1, NaN where
// unknown), its weighted term, and lethal cells at or above the threshold.
void addExternal(const OccupancyGrid& external, const FusionConfig& config, Grid* out, Grid::Layer* lethal_out,
                 Grid::Layer* external_term) {
  Grid::Layer& ext = out->add("external", std::numeric_limits<float>::quiet_NaN());
  for (int c = 0; c < out->cols(); ++c)
    for (int r = 0; r < out->rows(); ++r) {
      const Eigen::Vector2d p = out->position(r, c);
      const int occ = external.valueAt(p.x(), p.y());
      if (occ < 0) continue;
      ext(r, c) = occ / 100.0f;
      (*external_term)(r, c) = static_cast<float>(config.external_weight * occ / 100.0);
      if (occ >= config.external_lethal_threshold) (*lethal_out)(r, c) = 1.0f;
    }
}

// One learned layer made ready for fusion, in place: the learned floor first (so the unknown
// model fills with costs measured from the same floor), then the ray model's fill, then the
// expected model's for what is still unknown (the ray model leaves cells whose ray holds no known
// cell to it). Returns the expected model's cost beyond the map (NaN with the constant model or
// nothing known).
// The ray model's origin cell: the cell of `ray_origin` clamped into the map (the map's centre
// without a finite one, where a robot-centric map has its robot).
std::pair<int, int> rayOriginCell(const Grid& grid, const Eigen::Vector2d* ray_origin) {
  const int rows = grid.rows(), cols = grid.cols();
  if (!ray_origin || !ray_origin->allFinite()) return {rows / 2, cols / 2};
  const Eigen::Vector2d ci = grid.continuousIndex(ray_origin->x(), ray_origin->y());
  return {static_cast<int>(std::lround(std::min(std::max(ci.x(), 0.0), rows - 1.0))),
          static_cast<int>(std::lround(std::min(std::max(ci.y(), 0.0), cols - 1.0)))};
}

float prepareLearned(Grid::Layer& layer, const Grid::Layer& lethal, const Grid& grid, const FusionConfig& config,
                     std::pair<int, int> ray_cell,
                     const Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic>* uncertain) {
  // Uncertain cells first: from here on they are unobserved ground to the floor and the fill alike.
  if (uncertain)
    layer = uncertain->select(
        Grid::Layer::Constant(layer.rows(), layer.cols(), std::numeric_limits<float>::quiet_NaN()), layer);
  if (config.learned_floor == LearnedFloor::kQuantile) subtractFloor(layer, &lethal, config.learned_floor_quantile);
  const float margin = static_cast<float>(config.unknown_margin);
  if (config.unknown_model == UnknownModel::kRay)
    fillAlongRays(layer, &lethal, ray_cell.first, ray_cell.second, margin);
  if (config.unknown_model == UnknownModel::kConstant) return std::numeric_limits<float>::quiet_NaN();
  const int radius_cells = static_cast<int>(std::floor(config.unknown_radius / grid.resolution() + 1e-6));
  return fillExpected(layer, &lethal, radius_cells, margin);
}

}  // namespace

Grid fuseCostmaps(const GridGeometry& geometry, const Grid* learned, const Grid::Layer* lethal,
                  const OccupancyGrid* external, const FusionConfig& config, OutsideCosts* outside,
                  const Eigen::Vector2d* ray_origin) {
  config.validate();
  if (outside) outside->clear();
  Grid out(geometry);
  const int rows = geometry.rows, cols = geometry.cols;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  if (lethal && (lethal->rows() != rows || lethal->cols() != cols))
    throw std::invalid_argument("fuseCostmaps: lethal layer is " + std::to_string(lethal->rows()) + "x" +
                                std::to_string(lethal->cols()) + ", expected " + std::to_string(rows) + "x" +
                                std::to_string(cols));
  if (external) external->validate();

  const std::vector<std::pair<std::string, std::string>> sources = fusedSources(geometry, learned, config);

  // Lethal and external first: they are shared by every speed.
  Grid::Layer& lethal_out = out.add("lethal", nan);
  if (lethal) lethal_out = *lethal;
  Grid::Layer external_term = Grid::Layer::Zero(rows, cols);
  if (external) addExternal(*external, config, &out, &lethal_out, &external_term);

  const float unknown = static_cast<float>(config.unknownCostBeforeBound());
  const bool bound = config.boundsPassableCost();
  const float cap = static_cast<float>(config.passable_cost_cap);
  const float lethal_cost = static_cast<float>(config.lethal_cost);
  const float learned_weight = static_cast<float>(config.learned_weight);
  // Off, or a learned grid without the layer: no mask, and the layers go through as they always did.
  const bool mask_uncertain = config.masksUncertainty() && learned && learned->has(config.uncertainty_layer);
  const Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic> uncertain =
      mask_uncertain ? uncertainUnknown(learned->at(config.uncertainty_layer), config.uncertainty_unknown_above)
                     : Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic>();
  const bool prepare = config.use_learned && (mask_uncertain || config.unknown_model != UnknownModel::kConstant ||
                                              config.learned_floor != LearnedFloor::kNone);
  const std::pair<int, int> ray_cell = rayOriginCell(out, ray_origin);  // once for every layer
  std::map<std::string, std::pair<Grid::Layer, float>> prepared;        // learned layer -> (layer, outside)
  for (const auto& src : sources) {
    Grid::Layer fused(rows, cols);
    const Grid::Layer* learned_layer = src.first.empty() ? nullptr : &learned->at(src.first);
    if (prepare && learned_layer) {
      // "fused" often comes from a speed layer already prepared: reuse it.
      auto it = prepared.find(src.first);
      if (it == prepared.end()) {
        Grid::Layer layer = *learned_layer;
        const float beyond =
            prepareLearned(layer, lethal_out, out, config, ray_cell, mask_uncertain ? &uncertain : nullptr);
        it = prepared.emplace(src.first, std::make_pair(std::move(layer), beyond)).first;
      }
      learned_layer = &it->second.first;
      const float beyond = it->second.second;
      if (outside && config.unknown_model != UnknownModel::kConstant) {
        const float cost = std::isfinite(beyond) ? learned_weight * beyond : unknown;
        (*outside)[src.second] = bound ? boundPassableCost(cost, cap) : cost;
      }
    }
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) {
        float base;
        if (learned_layer) {
          const float v = (*learned_layer)(r, c);
          base = std::isfinite(v) ? learned_weight * v : unknown;
        } else {
          base = (lethal && !std::isnan((*lethal)(r, c))) ? 0.0f : unknown;
        }
        const float l = lethal_out(r, c);
        const float passable = base + external_term(r, c);
        fused(r, c) = (bound ? boundPassableCost(passable, cap) : passable) + ((l >= 0.5f) ? lethal_cost : 0.0f);
      }
    out.add(src.second, fused);
  }
  return out;
}

}  // namespace hdif
