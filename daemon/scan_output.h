#pragma once
// The output stage's file side (the bus side is the publish stage, drivers/dds): each finished tile is written as soon as it arrives
// under output.dir/<scan id>/tiles/rRRRRR_cCCC/ (a DESIGN §3 directory of the tile's own grid), and at the
// end of the scan the assembled result of DESIGN §3 plus scan.json (ids, timing, counters, summary)
// go to output.dir/<scan id>/. Memory does not grow with scan length: the assembly reads the tiles back
// once the scan is over. Every file is written under a temporary name and renamed, and result.yaml and
// scan.json come last, so a directory never looks complete before it is. Thread-bound (output stage).

#include <filesystem>
#include <string>
#include <vector>

#include "core/tiler.h"
#include "daemon/scan_context.h"
#include "daemon/stage_stats.h"

namespace ici {

struct StageSnapshot;

// {"result":"pass","reasons":[...],"checks":[{"name":..,"value":..,"limit":..,"ok":..}, ...]} (scan.json,
// status); a value that could not be measured is null.
std::string verdictJson(const Verdict &verdict);

class ScanOutput {
public:
  ScanOutput(std::filesystem::path root, bool keepTiles);

  // Creates output.dir/<scan id>/tiles/. Throws std::runtime_error naming the path.
  void begin(const ScanContext &scan);
  void addTile(const Tile &tile);
  // Assembles and writes the result (or a failed result naming the fault) and scan.json, and judges it
  // against the recipe's tolerances (scan.verdict; a failed or aborted scan always fails).
  void finish(ScanContext &scan, bool aborted, const std::vector<StageSnapshot> &stages,
              const LatencyHistogram &tileLatency);

  [[nodiscard]] std::filesystem::path scanDir(const ScanContext &scan) const { return root_ / scan.id; }

private:
  std::filesystem::path root_;
  bool keepTiles_;
  std::vector<std::filesystem::path> tiles_; // written this scan
  std::vector<Light> lights_;
  std::vector<std::string> lightNames_;
  std::filesystem::path tileDir_;
};

} // namespace ici
