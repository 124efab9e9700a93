#pragma once
// The daemon's DDS keys (dds.*, docs/dds.md) and where the Cyclone DDS configuration comes from.
// Plain values; no DDS header here (the config library stays free of the bus).

#include <string>

#include "config/schema.h"

namespace ici {

struct DdsConfig {
  bool enabled = true;       // publish tiles, scan events and health (drivers/dds)
  int domain = 0;            // DDS domain id
  std::string config;        // Cyclone XML file; "" = CYCLONEDDS_URI if set, else the built-in loopback XML
  std::string source;        // key of every sample: which daemon; "" = the host name
  int tileHistory = 8;       // keep-last depth of the Tile writer (per daemon)
  int queue = 4;             // tiles waiting for the publisher thread; a full queue drops (counted)
  int maxBlockingMs = 20;    // longest a tile write may wait for a slow reader before it is dropped
  double healthPeriodS = 1.0;
  bool ros2 = false; // also sensor_msgs PointCloud2 on rt/<ros2_prefix>/points and Images (docs/dds.md)
  std::string ros2Prefix = "icid";
  std::string ros2FrameId = "icid"; // header.frame_id: the TF frame of the object grid
};

// Declares the keys under `prefix` ("dds": dds.enabled, dds.domain, ...) bound to cfg.
void declareDdsConfig(config::Schema &s, DdsConfig *cfg, const std::string &prefix);
// Cross-field checks; throws config::ConfigError naming the key.
void validateDdsConfig(const DdsConfig &c, const std::string &prefix);

// The built-in loopback configuration: config/cyclonedds-loopback.xml, compiled in.
const std::string &loopbackDdsXml();

// What a participant is created with: the XML text (file content or the built-in one), or empty to
// let Cyclone read CYCLONEDDS_URI; `origin` says which, for the log. Throws std::runtime_error naming
// the file when it cannot be read.
struct DdsXml {
  std::string xml;
  std::string origin;
};
DdsXml resolveDdsXml(const std::string &configPath);

// dds.source when empty: the host name.
std::string defaultDdsSource();

} // namespace ici
