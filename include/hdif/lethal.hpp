// Lethal-height layer: cells whose highest point stands more than a threshold above the local
// ground are obstacles the learned cost cannot know about (it only learns from terrain that was
// driven over); they are inflated by the vehicle's footprint radius so that MPPI can check a
// rollout's centre point only.
//
// Local ground: the lowest `height_min` within a square window of half-width `ground_window`
// (NaN cells ignored). A rock or trunk narrower than the window is then measured against the
// ground beside it; on a slope the estimate sits up to ground_window * slope low, which with the
// defaults (1 m window, 0.5 m threshold) is harmless up to ~25 % grade.
//
// Both filters are O(cells) whatever the radius: a monotonic-queue sliding minimum per axis for
// the ground, and an exact Euclidean distance transform (lower envelope of parabolas, two 1-D
// passes) for the circular inflation.
#pragma once

#include <string>

#include "hdif/grid.hpp"

namespace hdif {

struct LethalConfig {
  double height_threshold = 0.5;  // [m] above local ground; the paper used 0.5 and 1.5
  double inflation_radius = 1.0;  // [m] footprint radius
  double ground_window = 1.0;     // [m] half-width of the ground-estimate window
  std::string height_max_layer = "height_max";
  std::string ground_layer = "height_min";

  void validate() const;  // throws std::invalid_argument naming the bad parameter
};

// 1 = lethal (or within inflation_radius of a lethal cell), 0 = known free,
// NaN = height unknown and not inflated over. Same rows x cols as `local_map`.
// Throws std::invalid_argument when a named layer is missing.
Grid::Layer lethalLayer(const Grid& local_map, const LethalConfig& config);

// Building blocks (exposed for tests and for reuse).

// Minimum over the (2*half+1)^2 square window, clipped at the borders. NaN is ignored; a window
// holding only NaN gives NaN.
Grid::Layer slidingMinimum(const Grid::Layer& layer, int half_window);

// Squared Euclidean distance, in cells, from every cell to the nearest cell where mask != 0
// (+inf when the mask is empty).
Eigen::MatrixXd squaredDistanceTransform(const Eigen::Matrix<unsigned char, Eigen::Dynamic, Eigen::Dynamic>& mask);

}  // namespace hdif
