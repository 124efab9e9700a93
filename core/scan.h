#pragma once
// The ici-scan/1 data model (DESIGN §2) as plain values, and the plan a reconstruction needs of a scan
// before its first frame (ScanPlan). Parsing and writing live in core/io.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/light_sequence.h"

namespace ici {

// The most lights a scan may have (scan.yaml's lights; scan_io refuses more).
inline constexpr int kMaxLights = 8;

struct Light {
  std::string name;
  std::array<double, 3> direction{0.0, 0.0, 1.0}; // unit vector surface → light, object axes (X, Y, up)
};

struct Sensor {
  int width = 0;
  int height = 0;
  int bitDepth = 8; // 8 or 16
};

struct ScanInfo {
  Sensor sensor;
  Optics optics;
  std::vector<Light> lights;
};

// One row of frames.csv.
struct FrameRecord {
  int64_t index = 0;       // camera frame counter; gaps are dropped frames
  int64_t timestampNs = 0; // exposure time stamp
  int light = 0;           // 0-based into ScanInfo::lights
  double transportMm = 0.0;
};

// What the reconstruction must know before the first frame arrives.
struct ScanPlan {
  LightSequence sequence{std::vector<int>{0}};
  double frameStepMm = 0.0;      // nominal transport between consecutive camera frames (signed)
  double transportStartMm = 0.0; // transport of the scan's first frame (anchors row 0 of the grid)
};

} // namespace ici
