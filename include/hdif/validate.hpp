// The core's config checks, so every validate() words a refused value the same way: each throws
// std::invalid_argument("<what> must be ..."), `what` naming the config and the field.
#pragma once

#include <cmath>
#include <stdexcept>
#include <string>

namespace hdif {

inline void requireFinite(double value, const std::string& what) {
  if (!std::isfinite(value)) throw std::invalid_argument(what + " must be finite");
}

// NaN fails the comparison, so it is refused like any other non-finite value.
inline void requireFiniteNonNegative(double value, const std::string& what) {
  if (!(value >= 0.0 && std::isfinite(value))) throw std::invalid_argument(what + " must be finite and >= 0");
}

inline void requireNamed(const std::string& name, const std::string& what) {
  if (name.empty()) throw std::invalid_argument(what + " must be named");
}

}  // namespace hdif
