// Fusion of the learned costmap with the lethal-height layer and an optional external occupancy
// layer (paper §IV-B: J_map(s) = learned(s, v) + lethal(s); unknown = 0.5).
//
// Per cell and per speed layer:
//   fused = base + external_weight * occupancy / 100 + lethal_cost * lethal
// where
//   base = learned cost at that speed          (learned mode; NaN -> unknown_cost)
//        = 0 if the height layer is known, else unknown_cost      (baseline mode, learned off)
// (learned cells whose optional uncertainty is above uncertainty_unknown_above count as NaN;
// with passable_cost_cap, base + external goes through boundPassableCost before the lethal term)
// An external cell that is unknown (-1, or outside the external grid) adds nothing: the unknown
// penalty is carried once, by the base term. External occupancy >= external_lethal_threshold is
// lethal too. Output layers (same geometry as the input):
//   "lethal"   1 / 0 / NaN (unknown height, not inflated over), external lethal OR-ed in
//   "external" occupancy / 100, NaN where unknown (only when an external grid was given)
//   "fused_v<speed>" per learned speed layer (same suffix as the "cost_v<speed>" it came from)
//   "fused"    from the learned "cost" layer if present, else from the slowest speed layer
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "hdif/grid.hpp"

namespace hdif {

// A learned cost layer that belongs to one speed, parsed from its name: "<prefix><speed>".
struct SpeedLayer {
  double speed = 0.0;
  std::string name;    // full layer name, e.g. "cost_v3.0"
  std::string suffix;  // the text after the prefix, e.g. "3.0"
};

// Speed layers of `grid` sorted by speed. Throws std::invalid_argument for a layer with the prefix
// whose suffix is not a number, and for two layers of the same speed.
std::vector<SpeedLayer> findSpeedLayers(const Grid& grid, const std::string& prefix = "cost_v");

// Indices and weight to interpolate between sorted `speeds` at `speed`, clamped at both ends:
// value = (1 - w) * layer[i0] + w * layer[i1]. Requires a non-empty list.
void bracketSpeed(const std::vector<double>& speeds, double speed, int& i0, int& i1, double& w);

// Learned cost at an arbitrary position and speed: bilinear in space, linear between the two
// nearest speed layers, clamped at the slowest and fastest. A grid without speed layers falls
// back to the single `fallback` layer (speed-independent).
class SpeedCostLookup {
 public:
  SpeedCostLookup(const Grid& grid, const std::string& prefix = "cost_v", const std::string& fallback = "cost");
  float at(double x, double y, double speed, float unknown) const;
  const std::vector<SpeedLayer>& layers() const { return layers_; }

 private:
  const Grid* grid_;
  std::vector<SpeedLayer> layers_;
  std::vector<double> speeds_;
  std::string fallback_;
};

// nav_msgs/OccupancyGrid without ROS: row-major, cell (i, j) = data[i + j * width] covers
// x in [i, i+1) * resolution along the grid's own x axis from `origin` (a pose with yaw).
struct OccupancyGrid {
  double resolution = 0.1;
  int width = 0, height = 0;
  double origin_x = 0.0, origin_y = 0.0, origin_yaw = 0.0;
  std::vector<int8_t> data;  // 0..100, -1 unknown

