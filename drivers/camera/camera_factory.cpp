// makeCamera apart from the config keys, so a build of the keys alone (tests/fuzz) needs no backend.
#include "drivers/camera/camera_config.h"

namespace ici {

std::unique_ptr<Camera> makeCamera(const CameraConfig &c) {
  if (c.driver == "sim") return std::make_unique<SimCamera>(c.sim);
  if (c.driver == "replay") return std::make_unique<ReplayCamera>(c.replay);
  if (c.driver == "aravis") return std::make_unique<AravisCamera>(c.aravis);
  throw config::ConfigError("camera.driver: '" + c.driver + "' is not a camera driver (expected sim, replay, aravis)");
}

} // namespace ici
