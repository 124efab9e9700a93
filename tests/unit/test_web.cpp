// ici-web without sockets (tools/web/): its config, the LiveView fed through ici-sub's per-sample
// handler as ici-web feeds it (samples built by tests/fuzz/sub_samples.h), the live stream's events,
// the recent scans on disk, and the Prometheus text. The HTTP side and the browser are the
// integration cases web.browser and web.bad-input (tests/integration/web_case.sh).

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "config/schema.h"
#include "tests/fuzz/sub_samples.h"
#include "tests/unit/temp_dir.h"
#include "tools/sub/sample_handler.h"
#include "tools/web/live_view.h"
#include "tools/web/metrics.h"
#include "tools/web/web_config.h"

namespace {

using namespace ici::subfuzz;
using ici::web::LiveView;
using ici::web::Message;
using ici::web::WebConfig;

std::string loadError(const std::string &yaml, const std::vector<std::string> &overrides = {}) {
  ici::test::TempDir d("web_config");
  const auto f = d.path() / "ici-web.yaml";
  { std::ofstream(f) << yaml; }
  try {
    ici::web::loadWebConfig(f.string(), overrides);
  } catch (const ici::config::ConfigError &e) {
    return e.what();
  }
  return "";
}

TEST(WebConfig, DefaultsListenOnLoopbackAndTheShippedFileSaysTheSame) {
  const WebConfig c = ici::web::loadWebConfig(std::nullopt, {});
  EXPECT_EQ(c.bind, "127.0.0.1");
  EXPECT_EQ(c.port, 8080);
  const WebConfig shipped = ici::web::loadWebConfig(std::string(ICI_SOURCE_DIR) + "/config/ici-web.yaml", {});
  EXPECT_EQ(shipped.bind, c.bind);
  EXPECT_EQ(shipped.port, c.port);
  EXPECT_EQ(shipped.maxClients, c.maxClients);
  EXPECT_EQ(shipped.clientDeadlineS, c.clientDeadlineS);
  EXPECT_EQ(shipped.recentScans, c.recentScans);
  EXPECT_EQ(shipped.maxTilePx, c.maxTilePx);
  EXPECT_EQ(shipped.maxLiveTiles, c.maxLiveTiles);
  EXPECT_EQ(ici::web::loadWebConfig(std::nullopt, {"port=9090", "bind=::1"}).port, 9090);
}

TEST(WebConfig, BadKeysTypesAndValuesAreRefusedWithTheLineAndTheKey) {
  EXPECT_NE(loadError("port: 8080\nlisten: 1\n").find(":2"), std::string::npos);
  EXPECT_NE(loadError("port: 8080\nlisten: 1\n").find("listen"), std::string::npos);
  EXPECT_NE(loadError("port: 0\n").find("port"), std::string::npos);
  EXPECT_NE(loadError("max_clients: many\n").find("max_clients"), std::string::npos);
  EXPECT_NE(loadError("dds:\n  domian: 3\n").find("dds.domian"), std::string::npos);
  EXPECT_NE(loadError("bind: localhost\n").find("bind: 'localhost' is not a numeric"), std::string::npos);
  EXPECT_NE(loadError("", {"client_deadline_s=0"}).find("client_deadline_s"), std::string::npos);
  EXPECT_EQ(loadError("bind: 0.0.0.0\n"), "") << "all interfaces when asked for";
}

TEST(WebConfig, ReferenceInDocsMatchesTheSchema) {
  WebConfig c;
  ici::config::Schema s;
  ici::web::declareWebConfig(s, &c);
  std::ifstream in(std::string(ICI_SOURCE_DIR) + "/docs/web.md");
  ASSERT_TRUE(in) << "docs/web.md missing";
  std::stringstream doc;
  doc << in.rdbuf();
  EXPECT_NE(doc.str().find(s.reference()), std::string::npos)
      << "docs/web.md is out of date; paste the output of build/bin/ici-web --print-config-reference";
}

std::vector<uint8_t> unbase64(const std::string &s) {
  std::vector<uint8_t> out;
  uint32_t v = 0;
  int bits = 0;
  for (const char c : s) {
    const char *a = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    const char *p = std::strchr(a, c);
    if (c == '=' || !p) break;
    v = (v << 6) | static_cast<uint32_t>(p - a);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(static_cast<uint8_t>(v >> bits));
    }
  }
  return out;
}

// The value of "key":"..." in a one-line JSON object (the events' data).
std::string field(const std::string &json, const std::string &key) {
  const std::string k = "\"" + key + "\":";
  const size_t at = json.find(k);
  if (at == std::string::npos) return "";
  size_t b = at + k.size(), e = b;
  if (json[b] == '"')
    e = json.find('"', ++b);
  else
    e = json.find_first_of(",}", b);
  return json.substr(b, e - b);
}