  void validate() const;  // throws std::invalid_argument naming the problem
  // Occupancy at a position; -1 outside the grid.
  int valueAt(double x, double y) const;
};

// What an unknown learned cell (NaN) costs in learned mode.
enum class UnknownModel {
  kConstant,  // the paper: unknown_cost (scaled with scale_unknown)
  kExpected,  // what the known, non-lethal learned cost around it costs, plus unknown_margin
  kRay,       // what the last known, non-lethal cell on the ray from the vehicle to it costs (+ margin)
};
const char* toString(UnknownModel model);
// "constant" | "expected" | "ray"; throws std::invalid_argument otherwise.
UnknownModel parseUnknownModel(const std::string& name);

// What the learned cost is measured from, per speed layer (learned mode only).
enum class LearnedFloor {
  kNone,      // the paper: the learned cost as predicted
  kQuantile,  // minus the layer's learned_floor_quantile of its known, non-lethal cells, clamped at 0
};
const char* toString(LearnedFloor floor);
// "none" | "quantile"; throws std::invalid_argument otherwise.
LearnedFloor parseLearnedFloor(const std::string& name);

struct FusionConfig {
  bool use_learned = true;  // false = the paper's baseline (lethal height only)
  double unknown_cost = 0.5;
  double lethal_cost = 1000.0;   // value added to lethal cells in the fused layers
  double external_weight = 1.0;  // weight of occupancy / 100
  // Scale of the (known) learned cost in the fused layers; 1 = the paper. The lethal layer is
  // never scaled; the unknown cost only with scale_unknown.
  double learned_weight = 1.0;
  // true: in learned mode learned_weight scales the unknown cost too, so unknown keeps its place
  // among the learned costs (the paper's 0.5 on the learned cost's 0..1 scale; with the known cost
  // scaled alone, every cell the model rates above unknown_cost / learned_weight costs more than
  // an unseen one, and the planner heads for shadows and the map's edge). Baseline mode ignores it.
  bool scale_unknown = false;
  // What the planner charges beyond the map's edge: false = the unknown cost (the paper's way);
  // true = the nearest edge cell's cost. With a costly unknown (scale_unknown) and a horizon longer
  // than the map reaches, the paper's way makes every rollout that leaves the map dear, and so
  // slow ones cheap.
  bool hold_map_edge = false;
  // kExpected (learned mode only): an unknown cell costs learned_weight * (mean + unknown_margin),
  // mean = the mean of the known learned cells of the same speed layer that are not lethal within
  // +-unknown_radius of it (a square), else of all of them; beyond the map the same with the mean
  // of all of them (unless hold_map_edge). A layer with no known cell at all keeps the constant
  // model's value. Lethal cells stay lethal: the lethal layer is added on top as always.
  // kRay (learned mode only): an unknown cell costs learned_weight * (c + unknown_margin), c = the
  // learned cost of the last known, non-lethal cell on the straight ray from the vehicle to it
  // (cells with none there: as kExpected); beyond the map the nearest edge cell's cost (as
  // hold_map_edge), so the ground beyond the view continues what the view ends with along each
  // ray. Why: rollouts leave the vehicle roughly radially, and what lies past the known view
  // along a trail is most likely more trail; a mean over the view (kExpected) is dominated by the
  // rougher ground beside the trail and makes every fast rollout, which reaches furthest into the
  // unseen, dearer than a slow one.
  UnknownModel unknown_model = UnknownModel::kConstant;
  double unknown_radius = 2.0;          // [m]
  double unknown_margin = 0.0;          // >= 0, on the learned cost's own scale
  int external_lethal_threshold = 100;  // occupancy >= this is lethal (101 disables)
  // kQuantile: each learned layer is charged relative to the smoothest ground the map holds at that
  // speed: cost - q-quantile(known, non-lethal cells of the layer), clamped at 0, before the
  // unknown model fills its cells and before learned_weight. Why: the IMU cost of even the
  // smoothest ground grows with speed, so with the paper's absolute cost every rollout is cheaper
  // the slower it drives, on a clear trail too, and the planner trades speed for nothing. Measured
  // from the floor, the trail costs ~0 at every speed and only ground rougher than it is avoided
  // (or crossed slower). A layer with no known, non-lethal cell is left as it is.
  LearnedFloor learned_floor = LearnedFloor::kNone;
  double learned_floor_quantile = 0.05;  // in [0, 1]
  // High uncertainty as unknown (learned mode only). With uncertainty_unknown_above > 0, every cell
  // whose `uncertainty_layer` value in the learned grid is above it (strictly), or is not finite, is
  // unknown (NaN) in every learned layer before the learned floor and the unknown model, so the
  // configured unknown model prices it exactly like unobserved ground. NaN or <= 0: off (the
  // paper's fusion); a learned grid without the layer is fused as if the option were off. Why: a
  // model with several heads says where it is guessing (the heads' spread); trusting a guess can
  // send the planner across ground the model has not learned, pricing it as unseen does not. The
  // spread's scale is small (~0.001-0.015 on the learned cost's 0..1 scale): set the threshold
  // from a calibration table (docs/online.md), not as an error bar.
  double uncertainty_unknown_above = 0.0;
  std::string uncertainty_layer = "uncertainty";
  // Passable-cost bound (learned and baseline mode; 0, negative or NaN = off, the default and the
  // paper's fusion). > 0: what every cell that is not lethal costs (base + external term), the
  // unknown cost and the costs beyond the map become boundPassableCost(cost, passable_cost_cap):
  // unchanged up to half the cap, then rising ever slower towards the cap, which no finite cost
  // reaches; lethal cells keep lethal_cost on top. Why: with a cost per step above what the goal
  // term pays for the metres a step covers, every rollout over a costly but passable band is dearer
  // than waiting in front of it, and the planner stalls there. With the cap from
  // passableCostCap(MppiConfig, ratio) (mppi.hpp) a metre of any non-lethal ground costs at most
  // ratio x goal_weight, so driving on towards the goal always beats standing still (docs/control.md
  // states for which objective and rollouts this holds); cheaper ground stays cheaper.
  double passable_cost_cap = 0.0;
  // false: plan on the single cost layer (`learned_fallback`, the cost at the speed the vehicle
  // had when the costmap was made) instead of reading each rollout's cost at its own speed.
  bool use_speed_layers = true;
  std::string learned_prefix = "cost_v";
  std::string learned_fallback = "cost";

