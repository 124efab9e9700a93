#pragma once
// The Publisher's twin for tests (DdsPublisher is the real one): keeps what was published in memory and
// can play a slow bus (each tile write takes `tileDelay`). Thread-safe: the pipeline's publish stage
// writes, the test reads.

#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

#include "drivers/dds/publisher.h"

namespace ici {

class MemoryPublisher final : public Publisher {
public:
  struct TileRecord {
    std::string scanId;
    int64_t tileRow = 0;
    int tileCol = 0;
    FrameStamp first, last;
    cv::Mat height; // a copy
  };

  explicit MemoryPublisher(std::chrono::milliseconds tileDelay = std::chrono::milliseconds(0)) : delay_(tileDelay) {}

  WriteResult publishTile(const TileMeta &meta, const Tile &tile) override {
    if (delay_.count() > 0) std::this_thread::sleep_for(delay_);
    std::lock_guard lock(mutex_);
    tiles_.push_back({std::string(meta.scanId), tile.tileRow, tile.tileCol, meta.first, meta.last, tile.height.clone()});
    return WriteResult::Ok;
  }
  WriteResult publishScanEvent(const ScanEventInfo &event) override {
    std::lock_guard lock(mutex_);
    events_.push_back(event);
    return WriteResult::Ok;
  }
  WriteResult publishHealth(const HealthInfo &health) override {
    std::lock_guard lock(mutex_);
    health_.push_back(health);
    return WriteResult::Ok;
  }
  [[nodiscard]] uint32_t tileReaders() const override { return 1; }

  [[nodiscard]] std::vector<TileRecord> tiles() const {
    std::lock_guard lock(mutex_);
    return tiles_;
  }
  [[nodiscard]] std::vector<ScanEventInfo> events() const {
    std::lock_guard lock(mutex_);
    return events_;
  }
  [[nodiscard]] std::vector<HealthInfo> health() const {
    std::lock_guard lock(mutex_);
    return health_;
  }

private:
  std::chrono::milliseconds delay_;
  mutable std::mutex mutex_;
  std::vector<TileRecord> tiles_;
  std::vector<ScanEventInfo> events_;
  std::vector<HealthInfo> health_;
};

} // namespace ici
