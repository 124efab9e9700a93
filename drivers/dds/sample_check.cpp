#include "drivers/dds/sample_check.h"

#include <cmath>
#include <cstring>

#include <fmt/format.h>

#include "core/io/result_io.h"

namespace ici::dds {

namespace {

std::string checkGrid(const icid_v1_GridSpec &g, const char *what, bool allowEmpty) {
  if (!std::isfinite(g.origin_x_mm) || !std::isfinite(g.origin_y_mm))
    return fmt::format("{}.origin: ({}, {}) (expected finite mm)", what, g.origin_x_mm, g.origin_y_mm);
  if (!(std::isfinite(g.pitch_mm) && g.pitch_mm > 0))
    return fmt::format("{}.pitch_mm: {} (expected a finite number > 0)", what, g.pitch_mm);
  const uint32_t lo = allowEmpty ? 0 : 1;
  if (g.width < lo || g.height < lo || g.width > static_cast<uint32_t>(kMaxGridSide) ||
      g.height > static_cast<uint32_t>(kMaxGridSide))
    return fmt::format("{}: {}x{} cells (expected {}..{} per side)", what, g.width, g.height, lo, kMaxGridSide);
  return "";
}

// The C mapping of a bounded string is char[N + 1]; a peer's sample is decoded into it terminated.
std::string_view text(const char *s, size_t cap) { return {s, strnlen(s, cap)}; }

} // namespace

bool plainName(std::string_view s) {
  if (s.empty() || s.size() > 64 || s.front() == '.') return false;
  for (char c : s) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
                    c == '-' || c == '.';
    if (!ok) return false;
  }
  return true;
}

std::string checkTile(const icid_v1_Tile &s) {
  const auto scan = text(s.scan_id, sizeof s.scan_id);
  if (!plainName(scan)) return fmt::format("scan_id: '{}' (expected 1..64 of A-Z a-z 0-9 _ - ., not starting with .)", scan);
  if (s.tile_row < 0 || s.tile_row >= kMaxTileIndex || s.tile_col < 0 || s.tile_col >= kMaxTileIndex)
    return fmt::format("tile {}, {}: out of range (expected 0..{})", s.tile_row, s.tile_col, kMaxTileIndex - 1);
  if (s.tile_side < 1 || s.tile_side > kMaxTileSide)
    return fmt::format("tile_side: {} (expected 1..{})", s.tile_side, kMaxTileSide);
  if (auto e = checkGrid(s.grid, "grid", false); !e.empty()) return e;
  if (s.grid.width > s.tile_side || s.grid.height > s.tile_side)
    return fmt::format("grid: {}x{} cells exceeds tile_side {}", s.grid.width, s.grid.height, s.tile_side);
  const uint64_t cells = static_cast<uint64_t>(s.grid.width) * s.grid.height;
  auto len = [&](const char *name, uint32_t got, uint64_t want, bool optional) -> std::string {
    if (got == want || (optional && got == 0)) return "";
    return fmt::format("{}: {} values for a {}x{} tile (expected {}{})", name, got, s.grid.width, s.grid.height,
                       want, optional ? " or 0" : "");
  };
  if (auto e = len("height", s.height._length, cells, false); !e.empty()) return e;
  if (auto e = len("confidence", s.confidence._length, cells, false); !e.empty()) return e;
  if (auto e = len("texture", s.texture._length, cells, true); !e.empty()) return e;
  if (auto e = len("normals", s.normals._length, 3 * cells, true); !e.empty()) return e;
  if (s.lights._length > 8) return fmt::format("lights: {} entries (expected at most 8)", s.lights._length);
  for (uint32_t l = 0; l < s.lights._length; ++l) {
    const icid_v1_LightPlanes &lp = s.lights._buffer[l];
    const auto name = text(lp.name, sizeof lp.name);
    if (!plainName(name)) return fmt::format("lights[{}].name: '{}' (expected a plain name)", l, name);
    if (auto e = len(fmt::format("lights[{}].height", l).c_str(), lp.height._length, cells, false); !e.empty()) return e;
    if (auto e = len(fmt::format("lights[{}].confidence", l).c_str(), lp.confidence._length, cells, false); !e.empty())
      return e;
  }
  return "";
}

