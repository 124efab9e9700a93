#pragma once
// Samples of icid's DDS topics built in memory and serialized as a Cyclone writer sends them, for
// fuzz_sub's input format (tests/fuzz/fuzz_sub.cpp, docs/fuzzing.md): its seed corpus
// (make_sub_corpus.cpp) and the unit tests (tests/unit/test_sub_samples.cpp) use the same builders.
//
// fuzz_sub input: records, each [topic byte][payload length, u32 little-endian][payload]; topic % 3:
// 0 icid/v1/Tile, 1 icid/v1/ScanEvent, 2 icid/v1/Health; a length past the end takes what is left.

#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "drivers/dds/cdr_sample.h"
#include "icid/v1/health.h"
#include "icid/v1/scan_event.h"
#include "icid/v1/tile.h"

namespace ici::subfuzz {

enum Topic : uint8_t { kTile = 0, kScanEvent = 1, kHealth = 2 };

inline void copyText(char *dst, size_t cap, const std::string &s) {
  std::memset(dst, 0, cap);
  std::memcpy(dst, s.data(), std::min(s.size(), cap - 1));
}

template <class T, class Seq> void point(Seq &seq, std::vector<T> &v) {
  seq._maximum = seq._length = static_cast<uint32_t>(v.size());
  seq._buffer = v.empty() ? nullptr : v.data();
  seq._release = false;
}

// A tile and the storage its sequences point into.
struct TileSample {
  icid_v1_Tile s{};
  std::vector<float> height, confidence, normals;
  std::vector<uint8_t> texture;
  std::vector<icid_v1_LightPlanes> lights;
  std::vector<std::vector<float>> lightHeight, lightConf;
};

// Tile (row, col) of a scan whose grid is gridW x gridH cells at 0.02 mm, tiles of `side` cells.
inline TileSample makeTile(const std::string &source, const std::string &scanId, int64_t row, int col, int side,
                           int gridW, int gridH, int nLights, bool texture, bool normals) {
  TileSample t;
  copyText(t.s.source, sizeof t.s.source, source);
  copyText(t.s.scan_id, sizeof t.s.scan_id, scanId);
  t.s.part_id = 7;
  t.s.tile_row = row;
  t.s.tile_col = col;
  t.s.tile_side = static_cast<uint32_t>(side);
  const int w = std::min(side, gridW - col * side), h = std::min(side, gridH - static_cast<int>(row) * side);
  t.s.grid = {col * side * 0.02, static_cast<double>(row) * side * 0.02, 0.02, static_cast<uint32_t>(w),
              static_cast<uint32_t>(h)};
  const size_t cells = static_cast<size_t>(w) * h;
  for (size_t i = 0; i < cells; ++i) {
    t.height.push_back(0.01f * static_cast<float>(i));
    t.confidence.push_back(i % 5 == 0 ? 0.0f : 0.5f);
  }
  if (!t.height.empty()) t.height[0] = NAN;
  if (texture) t.texture.assign(cells, 128);
  if (normals)
    for (size_t i = 0; i < cells; ++i) t.normals.insert(t.normals.end(), {0.0f, 0.0f, 1.0f});
  t.lights.resize(static_cast<size_t>(nLights));
  t.lightHeight.assign(static_cast<size_t>(nLights), t.height);
  t.lightConf.assign(static_cast<size_t>(nLights), t.confidence);
  for (int l = 0; l < nLights; ++l) {
    copyText(t.lights[l].name, sizeof t.lights[l].name, "L" + std::to_string(l));
    point(t.lights[l].height, t.lightHeight[l]);
    point(t.lights[l].confidence, t.lightConf[l]);
  }
  point(t.s.height, t.height);
  point(t.s.confidence, t.confidence);
  point(t.s.texture, t.texture);
  point(t.s.normals, t.normals);
  point(t.s.lights, t.lights);
  t.s.first_frame = {10, 1000, 2000, 0.5};
  t.s.last_frame = {20, 3000, 4000, 1.5};
  t.s.publish_time_ns = 1'700'000'000'000'000'000;
  return t;
}

struct EventSample {
  icid_v1_ScanEvent s{};
  std::vector<std::array<char, 65>> lights;
  std::vector<icid_v1_KeyValue> summary;
  std::string scanJson;
};

inline EventSample makeEvent(icid_v1_ScanEventKind kind, const std::string &source, const std::string &scanId,
                             int side, int gridW, int gridH, int nLights) {
  EventSample e;
  copyText(e.s.source, sizeof e.s.source, source);
  e.s.kind = kind;
  copyText(e.s.scan_id, sizeof e.s.scan_id, scanId);
  e.s.part_id = 7;
  e.s.time_ns = 1'700'000'001'000'000'000;
  e.s.started_at_ns = 1'700'000'000'000'000'000;
  copyText(e.s.status, sizeof e.s.status,
           kind == icid_v1_SCAN_STARTED ? "scanning" : kind == icid_v1_SCAN_ENDED ? "ok" : "failed");
  if (kind == icid_v1_SCAN_FAILED) {
    e.s.fault_code = 1;
    copyText(e.s.fault_name, sizeof e.s.fault_name, "camera_lost");
    copyText(e.s.fault_message, sizeof e.s.fault_message, "camera: no frame for 2000 ms");
  }
  e.s.verdict = kind == icid_v1_SCAN_FAILED ? icid_v1_VERDICT_FAIL : icid_v1_VERDICT_NONE;
  e.s.grid = {0.0, 0.0, 0.02, static_cast<uint32_t>(gridW), static_cast<uint32_t>(gridH)};
  e.s.tile_side = static_cast<uint32_t>(side);
  e.s.frames_acquired = 64;
  e.s.frames_dropped = 0;
  const uint64_t tiles = side > 0 ? static_cast<uint64_t>((gridW + side - 1) / side) * ((gridH + side - 1) / side) : 0;
  e.s.tiles_written = e.s.tiles_published = kind == icid_v1_SCAN_STARTED ? 0 : tiles;
  e.lights.resize(static_cast<size_t>(nLights));
  for (int l = 0; l < nLights; ++l) copyText(e.lights[l].data(), 65, "L" + std::to_string(l));
  e.s.lights._maximum = e.s.lights._length = static_cast<uint32_t>(nLights);
  e.s.lights._buffer = nLights ? reinterpret_cast<char (*)[65]>(e.lights.data()) : nullptr;
  e.s.normals = true;
  if (kind != icid_v1_SCAN_STARTED) {
    e.summary.resize(2);
    copyText(e.summary[0].key, 65, "coverage");
    copyText(e.summary[0].value, 257, "0.75");
    copyText(e.summary[1].key, 65, "mean_confidence");
    copyText(e.summary[1].value, 257, "0.5");
  }
  point(e.s.summary, e.summary);
  e.scanJson = kind == icid_v1_SCAN_STARTED ? "" : "{\"scan_id\":\"" + scanId + "\",\"status\":\"ok\"}\n";
  e.s.scan_json = e.scanJson.data();
  return e;
}

inline icid_v1_Health makeHealth(const std::string &source, const std::string &state) {
  icid_v1_Health h{};
  copyText(h.source, sizeof h.source, source);
  copyText(h.state, sizeof h.state, state);
  h.scans_completed = 3;
  copyText(h.scan_id, sizeof h.scan_id, "20260101T000000Z-0003");
  h.dds_tile_readers = 1;
  return h;
}

inline void appendRecord(std::vector<uint8_t> &out, Topic topic, const std::vector<uint8_t> &payload) {
  out.push_back(topic);
  const auto n = static_cast<uint32_t>(payload.size());
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<uint8_t>(n >> (8 * i)));
  out.insert(out.end(), payload.begin(), payload.end());
}

