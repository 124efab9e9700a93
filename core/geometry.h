#pragma once
// The projection model of DESIGN §1, shared by the simulator, the matcher, the integrator and ici-eval.
// Value types; thread-safe to read from any thread.

#include <cmath>
#include <optional>

namespace ici {

struct Point2 {
  double x = 0.0;
  double y = 0.0;
};

// Optics of one scan. All lengths in mm, positions in px.
struct Optics {
  double pixelPitchMm = 0.022;              // object-space pitch p at h = 0
  std::optional<double> projectionCenterMm; // signed Zc; nullopt = telecentric
  double u0 = 0.0;                          // principal point, px (column)
  double v0 = 0.0;                          // principal point, px (row)

  [[nodiscard]] bool telecentric() const { return !projectionCenterMm.has_value(); }
  [[nodiscard]] double zc() const { return projectionCenterMm.value_or(INFINITY); }

  // Magnification relative to h = 0: Zc / (Zc − h). 1 for telecentric optics.
  [[nodiscard]] double scale(double hMm) const {
    if (telecentric()) return 1.0;
    const double z = *projectionCenterMm;
    return z / (z - hMm);
  }

  // Disparity along v (px) of a point at height h between two frames whose transport differs by
  // shiftPx = ΔT / p: d = ΔT/p · h / (Zc − h).
  [[nodiscard]] double disparityFromHeight(double hMm, double shiftPx) const {
    if (telecentric()) return 0.0;
    const double z = *projectionCenterMm;
    return shiftPx * hMm / (z - hMm);
  }

  // Inverse of disparityFromHeight: h = Zc · d / (ΔT/p + d). NaN when undefined.
  [[nodiscard]] double heightFromDisparity(double dPx, double shiftPx) const {
    if (telecentric()) return NAN;
    const double den = shiftPx + dPx;
    if (den == 0.0) return NAN;
    return *projectionCenterMm * dPx / den;
  }

  // Pixel of object point (X, Y, h) at transport T.
  [[nodiscard]] Point2 pixelFromObject(double xMm, double yMm, double hMm, double transportMm) const {
    const double s = scale(hMm) / pixelPitchMm;
    return {u0 + xMm * s, v0 + (yMm + transportMm) * s};
  }

  // Object point seen at pixel (u, v) when the surface there has height h, at transport T.
  [[nodiscard]] Point2 objectFromPixel(double u, double v, double hMm, double transportMm) const {
    const double f = pixelPitchMm / scale(hMm); // p · (Zc − h) / Zc
    return {(u - u0) * f, (v - v0) * f - transportMm};
  }
};

// A regular raster on the object: pixel (col j, row i) has its centre at (x0 + j·q, y0 + i·q) (DESIGN §3).
struct Grid {
  double x0Mm = 0.0;
  double y0Mm = 0.0;
  double pitchMm = 0.0;
  int width = 0;
  int height = 0;

  [[nodiscard]] double xOf(double col) const { return x0Mm + col * pitchMm; }
  [[nodiscard]] double yOf(double row) const { return y0Mm + row * pitchMm; }
  [[nodiscard]] double colOf(double xMm) const { return (xMm - x0Mm) / pitchMm; }
  [[nodiscard]] double rowOf(double yMm) const { return (yMm - y0Mm) / pitchMm; }
};

} // namespace ici
