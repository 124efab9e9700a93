#include "daemon/devices.h"

#include "drivers/camera/camera_config.h"
#include "drivers/dds/dds_publisher.h"
#include "drivers/encoder/modbus_encoder.h"
#include "drivers/strobe/strobe_config.h"

namespace ici {

LineDevices buildLineDevices(const DaemonConfig &config) {
  LineDevices d;
  d.camera = makeCamera(config.camera);
  if (config.transport.source == "encoder")
    d.pipeline.encoder = std::make_unique<ModbusEncoder>(config.transport.encoder);
  if (config.strobe.mode == "select")
    d.pipeline.strobe = makeStrobe(config.strobe, static_cast<int>(config.geometry.lightDirections.size() / 3));
  if (config.dds.enabled) d.pipeline.publisher = std::make_unique<DdsPublisher>(config.dds); // docs/dds.md
  return d;
}

std::unique_ptr<ModbusServer> buildPlcServer(const DaemonConfig &config, PlcHandler &handler) {
  if (!config.modbus.enabled) return nullptr;
  return std::make_unique<ModbusServer>(handler, config.modbus);
}

} // namespace ici
