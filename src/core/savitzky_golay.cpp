#include "hdif/savitzky_golay.hpp"

#include <Eigen/Dense>
#include <stdexcept>
#include <string>

namespace hdif {

SavitzkyGolay::SavitzkyGolay(int half, int order) : half_(half) {
  if (half < 0) throw std::invalid_argument("SavitzkyGolay: half window must be >= 0");
  const int w = 2 * half + 1;
  if (half > 0 && (order < 0 || order >= w))
    throw std::invalid_argument("SavitzkyGolay: order must be in [0, " + std::to_string(w - 1) + "] for a window of " +
                                std::to_string(w));
  if (half == 0) {
    coeff_ = {1.0};
    return;
  }
  Eigen::MatrixXd V(w, order + 1);
  for (int i = 0; i < w; ++i)
    for (int k = 0; k <= order; ++k) V(i, k) = std::pow(double(i - half), k);
  // Least-squares pseudo-inverse (V^T V)^-1 V^T via the normal equations (tiny, well-conditioned
  // for these window sizes): rows of P map window samples to polynomial coefficients.
  const Eigen::MatrixXd VtV = V.transpose() * V;
  const Eigen::MatrixXd P = VtV.ldlt().solve(V.transpose());
  coeff_.assign(static_cast<size_t>(half + 1) * w, 0.0);
  for (int e = 0; e <= half; ++e)
    for (int i = 0; i < w; ++i) {
      double s = 0.0;
      for (int k = 0; k <= order; ++k) s += std::pow(double(e), k) * P(k, i);
      coeff_[static_cast<size_t>(e) * w + i] = s;
    }
}

void SavitzkyGolay::apply(const float* x, float* out, int n, int begin, int stride) const {
  const int w = 2 * half_ + 1;
  for (int j = begin; j < n; ++j) {
    // Window start and the offset of j inside it: centred when it fits, else the last window.
    int start = j - half_;
    int e = 0;
    if (start < 0) start = 0;  // only when the caller gave less history than half
    if (start + w > n) {
      start = n - w;
    }
    e = j - (start + half_);
    double acc = 0.0;
    if (e >= 0) {
      const double* c = coeff_.data() + static_cast<size_t>(e) * w;
      for (int i = 0; i < w; ++i) acc += c[i] * x[(start + i) * stride];
    } else {  // left edge without history: mirror of the right-edge rule
      const double* c = coeff_.data() + static_cast<size_t>(-e) * w;
      for (int i = 0; i < w; ++i) acc += c[w - 1 - i] * x[(start + i) * stride];
    }
    out[j * stride] = static_cast<float>(acc);
  }
}

}  // namespace hdif
