// drivers/encoder: the sample ring, counter unwrapping, config keys, the simulated twin, and the Modbus
// client against a pymodbus stage controller (tests/support/stage_server.py) whose true trace the
// interpolated positions are compared with. Sockets on 127.0.0.1 only (the ctest namespace).

#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "drivers/camera/sim_camera.h"
#include "drivers/encoder/encoder_config.h"
#include "drivers/encoder/modbus_encoder.h"
#include "core/clock.h"
#include "drivers/encoder/sample_ring.h"
#include "drivers/encoder/sim_encoder.h"
#include "tests/support/child_process.h"
#include "tests/unit/temp_dir.h"

namespace ici {
namespace {

using namespace std::chrono_literals;

constexpr int64_t kMs = 1'000'000;

// Waits up to `limit` for pred(); true when it held.
template <class Pred> bool waitFor(Pred pred, std::chrono::milliseconds limit) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (!pred()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(1ms);
  }
  return true;
}

TEST(CounterUnwrapper, OverflowBothWaysStaysContinuous) {
  CounterUnwrapper u;
  EXPECT_EQ(u.update(0x7FFFFFF0u), 0x7FFFFFF0);
  EXPECT_EQ(u.update(0x80000010u), int64_t{0x80000010}); // +32 across the int32 limit
  EXPECT_EQ(u.update(0x80000000u), int64_t{0x80000000});
  EXPECT_EQ(u.update(0x7FFFFFFFu), int64_t{0x7FFFFFFF}); // and back
  CounterUnwrapper d;
  EXPECT_EQ(d.update(5u), 5);
  EXPECT_EQ(d.update(0xFFFFFFFBu), -5); // through zero downward
  EXPECT_EQ(d.update(0x80000001u), -int64_t{0x7FFFFFFF});
  EXPECT_EQ(d.update(0x7FFFFFF0u), -int64_t{0x80000010}); // past int32 min
}

TEST(EncoderSampleRing, InterpolatesExtrapolatesAndRefuses) {
  EncoderSampleRing r(8);
  EXPECT_EQ(r.capacity(), 8u);
  EXPECT_FALSE(r.positionAt(0, 10 * kMs, 5 * kMs));
  for (int i = 0; i < 6; ++i) r.push(i * kMs, i * 0.1); // 100 mm/s
  EXPECT_NEAR(*r.positionAt(int64_t{2500000}, 10 * kMs, 5 * kMs), 0.25, 1e-12);
  EXPECT_NEAR(*r.positionAt(0, 10 * kMs, 5 * kMs), 0.0, 1e-12);
  EXPECT_NEAR(*r.positionAt(8 * kMs, 10 * kMs, 5 * kMs), 0.8, 1e-12); // 3 ms past the newest
  EXPECT_FALSE(r.positionAt(11 * kMs, 10 * kMs, 5 * kMs));             // 6 ms past: refused
  EXPECT_FALSE(r.positionAt(-1, 10 * kMs, 5 * kMs));                   // before the first
  r.push(40 * kMs, 4.0);                                               // after an outage
  EXPECT_FALSE(r.positionAt(20 * kMs, 10 * kMs, 5 * kMs));             // inside the gap
  EXPECT_FALSE(r.positionAt(41 * kMs, 10 * kMs, 5 * kMs));             // extrapolating over it
  for (int i = 41; i < 60; ++i) r.push(i * kMs, i * 0.1);
  EXPECT_FALSE(r.positionAt(41 * kMs, 10 * kMs, 5 * kMs)); // overwritten: too old
  EXPECT_NEAR(*r.positionAt(int64_t{57500000}, 10 * kMs, 5 * kMs), 5.75, 1e-12);
}

// Readers racing a lapping writer never see a wrong position: exact or nothing (run under TSan too).
TEST(EncoderSampleRing, ConcurrentReadersSeeExactOrNothing) {
  EncoderSampleRing r(64);
  std::atomic<bool> done{false};
  std::atomic<uint64_t> wrong{0}, answered{0};
  std::vector<std::thread> readers;
  for (int k = 0; k < 2; ++k)
    readers.emplace_back([&] {
      uint64_t i = 0;
      while (!done.load(std::memory_order_relaxed)) {
        const uint64_t n = r.count();
        if (n < 2) continue;
        const int64_t t = static_cast<int64_t>((n - 1 - (i++ % 80)) * 1000 + 500); // some lapped
        if (const auto p = r.positionAt(t, 2000, 1000)) {
          answered.fetch_add(1, std::memory_order_relaxed);
          if (std::abs(*p - static_cast<double>(t) * 1e-3) > 1e-9) wrong.fetch_add(1, std::memory_order_relaxed);
        }
      }
    });
  // At least 300000 samples, and on until the readers have answered often (they may start late).
  for (int64_t i = 0; i < 300000 || (answered.load(std::memory_order_relaxed) < 1000 && i < 200'000'000); ++i)
    r.push(i * 1000, static_cast<double>(i)); // 1 mm per µs-step
  done = true;
  for (auto &t : readers) t.join();
  EXPECT_EQ(wrong.load(), 0u);
  EXPECT_GT(answered.load(), 0u);
}

TEST(EncoderConfig, KeysDefaultsAndValidation) {
  EncoderConfig c;
  config::Schema s;
  declareEncoderConfig(s, &c);
  for (const char *key : {"host", "port", "unit", "table", "address", "counts_per_mm", "poll_hz", "sign", "stale_ms",
                          "fallback", "max_round_trip_us"}) {
    const std::string full = std::string("transport.encoder.") + key;
    EXPECT_TRUE(std::any_of(s.fields().begin(), s.fields().end(), [&](const auto &f) { return f.key == full; }))
        << full;
  }
  s.load(config::parseYaml("transport: {encoder: {host: 10.0.0.5, port: 5020, unit: 3, table: input, address: 100, "
                           "counts_per_mm: 2000, poll_hz: 2000, sign: -1, stale_ms: 20, fallback: nominal}}",
                           "t.yaml"),
         "t.yaml");
  EXPECT_EQ(c.host, "10.0.0.5");
  EXPECT_EQ(c.port, 5020);
  EXPECT_EQ(c.unit, 3);
  EXPECT_EQ(c.table, "input");
  EXPECT_EQ(c.address, 100);
  EXPECT_EQ(c.countsPerMm, 2000);
  EXPECT_EQ(c.sign, -1);
  EXPECT_EQ(c.staleMs, 20);
  EXPECT_EQ(c.fallback, "nominal");
  EXPECT_NO_THROW(validateEncoderConfig(c));

  auto rejects = [](const std::string &yaml) {
    EncoderConfig e;
    config::Schema sc;
    declareEncoderConfig(sc, &e);
    try {
      sc.load(config::parseYaml(yaml, "t.yaml"), "t.yaml");
      validateEncoderConfig(e);
    } catch (const config::ConfigError &) {
      return true;
    }
    return false;
  };
  EXPECT_TRUE(rejects("transport: {encoder: {poll_hz: 100}}"));
  EXPECT_TRUE(rejects("transport: {encoder: {sign: 0}}"));
  EXPECT_TRUE(rejects("transport: {encoder: {table: coils}}"));
  EXPECT_TRUE(rejects("transport: {encoder: {fallback: ignore}}"));
  EXPECT_TRUE(rejects("transport: {encoder: {counts_per_mm: 0}}"));
  EXPECT_TRUE(rejects("transport: {encoder: {speed: 3}}"));
  EXPECT_FALSE(rejects("transport: {encoder: {port: 5020}}"));
}

TEST(SimEncoder, FollowsItsProfileAndGoesStaleWhenSilent) {
  SimEncoder e(SimEncoder::constantSpeed(100.0, 5.0), 1000.0, 20);
  e.start();
  ASSERT_TRUE(waitFor([&] { return e.health().samples > 50; }, 5s));
  const int64_t t = monotonicNs() - 10 * kMs;
  const auto p = e.positionAt(t);
  ASSERT_TRUE(p);
  EXPECT_NEAR(*p, 5.0 + 100.0 * static_cast<double>(t - e.startNs()) * 1e-9, 1e-6); // linear: exact
  EXPECT_TRUE(e.fresh());
  EXPECT_NE(e.status().find("ok"), std::string::npos) << e.status();

  e.setAnswering(false);
  ASSERT_TRUE(waitFor([&] { return !e.fresh(); }, 5s));
  EXPECT_TRUE(e.health().stale);
  EXPECT_NE(e.status().find("no answer for"), std::string::npos) << e.status();
  EXPECT_FALSE(e.positionAt(monotonicNs())); // never a silent constant
  e.setAnswering(true);
  ASSERT_TRUE(waitFor([&] { return e.fresh(); }, 5s));
  e.stop();
}

// ---- Modbus TCP against the pymodbus stage -------------------------------------------------------

struct TracePoint {
  int64_t ns;
  double mm;
};

class StageServer {
public:
  StageServer(int port, const std::string &table, const std::string &profile, const std::string &trace,
              int64_t t0Ns = 0)
      : args_{"/usr/bin/python3", std::string(ICI_SOURCE_DIR) + "/tests/support/stage_server.py",
              "--port", std::to_string(port), "--table", table, "--address", "10", "--unit", "7",
              "--counts-per-mm", "1000", "--profile", profile, "--trace", trace,
              "--t0-ns", std::to_string(t0Ns == 0 ? monotonicNs() : t0Ns)} { // -1: the first request
    start();
  }
  void start() { process_ = std::make_unique<test::ChildProcess>(args_); }
  void signal(int sig) { ::kill(process_->pid(), sig); }
  void kill() { process_->kill(SIGKILL); }
  // SIGTERM: the server closes its trace file.
  void stop() { process_->kill(SIGTERM); }

private:
  std::vector<std::string> args_;
  std::unique_ptr<test::ChildProcess> process_;
};

std::vector<TracePoint> readTrace(const std::filesystem::path &path) {
  std::vector<TracePoint> out;
  std::ifstream in(path);
  TracePoint p{};
  while (in >> p.ns >> p.mm) out.push_back(p);
  return out;
}

EncoderConfig stageConfig(int port, const std::string &table) {
  EncoderConfig c;
  c.host = "127.0.0.1";
  c.port = port;
  c.unit = 7;
  c.table = table;
  c.address = 10;
  c.countsPerMm = 1000.0;
  c.pollHz = 1000.0;
  c.staleMs = 50;
  return c;
}

struct ErrorStats {
  size_t n = 0;
  double meanUm = 0, maxUm = 0;
};

// Compares positionAt() with every trace point the encoder's samples cover.
ErrorStats compare(const Encoder &e, const std::vector<TracePoint> &trace, int64_t fromNs, int64_t toNs) {
  ErrorStats s;
  double sum = 0;
  for (const TracePoint &p : trace) {
    if (p.ns < fromNs || p.ns > toNs) continue;
    const auto mm = e.positionAt(p.ns);
    if (!mm) continue;
    const double err = std::abs(*mm - p.mm) * 1000.0;
    sum += err;
    s.maxUm = std::max(s.maxUm, err);
    ++s.n;
  }
  s.meanUm = s.n ? sum / static_cast<double>(s.n) : 0;
  return s;
}

// Runs the encoder against one profile for `runMs`, returns its error against the trace.
ErrorStats runProfile(int port, const std::string &table, const std::string &profile, int runMs,
                      std::vector<double> *positions = nullptr, int64_t t0Ns = 0) {
  test::TempDir dir("encoder");
  const auto trace = dir.path() / "trace.txt";
  StageServer server(port, table, profile, trace.string(), t0Ns);
  ModbusEncoder e(stageConfig(port, table), 8192);
  e.start();
  EXPECT_TRUE(waitFor([&] { return e.health().samples > 20; }, 10s)) << e.status();
  const int64_t from = monotonicNs();
  const uint64_t samplesFrom = e.health().samples;
  std::this_thread::sleep_for(std::chrono::milliseconds(runMs));
  const int64_t to = monotonicNs() - 2 * kMs;
  const uint64_t samplesRun = e.health().samples - samplesFrom;
  e.stop();
  server.stop();
  const EncoderHealth h = e.health();
  const auto points = readTrace(trace);
  EXPECT_GT(points.size(), 100u);
  const ErrorStats s = compare(e, points, from, to);
  const double seconds = static_cast<double>(to - from) * 1e-9;
  std::printf("[ encoder  ] %-10s %-7s: %zu trace points, error mean %.2f um, max %.2f um; %llu samples "
              "in the run (%.0f/s), errors %llu, discarded %llu, round trip max %.0f us\n",
              profile.c_str(), table.c_str(), s.n, s.meanUm, s.maxUm, static_cast<unsigned long long>(samplesRun),
              static_cast<double>(samplesRun) / seconds, static_cast<unsigned long long>(h.errors),
              static_cast<unsigned long long>(h.discarded), h.roundTripUsMax);
  EXPECT_GT(s.n, points.size() / 4) << "the encoder covered too little of the trace";
  if (positions) {
    for (const TracePoint &p : points)
      if (p.ns >= from && p.ns <= to)
        if (const auto mm = e.positionAt(p.ns)) positions->push_back(*mm);
  }
  return s;
}

// Accuracy bounds are generous (a loaded machine delays the Python server); the printed numbers are
// the measurement. What they catch: a wrong word order, scale, sign, time base or interpolation, all
// of which give errors of millimetres.
TEST(ModbusEncoder, TracksTenMmPerSecondHolding) {
  const ErrorStats s = runProfile(15021, "holding", "const:10", 1000);
  EXPECT_LT(s.meanUm, 50.0);
  EXPECT_LT(s.maxUm, 500.0);
}

TEST(ModbusEncoder, TracksHundredMmPerSecondInput) {
  const ErrorStats s = runProfile(15022, "input", "const:100", 1000);
  EXPECT_LT(s.meanUm, 100.0);
  EXPECT_LT(s.maxUm, 2000.0);
}

TEST(ModbusEncoder, TracksVaryingSpeed) {
  const ErrorStats s = runProfile(15023, "holding", "varying", 1000);
  EXPECT_LT(s.meanUm, 100.0);
  EXPECT_LT(s.maxUm, 2000.0);
}

TEST(ModbusEncoder, CounterWrapAroundStaysContinuous) {
  std::vector<double> positions;
  // The limit 0.5 s after the first request: the client's first 20 samples may take a while under a
  // sanitizer on a loaded machine, and the compared window starts after them.
  const ErrorStats s = runProfile(15024, "input", "wrap:100:0.5", 800, &positions, -1);
  EXPECT_LT(s.meanUm, 100.0);
  ASSERT_GT(positions.size(), 100u);
  // The run crosses the int32 limit (2147483.647 mm at 1000 counts/mm) 500 ms after the first request.
  EXPECT_LT(positions.front(), 2147483.647);
  EXPECT_GT(positions.back(), 2147483.647);
  for (size_t i = 1; i < positions.size(); ++i) ASSERT_GT(positions[i], positions[i - 1] - 0.01) << i;
}

TEST(ModbusEncoder, StaleWhenTheServerStopsAndReconnectsWhenItReturns) {
  test::TempDir dir("encoder");
  const int port = 15025;
  const int64_t t0 = monotonicNs();
  StageServer server(port, "holding", "const:10", (dir.path() / "trace.txt").string(), t0);
  ModbusEncoder e(stageConfig(port, "holding"));
  e.start();
  ASSERT_TRUE(waitFor([&] { return e.fresh() && e.health().samples > 20; }, 10s)) << e.status();
  EXPECT_NE(e.status().find("ok"), std::string::npos) << e.status();

  // Frozen process: the connection stays up, nothing answers.
  server.signal(SIGSTOP);
  const int64_t stoppedNs = monotonicNs();
  ASSERT_TRUE(waitFor([&] { return !e.fresh(); }, 5s));
  std::printf("[ encoder  ] server stopped: stale after %.1f ms (stale_ms 50, poll 1 ms)\n",
              static_cast<double>(monotonicNs() - stoppedNs) * 1e-6);
  EXPECT_TRUE(e.health().stale);
  EXPECT_NE(e.status().find("no answer for"), std::string::npos) << e.status();
  EXPECT_NE(e.status().find("127.0.0.1:15025"), std::string::npos) << e.status();
  EXPECT_FALSE(e.positionAt(monotonicNs()));
  std::printf("[ encoder  ] %s\n", e.status().c_str());

  // The request in flight times out (stale_ms) and the connection is dropped before the server resumes.
  const uint64_t errorsBefore = e.health().errors;
  ASSERT_TRUE(waitFor([&] { return e.health().errors > errorsBefore; }, 5s));
  std::printf("[ encoder  ] %s\n", e.status().c_str());
  server.signal(SIGCONT);
  ASSERT_TRUE(waitFor([&] { return e.fresh(); }, 10s)) << e.status();
  const uint64_t reconnectsAfterStop = e.health().reconnects;
  EXPECT_GE(reconnectsAfterStop, 1u); // the timed-out connection was dropped and reopened

  // Killed process: connection refused until it is back on the same port.
  server.kill();
  ASSERT_TRUE(waitFor([&] { return !e.fresh(); }, 5s));
  ASSERT_TRUE(waitFor([&] { return !e.health().connected; }, 5s));
  std::printf("[ encoder  ] %s\n", e.status().c_str());
  EXPECT_NE(e.status().find("lost"), std::string::npos) << e.status();
  server.start();
  ASSERT_TRUE(waitFor([&] { return e.fresh() && e.health().connected; }, 10s)) << e.status();
  EXPECT_GT(e.health().reconnects, reconnectsAfterStop);
  EXPECT_GT(e.health().errors, 0u);
  // The position is still the stage's: the profile origin is the same t0.
  std::this_thread::sleep_for(20ms);
  const int64_t t = monotonicNs() - 5 * kMs;
  const auto p = e.positionAt(t);
  ASSERT_TRUE(p);
  EXPECT_NEAR(*p, 10.0 * static_cast<double>(t - t0) * 1e-9, 0.05);
  e.stop();
  server.stop();
}

TEST(ModbusEncoder, WrongUnitIsAnErrorNotAPosition) {
  test::TempDir dir("encoder");
  const int port = 15026;
  StageServer server(port, "holding", "const:10", (dir.path() / "trace.txt").string());
  EncoderConfig c = stageConfig(port, "holding");
  c.unit = 9; // the server serves unit 7 only
  ModbusEncoder e(c);
  e.start();
  ASSERT_TRUE(waitFor([&] { return e.health().errors > 3 && e.health().lastError.find("read") != std::string::npos; },
                      10s))
      << e.status();
  EXPECT_EQ(e.health().samples, 0u);
  EXPECT_FALSE(e.positionAt(monotonicNs()));
  std::printf("[ encoder  ] %s\n", e.status().c_str());
  e.stop();
  server.stop();
}

TEST(ModbusEncoder, NoServerSaysSo) {
  ModbusEncoder e(stageConfig(15027, "holding"));
  e.start();
  ASSERT_TRUE(waitFor([&] { return e.health().errors > 0; }, 5s));
  e.stop();
  EXPECT_FALSE(e.health().connected);
  EXPECT_NE(e.status().find("encoder 127.0.0.1:15027: not connected"), std::string::npos) << e.status();
  EXPECT_NE(e.status().find("refused"), std::string::npos) << e.status();
}

// The sim camera riding the stage (camera.sim.stage encoder) holds its last 8 exposures like a camera's
// buffer pool: a grabber that falls behind for a few periods loses nothing, one that falls behind for
// longer loses the older exposures, and a frame fetched late is placed where the stage was at its exposure.
TEST(SimCameraOnStage, HoldsEightExposuresAndPlacesLateFramesAtTheirExposure) {
  test::TempDir dir("encoder");
  const int port = 15028;
  const double speed = 0.5; // mm/s
  StageServer server(port, "holding", "const:0.5", (dir.path() / "trace.txt").string());
  SimCameraConfig c{"ei-pyramid", {"sensor.width=64", "sensor.height=48", "transport.frames=400"}, 20.0, 1};
  c.stage = "encoder";
  c.stageEncoder = stageConfig(port, "holding");
  SimCamera cam(c);
  cam.open();
  cam.start();
  cv::Mat frame;
  FrameMeta meta;
  auto grab = [&] {
    GrabStatus st = GrabStatus::Timeout;
    for (int i = 0; i < 100 && st == GrabStatus::Timeout; ++i) st = cam.grab(frame, meta, 100ms);
    EXPECT_EQ(st, GrabStatus::Frame) << cam.lastError();
    EXPECT_TRUE(meta.transportMm);
    return std::pair{meta.frameId, meta.transportMm.value_or(0.0)};
  };
  const auto [id0, mm0] = grab();
  std::this_thread::sleep_for(200ms); // 4 periods behind: all held
  const auto [id1, mm1] = grab();
  EXPECT_EQ(id1, id0 + 1);
  std::this_thread::sleep_for(1500ms); // 30 periods behind: the older exposures are lost
  const auto before2 = std::chrono::steady_clock::now();
  const auto [id2, mm2] = grab();
  EXPECT_GE(id2 - id1, 20) << "exposures older than the 8 held were not dropped";
  // id2 was the oldest of the 8 held. The next held ones follow without a gap as long as the grabber
  // keeps up: by the i-th grab after id2, fewer than i periods later, at most i new exposures can have
  // pushed out held ones. A grab that came later than that (a slow, instrumented build on a busy
  // machine) may rightly find its exposure gone, and is only checked to move forward.
  const auto period = std::chrono::duration<double>(1.0 / c.frameRateHz);
  std::vector<int64_t> ids{id2};
  int checked = 0;
  for (int i = 1; i <= 6; ++i) {
    ids.push_back(grab().first);
    const bool keptUp = std::chrono::steady_clock::now() - before2 < i * period;
    if (keptUp) {
      ++checked;
      EXPECT_EQ(ids.back(), ids[ids.size() - 2] + 1) << "a held exposure was lost (grab " << i << ")";
    } else {
      EXPECT_GT(ids.back(), ids[ids.size() - 2]) << "grab " << i;
    }
  }
  std::printf("[ sim cam  ] %d of 6 grabs after frame %lld came in time to be checked for a gap\n", checked,
              static_cast<long long>(id2));
  // Positions follow the stage at the exposures, late or not (10 µm: the encoder's error at 0.5 mm/s
  // is far below that; a frame rendered at its fetch time would be off by up to 0.2 mm).
  std::printf("[ sim cam  ] frames %lld, %lld, %lld: %.4f, %.4f, %.4f mm\n", static_cast<long long>(id0),
              static_cast<long long>(id1), static_cast<long long>(id2), mm0, mm1, mm2);
  EXPECT_NEAR(mm1 - mm0, speed * static_cast<double>(id1 - id0) / 20.0, 0.01);
  EXPECT_NEAR(mm2 - mm0, speed * static_cast<double>(id2 - id0) / 20.0, 0.01);
  cam.close();
  server.stop();
}

} // namespace
} // namespace ici
