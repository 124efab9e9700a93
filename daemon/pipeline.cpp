#include "daemon/pipeline.h"

#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/clock.h"
#include "core/io/scan_io.h"
#include "daemon/control/json.h"
#include "daemon/scan_output.h"
#include "daemon/strobe_driver.h"
#include "daemon/thread_plan.h"
#include "drivers/encoder/modbus_encoder.h"

namespace ici {

namespace {


FinisherSetup finisherSetupOf(const ReconSetup &s) {
  return {s.info, s.grid, s.params, s.heightUnitMm, s.geometry.sigmaRefMm};
}

// Copies src into a view of buf's first rows; buf grows to the largest plane seen and is never reallocated
// for a smaller one (bands vary by a few rows from frame to frame).
void copyPlane(const cv::Mat &src, cv::Mat &buf, cv::Mat &dst) {
  if (src.empty()) {
    dst = cv::Mat();
    return;
  }
  if (buf.rows < src.rows || buf.cols != src.cols || buf.type() != src.type())
    buf.create(std::max(buf.rows, src.rows), src.cols, src.type());
  dst = buf.rowRange(0, src.rows);
  src.copyTo(dst);
}

} // namespace

const char *faultName(FaultCode code) {
  switch (code) {
  case FaultCode::None: return "none";
  case FaultCode::CameraLost: return "camera_lost";
  case FaultCode::CameraTimeout: return "camera_timeout";
  case FaultCode::CameraUnavailable: return "camera_unavailable";
  case FaultCode::Overflow: return "overflow";
  case FaultCode::Reconstruction: return "reconstruction";
  case FaultCode::Output: return "output";
  case FaultCode::Record: return "record";
  case FaultCode::Aborted: return "aborted";
  case FaultCode::Internal: return "internal";
  case FaultCode::EncoderLost: return "encoder_lost";
  case FaultCode::Strobe: return "strobe";
  case FaultCode::Interrupted: return "interrupted";
  case FaultCode::FramesLost: return "frames_lost";
  }
  return "unknown";
}

std::string stagesJson(const std::vector<StageSnapshot> &stages) {
  std::string out = "[";
  for (size_t i = 0; i < stages.size(); ++i) {
    const auto &s = stages[i];
    json::ObjectBuilder w;
    w.add("name", s.name)
        .add("in", static_cast<int64_t>(s.in))
        .add("out", static_cast<int64_t>(s.out))
        .add("drops", static_cast<int64_t>(s.drops))
        .add("ring_high_water", static_cast<int64_t>(s.ringHighWater))
        .add("latency_p50_ms", s.latencyP50Ms)
        .add("latency_p99_ms", s.latencyP99Ms);
    out += (i ? "," : "") + w.str();
  }
  return out + "]";
}

Pipeline::Pipeline(const DaemonConfig &config, std::unique_ptr<Camera> camera, PipelineCallbacks callbacks,
                   PipelineDevices devices)
    : config_(config), camera_(std::move(camera)), encoder_(std::move(devices.encoder)),
      strobe_(std::move(devices.strobe)), callbacks_(std::move(callbacks)),
      lossless_(cameraPacedByConsumer(config.camera)),
      framePool_(static_cast<uint32_t>(config.pipeline.framePool), [](PoolHandle) { return FrameSlot{}; }),
      rowPool_(static_cast<uint32_t>(config.pipeline.rowPool), [](PoolHandle) { return RowSlot{}; }),
      // Tiles queued for the publisher hold their slot: the pool is larger by that queue, so the TGV
      // stage never waits on DDS.
      tilePool_(static_cast<uint32_t>(config.pipeline.tilePool + (devices.publisher ? config.dds.queue : 0)),
                [](PoolHandle) { return TileSlot{}; }),
      framesRing_(static_cast<size_t>(config.pipeline.frames.capacity)),
      rowsRing_(static_cast<size_t>(config.pipeline.rows.capacity)),
      tilesRing_(static_cast<size_t>(config.pipeline.tiles.capacity)),
      recordRing_(static_cast<size_t>(config.pipeline.record.capacity)), publisher_(std::move(devices.publisher)),
      publishQueue_(static_cast<size_t>(config.dds.queue)), publishRing_(static_cast<size_t>(config.dds.queue) + 4),
      cameraError_("opening the camera") {
  // spdlog's registry is created on first use: make that happen here, before the stage threads log.
  spdlog::default_logger();
  const int workers = config.pipeline.matchers;
  for (int l = 0; l < kMaxLightRings; ++l)
    lightRings_.push_back(std::make_unique<SpscRing<Msg>>(static_cast<size_t>(config.pipeline.lights.capacity)));
  for (int k = 0; k < workers; ++k) {
    estimateRings_.push_back(std::make_unique<SpscRing<Msg>>(static_cast<size_t>(config.pipeline.estimates.capacity)));
    estimatePools_.push_back(std::make_unique<SlotPool<EstimateSlot>>(
        static_cast<uint32_t>(config.pipeline.estimatePool), [](PoolHandle) { return EstimateSlot{}; }));
    matcherStats_.push_back(std::make_unique<StageStats>(fmt::format("matcher{}", k)));
    matcherForks_.push_back(std::make_unique<ForkJoin>());
  }
  if (!encoder_ && config.transport.source == "encoder")
    encoder_ = std::make_unique<ModbusEncoder>(config.transport.encoder);
  if (!strobe_ && config.strobe.mode == "select")
    strobe_ = makeStrobe(config.strobe, static_cast<int>(config.geometry.lightDirections.size() / 3));
  if (strobe_)
    strobeDriver_ = std::make_unique<StrobeDriver>(*strobe_, nominalFrameRateHz(config.camera), config.pipeline.strobe);
}

Pipeline::~Pipeline() { shutdown(); }

void Pipeline::start() {
  if (running_.load()) return;
  if (strobe_) {
    strobe_->configure(); // throws StrobeError: the daemon does not start without its lights
    strobeDriver_->start();
    spdlog::info("strobe: {} ({} lights, mode select)", strobe_->name(), strobe_->lightCount());
  }
  if (encoder_) encoder_->start(); // samples from now on, so a scan starts with a known position
  running_.store(true);
  threads_.emplace_back([this] { acquisitionLoop(); });
  threads_.emplace_back([this] { demuxLoop(); });
  for (int k = 0; k < config_.pipeline.matchers; ++k) threads_.emplace_back([this, k] { matcherLoop(k); });
  threads_.emplace_back([this] { integrateLoop(); });
  threads_.emplace_back([this] { tgvLoop(); });
  threads_.emplace_back([this] { outputLoop(); });
  threads_.emplace_back([this] { recorderLoop(); });
  if (publisher_) threads_.emplace_back([this] { publishLoop(); });
}

void Pipeline::shutdown() {
  // The controller drains a running scan first (abort, then wait for its files); this only stops.
  if (!running_.load()) return;
  running_.store(false);
  for (auto &t : threads_) t.join();
  threads_.clear();
  if (strobeDriver_) strobeDriver_->stop();
  if (strobe_) strobe_->release();
  if (encoder_) encoder_->stop();
}

uint64_t Pipeline::strobeLate() const { return strobeDriver_ ? strobeDriver_->late() : 0; }

void Pipeline::beginScan(ScanContext *scan) {
  std::lock_guard lock(commandMutex_);
  command_ = Command::Begin;
  commandScan_ = scan;
  commandPending_.store(true, std::memory_order_release);
}

void Pipeline::stopScan() {
  std::lock_guard lock(commandMutex_);
  if (command_ == Command::None) command_ = Command::Stop;
  commandPending_.store(true, std::memory_order_release);
}

void Pipeline::abortScan(const std::string &why) {
  std::lock_guard lock(commandMutex_);
  command_ = Command::Abort;
  commandWhy_ = why;
  commandPending_.store(true, std::memory_order_release);
}

CameraHealth Pipeline::cameraHealth() const { return camera_->health(); }

std::string Pipeline::cameraError() const {
  std::lock_guard lock(cameraMutex_);
  return cameraError_;
}

std::optional<Sensor> Pipeline::sensor() const {
  std::lock_guard lock(cameraMutex_);
  return sensor_;
}

std::optional<SourceScan> Pipeline::sourceScan() const {
  std::lock_guard lock(cameraMutex_);
  return sourceScan_;
}

std::vector<StageSnapshot> Pipeline::stages() const {
  std::vector<StageSnapshot> out;
  auto snap = [&](const StageStats &s) {
    out.push_back({s.name, s.in.load(), s.out.load(), s.drops.load(), s.ringHighWater.load(),
                   s.latency.quantileMs(0.5), s.latency.quantileMs(0.99)});
  };
  snap(acqStats_);
  snap(demuxStats_);
  for (const auto &m : matcherStats_) snap(*m);
  snap(integrateStats_);
  snap(tgvStats_);
  snap(outputStats_);
  snap(recordStats_);
  if (publisher_) snap(publishStats_);
  return out;
}

PublishCounters Pipeline::publishCounters() const {
  PublishCounters c;
  c.tilesPublished = pubTiles_.load(std::memory_order_relaxed);
  c.tilesDropped = pubDropped_.load(std::memory_order_relaxed);
  c.writeTimeouts = pubTimeouts_.load(std::memory_order_relaxed);
  c.bytesPublished = pubBytes_.load(std::memory_order_relaxed);
  c.tileReaders = publisher_ ? publisher_->tileReaders() : 0;
  return c;
}

void Pipeline::idleWait(int &spins) {
  // Spin briefly (a frame is usually close behind), yield, then sleep, longer the longer the stage has
  // been idle: 100 µs doubling every 16 sleeps up to 1 ms. An idle stage wakes ~1000 times a second
  // instead of 5000 (seven idle stages cost ~25 % of a core at 200 µs), and a stage that was idle for a
  // while picks up its next item within 1 ms — well below a frame period's share of the tile latency.
  if (++spins < 64) return;
  if (spins < 128) {
    std::this_thread::yield();
    return;
  }
  const int level = std::min((spins - 128) / 16, 4);
  std::this_thread::sleep_for(std::chrono::microseconds(std::min(1000, 100 << level)));
  if (spins > 1'000'000) spins = 1'000; // stays at the longest sleep without overflowing
}

bool Pipeline::pushBlocking(SpscRing<Msg> &ring, const Msg &msg) {
  int spins = 0;
  while (!ring.tryPush(msg)) {
    if (!running_.load(std::memory_order_relaxed)) return false;
    idleWait(spins);
  }
  return true;
}

bool Pipeline::pushPolicy(SpscRing<Msg> &ring, const Msg &msg, RingPolicy policy, ScanContext *scan,
                          StageStats &stats, const char *what) {
  if (ring.tryPush(msg)) return true;
  if (policy == RingPolicy::Block || lossless_) return pushBlocking(ring, msg);
  if (policy == RingPolicy::Fault) {
    scan->fail(FaultCode::Overflow, fmt::format("{} ring full (capacity {}): the pipeline fell behind", what,
                                                ring.capacity()));
    reportFailure(scan);
  }
  stats.bump(stats.drops);
  return false;
}

bool Pipeline::popMerged(std::vector<SpscRing<Msg> *> &rings, size_t &cursor, Msg &out, size_t *from) {
  const size_t n = rings.size();
  size_t controls = 0;
  for (size_t i = 0; i < n; ++i) {
    SpscRing<Msg> &r = *rings[(cursor + i) % n];
    Msg *front = r.front();
    if (!front) continue;
    if (front->kind == MsgKind::Frame) {
      out = *front;
      r.popFront();
      if (from) *from = (cursor + i) % n;
      cursor = (cursor + i + 1) % n;
      return true;
    }
    ++controls;
  }
  if (controls < n) return false;
  // A control message heads every ring: the same one (they were broadcast together).
  out = *rings[0]->front();
  for (auto *r : rings) r->popFront();
  return true;
}

void Pipeline::reportFailure(ScanContext *scan) {
  if (callbacks_.scanFailed) callbacks_.scanFailed(*scan);
}

void Pipeline::terminalDone(ScanContext *scan) {
  if (scan->terminalStagesLeft.fetch_sub(1) == 1 && callbacks_.scanFinished) callbacks_.scanFinished(*scan);
}

void Pipeline::publishCameraState(bool connected, const std::string &error) {
  {
    std::lock_guard lock(cameraMutex_);
    cameraError_ = error;
  }
  cameraConnected_.store(connected, std::memory_order_release);
}

bool Pipeline::openCamera() {
  try {
    camera_->open();
    const Sensor s = camera_->sensor();
    openSensor_ = s; // openCamera runs on the acquisition thread only
    {
      std::lock_guard lock(cameraMutex_);
      sensor_ = s;
      sourceScan_ = camera_->sourceScan();
    }
    publishCameraState(true, "");
    spdlog::info("camera open: {}x{} px, {} bit", s.width, s.height, s.bitDepth);
    return true;
  } catch (const std::exception &e) {
    const std::string before = cameraError();
    const bool first = cameraConnected_.load() || before != e.what(); // log each new cause once
    publishCameraState(false, e.what());
    if (first) spdlog::error("camera: {}", e.what());
    return false;
  }
}

// ---- acquisition ------------------------------------------------------------------------------

void Pipeline::acquisitionLoop() {
  spdlog::info("stage acquisition: {}", applyThreadPlan("ici-acq", config_.pipeline.acquisition));
  using Clock = std::chrono::steady_clock;
  const auto reconnect = std::chrono::duration<double>(config_.scan.reconnectIntervalS);
  const auto frameTimeout = std::chrono::duration<double>(config_.scan.frameTimeoutS);
  auto lastOpenTry = Clock::now() - std::chrono::hours(1);
  auto lastIdleCheck = Clock::now();
  ScanContext *scan = nullptr;
  bool streaming = false;
  int64_t firstIndex = 0, lastIndex = 0, firstTsNs = 0;
  bool haveFirst = false;
  auto lastFrame = Clock::now();
  cv::Mat scratch; // receives frames that are dropped for lack of a buffer
  const RingPolicy framesPolicy = ringPolicy(config_.pipeline.frames);
  const RingPolicy recordPolicy = ringPolicy(config_.pipeline.record);
  const bool nominal = config_.transport.source == "nominal";
  const bool fromEncoder = encoder_ && config_.transport.source == "encoder";
  const bool encoderFallback = config_.transport.encoder.fallback == "nominal";
  const int64_t encoderStaleNs = int64_t{config_.transport.encoder.staleMs} * 1'000'000;
  const auto exposureDelayNs = static_cast<int64_t>(std::llround(config_.transport.exposureDelayUs * 1e3));
  // Encoder transport: relative to the first frame's encoder position (the grid starts there); the last
  // placed frame carries the fallback on when the encoder is stale.
  bool haveEncoderOrigin = false, haveFirstPlaced = false;
  double encoderOriginMm = 0.0;
  double lastTransportMm = 0.0;
  int64_t lastExposureNs = 0;
  // Encoder motion checks (transport.encoder.stall_frames): the furthest position along the plan's
  // direction, and where and since which frame the position last moved on by a tenth of a step.
  double furthestMm = 0.0, movedMm = 0.0;
  int64_t movedIndex = 0;
  int64_t nextCounter = 0; // the strobe's guess of the next scan's first counter
  // Sim and replay sources carry their own sequence; the origin setting is for live cameras.
  const bool fromAcquisition = config_.geometry.sequenceOrigin == "acquisition" && config_.camera.driver == "aravis";
  int64_t indexOrigin = 0;

  auto endScan = [&](MsgKind kind) {
    if (!scan) return;
    // Hand the end on first: stopping a camera that has died can block for seconds inside Aravis,
    // and the line must learn of the fault without waiting for that.
    scan->acquisitionEndMonoNs.store(monotonicNs());
    const Msg m{kind, 0, scan};
    pushBlocking(framesRing_, m);
    if (scan->recording) pushBlocking(recordRing_, m);
    if (callbacks_.acquisitionEnded) callbacks_.acquisitionEnded(*scan);
    scan = nullptr;
    if (strobeDriver_) strobeDriver_->disarm();
    if (streaming) {
      streaming = false;
      try {
        camera_->stop();
      } catch (const std::exception &e) {
        spdlog::warn("camera stop: {}", e.what());
      }
    }
  };

  // scan.max_frames counts frames the camera delivered, kept or dropped.
  auto endIfComplete = [&] {
    if (scan && config_.scan.maxFrames > 0 &&
        scan->framesAcquired.load(std::memory_order_relaxed) >= static_cast<uint64_t>(config_.scan.maxFrames))
      endScan(MsgKind::End);
  };

  // transport.source encoder: the position at the exposure, relative to the scan's first frame. False
  // when the encoder has none and the scan has been failed for it (fallback fault).
  auto placeByEncoder = [&](FrameRecord &rec, int64_t exposureNs) {
    const double startMm = scan->setup.plan.transportStartMm;
    if (!haveFirstPlaced) {
      lastTransportMm = startMm;
      lastExposureNs = exposureNs;
      furthestMm = movedMm = startMm; // where the first frame is placed
      movedIndex = rec.index;
    }
    // The sample after the exposure is normally one poll period away: wait for it while the encoder is
    // fresh (bounded by transport.encoder.stale_ms).
    std::optional<double> p = encoder_->positionAt(exposureNs);
    const int64_t giveUpNs = monotonicNs() + encoderStaleNs;
    while (!p && encoder_->fresh() && monotonicNs() < giveUpNs) {
      sleepForNs(200'000);
      p = encoder_->positionAt(exposureNs);
    }
    if (p) {
      // The origin is set so that the first frame sits at the plan's start, and after a fallback run so
      // that the position continues from where the fallback left it.
      if (!haveEncoderOrigin) {
        haveEncoderOrigin = true;
        encoderOriginMm = *p - (haveFirstPlaced ? lastTransportMm + config_.transport.speedMmS * 1e-9 *
                                                                       static_cast<double>(exposureNs - lastExposureNs) -
                                                    startMm
                                              : 0.0);
        scan->encoderOriginMm.store(encoderOriginMm, std::memory_order_relaxed);
      }
      rec.transportMm = startMm + (*p - encoderOriginMm);
      // A stage that runs backwards reaches rows the streaming grid has closed, and a frozen counter puts a
      // moving part at one place: both would make a wrong result look complete, so both fail the scan.
      const double step = scan->setup.plan.frameStepMm;
      if (step != 0.0) {
        const double dir = step > 0.0 ? 1.0 : -1.0;
        std::string why;
        if (dir * (rec.transportMm - furthestMm) < -0.5 * std::abs(step)) {
          why = fmt::format("encoder ran backwards: frame {} at {:.4f} mm, {:.4f} mm behind the furthest frame "
                            "(frame step {:.4f} mm; {})",
                            rec.index, rec.transportMm, std::abs(rec.transportMm - furthestMm), step, encoder_->status());
        } else if (dir * (rec.transportMm - movedMm) >= 0.1 * std::abs(step)) {
          movedMm = rec.transportMm;
          movedIndex = rec.index;
        } else if (config_.transport.encoderStallFrames > 0 &&
                   rec.index - movedIndex >= config_.transport.encoderStallFrames) {
          why = fmt::format("encoder frozen or stage stopped: frames {}..{} all within {:.4f} mm of {:.4f} mm "
                            "(transport.encoder.stall_frames {}; {})",
                            movedIndex, rec.index, 0.1 * std::abs(step), movedMm,
                            config_.transport.encoderStallFrames, encoder_->status());
        }
        if (!why.empty()) {
          scan->fail(FaultCode::EncoderLost, why);
          reportFailure(scan);
          endScan(MsgKind::Abort);
          return false;
        }
        if (dir * (rec.transportMm - furthestMm) > 0.0) furthestMm = rec.transportMm;
      }
    } else if (encoderFallback) {
      if (scan->encoderFallbackFrames.fetch_add(1, std::memory_order_relaxed) == 0)
        spdlog::warn("scan {}: no encoder position ({}); placing frames at transport.speed_mm_s", scan->id,
                     encoder_->status());
      rec.transportMm = lastTransportMm + config_.transport.speedMmS * 1e-9 * static_cast<double>(exposureNs - lastExposureNs);
    } else {
      scan->fail(FaultCode::EncoderLost, "encoder lost: no position for frame " + std::to_string(rec.index) + " (" +
                                             encoder_->status() + ")");
      reportFailure(scan);
      endScan(MsgKind::Abort);
      return false;
    }
    haveFirstPlaced = true;
    lastTransportMm = rec.transportMm;
    lastExposureNs = exposureNs;
    return true;
  };

  // A camera that failed or fell silent during a scan is closed and reopened before the next one: its
  // connection is not to be trusted (a restarted GigE camera does not know its old control channel).
  auto failCamera = [&](FaultCode code, const std::string &why) {
    if (code == FaultCode::CameraLost || code == FaultCode::CameraTimeout) {
      publishCameraState(false, why);
      lastOpenTry = Clock::now();
    }
    if (scan) {
      scan->fail(code, why);
      reportFailure(scan);
      endScan(MsgKind::Abort);
    }
  };

  while (running_.load(std::memory_order_relaxed)) {
    if (commandPending_.load(std::memory_order_acquire)) {
      Command cmd;
      ScanContext *next;
      std::string why;
      {
        std::lock_guard lock(commandMutex_);
        cmd = command_;
        next = commandScan_;
        why = commandWhy_;
        command_ = Command::None;
        commandScan_ = nullptr;
        commandPending_.store(false, std::memory_order_release);
      }
      if (cmd == Command::Begin && next) {
        if (scan) endScan(MsgKind::Abort);
        scan = next;
        const Msg m{MsgKind::Begin, 0, scan};
        pushBlocking(framesRing_, m);
        if (scan->recording) pushBlocking(recordRing_, m);
        haveFirst = false;
        haveFirstPlaced = false;
        haveEncoderOrigin = false;
        lastFrame = Clock::now();
        std::string strobeWhy;
        if (strobeDriver_ &&
            !strobeDriver_->arm(StrobeSequence(scan->setup.plan.sequence, 0), fromAcquisition ? 0 : nextCounter,
                                &strobeWhy)) {
          scan->fail(FaultCode::Strobe, "strobe: " + strobeWhy);
          reportFailure(scan);
          endScan(MsgKind::Abort);
        } else if (!cameraConnected()) {
          failCamera(FaultCode::CameraUnavailable, "camera not connected: " + cameraError());
        } else {
          try {
            camera_->start();
            streaming = true;
          } catch (const std::exception &e) {
            publishCameraState(false, e.what());
            failCamera(FaultCode::CameraLost, std::string("camera start failed: ") + e.what());
          }
        }
      } else if (cmd == Command::Stop) {
        endScan(MsgKind::End);
      } else if (cmd == Command::Abort) {
        if (scan) {
          scan->fail(FaultCode::Aborted, why.empty() ? "aborted" : why);
          endScan(MsgKind::Abort);
        }
      }
    }

    if (!cameraConnected()) {
      if (Clock::now() - lastOpenTry >= reconnect) {
        lastOpenTry = Clock::now();
        try {
          camera_->close();
        } catch (const std::exception &) {
        }
        openCamera();
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      continue;
    }
    if (!scan || !streaming) {
      // Idle: no grab() notices a camera that went away, its own health does (Aravis: the control
      // channel's heartbeat). Then the reconnect loop above takes over, and start is refused meanwhile.
      if (Clock::now() - lastIdleCheck >= std::chrono::milliseconds(100)) {
        lastIdleCheck = Clock::now();
        if (const CameraHealth ch = camera_->health(); !ch.connected) {
          spdlog::error("camera lost while idle: {}", ch.lastError.empty() ? "not connected" : ch.lastError);
          publishCameraState(false, ch.lastError.empty() ? "camera lost while idle" : ch.lastError);
          lastOpenTry = Clock::now(); // first reconnect attempt after scan.reconnect_interval_s
          continue;
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      continue;
    }
    if (scan->failed()) { // a later stage failed: stop acquiring
      endScan(MsgKind::Abort);
      continue;
    }

    // One frame.
    std::optional<PoolHandle> h = framePool_.tryAcquire();
    if (!h && lossless_) {
      int spins = 0;
      while (!h && running_.load(std::memory_order_relaxed) && !commandPending_.load()) {
        idleWait(spins);
        h = framePool_.tryAcquire();
      }
      if (!h) continue;
    }
    const Sensor &sensor = openSensor_; // this thread's copy: no lock per frame
    const int type = sensor.bitDepth > 8 ? CV_16UC1 : CV_8UC1;
    cv::Mat *dst = &scratch;
    if (h) dst = &framePool_.at(*h).image;
    dst->create(sensor.height, sensor.width, type);
    FrameMeta meta;
    GrabStatus st;
    try {
      st = camera_->grab(*dst, meta, std::chrono::milliseconds(100));
    } catch (const std::exception &e) {
      st = GrabStatus::Error;
      publishCameraState(false, e.what());
    }
    if (st != GrabStatus::Frame && h) framePool_.release(*h);
    if (st == GrabStatus::Timeout) {
      if (Clock::now() - lastFrame > frameTimeout) {
        streaming = false; // do not wait on a silent camera's stop
        failCamera(FaultCode::CameraTimeout,
                   fmt::format("no frame from the camera for {:.1f} s", config_.scan.frameTimeoutS));
      }
      continue;
    }
    if (st == GrabStatus::EndOfStream) {
      endScan(MsgKind::End);
      continue;
    }
    if (st == GrabStatus::Error) {
      const std::string why = camera_->lastError().empty() ? cameraError() : camera_->lastError();
      publishCameraState(false, why);
      spdlog::error("camera failed: {}", why);
      streaming = false;
      failCamera(FaultCode::CameraLost, "camera lost: " + why);
      continue;
    }
    const auto t0 = monotonicNs(); // the frame has arrived: from here on it is the pipeline's time
    lastFrame = Clock::now();
    acqStats_.bump(acqStats_.in);
    scan->framesAcquired.fetch_add(1, std::memory_order_relaxed);
    // Gaps in the camera's counter are frames the camera or the link dropped.
    if (haveFirst && meta.frameId > lastIndex + 1)
      scan->framesDropped.fetch_add(static_cast<uint64_t>(meta.frameId - lastIndex - 1), std::memory_order_relaxed);
    if (!haveFirst) {
      firstIndex = meta.frameId;
      firstTsNs = meta.timestampNs;
      lastIndex = meta.frameId; // counters restart with each replay: gaps count within this scan
      haveFirst = true;
      indexOrigin = fromAcquisition ? meta.frameId : 0;
    }
    lastIndex = std::max(lastIndex, meta.frameId);
    nextCounter = lastIndex + 1 - indexOrigin;
    // When the exposure happened on this host's clock: what the encoder is read at and the strobe
    // schedule is anchored on.
    const int64_t exposureNs = meta.exposureMonoNs.value_or(meta.hostTimestampNs - exposureDelayNs);
    if (strobeDriver_) strobeDriver_->onFrame(meta.frameId - indexOrigin, exposureNs);
    if (!h) { // no buffer: the frame is lost, its light assignment is not (it comes from the counter)
      scan->framesDropped.fetch_add(1, std::memory_order_relaxed);
      acqStats_.bump(acqStats_.drops);
      if (framesPolicy == RingPolicy::Fault) {
        scan->fail(FaultCode::Overflow, fmt::format("frame pool exhausted ({} buffers): the pipeline fell behind",
                                                    framePool_.capacity()));
        reportFailure(scan);
      }
      endIfComplete();
      continue;
    }
    FrameSlot &slot = framePool_.at(*h);
    slot.hostNs = t0;
    // Indices count from the sequence origin, so light and stack ordinal follow from them alone.
    slot.record.index = meta.frameId - indexOrigin;
    slot.record.timestampNs = meta.timestampNs;
    const LightSequence &seq = scan->setup.plan.sequence;
    slot.record.light = seq.lightOf(slot.record.index);
    if (meta.light && *meta.light != slot.record.light) scan->lightMismatches.fetch_add(1, std::memory_order_relaxed);
    if (fromEncoder) {
      if (!placeByEncoder(slot.record, exposureNs)) {
        framePool_.release(*h);
        continue;
      }
    } else if (nominal || !meta.transportMm) {
      const double step = scan->setup.plan.frameStepMm;
      const double speed = config_.transport.speedMmS;
      slot.record.transportMm = scan->setup.plan.transportStartMm +
                                (nominal && meta.timestampNs != 0 ? speed * 1e-9 * static_cast<double>(meta.timestampNs - firstTsNs)
                                                                  : step * static_cast<double>(meta.frameId - firstIndex));
    } else {
      slot.record.transportMm = *meta.transportMm;
    }
    if (scan->recording) {
      framePool_.retain(*h);
      if (!pushPolicy(recordRing_, {MsgKind::Frame, *h, scan}, recordPolicy, scan, recordStats_, "record")) {
        framePool_.release(*h);
        scan->recordDropped.fetch_add(1, std::memory_order_relaxed);
      }
    }
    if (pushPolicy(framesRing_, {MsgKind::Frame, *h, scan}, framesPolicy, scan, acqStats_, "frames")) {
      acqStats_.bump(acqStats_.out);
    } else {
      framePool_.release(*h);
      scan->framesDropped.fetch_add(1, std::memory_order_relaxed);
    }
    acqStats_.latency.record(monotonicNs() - t0);
    endIfComplete();
  }
  if (scan) {
    scan->fail(FaultCode::Aborted, "daemon shutting down");
    endScan(MsgKind::Abort);
  }
  try {
    camera_->close();
  } catch (const std::exception &) {
  }
}

// ---- demux --------------------------------------------------------------------------------------

void Pipeline::demuxLoop() {
  spdlog::debug("stage demux: {}", applyThreadPlan("ici-demux", config_.pipeline.demux));
  const RingPolicy policy = ringPolicy(config_.pipeline.lights);
  int spins = 0;
  Msg m;
  while (running_.load(std::memory_order_relaxed)) {
    if (!framesRing_.tryPop(m)) {
      idleWait(spins);
      continue;
    }
    spins = 0;
    demuxStats_.ringHighWater.store(framesRing_.highWaterMark(), std::memory_order_relaxed);
    if (m.kind != MsgKind::Frame) {
      for (auto &r : lightRings_) pushBlocking(*r, m);
      continue;
    }
    const auto t0 = monotonicNs();
    demuxStats_.bump(demuxStats_.in);
    const int light = framePool_.at(m.handle).record.light;
    if (pushPolicy(*lightRings_[static_cast<size_t>(light)], m, policy, m.scan, demuxStats_, "light")) {
      demuxStats_.bump(demuxStats_.out);
    } else {
      framePool_.release(m.handle);
      m.scan->framesDropped.fetch_add(1, std::memory_order_relaxed);
    }
    demuxStats_.latency.record(monotonicNs() - t0);
  }
}

// ---- matching -----------------------------------------------------------------------------------

void Pipeline::matcherLoop(int worker) {
  const int workers = config_.pipeline.matchers;
  StageThreadConfig plan;
  if (static_cast<size_t>(worker) < config_.pipeline.matcherCpus.size())
    plan.cpu = config_.pipeline.matcherCpus[static_cast<size_t>(worker)];
  plan.rtPriority = config_.pipeline.matcherRtPriority;
  spdlog::debug("stage matcher{}: {}", worker, applyThreadPlan(fmt::format("ici-match{}", worker), plan));
  StageStats &stats = *matcherStats_[static_cast<size_t>(worker)];
  std::vector<SpscRing<Msg> *> inputs;
  std::vector<int> lightsOf;
  for (int l = worker; l < kMaxLightRings; l += workers) {
    inputs.push_back(lightRings_[static_cast<size_t>(l)].get());
    lightsOf.push_back(l);
  }
  SpscRing<Msg> &outRing = *estimateRings_[static_cast<size_t>(worker)];
  SlotPool<EstimateSlot> &pool = *estimatePools_[static_cast<size_t>(worker)];
  const RingPolicy policy = ringPolicy(config_.pipeline.estimates);
  std::vector<std::unique_ptr<LightStack>> stacks(kMaxLightRings);
  ScanContext *scan = nullptr;
  bool discard = false;
  size_t cursor = 0;
  int spins = 0;
  Msg m;

  auto sinkFor = [&](int light, int64_t hostNs) {
    return [&, light, hostNs](FrameEstimate &e) {
      std::optional<PoolHandle> h = pool.tryAcquire();
      if (!h && (policy == RingPolicy::Block || lossless_)) {
        int s = 0;
        while (!h && running_.load(std::memory_order_relaxed)) {
          idleWait(s);
          h = pool.tryAcquire();
        }
      }
      if (!h) {
        stats.bump(stats.drops);
        if (policy == RingPolicy::Fault) {
          scan->fail(FaultCode::Overflow, "estimate pool exhausted: integration fell behind");
          reportFailure(scan);
        }
        return;
      }
      EstimateSlot &slot = pool.at(*h);
      slot.light = light;
      slot.record = e.record;
      slot.hostNs = hostNs;
      slot.firstRow = e.firstRow;
      copyPlane(e.image, slot.buf[0], slot.image);
      copyPlane(e.height, slot.buf[1], slot.height);
      copyPlane(e.confidence, slot.buf[2], slot.confidence);
      copyPlane(e.weight, slot.buf[3], slot.weight);
      if (pushPolicy(outRing, {MsgKind::Frame, *h, scan}, policy, scan, stats, "estimates"))
        stats.bump(stats.out);
      else
        pool.release(*h);
    };
  };

  // The matcher this one is lent to while its own lights are not in the scan (none: -1).
  int lentTo = -1;
  while (running_.load(std::memory_order_relaxed)) {
    if (!popMerged(inputs, cursor, m)) {
      if (lentTo >= 0 && matcherForks_[static_cast<size_t>(lentTo)]->serve()) {
        spins = 0;
        continue;
      }
      idleWait(spins);
      continue;
    }
    spins = 0;
    uint64_t hw = 0;
    for (auto *r : inputs) hw = std::max<uint64_t>(hw, r->highWaterMark());
    stats.ringHighWater.store(hw, std::memory_order_relaxed);
    if (m.kind == MsgKind::Begin) {
      scan = m.scan;
      discard = false;
      const int lights = static_cast<int>(scan->setup.info.lights.size());
      // Fewer lights than matchers: matcher k ≥ S has nothing of its own and helps matcher k − S.
      lentTo = worker >= lights && worker - lights < lights ? worker - lights : -1;
      ForkJoin *fork = worker < lights && worker + lights < workers ? matcherForks_[static_cast<size_t>(worker)].get()
                                                                    : nullptr;
      for (size_t i = 0; i < lightsOf.size(); ++i) {
        const int l = lightsOf[i];
        stacks[static_cast<size_t>(l)] =
            l < lights ? std::make_unique<LightStack>(scan->setup.geometry, scan->setup.params) : nullptr;
        if (stacks[static_cast<size_t>(l)]) stacks[static_cast<size_t>(l)]->setForkJoin(fork);
      }
      pushBlocking(outRing, m);
      continue;
    }
    if (m.kind == MsgKind::End || m.kind == MsgKind::Abort) {
      if (m.kind == MsgKind::End && !discard && !scan->failed()) {
        try {
          for (int l : lightsOf) {
            if (auto &st = stacks[static_cast<size_t>(l)]) st->flush(sinkFor(l, monotonicNs()));
          }
        } catch (const std::exception &e) {
          scan->fail(FaultCode::Reconstruction, e.what());
          reportFailure(scan);
        }
      }
      for (int l : lightsOf) stacks[static_cast<size_t>(l)].reset();
      pushBlocking(outRing, m);
      scan = nullptr;
      continue;
    }
    // A frame.
    stats.bump(stats.in);
    FrameSlot &frame = framePool_.at(m.handle);
    const auto t0 = monotonicNs();
    if (!discard && scan && !scan->failed()) {
      auto &stack = stacks[static_cast<size_t>(frame.record.light)];
      try {
        if (!stack) throw ReconError(fmt::format("frame {}: light {} is not in the scan", frame.record.index,
                                                 frame.record.light));
        stack->push(scan->setup.plan.sequence.ordinalOf(frame.record.index), frame.record, frame.image,
                    sinkFor(frame.record.light, frame.hostNs));
        scan->framesMatched.fetch_add(1, std::memory_order_relaxed);
      } catch (const std::exception &e) {
        discard = true;
        scan->fail(FaultCode::Reconstruction, e.what());
        reportFailure(scan);
      }
    }
    framePool_.release(m.handle);
    stats.latency.record(monotonicNs() - t0);
  }
}

// ---- fuse + integrate ---------------------------------------------------------------------------

void Pipeline::integrateLoop() {
  spdlog::debug("stage integrate: {}", applyThreadPlan("ici-integrate", config_.pipeline.integrate));
  std::vector<SpscRing<Msg> *> inputs;
  for (auto &r : estimateRings_) inputs.push_back(r.get());
  std::unique_ptr<FrameIntegrator> integrator;
  ScanContext *scan = nullptr;
  bool discard = false;
  int64_t newestHostNs = 0;
  size_t cursor = 0;
  int spins = 0;
  Msg m;
  // Which frame first reached which rows (for the tiles' provenance): entry k covers rows
  // [rowEnd of k-1, rowEnd of k). A fixed ring; when it is full the oldest entries are overwritten
  // and rows fall back to the newest frame.
  struct Reach {
    int64_t rowEnd = 0;
    FrameStamp frame;
  };
  std::vector<Reach> reach(4096);
  size_t reachHead = 0, reachCount = 0;
  FrameStamp newest;
  int64_t realOffsetNs = 0; // CLOCK_REALTIME − CLOCK_MONOTONIC of this scan
  const auto rowSink = [&](const GridRow &row) {
    std::optional<PoolHandle> h = rowPool_.tryAcquire();
    int s = 0;
    while (!h && running_.load(std::memory_order_relaxed)) { // rows are never dropped: holes would be silent
      idleWait(s);
      h = rowPool_.tryAcquire();
    }
    if (!h) return;
    RowSlot &slot = rowPool_.at(*h);
    if (slot.row.lightHeight.size() != row.lightHeight.size() || slot.row.height.cols != row.height.cols)
      slot.row.allocate(static_cast<int>(row.lightHeight.size()), row.height.cols);
    row.copyTo(slot.row);
    slot.lastFrameHostNs = newestHostNs;
    while (reachCount > 0 && reach[reachHead].rowEnd <= row.j) {
      reachHead = (reachHead + 1) % reach.size();
      --reachCount;
    }
    slot.firstFrame = reachCount > 0 ? reach[reachHead].frame : newest;
    slot.lastFrame = newest;
    scan->rowsClosed.fetch_add(1, std::memory_order_relaxed);
    if (pushBlocking(rowsRing_, {MsgKind::Frame, *h, scan}))
      integrateStats_.bump(integrateStats_.out);
    else
      rowPool_.release(*h);
  };

  while (running_.load(std::memory_order_relaxed)) {
    size_t from = 0;
    if (!popMerged(inputs, cursor, m, &from)) {
      idleWait(spins);
      continue;
    }
    spins = 0;
    uint64_t hw = 0;
    for (auto *r : inputs) hw = std::max<uint64_t>(hw, r->highWaterMark());
    integrateStats_.ringHighWater.store(hw, std::memory_order_relaxed);
    if (m.kind == MsgKind::Begin) {
      scan = m.scan;
      discard = false;
      newestHostNs = 0;
      reachHead = reachCount = 0;
      newest = FrameStamp{};
      realOffsetNs = scan->startRealNs - scan->startMonoNs;
      try {
        integrator = std::make_unique<FrameIntegrator>(scan->setup);
      } catch (const std::exception &e) {
        discard = true;
        scan->fail(FaultCode::Reconstruction, e.what());
        reportFailure(scan);
      }
      pushBlocking(rowsRing_, m);
      continue;
    }
    if (m.kind == MsgKind::End || m.kind == MsgKind::Abort) {
      if (m.kind == MsgKind::End && integrator && !discard && !scan->failed()) integrator->finish(rowSink);
      integrator.reset();
      pushBlocking(rowsRing_, m);
      scan = nullptr;
      continue;
    }
    integrateStats_.bump(integrateStats_.in);
    // The handle belongs to the pool of the worker whose ring it came from.
    SlotPool<EstimateSlot> *pool = estimatePools_[from].get();
    EstimateSlot &slot = pool->at(m.handle);
    const auto t0 = monotonicNs();
    if (integrator && !discard && !scan->failed()) {
      if (slot.hostNs >= newestHostNs)
        newest = {slot.record.index, slot.record.timestampNs, slot.hostNs + realOffsetNs, slot.record.transportMm};
      newestHostNs = std::max(newestHostNs, slot.hostNs);
      const FrameEstimate e{slot.record, slot.image, slot.height, slot.confidence, slot.weight, slot.firstRow};
      const int64_t reachedBefore = integrator->rowsReached();
      integrator->add(slot.light, e, rowSink);
      if (integrator->rowsReached() > reachedBefore) {
        const FrameStamp self{slot.record.index, slot.record.timestampNs, slot.hostNs + realOffsetNs,
                              slot.record.transportMm};
        if (reachCount == reach.size()) { // full: drop the oldest
          reachHead = (reachHead + 1) % reach.size();
          --reachCount;
        }
        reach[(reachHead + reachCount) % reach.size()] = {integrator->rowsReached(), self};
        ++reachCount;
      }
      scan->estimatesIntegrated.fetch_add(1, std::memory_order_relaxed);
    }
    pool->release(m.handle);
    integrateStats_.latency.record(monotonicNs() - t0);
  }
}

// ---- TGV + tiles --------------------------------------------------------------------------------

void Pipeline::tgvLoop() {
  spdlog::debug("stage tgv: {}", applyThreadPlan("ici-tgv", config_.pipeline.tgv));
  std::unique_ptr<TileFinisher> finisher;
  ScanContext *scan = nullptr;
  bool discard = false;
  int64_t lastFrameHostNs = 0;
  // First frame of each row still within a tile's reach (row j at j mod size), newest frame so far.
  std::vector<FrameStamp> rowFirst;
  FrameStamp lastFrame;
  int spins = 0;
  Msg m;
  const auto tileSink = [&](const Tile &t) {
    std::optional<PoolHandle> h = tilePool_.tryAcquire();
    int s = 0;
    while (!h && running_.load(std::memory_order_relaxed)) {
      idleWait(s);
      h = tilePool_.tryAcquire();
    }
    if (!h) return;
    TileSlot &slot = tilePool_.at(*h);
    const int side = finisher->tileSide();
    const size_t lights = t.lightHeight.size();
    // Buffers at the full tile size, allocated on first use; edge tiles are views into them.
    const size_t planes = 3 + 2 * lights + 1;
    if (slot.full.size() != planes) slot.full.assign(planes, cv::Mat());
    auto into = [&](size_t i, const cv::Mat &src, cv::Mat &view) {
      if (src.empty()) {
        view.release();
        return;
      }
      slot.full[i].create(side, side, src.type());
      // A continuous plane over the front of the buffer (not an ROI of it), so an edge tile too can be
      // handed to the DDS serialiser as one array.
      view = cv::Mat(src.rows, src.cols, src.type(), slot.full[i].data);
      src.copyTo(view);
    };
    Tile &d = slot.tile;
    d.tileRow = t.tileRow;
    d.tileCol = t.tileCol;
    d.grid = t.grid;
    into(0, t.height, d.height);
    into(1, t.confidence, d.confidence);
    into(2, t.texture, d.texture);
    into(3, t.normals, d.normals);
    d.lightHeight.resize(lights);
    d.lightConf.resize(lights);
    for (size_t l = 0; l < lights; ++l) {
      into(4 + 2 * l, t.lightHeight[l], d.lightHeight[l]);
      into(5 + 2 * l, t.lightConf[l], d.lightConf[l]);
    }
    slot.lastFrameHostNs = lastFrameHostNs;
    slot.firstFrame = rowFirst.empty() ? lastFrame : rowFirst[static_cast<size_t>(t.tileRow * side) % rowFirst.size()];
    slot.lastFrame = lastFrame;
    if (pushBlocking(tilesRing_, {MsgKind::Frame, *h, scan}))
      tgvStats_.bump(tgvStats_.out);
    else
      tilePool_.release(*h);
  };

  while (running_.load(std::memory_order_relaxed)) {
    if (!rowsRing_.tryPop(m)) {
      idleWait(spins);
      continue;
    }
    spins = 0;
    tgvStats_.ringHighWater.store(rowsRing_.highWaterMark(), std::memory_order_relaxed);
    if (m.kind == MsgKind::Begin) {
      scan = m.scan;
      discard = false;
      try {
        finisher = std::make_unique<TileFinisher>(finisherSetupOf(scan->setup));
        rowFirst.assign(static_cast<size_t>(2 * (finisher->tileSide() + finisher->lookaheadRows()) + 8), FrameStamp{});
        lastFrame = FrameStamp{};
      } catch (const std::exception &e) {
        discard = true;
        scan->fail(FaultCode::Reconstruction, e.what());
        reportFailure(scan);
      }
      pushBlocking(tilesRing_, m);
      continue;
    }
    if (m.kind == MsgKind::End || m.kind == MsgKind::Abort) {
      if (m.kind == MsgKind::End && finisher && !discard && !scan->failed()) {
        try {
          finisher->finish(tileSink);
        } catch (const std::exception &e) {
          scan->fail(FaultCode::Reconstruction, e.what());
          reportFailure(scan);
        }
      }
      if (finisher) {
        scan->rows.store(finisher->rowsReceived());
        scan->tgvSolves.store(static_cast<uint64_t>(finisher->tgvSolves()));
        scan->tgvIterations.store(static_cast<uint64_t>(finisher->tgvIterations()));
        scan->tgvGapMedian.store(finisher->tgvGapMedian());
      }
      finisher.reset();
      pushBlocking(tilesRing_, m);
      scan = nullptr;
      continue;
    }
    tgvStats_.bump(tgvStats_.in);
    RowSlot &slot = rowPool_.at(m.handle);
    const auto t0 = monotonicNs();
    if (finisher && !discard && !scan->failed()) {
      lastFrameHostNs = slot.lastFrameHostNs;
      lastFrame = slot.lastFrame;
      if (!rowFirst.empty()) rowFirst[static_cast<size_t>(slot.row.j) % rowFirst.size()] = slot.firstFrame;
      try {
        finisher->addRow(slot.row, tileSink);
      } catch (const std::exception &e) {
        discard = true;
        scan->fail(FaultCode::Reconstruction, e.what());
        reportFailure(scan);
      }
    }
    rowPool_.release(m.handle);
    tgvStats_.latency.record(monotonicNs() - t0);
  }
}

// ---- output -------------------------------------------------------------------------------------

void Pipeline::outputLoop() {
  spdlog::debug("stage output: {}", applyThreadPlan("ici-output", config_.pipeline.output));
  ScanOutput output(config_.output.dir, config_.output.keepTiles);
  ScanContext *scan = nullptr;
  int spins = 0;
  Msg m;
  while (running_.load(std::memory_order_relaxed)) {
    if (!tilesRing_.tryPop(m)) {
      idleWait(spins);
      continue;
    }
    spins = 0;
    outputStats_.ringHighWater.store(tilesRing_.highWaterMark(), std::memory_order_relaxed);
    if (m.kind == MsgKind::Begin) {
      scan = m.scan;
      tileLatency_.reset(); // per scan (this thread is its only writer)
      try {
        output.begin(*scan);
      } catch (const std::exception &e) {
        scan->fail(FaultCode::Output, e.what());
        reportFailure(scan);
      }
      if (publisher_) pushBlocking(publishRing_, m); // room is kept for control messages: no wait in practice
      continue;
    }
    if (m.kind == MsgKind::End || m.kind == MsgKind::Abort) {
      const uint64_t acquired = scan->framesAcquired.load(), dropped = scan->framesDropped.load();
      if (m.kind == MsgKind::End && !scan->failed() && acquired + dropped > 0 &&
          static_cast<double>(dropped) > config_.scan.maxDroppedFraction * static_cast<double>(acquired + dropped)) {
        scan->fail(FaultCode::FramesLost,
                   fmt::format("{} of {} frames were lost (more than scan.max_dropped_fraction {:g}): a result made "
                               "of the rest is not published as good",
                               dropped, acquired + dropped, config_.scan.maxDroppedFraction));
        reportFailure(scan);
      }
      if (m.kind == MsgKind::End && !scan->failed() && scan->rows.load() == 0) {
        scan->fail(FaultCode::Reconstruction,
                   fmt::format("no height was measured: {} frames are too few for the smallest baseline ({} "
                               "frames of one light apart)",
                               scan->framesAcquired.load(), scan->setup.geometry.baselines.front()));
        reportFailure(scan);
      }
      try {
        output.finish(*scan, m.kind == MsgKind::Abort, stages(), tileLatency_);
      } catch (const std::exception &e) {
        scan->fail(FaultCode::Output, e.what());
        reportFailure(scan);
        spdlog::error("scan {}: results not written: {}", scan->id, e.what());
      }
      if (publisher_) pushBlocking(publishRing_, m); // after scan->outcome is written
      terminalDone(scan);
      scan = nullptr;
      continue;
    }
    outputStats_.bump(outputStats_.in);
    TileSlot &slot = tilePool_.at(m.handle);
    const auto t0 = monotonicNs();
    if (publisher_ && !scan->failed()) {
      // Hand the tile to the publish stage before writing it: the bus gets it without waiting for the
      // disk. Never wait for the publisher: a full queue costs the bus this tile, counted.
      tilePool_.retain(m.handle);
      if (publishRing_.size() >= publishQueue_ || !publishRing_.tryPush({MsgKind::Frame, m.handle, scan})) {
        tilePool_.release(m.handle);
        scan->tilesUnpublished.fetch_add(1, std::memory_order_relaxed);
        pubDropped_.fetch_add(1, std::memory_order_relaxed);
        publishStats_.bump(publishStats_.drops);
      }
    }
    if (!scan->failed()) {
      try {
        output.addTile(slot.tile);
        scan->tilesWritten.fetch_add(1, std::memory_order_relaxed);
        outputStats_.bump(outputStats_.out);
        if (slot.lastFrameHostNs > 0) tileLatency_.record(monotonicNs() - slot.lastFrameHostNs);
      } catch (const std::exception &e) {
        scan->fail(FaultCode::Output, e.what());
        reportFailure(scan);
      }
    }
    tilePool_.release(m.handle);
    outputStats_.latency.record(monotonicNs() - t0);
  }
}

// ---- recorder -----------------------------------------------------------------------------------

void Pipeline::recorderLoop() {
  spdlog::debug("stage recorder: {}", applyThreadPlan("ici-record", config_.pipeline.recorder));
  std::unique_ptr<ScanWriter> writer;
  ScanContext *scan = nullptr;
  int spins = 0;
  Msg m;
  auto close = [&] {
    if (!writer) return;
    try {
      writer->close();
    } catch (const std::exception &e) {
      scan->fail(FaultCode::Record, e.what());
      reportFailure(scan);
    }
    writer.reset();
  };
  while (running_.load(std::memory_order_relaxed)) {
    if (!recordRing_.tryPop(m)) {
      idleWait(spins);
      continue;
    }
    spins = 0;
    recordStats_.ringHighWater.store(recordRing_.highWaterMark(), std::memory_order_relaxed);
    if (m.kind == MsgKind::Begin) {
      scan = m.scan;
      try {
        writer = std::make_unique<ScanWriter>(std::filesystem::path(config_.record.dir) / scan->id, scan->setup.info);
      } catch (const std::exception &e) {
        scan->fail(FaultCode::Record, std::string("recording: ") + e.what());
        reportFailure(scan);
      }
      continue;
    }
    if (m.kind == MsgKind::End || m.kind == MsgKind::Abort) {
      close();
      terminalDone(scan);
      scan = nullptr;
      continue;
    }
    recordStats_.bump(recordStats_.in);
    const auto t0 = monotonicNs();
    if (writer) {
      FrameSlot &slot = framePool_.at(m.handle);
      try {
        writer->writeFrame(slot.record, slot.image);
        scan->framesRecorded.fetch_add(1, std::memory_order_relaxed);
        recordStats_.bump(recordStats_.out);
      } catch (const std::exception &e) {
        writer.reset();
        scan->fail(FaultCode::Record, std::string("recording: ") + e.what());
        reportFailure(scan);
      }
    }
    framePool_.release(m.handle);
    recordStats_.latency.record(monotonicNs() - t0);
  }
}

// ---- publish (DDS) -------------------------------------------------------------------------------

void Pipeline::publishHealth() {
  if (!callbacks_.health) return;
  try {
    if (publisher_->publishHealth(callbacks_.health()) == WriteResult::Ok) return;
  } catch (const std::exception &e) {
    spdlog::warn("health: {}", e.what());
  }
}

void Pipeline::publishLoop() {
  // Off the frame path: not pinned, normal scheduling (a slow bus must not take a pipeline CPU).
  spdlog::debug("stage publish: {}", applyThreadPlan("ici-publish", StageThreadConfig{}));
  const auto periodNs = static_cast<int64_t>(config_.dds.healthPeriodS * 1e9);
  int64_t nextHealthNs = 0;
  ScanContext *scan = nullptr;
  int spins = 0;
  Msg m;
  auto eventOf = [&](ScanEventKind kind) {
    ScanEventInfo e;
    e.kind = kind;
    e.scanId = scan->id;
    e.partId = scan->partId;
    e.timeNs = realtimeNs();
    e.startedAtNs = scan->startRealNs;
    e.tileSide = scan->setup.params.tgv.tileSize;
    for (const auto &l : scan->setup.info.lights) e.lights.push_back(l.name);
    return e;
  };
  while (running_.load(std::memory_order_relaxed)) {
    const int64_t now = monotonicNs();
    if (now >= nextHealthNs || (healthRequested_.load(std::memory_order_relaxed) && healthRequested_.exchange(false))) {
      publishHealth();
      nextHealthNs = now + periodNs;
    }
    if (!publishRing_.tryPop(m)) {
      idleWait(spins);
      continue;
    }
    spins = 0;
    publishStats_.ringHighWater.store(publishRing_.highWaterMark(), std::memory_order_relaxed);
    if (m.kind == MsgKind::Begin) {
      scan = m.scan;
      ScanEventInfo e = eventOf(ScanEventKind::Started);
      e.status = "scanning";
      publisher_->publishScanEvent(e);
      continue;
    }
    if (m.kind == MsgKind::End || m.kind == MsgKind::Abort) {
      const ScanOutcome &o = scan->outcome;
      ScanEventInfo e = eventOf(o.status == "ok" ? ScanEventKind::Ended : ScanEventKind::Failed);
      e.status = o.status.empty() ? "failed" : o.status; // empty: the results could not be written
      e.faultCode = static_cast<uint16_t>(scan->code());
      e.faultName = faultName(scan->code());
      e.faultMessage = o.failure.empty() ? scan->failure() : o.failure; // result.yaml's failure text
      // The verdict as the daemon reports it (Daemon::onScanFinished): a scan that failed fails.
      const Verdict v = scan->failed() ? failedScanVerdict(e.status, scan->failure()) : scan->verdict;
      e.verdict = v.result;
      for (const auto &why : v.reasons) e.verdictReason += (e.verdictReason.empty() ? "" : "; ") + why;
      e.grid = o.grid;
      e.framesAcquired = scan->framesAcquired.load();
      e.framesDropped = scan->framesDropped.load();
      e.tilesWritten = scan->tilesWritten.load();
      e.tilesPublished = scan->tilesPublished.load();
      e.tilesDropped = scan->tilesUnpublished.load();
      e.lights = o.lights;
      e.normals = o.normals;
      e.summary = o.summary;
      e.scanJson = o.scanJson;
      if (publisher_->publishScanEvent(e) != WriteResult::Ok)
        spdlog::warn("scan {}: the scan event was not published", scan->id);
      ScanContext *done = scan;
      scan = nullptr;
      terminalDone(done);
      requestHealth();
      continue;
    }
    publishStats_.bump(publishStats_.in);
    TileSlot &slot = tilePool_.at(m.handle);
    const auto t0 = monotonicNs();
    TileMeta meta;
    meta.scanId = m.scan->id;
    meta.partId = m.scan->partId;
    meta.tileSide = m.scan->setup.params.tgv.tileSize;
    meta.first = slot.firstFrame;
    meta.last = slot.lastFrame;
    meta.lights = &m.scan->setup.info.lights;
    WriteResult r = WriteResult::Error;
    try {
      r = publisher_->publishTile(meta, slot.tile);
    } catch (const std::exception &e) {
      spdlog::warn("scan {}: tile {},{} not published: {}", m.scan->id, slot.tile.tileRow, slot.tile.tileCol, e.what());
    }
    if (r == WriteResult::Ok) {
      m.scan->tilesPublished.fetch_add(1, std::memory_order_relaxed);
      pubTiles_.fetch_add(1, std::memory_order_relaxed);
      pubBytes_.fetch_add(Publisher::tileBytes(slot.tile), std::memory_order_relaxed);
      publishStats_.bump(publishStats_.out);
    } else {
      if (r == WriteResult::Timeout) pubTimeouts_.fetch_add(1, std::memory_order_relaxed);
      m.scan->tilesUnpublished.fetch_add(1, std::memory_order_relaxed);
      pubDropped_.fetch_add(1, std::memory_order_relaxed);
      publishStats_.bump(publishStats_.drops);
    }
    tilePool_.release(m.handle);
    publishStats_.latency.record(monotonicNs() - t0);
  }
}

} // namespace ici