std::string checkScanEvent(const icid_v1_ScanEvent &s) {
  const auto scan = text(s.scan_id, sizeof s.scan_id);
  if (!plainName(scan)) return fmt::format("scan_id: '{}' (expected a plain name)", scan);
  // The raw value: loading an enum outside its enumerators' range is undefined (Cyclone's normalize
  // refuses such a value on the wire, but a sample need not come from the wire).
  static_assert(sizeof s.kind == sizeof(int32_t));
  int32_t kind = 0;
  std::memcpy(&kind, &s.kind, sizeof kind);
  if (kind != icid_v1_SCAN_STARTED && kind != icid_v1_SCAN_ENDED && kind != icid_v1_SCAN_FAILED)
    return fmt::format("kind: {} (expected 0..2)", kind);
  if (s.kind == icid_v1_SCAN_STARTED) return "";
  if (auto e = checkGrid(s.grid, "grid", true); !e.empty()) return e;
  if (s.kind == icid_v1_SCAN_ENDED && (s.tile_side < 1 || s.tile_side > kMaxTileSide))
    return fmt::format("tile_side: {} (expected 1..{})", s.tile_side, kMaxTileSide);
  if (s.kind == icid_v1_SCAN_ENDED) {
    const uint64_t side = s.tile_side, rows = (s.grid.height + side - 1) / side, cols = (s.grid.width + side - 1) / side;
    if (rows * cols > kMaxScanTiles)
      return fmt::format("grid: {}x{} cells in tiles of {}: {} tiles (expected at most {})", s.grid.width,
                         s.grid.height, s.tile_side, rows * cols, kMaxScanTiles);
  }
  if (s.lights._length > 8) return fmt::format("lights: {} names (expected at most 8)", s.lights._length);
  for (uint32_t l = 0; l < s.lights._length; ++l) {
    const auto name = text(s.lights._buffer[l], 65);
    if (!plainName(name)) return fmt::format("lights[{}]: '{}' (expected a plain name)", l, name);
  }
  return "";
}

Grid gridOf(const icid_v1_GridSpec &g) {
  Grid r;
  r.x0Mm = g.origin_x_mm;
  r.y0Mm = g.origin_y_mm;
  r.pitchMm = g.pitch_mm;
  r.width = static_cast<int>(g.width);
  r.height = static_cast<int>(g.height);
  return r;
}

Tile tileView(const icid_v1_Tile &s) {
  Tile t;
  t.tileRow = s.tile_row;
  t.tileCol = s.tile_col;
  t.grid = gridOf(s.grid);
  const int w = t.grid.width, h = t.grid.height;
  t.height = cv::Mat(h, w, CV_32F, s.height._buffer);
  t.confidence = cv::Mat(h, w, CV_32F, s.confidence._buffer);
  if (s.texture._length) t.texture = cv::Mat(h, w, CV_8U, s.texture._buffer);
  if (s.normals._length) t.normals = cv::Mat(h, w, CV_32FC3, s.normals._buffer);
  for (uint32_t l = 0; l < s.lights._length; ++l) {
    t.lightHeight.emplace_back(h, w, CV_32F, s.lights._buffer[l].height._buffer);
    t.lightConf.emplace_back(h, w, CV_32F, s.lights._buffer[l].confidence._buffer);
  }
  return t;
}

std::vector<std::string> lightNames(const icid_v1_Tile &s) {
  std::vector<std::string> out;
  for (uint32_t l = 0; l < s.lights._length; ++l)
    out.emplace_back(text(s.lights._buffer[l].name, sizeof s.lights._buffer[l].name));
  return out;
}

ScanEventInfo scanEventOf(const icid_v1_ScanEvent &s) {
  ScanEventInfo e;
  e.kind = s.kind == icid_v1_SCAN_STARTED ? ScanEventKind::Started
           : s.kind == icid_v1_SCAN_ENDED ? ScanEventKind::Ended
                                          : ScanEventKind::Failed;
  e.scanId = std::string(text(s.scan_id, sizeof s.scan_id));
  e.partId = s.part_id;
  e.timeNs = s.time_ns;
  e.startedAtNs = s.started_at_ns;
  e.status = std::string(text(s.status, sizeof s.status));
  e.faultCode = s.fault_code;
  e.faultName = std::string(text(s.fault_name, sizeof s.fault_name));
  e.faultMessage = std::string(text(s.fault_message, sizeof s.fault_message));
  e.verdict = s.verdict == icid_v1_VERDICT_PASS ? VerdictResult::Pass
              : s.verdict == icid_v1_VERDICT_FAIL ? VerdictResult::Fail
                                                  : VerdictResult::None;
  e.verdictReason = std::string(text(s.verdict_reason, sizeof s.verdict_reason));
  e.grid = gridOf(s.grid);
  e.tileSide = static_cast<int>(s.tile_side);
  e.framesAcquired = s.frames_acquired;
  e.framesDropped = s.frames_dropped;
  e.tilesWritten = s.tiles_written;
  e.tilesPublished = s.tiles_published;
  e.tilesDropped = s.tiles_dropped;
  for (uint32_t l = 0; l < s.lights._length; ++l) e.lights.emplace_back(text(s.lights._buffer[l], 65));
  e.normals = s.normals;
  for (uint32_t i = 0; i < s.summary._length; ++i) {
    const icid_v1_KeyValue &kv = s.summary._buffer[i];
    e.summary[std::string(text(kv.key, sizeof kv.key))] = std::string(text(kv.value, sizeof kv.value));
  }
  e.scanJson = s.scan_json ? s.scan_json : "";
  return e;
}

} // namespace ici::dds
