#include "drivers/strobe/strobe_config.h"

#include <algorithm>

namespace ici {

void declareStrobeConfig(config::Schema &s, StrobeConfig *c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  s.text(k + "mode", &c->mode, {"none", "select", "camera"},
         "`none`: the lights are sequenced elsewhere; `select`: the host sets one light-select line per light "
         "between exposures (frame counter n+1's light); `camera`: the lights hang on the camera's output lines");
  s.text(k + "backend", &c->backend, {"sim", "gpiod"},
         "mode select: `gpiod` drives Linux GPIO lines (libgpiod); `sim` records the pulses");
  s.text(k + "chip", &c->chip, {}, "gpiod: GPIO chip name (gpiochip0 = /dev/gpiochip0) or path");
  s.integers(k + "lines", &c->lines, 0, 65535, 0, 64,
             "select: GPIO line offset of each light, in light order; camera: the camera's output line numbers "
             "(n = GenICam Line<n>)");
  s.boolean(k + "active_low", &c->activeLow, "a line is active (light selected) when low");
  s.integer(k + "settle_us", &c->settleUs, 0, 100000,
            "select: microseconds between setting the lines and the next exposure (the driver's settle time)");
  s.text(k + "camera_line_source", &c->cameraLineSource, {},
         "camera: GenICam LineSource of each output line (ExposureActive, Timer0Active, ...)");
}

void validateStrobeConfig(const StrobeConfig &c, int lightCount, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  if (c.mode == "none") return;
  if (c.lines.empty()) throw config::ConfigError(k + "lines: mode " + c.mode + " needs the lines of the lights");
  std::vector<int> sorted = c.lines;
  std::sort(sorted.begin(), sorted.end());
  if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end())
    throw config::ConfigError(k + "lines: a line is listed twice");
  if (c.mode == "select") {
    if (static_cast<int>(c.lines.size()) != lightCount)
      throw config::ConfigError(k + "lines: " + std::to_string(c.lines.size()) + " lines for " +
                                std::to_string(lightCount) + " lights (one line per light)");
    if (c.backend == "gpiod" && c.chip.empty()) throw config::ConfigError(k + "chip: backend gpiod needs a chip");
  }
  if (c.mode == "camera") {
    if (c.cameraLineSource.empty())
      throw config::ConfigError(k + "camera_line_source: mode camera needs a LineSource");
    if (static_cast<int>(c.lines.size()) > lightCount)
      throw config::ConfigError(k + "lines: " + std::to_string(c.lines.size()) + " camera output lines for " +
                                std::to_string(lightCount) + " lights");
  }
}

std::vector<std::pair<std::string, std::string>> cameraStrobeSettings(const StrobeConfig &c) {
  std::vector<std::pair<std::string, std::string>> out;
  if (c.mode != "camera") return out;
  for (int line : c.lines) {
    out.emplace_back("LineSelector", "Line" + std::to_string(line));
    out.emplace_back("LineMode", "Output");
    out.emplace_back("LineInverter", c.activeLow ? "true" : "false");
    out.emplace_back("LineSource", c.cameraLineSource);
  }
  return out;
}

} // namespace ici
