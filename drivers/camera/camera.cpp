#include "drivers/camera/camera.h"

namespace ici {

DeviceHealth Camera::deviceHealth() const {
  const CameraHealth h = health();
  DeviceHealth d;
  d.ok = h.connected;
  d.summary = std::string(h.connected ? "connected" : "not connected") + ", " + std::to_string(h.framesCompleted) +
              " frames, " + std::to_string(h.framesIncomplete) + " incomplete, " + std::to_string(h.reconnects) +
              " reconnects" + (h.lastError.empty() ? "" : " (last error: " + h.lastError + ")");
  return d;
}

} // namespace ici
