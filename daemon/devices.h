#pragma once
// The composition root (docs/architecture.md): every line device the daemon talks to is built here, and
// only here, from the config. The pipeline and the daemon see the device interfaces (drivers/device.h
// and each kind's own), never a backend; tests hand in simulated twins instead of calling these.
//
//   camera.driver            → sim | replay | Aravis camera          (always)
//   transport.source encoder → the Modbus TCP stage encoder          (else none)
//   strobe.mode select       → the sim or gpiod strobe               (else none)
//   dds.enabled              → the Cyclone DDS publisher             (else none)
//   modbus.enabled           → the Modbus TCP PLC server             (else none; built last, with its handler)

#include <memory>

#include "daemon/daemon_config.h"
#include "daemon/pipeline.h"
#include "drivers/camera/camera.h"
#include "drivers/plc/modbus_server.h"

namespace ici {

struct LineDevices {
  std::unique_ptr<Camera> camera;
  PipelineDevices pipeline; // encoder, strobe, publisher
};

// Throws the device's error (config::ConfigError for an unknown driver, DDS errors) naming what failed.
[[nodiscard]] LineDevices buildLineDevices(const DaemonConfig &config);

// The PLC server (not yet started) on the daemon's handler; nullptr when modbus.enabled is false.
[[nodiscard]] std::unique_ptr<ModbusServer> buildPlcServer(const DaemonConfig &config, PlcHandler &handler);

} // namespace ici
