#pragma once
// The strobe section of the daemon config (strobe.mode, backend, chip, lines, active_low, settle_us,
// camera_line_source; docs/strobe.md), its validation against the lights of the geometry, the factory,
// and the camera settings of mode `camera`. Plain values; the functions are thread-safe.

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "config/schema.h"
#include "drivers/strobe/strobe.h"

namespace ici {

struct StrobeConfig {
  std::string mode = "none";   // none | select | camera
  std::string backend = "sim"; // sim | gpiod (mode select)
  std::string chip = "gpiochip0";
  std::vector<int> lines;      // select: GPIO line offset per light; camera: the camera's output line numbers
  bool activeLow = false;
  int settleUs = 0;            // select: wait after setting the lines before the exposure may start
  std::string cameraLineSource = "ExposureActive"; // camera: GenICam LineSource of each output line
};

void declareStrobeConfig(config::Schema &schema, StrobeConfig *cfg, const std::string &prefix = "strobe");

// Checks the schema cannot express, against the geometry's lightCount. Throws config::ConfigError
// naming the key ("strobe.lines: 3 lines for 4 lights (one line per light)").
void validateStrobeConfig(const StrobeConfig &cfg, int lightCount, const std::string &prefix = "strobe");

// The host strobe of mode `select` (sim or gpiod backend, not yet configured); nullptr for `none` and
// `camera` (no host lines). Throws config::ConfigError for an unknown backend.
[[nodiscard]] std::unique_ptr<Strobe> makeStrobe(const StrobeConfig &cfg, int lightCount);

// Mode `camera`: the (GenICam feature, value) settings that route the strobe to the camera's output
// lines, in the order to apply them (LineSelector first for each line). Empty for other modes.
[[nodiscard]] std::vector<std::pair<std::string, std::string>> cameraStrobeSettings(const StrobeConfig &cfg);

} // namespace ici
