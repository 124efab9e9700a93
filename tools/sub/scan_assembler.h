#pragma once
// ici-sub's bus-neutral half: tiles and scan events in, DESIGN §3 result directories out
// (DIR/<scan id>/, the same files as the daemon's output.dir/<scan id>/). Each tile is written to
// tiles/ as it arrives (memory does not grow with the scan); when a scan's end event has come and
// every expected tile is there, or the grace period after the end has passed, the result is assembled
// from the tiles (core/io/tile_dirs.h, as the daemon does) and scan.json is written. A scan that ends
// without all its tiles is written as failed, naming the missing tiles. Thread-bound.
// What a peer can make it hold is bounded: kMaxOpenScans scans at once, kMaxScanTiles (drivers/dds/publisher.h) tiles a scan
// (expected from an end event or received), kMaxFinishedScans written scans remembered; beyond, onStarted,
// onTile and onEnded throw std::length_error naming the bound, and nothing is kept. The result rasters
// of one scan are assembled in memory: a scan whose rasters (resultBytes) exceed maxScanBytes is written
// as failed, naming its size and the bound, with its tiles kept in tiles/.

#include <cstdint>
#include <deque>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "core/tile_finisher.h"
#include "drivers/dds/publisher.h"

namespace ici {

struct AssembledScan {
  std::string source, scanId;
  uint32_t partId = 0;
  std::string status;   // as written to result.yaml/scan.json: ok | failed | aborted
  bool complete = true; // every expected tile arrived
  bool tooLarge = false; // complete, but its rasters exceed the assembler's memory bound (status failed)
  size_t tilesReceived = 0, tilesExpected = 0;
  std::vector<std::string> missing; // rRRRRR_cCCC
  std::string line;                 // the one line ici-sub prints
};

class ScanAssembler {
public:
  static constexpr size_t kMaxOpenScans = 64;       // started or joined, not yet written
  static constexpr size_t kMaxFinishedScans = 4096; // remembered to ignore their late tiles
  static constexpr uint64_t kDefaultMaxScanBytes = uint64_t{4} << 30; // ici-sub --max-scan-mib 4096

  ScanAssembler(std::filesystem::path root, double graceS, bool writeFiles = true,
                uint64_t maxScanBytes = kDefaultMaxScanBytes);

  // Bytes of the result rasters of a scan ended with `e` (height, confidence, texture, normals when it
  // has them, height and confidence per light).
  static uint64_t resultBytes(const ScanEventInfo &e);

  // Each returns a line worth printing, or "".
  std::string onStarted(const std::string &source, const ScanEventInfo &e, int64_t nowNs);
  std::string onTile(const std::string &source, const std::string &scanId, uint32_t partId, int tileSide,
                     const Tile &tile, const std::vector<std::string> &lightNames, int64_t nowNs);
  std::string onEnded(const std::string &source, const ScanEventInfo &e, int64_t nowNs);
  // Scans that are complete, or whose grace period has run out, are written and returned.
  std::vector<AssembledScan> poll(int64_t nowNs);
  // Writes every scan that has an end event, whatever is missing (at exit).
  std::vector<AssembledScan> flush();

  [[nodiscard]] uint64_t duplicateTiles() const { return duplicates_; }
  [[nodiscard]] uint64_t lateTiles() const { return late_; }

private:
  struct State {
    std::string source, scanId;
    uint32_t partId = 0;
    int tileSide = 0;
    std::set<std::pair<int64_t, int>> tiles;
    std::vector<std::pair<std::pair<int64_t, int>, std::filesystem::path>> dirs; // in arrival order
    std::optional<ScanEventInfo> end;
    int64_t endNs = 0;
  };
  using Key = std::pair<std::string, std::string>; // source, scan id
  AssembledScan write(State &s);

  std::filesystem::path root_;
  int64_t graceNs_;
  bool writeFiles_;
  uint64_t maxScanBytes_;
  std::map<Key, State> scans_;
  void finish(const Key &key);
  State &open(const Key &key, const std::string &source, const std::string &scanId);

  std::set<Key> finished_;
  std::deque<Key> finishedOrder_; // oldest first
  uint64_t duplicates_ = 0, late_ = 0;
};

} // namespace ici
