#include "tools/sub/scan_assembler.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "core/io/result_io.h"
#include "core/io/scan_io.h"
#include "core/io/tile_dirs.h"
#include "core/result_assembler.h"

namespace ici {

namespace {

std::string tileName(int64_t row, int col) { return fmt::format("r{:05d}_c{:03d}", row, col); }

std::string summaryText(const std::map<std::string, std::string> &summary) {
  std::string out;
  auto pct = [&](const char *key, const char *label) {
    const auto it = summary.find(key);
    if (it == summary.end()) return;
    try {
      out += fmt::format(", {} {:.1f}%", label, 100.0 * std::stod(it->second));
    } catch (const std::exception &) {
    }
  };
  pct("coverage", "coverage");
  if (const auto it = summary.find("mean_confidence"); it != summary.end()) out += ", mean confidence " + it->second;
  return out;
}

} // namespace

ScanAssembler::ScanAssembler(std::filesystem::path root, double graceS, bool writeFiles, uint64_t maxScanBytes)
    : root_(std::move(root)), graceNs_(static_cast<int64_t>(graceS * 1e9)), writeFiles_(writeFiles),
      maxScanBytes_(maxScanBytes) {}

uint64_t ScanAssembler::resultBytes(const ScanEventInfo &e) {
  const uint64_t cells = static_cast<uint64_t>(std::max(0, e.grid.width)) * static_cast<uint64_t>(std::max(0, e.grid.height));
  const uint64_t perCell = 4 + 4 + 1 + (e.normals ? 12 : 0) + 8 * static_cast<uint64_t>(e.lights.size());
  return cells * perCell;
}

namespace {

// Tiles the end event's grid is cut into (rows x cols), in 64 bits: any grid, any side >= 1.
uint64_t expectedTiles(const ScanEventInfo &e, int64_t *rows = nullptr, int64_t *cols = nullptr) {
  const int64_t side = std::max(1, e.tileSide);
  const int64_t r = (std::max(0, e.grid.height) + side - 1) / side, c = (std::max(0, e.grid.width) + side - 1) / side;
  if (rows) *rows = r;
  if (cols) *cols = c;
  return static_cast<uint64_t>(r) * static_cast<uint64_t>(c);
}

} // namespace

ScanAssembler::State &ScanAssembler::open(const Key &key, const std::string &source, const std::string &scanId) {
  if (scans_.size() >= kMaxOpenScans)
    throw std::length_error(fmt::format("scan {} from {}: {} scans already open (at most {}): ignored", scanId,
                                        source, scans_.size(), kMaxOpenScans));
  State &s = scans_[key];
  s.source = source;
  s.scanId = scanId;
  return s;
}

void ScanAssembler::finish(const Key &key) {
  if (!finished_.insert(key).second) return;
  finishedOrder_.push_back(key);
  if (finishedOrder_.size() > kMaxFinishedScans) {
    finished_.erase(finishedOrder_.front());
    finishedOrder_.pop_front();
  }
}

std::string ScanAssembler::onStarted(const std::string &source, const ScanEventInfo &e, int64_t) {
  const Key key{source, e.scanId};
  if (finished_.count(key) || scans_.count(key)) return "";
  State &s = open(key, source, e.scanId);
  s.partId = e.partId;
  s.tileSide = e.tileSide;
  return fmt::format("scan {} part {} from {}: started", e.scanId, e.partId, source);
}

std::string ScanAssembler::onTile(const std::string &source, const std::string &scanId, uint32_t partId, int tileSide,
                                  const Tile &tile, const std::vector<std::string> &lightNames, int64_t) {
  const Key key{source, scanId};
  if (finished_.count(key)) {
    ++late_;
    return fmt::format("scan {}: tile {} arrived after the scan was written: ignored", scanId,
                       tileName(tile.tileRow, tile.tileCol));
  }
  std::string line;
  auto it = scans_.find(key);
  if (it == scans_.end()) { // joined mid-scan: the start event went by before this subscriber
    open(key, source, scanId);
    it = scans_.find(key);
    line = fmt::format("scan {} part {} from {}: joined while running (tiles before now are missing)", scanId,
                       partId, source);
  }
  State &s = it->second;
  s.partId = partId;
  s.tileSide = tileSide;
  if (s.tiles.size() >= kMaxScanTiles && !s.tiles.count({tile.tileRow, tile.tileCol}))
    throw std::length_error(fmt::format("scan {}: tile {}: {} tiles received already (at most {}): ignored", scanId,
                                        tileName(tile.tileRow, tile.tileCol), s.tiles.size(), kMaxScanTiles));
  if (!s.tiles.insert({tile.tileRow, tile.tileCol}).second) {
    ++duplicates_;
    return "";
  }
  if (writeFiles_) {
    const auto dir = tileDirOf(root_ / scanId / "tiles", tile.tileRow, tile.tileCol);
    writeTileDir(dir, tile, lightNames);
    s.dirs.push_back({{tile.tileRow, tile.tileCol}, dir});
  }
  return line;
}

std::string ScanAssembler::onEnded(const std::string &source, const ScanEventInfo &e, int64_t nowNs) {
  const Key key{source, e.scanId};
  if (finished_.count(key)) return "";
  if (e.kind == ScanEventKind::Ended && expectedTiles(e) > kMaxScanTiles)
    throw std::length_error(fmt::format("scan {}: end event: {}x{} cells in tiles of {}: {} tiles (at most {})",
                                        e.scanId, e.grid.width, e.grid.height, e.tileSide, expectedTiles(e),
                                        kMaxScanTiles));
  auto it = scans_.find(key);
  if (it == scans_.end()) // the last event before this subscriber joined (transient-local): history only
    return fmt::format("last scan from {} before this subscriber: {} part {} {}, {} tiles", source, e.scanId,
                       e.partId, e.status, e.tilesWritten);
  it->second.end = e;
  it->second.endNs = nowNs;
  it->second.partId = e.partId;
  return "";
}

std::vector<AssembledScan> ScanAssembler::poll(int64_t nowNs) {
  std::vector<AssembledScan> out;
  for (auto it = scans_.begin(); it != scans_.end();) {
    State &s = it->second;
    bool ready = false;
    if (s.end) {
      const ScanEventInfo &e = *s.end;
      // Tiles and events travel on different topics: tiles may still be on their way after the end.
      // Wait for every expected tile (ended) or every published one (failed), or the grace period.
      const uint64_t wanted = e.kind == ScanEventKind::Ended ? expectedTiles(e) : e.tilesPublished;
      ready = s.tiles.size() >= wanted || nowNs - s.endNs >= graceNs_;
    }
    if (ready) {
      out.push_back(write(s));
      finish(it->first);
      it = scans_.erase(it);
    } else {
      ++it;
    }
  }
  return out;
}

std::vector<AssembledScan> ScanAssembler::flush() {
  std::vector<AssembledScan> out;
  for (auto it = scans_.begin(); it != scans_.end();) {
    if (it->second.end) {
      out.push_back(write(it->second));
      finish(it->first);
      it = scans_.erase(it);
    } else {
      ++it;
    }
  }
  return out;
}

AssembledScan ScanAssembler::write(State &s) {
  const ScanEventInfo &e = *s.end;
  AssembledScan a;
  a.source = s.source;
  a.scanId = s.scanId;
  a.partId = e.partId;
  a.tilesReceived = s.tiles.size();
  const auto dir = root_ / s.scanId;
  Result result;
  if (e.kind == ScanEventKind::Ended) {
    int64_t rows = 0, cols = 0;
    a.tilesExpected = expectedTiles(e, &rows, &cols); // at most kMaxScanTiles (onEnded)
    for (int64_t r = 0; r < rows; ++r)
      for (int c = 0; c < static_cast<int>(cols); ++c)
        if (!s.tiles.count({r, c})) a.missing.push_back(tileName(r, c));
    // Tiles outside the grid the end event announced (a peer's mistake) are never placed.
    std::vector<std::filesystem::path> inside;
    for (const auto &[index, path] : s.dirs)
      if (index.first < rows && index.second < cols) inside.push_back(path);
    a.complete = a.missing.empty();
    const uint64_t bytes = resultBytes(e);
    if (a.complete && bytes > maxScanBytes_) {
      // Every tile is here (in tiles/), but the whole rasters would not fit the memory this process may use.
      result.grid = e.grid;
      result.status = "failed";
      result.failure = fmt::format("too large to assemble: {}x{} cells, {} per-light planes{}: {} MiB of rasters, "
                                   "more than ici-sub's --max-scan-mib {}{}",
                                   e.grid.width, e.grid.height, e.lights.size(), e.normals ? ", normals" : "",
                                   (bytes + (1 << 20) - 1) >> 20, maxScanBytes_ >> 20,
                                   writeFiles_ ? fmt::format("; the {} tiles are in tiles/", a.tilesReceived) : "");
      a.status = "failed";
      a.tooLarge = true;
    } else if (a.complete) {
      std::vector<Light> lights;
      for (const auto &n : e.lights) lights.push_back({n, {0.0, 0.0, 1.0}});
      result = emptyResult(e.grid, lights, e.normals);
      if (writeFiles_) placeTileDirs(result, inside);
      result.summary = e.summary;
      a.status = "ok";
    } else {
      result.grid = e.grid;
      result.status = "failed";
      std::string list;
      for (size_t i = 0; i < a.missing.size() && i < 32; ++i) list += (i ? ", " : "") + a.missing[i];
      if (a.missing.size() > 32) list += fmt::format(", ... ({} more)", a.missing.size() - 32);
      result.failure = fmt::format("incomplete: {} of {} tiles received over DDS; missing {}", a.tilesReceived,
                                   a.tilesExpected, list);
      a.status = "failed";
    }
  } else {
    result.grid = e.grid;
    if (!(result.grid.pitchMm > 0)) result.grid.pitchMm = 1.0;
    result.status = "failed";
    result.failure = e.faultMessage;
    a.status = e.status.empty() ? "failed" : e.status;
  }
  if (writeFiles_) {
    std::filesystem::create_directories(dir);
    writeResult(dir, result);
    if (!e.scanJson.empty()) writeFileAtomic(dir / "scan.json", e.scanJson);
  }
  if (a.tooLarge) {
    a.line = fmt::format("scan {} part {} from {}: FAILED, {}", s.scanId, e.partId, s.source, result.failure);
  } else if (e.kind == ScanEventKind::Ended && a.complete) {
    a.line = fmt::format("scan {} part {} from {}: ok, {}/{} tiles{} -> {}", s.scanId, e.partId, s.source,
                         a.tilesReceived, a.tilesExpected, summaryText(e.summary), dir.string());
  } else if (e.kind == ScanEventKind::Ended) {
    a.line = fmt::format("scan {} part {} from {}: INCOMPLETE, {}/{} tiles ({} not published by the daemon); "
                         "missing: {}",
                         s.scanId, e.partId, s.source, a.tilesReceived, a.tilesExpected, e.tilesDropped,
                         result.failure.substr(result.failure.find("missing ") + 8));
  } else {
    a.line = fmt::format("scan {} part {} from {}: {} ({}): {}, {} tiles received", s.scanId, e.partId, s.source,
                         a.status, e.faultName, e.faultMessage, a.tilesReceived);
  }
  return a;
}

} // namespace ici
