#pragma once
// A band-limited texture that can be evaluated at any real position, so a shifted copy is exact: the
// matcher's and the root search's synthetic pairs (tests/unit/test_matcher.cpp, test_root_search.cpp).

#include <cmath>
#include <random>
#include <vector>

namespace ici::test {

struct WaveTexture {
  struct Wave {
    double fu, fv, phase, amp;
  };
  std::vector<Wave> waves;
  explicit WaveTexture(unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> f(-0.9, 0.9), ph(0, 2 * M_PI), a(0.02, 0.06);
    for (int i = 0; i < 40; ++i) waves.push_back({f(rng), f(rng), ph(rng), a(rng)});
  }
  [[nodiscard]] double at(double u, double v) const {
    double s = 0.5;
    for (const auto &w : waves) s += w.amp * std::sin(w.fu * u + w.fv * v + w.phase);
    return s;
  }
};

} // namespace ici::test
