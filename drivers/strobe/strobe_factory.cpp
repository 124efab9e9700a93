// makeStrobe apart from the config keys, so a build of the keys alone (tests/fuzz) needs no backend.
#include "drivers/strobe/strobe_config.h"

#include "drivers/strobe/gpiod_strobe.h"
#include "drivers/strobe/sim_strobe.h"

namespace ici {

std::unique_ptr<Strobe> makeStrobe(const StrobeConfig &c, int lightCount) {
  if (c.mode != "select") return nullptr;
  if (c.backend == "sim") return std::make_unique<SimStrobe>(lightCount, c.settleUs);
  if (c.backend == "gpiod") return std::make_unique<GpiodStrobe>(c.chip, c.lines, c.activeLow, c.settleUs);
  throw config::ConfigError("strobe.backend: '" + c.backend + "' is not a strobe backend (expected sim, gpiod)");
}

} // namespace ici
