// Savitzky–Golay smoothing: least-squares polynomial fit of order `order` over a window of
// 2*half+1 uniformly spaced samples, evaluated at the window centre, or, near the end of a
// sequence where no future samples exist, at an off-centre point of the last full window (so the
// end is smoothed too, not copied). Polynomials of degree <= order pass through unchanged.
#pragma once

#include <vector>

namespace hdif {

class SavitzkyGolay {
 public:
  SavitzkyGolay() = default;
  // Throws std::invalid_argument unless half >= 0 and 0 <= order < 2*half+1 (order ignored when
  // half == 0, which makes the filter the identity).
  SavitzkyGolay(int half, int order);

  int half() const { return half_; }

  // Smooths the samples [begin, n) of `x` (the ones before `begin` are history: read, not
  // written), with `stride` floats between samples, into `out` at the same positions.
  // Requires n >= 2*half+1. No allocation.
  void apply(const float* x, float* out, int n, int begin, int stride) const;

 private:
  int half_ = 0;
  // coeff_[e * (2*half+1) + i]: weight of window sample i when evaluating at offset e from centre
  std::vector<double> coeff_;
};

}  // namespace hdif