  void validate() const;
  // Whether high uncertainty makes cells unknown (uncertainty_unknown_above > 0, learned mode).
  bool masksUncertainty() const { return use_learned && uncertainty_unknown_above > 0.0; }
  // Whether the passable-cost bound is on (passable_cost_cap > 0).
  bool boundsPassableCost() const { return passable_cost_cap > 0.0; }
  // Whether the planner charges the nearest edge cell's cost beyond the map.
  bool holdsMapEdge() const { return hold_map_edge || (use_learned && unknown_model == UnknownModel::kRay); }
  // The cost the fused map gives unknown cells (with no external term) and the planner gives cells
  // outside the map: unknownCostBeforeBound(), through the passable-cost bound when it is on.
  double effectiveUnknownCost() const;
  // The unknown cost on the fused map's scale before the bound: learned_weight x unknown_cost with
  // scale_unknown in learned mode, else unknown_cost.
  double unknownCostBeforeBound() const {
    return (use_learned && scale_unknown) ? learned_weight * unknown_cost : unknown_cost;
  }
};

// The passable-cost bound: `cost` itself up to cap / 2, above it cap - (cap / 2)^2 / cost. Continuous
// with a continuous slope (1 at the knee), strictly increasing, below `cap` for every finite cost
// and never above the cost itself (so the difference between two costs shrinks, never grows); +inf
// gives cap, NaN stays NaN. Evaluated as cap - knee * (knee / cost), which float rounding keeps
// monotone and within [knee, cap]. Requires cap > 0 and finite.
inline float boundPassableCost(float cost, float cap) {
  const float knee = 0.5f * cap;
  if (!(cost > knee)) return cost;  // also NaN
  return cap - knee * (knee / cost);
}

// Per fused layer name, the cost beyond the map's edge (filled by the expected unknown model).
using OutsideCosts = std::map<std::string, float>;

// `learned` (required when use_learned) must have the geometry `geometry`; `lethal` (optional,
// from lethalLayer) must be rows x cols. Throws std::invalid_argument on a mismatch, a missing
// learned layer, or a bad config. With the expected or ray unknown model in learned mode,
// `outside` (if given) receives each fused layer's mean cost beyond the map; otherwise it is left
// empty. `ray_origin` (the ray model's vehicle position; default the map's centre, where a
// robot-centric map has its robot) is clamped into the map. With config.masksUncertainty(), the
// cells of `learned`'s `uncertainty_layer` (when it has one) that uncertainUnknown marks are unknown
// in every learned layer (the learned grid itself is not changed).
Grid fuseCostmaps(const GridGeometry& geometry, const Grid* learned, const Grid::Layer* lethal,
                  const OccupancyGrid* external, const FusionConfig& config, OutsideCosts* outside = nullptr,
                  const Eigen::Vector2d* ray_origin = nullptr);

// The expected unknown model on one layer, in place: every non-finite cell of `layer` becomes the
// mean of its finite cells that `lethal` (optional, same size) does not mark lethal (>= 0.5) within
// +-radius_cells (a square), else the mean of all such cells, plus `margin`. Returns that global
// mean plus margin; with no such cell nothing changes and it returns NaN. O(cells) for any radius
// (integral images).
float fillExpected(Grid::Layer& layer, const Grid::Layer* lethal, int radius_cells, float margin);

// The ray unknown model on one layer, in place: every non-finite cell takes the value of the last
// finite cell that `lethal` (optional, same size) does not mark lethal on the discrete ray from
// cell (origin_row, origin_col) to it, plus `margin`; a cell with no such cell on its ray stays
// non-finite. The rays are traced ring by ring (Chebyshev distance k from the origin; a cell's
// predecessor is the cell at k - 1 on the rounded straight line to the origin), so O(cells).
// Throws std::invalid_argument for an origin outside the layer or a lethal layer of another size.
// Returns how many cells it filled.
int fillAlongRays(Grid::Layer& layer, const Grid::Layer* lethal, int origin_row, int origin_col, float margin);

// The cells high uncertainty makes unknown: true where `uncertainty` is above `above` (strictly) or
// not finite (a producer that cannot say how sure it is has not said it is sure).
Eigen::Array<bool, Eigen::Dynamic, Eigen::Dynamic> uncertainUnknown(const Grid::Layer& uncertainty, double above);

// The learned floor on one layer, in place: the lower `quantile` (0..1; the value at rank
// floor(quantile * (n - 1)) of the n finite cells that `lethal` (optional, same size) does not mark
// lethal) is subtracted from every finite cell, clamped at 0; non-finite cells stay as they are.
// Returns the floor, or NaN (and changes nothing) when there is no such cell.
float subtractFloor(Grid::Layer& layer, const Grid::Layer* lethal, double quantile);

}  // namespace hdif
