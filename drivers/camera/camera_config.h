#pragma once
// The camera section of the daemon config (DESIGN §6: camera.driver, camera.replay.path,
// camera.replay.realtime, camera.aravis.address; the other keys are documented in docs/cameras.md)
// and the factory that turns it into a Camera. Plain values; the factory is thread-safe.

#include <memory>
#include <string>

#include "config/schema.h"
#include "drivers/camera/aravis_camera.h"
#include "drivers/camera/camera.h"
#include "drivers/camera/replay_camera.h"
#include "drivers/camera/sim_camera.h"

namespace ici {

struct CameraConfig {
  std::string driver = "sim"; // sim | replay | aravis
  AravisConfig aravis;
  SimCameraConfig sim;
  ReplayConfig replay;
};

// Declares every camera key under `prefix` (the daemon passes "camera": camera.driver,
// camera.aravis.address, ...), bound to `cfg`; defaults are cfg's current values.
void declareCameraConfig(config::Schema &schema, CameraConfig *cfg, const std::string &prefix = "camera");

// Checks a schema cannot express (the chosen driver has what it needs). Throws config::ConfigError
// naming the key.
void validateCameraConfig(const CameraConfig &cfg, const std::string &prefix = "camera");

// The backend cfg.driver names, not yet opened. Throws config::ConfigError for an unknown driver.
[[nodiscard]] std::unique_ptr<Camera> makeCamera(const CameraConfig &cfg);

} // namespace ici
