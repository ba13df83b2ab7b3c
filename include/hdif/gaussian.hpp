// Fast standard-normal sampling for MPPI noise: a counter-seeded splitmix64 generator and the
// ziggurat method (Marsaglia & Tsang, 2000; 128 layers). ~99 % of draws cost one 64-bit random
// number, a multiply and a compare; the rest take the exact wedge/tail corrections, so the
// distribution is the exact normal (to float precision), tails included. Unlike the original
// ziggurat, the layer index and the value come from disjoint bits of the random word.
#pragma once

#include <cmath>
#include <cstdint>

namespace hdif {

// splitmix64: the state advances by the golden-ratio increment, the output is its finaliser.
// Statistically strong, one multiply-xorshift chain per draw, and seedable per sample.
inline uint64_t mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

struct SplitMix64 {
  uint64_t state;
  uint64_t next() { return mix64(state += 0x9E3779B97F4A7C15ull); }
  // Uniform in (0, 1), never 0 or 1 (24 bits + half a step).
  float uniform() { return (static_cast<float>(next() >> 40) + 0.5f) * (1.0f / 16777216.0f); }
};

class ZigguratNormal {
 public:
  static const ZigguratNormal& instance() {
    static const ZigguratNormal z;
    return z;
  }

  // The common case inline (one draw, a multiply, a compare); the rare wedge and tail out of line.
  template <class Rng>
  float sample(Rng& rng) const {
    const uint64_t r = rng.next();
    const int32_t hz = static_cast<int32_t>(static_cast<uint32_t>(r));
    const uint32_t iz = static_cast<uint32_t>(r >> 32) & 127u;
    const int64_t mag = hz < 0 ? -static_cast<int64_t>(hz) : hz;
    if (mag < k_[iz]) return static_cast<float>(hz) * w_[iz];  // inside the layer's rectangle
    return sampleEdge(rng, hz, iz);
  }

 private:
  template <class Rng>
#if defined(__GNUC__)
  __attribute__((noinline))
#endif
  float
  sampleEdge(Rng& rng, int32_t hz, uint32_t iz) const {
    while (true) {
      const float x = static_cast<float>(hz) * w_[iz];
      if (iz == 0) {  // the tail beyond R: Marsaglia's exponential rejection
        float xt, y;
        do {
          xt = -std::log(rng.uniform()) * (1.0f / kR);
          y = -std::log(rng.uniform());
        } while (y + y < xt * xt);
        return hz > 0 ? kR + xt : -kR - xt;
      }
      // The wedge between the rectangle and the density.
      if (f_[iz] + rng.uniform() * (f_[iz - 1] - f_[iz]) < std::exp(-0.5f * x * x)) return x;
      const uint64_t r = rng.next();
      hz = static_cast<int32_t>(static_cast<uint32_t>(r));
      iz = static_cast<uint32_t>(r >> 32) & 127u;
      const int64_t mag = hz < 0 ? -static_cast<int64_t>(hz) : hz;
      if (mag < k_[iz]) return static_cast<float>(hz) * w_[iz];
    }
  }

  static constexpr float kR = 3.442619855899f;  // start of the tail
  ZigguratNormal() {
    const double m = 2147483648.0;          // 2^31
    const double vn = 9.91256303526217e-3;  // area of every layer
    double dn = 3.442619855899, tn = dn;
    const double q = vn / std::exp(-0.5 * dn * dn);
    k_[0] = static_cast<int64_t>((dn / q) * m);
    k_[1] = 0;
    w_[0] = static_cast<float>(q / m);
    w_[127] = static_cast<float>(dn / m);
    f_[0] = 1.0f;
    f_[127] = static_cast<float>(std::exp(-0.5 * dn * dn));
    for (int i = 126; i >= 1; --i) {
      dn = std::sqrt(-2.0 * std::log(vn / dn + std::exp(-0.5 * dn * dn)));
      k_[i + 1] = static_cast<int64_t>((dn / tn) * m);
      tn = dn;
      f_[i] = static_cast<float>(std::exp(-0.5 * dn * dn));
      w_[i] = static_cast<float>(dn / m);
    }
  }
  int64_t k_[128];
  float w_[128], f_[128];
};

}  // namespace hdif
