#pragma once
// Counter-based random numbers and smooth procedural noise for the simulator.
// Everything here is a pure function of its arguments (no hidden state), so results are identical
// for any thread count or evaluation order. Thread-safe.

#include <cmath>
#include <cstdint>

namespace ici::sim {

// SplitMix64 finaliser: a cheap, well-mixed 64-bit hash.
[[nodiscard]] constexpr uint64_t mix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

[[nodiscard]] constexpr uint64_t hashOf(uint64_t a, uint64_t b) { return mix64(a ^ mix64(b + 0x632BE59BD9B4E019ull)); }
[[nodiscard]] constexpr uint64_t hashOf(uint64_t a, uint64_t b, uint64_t c) { return hashOf(hashOf(a, b), c); }

// Uniform in the open interval (0, 1) from the top 53 bits of a hash.
[[nodiscard]] inline double uniformOf(uint64_t h) { return (static_cast<double>(h >> 11) + 0.5) * 0x1.0p-53; }

// A standard normal deviate for (key, counter): Box–Muller on two hashed uniforms.
[[nodiscard]] inline double gaussianOf(uint64_t key, uint64_t counter) {
  const uint64_t h = hashOf(key, counter);
  const double u1 = uniformOf(h);
  const double u2 = uniformOf(mix64(h));
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}

// 2-D gradient (Perlin-style) noise with unit lattice spacing, hashed gradients, quintic fade.
// Zero at lattice points, band-limited around a wavelength of ~1 lattice unit, values in about [-1, 1]
// (standard deviation ≈ kGradientNoiseStd).
class GradientNoise {
public:
  explicit GradientNoise(uint64_t seed) : seed_(seed) {}

  [[nodiscard]] double at(double x, double y) const {
    const double fx = std::floor(x);
    const double fy = std::floor(y);
    const auto ix = static_cast<int64_t>(fx);
    const auto iy = static_cast<int64_t>(fy);
    const double tx = x - fx;
    const double ty = y - fy;
    const double n00 = corner(ix, iy, tx, ty);
    const double n10 = corner(ix + 1, iy, tx - 1.0, ty);
    const double n01 = corner(ix, iy + 1, tx, ty - 1.0);
    const double n11 = corner(ix + 1, iy + 1, tx - 1.0, ty - 1.0);
    const double sx = fade(tx);
    const double sy = fade(ty);
    const double a = n00 + sx * (n10 - n00);
    const double b = n01 + sx * (n11 - n01);
    return (a + sy * (b - a)) * 1.41421356237; // scale so the extreme values approach ±1
  }

private:
  static double fade(double t) { return t * t * t * (t * (t * 6.0 - 15.0) + 10.0); }
  struct Gradients {
    double x[256], y[256];
    Gradients() {
      for (int i = 0; i < 256; ++i) {
        x[i] = std::cos(6.283185307179586 * (i + 0.5) / 256.0);
        y[i] = std::sin(6.283185307179586 * (i + 0.5) / 256.0);
      }
    }
  };
  [[nodiscard]] double corner(int64_t ix, int64_t iy, double dx, double dy) const {
    static const Gradients g; // 256 evenly spread unit gradients: no trigonometry per lookup
    const auto k = static_cast<unsigned>(hashOf(seed_, static_cast<uint64_t>(ix), static_cast<uint64_t>(iy)) >> 56);
    return g.x[k] * dx + g.y[k] * dy;
  }

  uint64_t seed_;
};

inline constexpr double kGradientNoiseStd = 0.305; // measured over 2.7 M samples of the plane

} // namespace ici::sim