struct Fixture {
  explicit Fixture(WebConfig c, bool write = false) : dir("web_view"), view(c, dir.path()) {
    ici::SubOptions o;
    o.out = dir.path();
    o.write = write;
    o.graceS = 1.0;
    o.observer = &view;
    handler = std::make_unique<ici::SubSampleHandler>(o, out, err);
  }
  // A whole scan of gridW x gridH cells in tiles of `side`, as the daemon publishes it.
  void scan(const std::string &id, int side, int gridW, int gridH) {
    auto start = makeEvent(icid_v1_SCAN_STARTED, "cam1", id, side, gridW, gridH, 0);
    handler->onScanEvent(start.s, now);
    for (int r = 0; r * side < gridH; ++r)
      for (int c = 0; c * side < gridW; ++c) {
        TileSample t = makeTile("cam1", id, r, c, side, gridW, gridH, 0, false, false);
        t.s.publish_time_ns = 1'000'000'000;
        handler->onTile(t.s, 1'010'000'000, now);
      }
    auto end = makeEvent(icid_v1_SCAN_ENDED, "cam1", id, side, gridW, gridH, 0);
    handler->onScanEvent(end.s, now);
    now += 5'000'000'000;
    handler->poll(now);
  }
  ici::test::TempDir dir;
  LiveView view;
  std::ostringstream out, err;
  std::unique_ptr<ici::SubSampleHandler> handler;
  int64_t now = 1'000'000'000;
};

std::vector<std::string> events(const std::vector<Message> &ms) {
  std::vector<std::string> names;
  for (const auto &m : ms) names.push_back(m->substr(7, m->find('\n') - 7));
  return names;
}

TEST(LiveView, ALateBrowserGetsTheLatestScanWithItsTilesDecimatedToEveryStepthCell) {
  WebConfig c;
  c.maxTilePx = 3; // tiles of 6 cells are sent as every 2nd cell
  Fixture f(c);
  f.scan("20260101T000000Z-0001", 6, 10, 8);
  std::vector<Message> snap;
  uint64_t cursor = 0;
  f.view.snapshot(snap, cursor);
  const std::vector<std::string> want = {"reset", "status", "scans", "scan", "tile",
                                         "tile",  "tile",   "tile",  "end",  "live"};
  EXPECT_EQ(events(snap), want);
  // Tile (1, 1): 4 x 2 cells at the grid's corner; makeTile's heights are 0.01·i, NaN at i = 0.
  const std::string data = snap[7]->substr(snap[7]->find("data: ") + 6);
  EXPECT_EQ(field(data, "row"), "1");
  EXPECT_EQ(field(data, "col"), "1");
  EXPECT_EQ(field(data, "step"), "2");
  EXPECT_EQ(field(data, "cols"), "4");
  EXPECT_EQ(field(data, "rows"), "2");
  ASSERT_EQ(field(data, "w"), "2");
  ASSERT_EQ(field(data, "h"), "1");
  const std::vector<uint8_t> h = unbase64(field(data, "height"));
  ASSERT_EQ(h.size(), 2 * sizeof(float));
  float v[2];
  std::memcpy(v, h.data(), sizeof v);
  TileSample ref = makeTile("cam1", "x", 1, 1, 6, 10, 8, 0, false, false);
  for (int q = 0; q < 2; ++q) {
    const float r = ref.height[static_cast<size_t>(q) * 2];
    if (std::isnan(r))
      EXPECT_TRUE(std::isnan(v[q]));
    else
      EXPECT_EQ(v[q], r) << "cell " << q;
  }
  EXPECT_EQ(unbase64(field(data, "confidence")).size(), 2u);
  EXPECT_NE(snap[8]->find("\"status\":\"ok\""), std::string::npos);
  // Nothing new: next() waits and returns true with nothing; a new scan arrives as its events.
  std::vector<Message> more;
  EXPECT_TRUE(f.view.next(cursor, more, std::chrono::milliseconds(1)));
  EXPECT_TRUE(more.empty());
  f.scan("20260101T000000Z-0002", 6, 6, 6);
  EXPECT_TRUE(f.view.next(cursor, more, std::chrono::milliseconds(1)));
  const std::vector<std::string> second = {"scan", "tile", "end", "scans"};
  EXPECT_EQ(events(more), second);
}

TEST(LiveView, AStreamThatFallsBehindTheWindowIsToldToStartOver) {
  WebConfig c;
  Fixture f(c);
  std::vector<Message> snap, more;
  uint64_t cursor = 0;
  f.view.snapshot(snap, cursor);
  // More tiles than the window holds, none read.
  for (int i = 0; i < static_cast<int>(LiveView::kWindowEvents) + 8; ++i) {
    TileSample t = makeTile("cam1", "20260101T000000Z-0003", i, 0, 2, 2, 2 * (i + 1), 0, false, false);
    f.handler->onTile(t.s, 0, f.now);
  }
  EXPECT_FALSE(f.view.next(cursor, more, std::chrono::milliseconds(1)));
  snap.clear();
  f.view.snapshot(snap, cursor);
  EXPECT_EQ(events(snap).front(), "reset");
  f.view.stop();
  EXPECT_FALSE(f.view.next(cursor, more, std::chrono::milliseconds(1))) << "stopped";
}

TEST(LiveView, KeepsOnlyRecentScansOnDiskAndCountsWhatTheMetricsSay) {
  WebConfig c;
  c.recentScans = 2;
  Fixture f(c, true);
  for (const char *id : {"20260101T000000Z-0001", "20260101T000000Z-0002", "20260101T000000Z-0003"})
    f.scan(id, 4, 8, 4);
  EXPECT_FALSE(std::filesystem::exists(f.dir.path() / "20260101T000000Z-0001"));
  EXPECT_TRUE(std::filesystem::exists(f.dir.path() / "20260101T000000Z-0002" / "height.tiff"));
  EXPECT_TRUE(std::filesystem::exists(f.dir.path() / "20260101T000000Z-0003" / "height.tiff"));
  const std::string scans = f.view.scansJson();
  EXPECT_LT(scans.find("Z-0003"), scans.find("Z-0002")) << "newest first: " << scans;
  EXPECT_EQ(scans.find("Z-0001"), std::string::npos);
  ASSERT_TRUE(f.view.recentScan("20260101T000000Z-0003"));
  EXPECT_TRUE(f.view.recentScan("20260101T000000Z-0003")->complete);
  EXPECT_FALSE(f.view.recentScan("20260101T000000Z-0001"));

  // A bad tile is refused by the handler's checks and counted.
  TileSample bad = makeTile("cam1", "../etc", 0, 0, 4, 4, 4, 0, false, false);
  f.handler->onTile(bad.s, 0, f.now);
  // A second ici-web on the same directory adopts the two scans and deletes nothing more.
  LiveView again(c, f.dir.path());
  EXPECT_TRUE(again.recentScan("20260101T000000Z-0002"));

  const std::string m = f.view.metricsText();
  EXPECT_NE(m.find("icid_scans_total{source=\"cam1\",status=\"ok\",verdict=\"none\"} 3\n"), std::string::npos) << m;
  EXPECT_NE(m.find("icid_frames_total{source=\"cam1\"} 192\n"), std::string::npos);
  EXPECT_NE(m.find("ici_web_tiles_received_total{source=\"cam1\"} 6\n"), std::string::npos);
  EXPECT_NE(m.find("ici_web_samples_rejected_total 1\n"), std::string::npos);
  // 6 tiles received 10 ms after their publication: all in the 0.01 s bucket and above.
  EXPECT_NE(m.find("ici_web_tile_latency_seconds_bucket{le=\"0.005\"} 0\n"), std::string::npos);
  EXPECT_NE(m.find("ici_web_tile_latency_seconds_bucket{le=\"0.02\"} 6\n"), std::string::npos);
  EXPECT_NE(m.find("ici_web_tile_latency_seconds_count 6\n"), std::string::npos);
  EXPECT_NE(m.find("# TYPE icid_scan_duration_seconds histogram\n"), std::string::npos);
}

TEST(Metrics, HistogramBucketsAreCumulativeAndLabelsEscaped) {
  ici::web::Histogram h({1, 2});
  for (const double v : {0.5, 1.0, 1.5, 3.0}) h.observe(v);
  std::string out;
  h.write(out, "x", ici::web::labelText("a", "q\"\\\n"));
  EXPECT_EQ(out, "x_bucket{a=\"q\\\"\\\\\\n\",le=\"1\"} 2\n"
                 "x_bucket{a=\"q\\\"\\\\\\n\",le=\"2\"} 3\n"
                 "x_bucket{a=\"q\\\"\\\\\\n\",le=\"+Inf\"} 4\n"
                 "x_sum{a=\"q\\\"\\\\\\n\"} 6\n"
                 "x_count{a=\"q\\\"\\\\\\n\"} 4\n");
}

} // namespace
