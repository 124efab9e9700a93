#pragma once
// Light-select lines on a Linux GPIO chip through libgpiod 1.6 (v1 API, wrapped here only): one output
// line per light, requested at open() with consumer "icid", optionally active-low (the kernel
// inverts, so "lit" is always 1 here). Thread-bound (see Strobe).

#include <string>
#include <vector>

#include "drivers/strobe/strobe.h"

struct gpiod_chip;
struct gpiod_line;

namespace ici {

class GpiodStrobe final : public Strobe {
public:
  // chip: a name ("gpiochip0", opened as /dev/gpiochip0) or a path; lines[i]: offset of light i's line.
  GpiodStrobe(std::string chip, std::vector<int> lines, bool activeLow, int settleUs);
  ~GpiodStrobe() override;

  [[nodiscard]] std::string name() const override { return "gpio strobe " + chipPath_; }

protected:
  void openLines() override;
  void closeLines() override;
  bool setLine(int light, bool on, int64_t frameCounter, const char **why) override;

private:
  std::string chipName_, chipPath_; // as configured; the device path for messages
  std::vector<int> offsets_;
  bool activeLow_;
  gpiod_chip *chip_ = nullptr;
  std::vector<gpiod_line *> lines_;
};

} // namespace ici