// The three types' (de)serializers.
struct Types {
  dds::CdrType tile{icid_v1_Tile_desc}, event{icid_v1_ScanEvent_desc}, health{icid_v1_Health_desc};
};

// A whole scan as fuzz_sub input: start, every tile of a gridW x gridH grid (tiles of `side`; `skip`
// tiles left out from the end), end event, a health sample.
inline std::vector<uint8_t> scanRecords(const Types &t, const std::string &scanId, int side, int gridW, int gridH,
                                        int nLights, int skip = 0) {
  std::vector<uint8_t> out;
  EventSample start = makeEvent(icid_v1_SCAN_STARTED, "cam1", scanId, side, gridW, gridH, nLights);
  appendRecord(out, kScanEvent, t.event.encode(&start.s));
  const int rows = (gridH + side - 1) / side, cols = (gridW + side - 1) / side;
  int left = rows * cols - skip;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      if (left-- > 0) {
        TileSample ts = makeTile("cam1", scanId, r, c, side, gridW, gridH, nLights, (r + c) % 2 == 0, c == 0);
        appendRecord(out, kTile, t.tile.encode(&ts.s));
      }
  EventSample end = makeEvent(icid_v1_SCAN_ENDED, "cam1", scanId, side, gridW, gridH, nLights);
  appendRecord(out, kScanEvent, t.event.encode(&end.s));
  icid_v1_Health h = makeHealth("cam1", "idle");
  appendRecord(out, kHealth, t.health.encode(&h));
  return out;
}

} // namespace ici::subfuzz
