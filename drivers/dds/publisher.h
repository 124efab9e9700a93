#pragma once
// What the daemon publishes (DESIGN §5 `Publisher`): finished tiles, scan events and health. This is
// the bus-neutral side: plain C++ values and an interface, no DDS header (STYLE.md habit 1). The
// Cyclone DDS backend is dds_publisher.h; memory_publisher.h is its twin for tests.
//
// Thread-safety: a Publisher is used by one thread, the pipeline's publish stage (tiles, events and
// health alike); tileReaders() may be called from any thread.

#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "core/geometry.h"
#include "core/scan.h"
#include "core/tile_finisher.h"
#include "core/verdict.h"
#include "drivers/device.h"

namespace ici {

// One camera frame as a tile refers to it.
struct FrameStamp {
  int64_t index = -1;       // camera frame counter; -1 unknown
  int64_t cameraNs = 0;     // the camera's time stamp
  int64_t hostRealNs = 0;   // CLOCK_REALTIME when the host received the frame
  double transportMm = 0.0; // stage position at exposure
  // CLOCK_REALTIME of the exposure: the camera's exposure time mapped to the host clock (the backend's
  // own exposure time, else arrival − transport.exposure_delay_us); 0 unknown. ROS 2 header.stamp.
  int64_t exposureRealNs = 0;
};

// A tile's identity and provenance; the pixels are the Tile's planes (borrowed for the call).
struct TileMeta {
  std::string_view scanId;
  uint32_t partId = 0;
  int tileSide = 0;
  FrameStamp first, last;
  const std::vector<Light> *lights = nullptr; // names of Tile::lightHeight/lightConf, in order
};

enum class ScanEventKind : uint8_t { Started, Ended, Failed };

// Tiles of one scan: an end event whose grid cut by its tile_side gives more is refused (ici-sub would
// enumerate them to name the missing ones), and the assembler takes no more tiles than this per scan.
// 512x512 tiles: a 65536-cell-side grid in tiles of 128.
inline constexpr uint64_t kMaxScanTiles = 1 << 18;

struct ScanEventInfo {
  ScanEventKind kind = ScanEventKind::Started;
  std::string scanId;
  uint32_t partId = 0;
  int64_t timeNs = 0, startedAtNs = 0; // CLOCK_REALTIME
  std::string status;                  // scanning | ok | failed | aborted
  uint16_t faultCode = 0;
  std::string faultName, faultMessage;
  VerdictResult verdict = VerdictResult::None; // the recipe's pass/fail (core/verdict.h)
  std::string verdictReason;                   // its reasons, "; "-separated
  Grid grid;
  int tileSide = 0;
  uint64_t framesAcquired = 0, framesDropped = 0;
  uint64_t tilesWritten = 0, tilesPublished = 0, tilesDropped = 0;
  std::vector<std::string> lights;
  bool normals = false;
  std::map<std::string, std::string> summary; // result.yaml's summary, as written
  std::string scanJson;                       // scan.json, as written
};

struct StageHealthInfo {
  std::string name;
  uint64_t in = 0, out = 0, drops = 0, ringHighWater = 0;
  double latencyP50Ms = 0.0, latencyP99Ms = 0.0;
};

struct HealthInfo {
  int64_t timeNs = 0;
  std::string state;
  uint16_t faultCode = 0;
  std::string faultMessage;
  double uptimeS = 0.0;
  uint64_t commandsAccepted = 0, commandsRejected = 0, scansCompleted = 0;
  std::string scanId;
  uint32_t partId = 0;
  uint64_t framesAcquired = 0, framesDropped = 0, tiles = 0;
  double meanConfidence = 0.0, coverage = 0.0;
  bool cameraConnected = false;
  uint64_t cameraFramesCompleted = 0, cameraFramesIncomplete = 0, cameraMissingPackets = 0, cameraReconnects = 0;
  uint64_t tilesPublished = 0, tilesDropped = 0, writeTimeouts = 0, bytesPublished = 0;
  uint32_t tileReaders = 0;
  double tileLatencyP50Ms = 0.0, tileLatencyP99Ms = 0.0;
  std::vector<StageHealthInfo> stages;
};

enum class WriteResult {
  Ok,
  Timeout, // a reliable reader did not acknowledge within the blocking time: the sample was not sent
  Error,
};

// The Device lifecycle (drivers/device.h) of a publisher: the entities are made at construction (a DDS
// participant that cannot be made throws there), so open/start/stop/close have nothing to do.
class Publisher : public Device {
public:
  [[nodiscard]] DeviceHealth deviceHealth() const override {
    return {true, std::to_string(tileReaders()) + " tile reader(s) matched"};
  }
  // May wait up to the configured blocking time for a slow reader; never longer.
  virtual WriteResult publishTile(const TileMeta &meta, const Tile &tile) = 0;
  virtual WriteResult publishScanEvent(const ScanEventInfo &event) = 0;
  virtual WriteResult publishHealth(const HealthInfo &health) = 0;
  // Readers matched on the tile topic now (any thread).
  [[nodiscard]] virtual uint32_t tileReaders() const = 0;
  // Payload bytes of a tile as published (for the byte counter).
  [[nodiscard]] static uint64_t tileBytes(const Tile &t) {
    uint64_t n = t.height.total() * t.height.elemSize() + t.confidence.total() * t.confidence.elemSize() +
                 t.texture.total() * t.texture.elemSize() + t.normals.total() * t.normals.elemSize();
    for (size_t l = 0; l < t.lightHeight.size(); ++l)
      n += t.lightHeight[l].total() * t.lightHeight[l].elemSize() + t.lightConf[l].total() * t.lightConf[l].elemSize();
    return n;
  }
};

} // namespace ici
