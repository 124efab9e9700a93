#pragma once
// The Cyclone DDS backend of Publisher (docs/dds.md): writers for icid/v1/Tile, icid/v1/ScanEvent and
// icid/v1/Health, and with dds.ros2 the ROS 2 PointCloud2 and Images (ros2_messages.h). A tile is serialised straight from
// the pipeline's tile buffers: the sample's sequences point into them (no copy into a staging sample);
// Cyclone's serialiser then makes the one copy the wire needs. (True loans, dds_loan_sample, need
// Cyclone built with shared memory, which the Debian package is not.)
// Thread-safety: as Publisher (one publishing thread; tileReaders() from any thread).

#include <memory>

#include "drivers/dds/dds_config.h"
#include "drivers/dds/publisher.h"

namespace ici {

class DdsPublisher final : public Publisher {
public:
  // Creates the participant and writers. Throws std::runtime_error naming what failed.
  explicit DdsPublisher(const DdsConfig &config);
  ~DdsPublisher() override;
  DdsPublisher(const DdsPublisher &) = delete;
  DdsPublisher &operator=(const DdsPublisher &) = delete;

  WriteResult publishTile(const TileMeta &meta, const Tile &tile) override;
  WriteResult publishScanEvent(const ScanEventInfo &event) override;
  WriteResult publishHealth(const HealthInfo &health) override;
  [[nodiscard]] uint32_t tileReaders() const override;

  // Where the Cyclone configuration came from (for the start-up log).
  [[nodiscard]] const std::string &configOrigin() const;
  [[nodiscard]] const std::string &source() const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

} // namespace ici
