#pragma once
// The output stage's file side (the bus side is the publish stage, drivers/dds): each finished tile is written as soon as it arrives
// under output.dir/<scan id>/tiles/rRRRRR_cCCC/ (a DESIGN §3 directory of the tile's own grid), and at the
// end of the scan the assembled result of DESIGN §3 plus scan.json (ids, timing, counters, summary)
// go to output.dir/<scan id>/. Memory does not grow with scan length: the assembly reads the tiles back
// once the scan is over. Every file is written under a temporary name and renamed, and result.yaml and
// scan.json come last, so a directory never looks complete before it is. While a scan runs its directory
// holds scan.running.json (ids, start); finish() removes it once scan.json is written, so a directory that
// still has it after a restart is a scan the daemon never finished. A scan whose failed result cannot be
// written (disk full) is remembered and closed at the next begin(). Thread-bound (output stage).

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/tile_finisher.h"
#include "daemon/scan_context.h"
#include "daemon/stage_stats.h"

namespace ici {

struct StageSnapshot;

// {"result":"pass","reasons":[...],"checks":[{"name":..,"value":..,"limit":..,"ok":..}, ...]} (scan.json,
// status); a value that could not be measured is null.
std::string verdictJson(const Verdict &verdict);

// The marker of a scan begun and not yet finished (output.dir/<scan id>/scan.running.json).
inline constexpr const char *kScanRunningMarker = "scan.running.json";

// Start-up (before the pipeline runs): closes every scan in `root` that a daemon began and never finished
// (killed, crashed, power lost: scan.running.json still there, or tiles without scan.json) as failed with
// fault `interrupted`: result.yaml status failed, scan.json status failed, the ids from the marker, the
// marker and leftover temporary files removed. Finished scans are not touched. Returns the ids closed;
// throws std::runtime_error naming the path when one cannot be written (the caller logs it and goes on).
std::vector<std::string> recoverInterruptedScans(const std::filesystem::path &root);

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

  // A scan directory closed as failed without its data: result.yaml status failed, scan.json with the
  // ids, the fault and "recovered": true; the running marker and temporary files removed. Throws on I/O.
  struct ClosedScan {
    std::filesystem::path dir;
    uint32_t partId = 0;
    uint16_t recipeIndex = 0;
    std::string recipeName = "default";
    std::string startedAt;
    FaultCode code = FaultCode::Output;
    std::string message;
  };
  static void writeClosedAsFailed(const ClosedScan &scan);

private:
  void writeFinished(ScanContext &scan, bool aborted, const std::vector<StageSnapshot> &stages,
                     const LatencyHistogram &tileLatency);

  std::filesystem::path root_;
  bool keepTiles_;
  std::vector<std::filesystem::path> tiles_; // written this scan
  std::vector<Light> lights_;
  std::vector<std::string> lightNames_;
  std::filesystem::path tileDir_;
  std::optional<ClosedScan> unclosed_; // a failed scan whose files could not be written (retried at begin)
};

} // namespace ici
