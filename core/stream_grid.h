#pragma once
// The object grid of a streaming scan. Its width is fixed by the sensor; its length grows with the scan,
// so rows are numbered in the order in which they become final: row j = 0 is the first object row the
// scan sees completely, and j grows in the direction the object leaves the field of view. With a
// positive transport step content moves toward +v (DESIGN §1), so object rows of high Y leave first and
// Y falls with j; with a negative step Y grows with j. Tiles and the result always store rows in
// increasing Y (DESIGN §3); resultGrid() gives that grid once the number of rows is known.
// Value type; thread-safe to read.

#include <cmath>
#include <cstdint>

#include "core/geometry.h"

namespace ici {

struct StreamGrid {
  double x0Mm = 0.0;    // X of column 0
  double yStartMm = 0.0; // Y of row j = 0
  double pitchMm = 0.0; // q, both axes
  int width = 0;        // columns
  int direction = 1;    // +1: Y = yStart − j·q (transport step > 0); −1: Y = yStart + j·q

  [[nodiscard]] double xOf(double col) const { return x0Mm + col * pitchMm; }
  [[nodiscard]] double colOf(double xMm) const { return (xMm - x0Mm) / pitchMm; }
  [[nodiscard]] double yOf(double j) const { return yStartMm - direction * j * pitchMm; }
  [[nodiscard]] double rowOf(double yMm) const { return direction * (yStartMm - yMm) / pitchMm; }

  // The DESIGN §3 grid of rows [j0, j0 + rows), rows in increasing Y.
  [[nodiscard]] Grid gridOf(int64_t j0, int rows, int col0, int cols) const {
    Grid g;
    g.pitchMm = pitchMm;
    g.width = cols;
    g.height = rows;
    g.x0Mm = xOf(col0);
    g.y0Mm = direction > 0 ? yOf(static_cast<double>(j0 + rows - 1)) : yOf(static_cast<double>(j0));
    return g;
  }
  [[nodiscard]] Grid resultGrid(int64_t rows) const { return gridOf(0, static_cast<int>(rows), 0, width); }
};

} // namespace ici
