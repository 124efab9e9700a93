#pragma once
// One lifecycle for every line device (docs/architecture.md): the camera, the stage encoder, the strobe,
// the result publisher and the PLC server are built in one place from the config (daemon/devices.h) and
// driven through
//
//   open() → start() → … → stop() → close()
//
// open() acquires what the device needs (connects, claims lines, binds) and throws the device's own error
// when it cannot; start() begins its work (streaming, sampling, serving); stop() ends the work and keeps
// what open() acquired, so start() may follow again; close() releases everything and never throws.
// deviceHealth() is one line for status and logs; each interface also has its own typed health.
// What a step means for a kind of device is said in its interface; a device with nothing to do in a step
// keeps the default (nothing).
//
// Thread-safety: the lifecycle calls come from the device's owner; deviceHealth() from any thread.

#include <string>

namespace ici {

struct DeviceHealth {
  bool ok = false;     // working as configured
  std::string summary; // "camera 2320x1728: connected, 12034 frames" / the failure in words
};

class Device {
public:
  virtual ~Device() = default;
  Device() = default;
  Device(const Device &) = delete;
  Device &operator=(const Device &) = delete;

  virtual void open() {}
  virtual void start() {}
  virtual void stop() {}
  virtual void close() {}
  [[nodiscard]] virtual DeviceHealth deviceHealth() const = 0;
};

} // namespace ici
