#include "daemon/stages/acquisition.h"

#include <cmath>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/clock.h"
#include "daemon/strobe_driver.h"
#include "daemon/thread_plan.h"

namespace ici {

AcquisitionStage::AcquisitionStage(const StageRuntime &rt, const DaemonConfig &config, Camera &camera,
                                   const Encoder *encoder, StrobeDriver *strobe, SlotPool<FrameSlot> &frames,
                                   SpscRing<Msg> &framesRing, SpscRing<Msg> &recordRing, StageStats &stats,
                                   std::function<void(ScanContext &)> acquisitionEnded)
    : rt_(rt), config_(config), camera_(camera), encoder_(encoder), strobe_(strobe), frames_(frames),
      framesRing_(framesRing), recordRing_(recordRing), stats_(stats), acquisitionEnded_(std::move(acquisitionEnded)),
      framesPolicy_(ringPolicy(config.pipeline.frames)), recordPolicy_(ringPolicy(config.pipeline.record)),
      nominal_(config.transport.source == "nominal"), fromEncoder_(encoder && config.transport.source == "encoder"),
      // Sim and replay sources carry their own sequence; the origin setting is for live cameras.
      fromAcquisition_(config.geometry.sequenceOrigin == "acquisition" && config.camera.driver == "aravis"),
      exposureDelayNs_(static_cast<int64_t>(std::llround(config.transport.exposureDelayUs * 1e3))) {
  if (fromEncoder_)
    encoderPlacement_.emplace(*encoder, EncoderPlacementSettings{config.transport.speedMmS,
                                                                 config.transport.encoder.fallback == "nominal",
                                                                 int64_t{config.transport.encoder.staleMs} * 1'000'000,
                                                                 config.transport.encoderStallFrames});
}

void AcquisitionStage::beginScan(ScanContext *scan) {
  std::lock_guard lock(commandMutex_);
  command_ = Command::Begin;
  commandScan_ = scan;
  commandPending_.store(true, std::memory_order_release);
  rt_.wakeAll(); // the acquisition thread may sleep for a frame slot or for work
}

void AcquisitionStage::stopScan() {
  std::lock_guard lock(commandMutex_);
  if (command_ == Command::None) command_ = Command::Stop;
  commandPending_.store(true, std::memory_order_release);
  rt_.wakeAll(); // the acquisition thread may sleep for a frame slot or for work
}

void AcquisitionStage::abortScan(const std::string &why) {
  std::lock_guard lock(commandMutex_);
  command_ = Command::Abort;
  commandWhy_ = why;
  commandPending_.store(true, std::memory_order_release);
  rt_.wakeAll(); // the acquisition thread may sleep for a frame slot or for work
}

std::string AcquisitionStage::cameraError() const {
  std::lock_guard lock(cameraMutex_);
  return cameraError_;
}

std::optional<Sensor> AcquisitionStage::sensor() const {
  std::lock_guard lock(cameraMutex_);
  return sensor_;
}

std::optional<SourceScan> AcquisitionStage::sourceScan() const {
  std::lock_guard lock(cameraMutex_);
  return sourceScan_;
}

void AcquisitionStage::publishCameraState(bool connected, const std::string &error) {
  {
    std::lock_guard lock(cameraMutex_);
    cameraError_ = error;
  }
  cameraConnected_.store(connected, std::memory_order_release);
}

bool AcquisitionStage::openCamera() {
  try {
    camera_.open();
    const Sensor s = camera_.sensor();
    openSensor_ = s;
    {
      std::lock_guard lock(cameraMutex_);
      sensor_ = s;
      sourceScan_ = camera_.sourceScan();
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

void AcquisitionStage::endScan(MsgKind kind) {
  if (!scan_) return;
  // Hand the end on first: stopping a camera that has died can block for seconds inside Aravis,
  // and the line must learn of the fault without waiting for that.
  scan_->acquisitionEndMonoNs.store(monotonicNs());
  const Msg m{kind, 0, scan_};
  rt_.pushBlocking(framesRing_, m);
  if (scan_->recording) rt_.pushBlocking(recordRing_, m);
  if (acquisitionEnded_) acquisitionEnded_(*scan_);
  scan_ = nullptr;
  if (strobe_) strobe_->disarm();
  if (streaming_) {
    streaming_ = false;
    try {
      camera_.stop();
    } catch (const std::exception &e) {
      spdlog::warn("camera stop: {}", e.what());
    }
  }
}

void AcquisitionStage::endIfComplete() {
  if (scan_ && config_.scan.maxFrames > 0 &&
      scan_->framesAcquired.load(std::memory_order_relaxed) >= static_cast<uint64_t>(config_.scan.maxFrames))
    endScan(MsgKind::End);
}

void AcquisitionStage::failCamera(FaultCode code, const std::string &why) {
  // Its connection is not to be trusted (a restarted GigE camera does not know its old control channel).
  if (code == FaultCode::CameraLost || code == FaultCode::CameraTimeout) {
    publishCameraState(false, why);
    lastOpenTry_ = Clock::now();
  }
  if (scan_) {
    rt_.fail(*scan_, code, why);
    endScan(MsgKind::Abort);
  }
}

void AcquisitionStage::beginNext(ScanContext *next) {
  if (scan_) endScan(MsgKind::Abort);
  scan_ = next;
  const Msg m{MsgKind::Begin, 0, scan_};
  rt_.pushBlocking(framesRing_, m);
  if (scan_->recording) rt_.pushBlocking(recordRing_, m);
  haveFirst_ = false;
  if (encoderPlacement_) encoderPlacement_->begin(scan_->setup.plan.transportStartMm, scan_->setup.plan.frameStepMm);
  lastFrame_ = Clock::now();
  std::string strobeWhy;
  if (strobe_ &&
      !strobe_->arm(StrobeSequence(scan_->setup.plan.sequence, 0), fromAcquisition_ ? 0 : nextCounter_, &strobeWhy)) {
    rt_.fail(*scan_, FaultCode::Strobe, "strobe: " + strobeWhy);
    endScan(MsgKind::Abort);
  } else if (!cameraConnected()) {
    failCamera(FaultCode::CameraUnavailable, "camera not connected: " + cameraError());
  } else {
    try {
      camera_.start();
      streaming_ = true;
    } catch (const std::exception &e) {
      publishCameraState(false, e.what());
      failCamera(FaultCode::CameraLost, std::string("camera start failed: ") + e.what());
    }
  }
}

void AcquisitionStage::takeCommand() {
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
    beginNext(next);
  } else if (cmd == Command::Stop) {
    endScan(MsgKind::End);
  } else if (cmd == Command::Abort) {
    if (scan_) {
      scan_->fail(FaultCode::Aborted, why.empty() ? "aborted" : why);
      endScan(MsgKind::Abort);
    }
  }
}

bool AcquisitionStage::place(FrameRecord &rec, const FrameMeta &meta, int64_t exposureNs) {
  const ScanPlan &plan = scan_->setup.plan;
  if (fromEncoder_) {
    const EncoderPlacement::Placement p = encoderPlacement_->place(rec.index, exposureNs);
    if (p.outcome == EncoderPlacement::Outcome::Failed) {
      rt_.fail(*scan_, FaultCode::EncoderLost, p.why);
      endScan(MsgKind::Abort);
      return false;
    }
    if (p.outcome == EncoderPlacement::Outcome::Fallback &&
        scan_->encoderFallbackFrames.fetch_add(1, std::memory_order_relaxed) == 0)
      spdlog::warn("scan {}: no encoder position ({}); placing frames at transport.speed_mm_s", scan_->id, p.why);
    if (p.originSet) scan_->encoderOriginMm.store(*encoderPlacement_->originMm(), std::memory_order_relaxed);
    rec.transportMm = p.transportMm;
  } else if (nominal_ || !meta.transportMm) {
    const double speed = config_.transport.speedMmS;
    rec.transportMm =
        plan.transportStartMm + (nominal_ && meta.timestampNs != 0
                                     ? speed * 1e-9 * static_cast<double>(meta.timestampNs - firstTsNs_)
                                     : plan.frameStepMm * static_cast<double>(meta.frameId - firstIndex_));
  } else {
    rec.transportMm = *meta.transportMm;
  }
  return true;
}

void AcquisitionStage::grabOne() {
  // One frame.
  std::optional<PoolHandle> h = frames_.tryAcquire();
  if (!h && rt_.lossless()) {
    int spins = 0;
    while (!h && rt_.running() && !commandPending_.load()) {
      rt_.idleWait(spins, rt_.roomBell(),
                   [this] { return frames_.available() > 0 || commandPending_.load(std::memory_order_relaxed); });
      h = frames_.tryAcquire();
    }
    if (!h) return;
  }
  const Sensor &sensor = openSensor_; // this thread's copy: no lock per frame
  const int type = sensor.bitDepth > 8 ? CV_16UC1 : CV_8UC1;
  cv::Mat *dst = &scratch_;
  if (h) dst = &frames_.at(*h).image;
  dst->create(sensor.height, sensor.width, type);
  FrameMeta meta;
  GrabStatus st;
  try {
    st = camera_.grab(*dst, meta, std::chrono::milliseconds(100));
  } catch (const std::exception &e) {
    st = GrabStatus::Error;
    publishCameraState(false, e.what());
  }
  if (st != GrabStatus::Frame && h) frames_.release(*h);
  if (st == GrabStatus::Timeout) {
    if (Clock::now() - lastFrame_ > std::chrono::duration<double>(config_.scan.frameTimeoutS)) {
      streaming_ = false; // do not wait on a silent camera's stop
      failCamera(FaultCode::CameraTimeout,
                 fmt::format("no frame from the camera for {:.1f} s", config_.scan.frameTimeoutS));
    }
    return;
  }
  if (st == GrabStatus::EndOfStream) {
    endScan(MsgKind::End);
    return;
  }
  if (st == GrabStatus::Error) {
    const std::string why = camera_.lastError().empty() ? cameraError() : camera_.lastError();
    publishCameraState(false, why);
    spdlog::error("camera failed: {}", why);
    streaming_ = false;
    failCamera(FaultCode::CameraLost, "camera lost: " + why);
    return;
  }
  const auto t0 = monotonicNs(); // the frame has arrived: from here on it is the pipeline's time
  lastFrame_ = Clock::now();
  stats_.bump(stats_.in);
  scan_->framesAcquired.fetch_add(1, std::memory_order_relaxed);
  // Gaps in the camera's counter are frames the camera or the link dropped.
  if (haveFirst_ && meta.frameId > lastIndex_ + 1)
    scan_->framesDropped.fetch_add(static_cast<uint64_t>(meta.frameId - lastIndex_ - 1), std::memory_order_relaxed);
  if (!haveFirst_) {
    firstIndex_ = meta.frameId;
    firstTsNs_ = meta.timestampNs;
    lastIndex_ = meta.frameId; // counters restart with each replay: gaps count within this scan
    haveFirst_ = true;
    indexOrigin_ = fromAcquisition_ ? meta.frameId : 0;
  }
  lastIndex_ = std::max(lastIndex_, meta.frameId);
  nextCounter_ = lastIndex_ + 1 - indexOrigin_;
  // When the exposure happened on this host's clock: what the encoder is read at and the strobe
  // schedule is anchored on.
  const int64_t exposureNs = meta.exposureMonoNs.value_or(meta.hostTimestampNs - exposureDelayNs_);
  if (strobe_) strobe_->onFrame(meta.frameId - indexOrigin_, exposureNs);
  if (!h) { // no buffer: the frame is lost, its light assignment is not (it comes from the counter)
    scan_->framesDropped.fetch_add(1, std::memory_order_relaxed);
    stats_.bump(stats_.drops);
    if (framesPolicy_ == RingPolicy::Fault) {
      rt_.fail(*scan_, FaultCode::Overflow,
               fmt::format("frame pool exhausted ({} buffers): the pipeline fell behind", frames_.capacity()));
    }
    endIfComplete();
    return;
  }
  FrameSlot &slot = frames_.at(*h);
  slot.hostNs = t0;
  slot.exposureNs = exposureNs;
  // Indices count from the sequence origin, so light and stack ordinal follow from them alone.
  slot.record.index = meta.frameId - indexOrigin_;
  slot.record.timestampNs = meta.timestampNs;
  const LightSequence &seq = scan_->setup.plan.sequence;
  slot.record.light = seq.lightOf(slot.record.index);
  if (meta.light && *meta.light != slot.record.light) scan_->lightMismatches.fetch_add(1, std::memory_order_relaxed);
  if (!place(slot.record, meta, exposureNs)) {
    frames_.release(*h);
    return;
  }
  ScanContext *scan = scan_;
  if (scan->recording) {
    frames_.retain(*h);
    if (!rt_.pushPolicy(recordRing_, {MsgKind::Frame, *h, scan}, recordPolicy_, scan, stats_, "record")) {
      frames_.release(*h);
      scan->recordDropped.fetch_add(1, std::memory_order_relaxed);
    }
  }
  if (rt_.pushPolicy(framesRing_, {MsgKind::Frame, *h, scan}, framesPolicy_, scan, stats_, "frames")) {
    stats_.bump(stats_.out);
  } else {
    frames_.release(*h);
    scan->framesDropped.fetch_add(1, std::memory_order_relaxed);
  }
  stats_.latency.record(monotonicNs() - t0);
  endIfComplete();
}

void AcquisitionStage::run() {
  spdlog::info("stage acquisition: {}", applyThreadPlan("ici-acq", config_.pipeline.acquisition));
  const auto reconnect = std::chrono::duration<double>(config_.scan.reconnectIntervalS);
  lastOpenTry_ = Clock::now() - std::chrono::hours(1);
  lastIdleCheck_ = Clock::now();
  lastFrame_ = Clock::now();
  while (rt_.running()) {
    if (commandPending_.load(std::memory_order_acquire)) takeCommand();
    if (!cameraConnected()) {
      if (Clock::now() - lastOpenTry_ >= reconnect) {
        lastOpenTry_ = Clock::now();
        try {
          camera_.close();
        } catch (const std::exception &) {}
        openCamera();
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      continue;
    }
    if (!scan_ || !streaming_) {
      // Idle: no grab() notices a camera that went away, its own health does (Aravis: the control
      // channel's heartbeat). Then the reconnect loop above takes over, and start is refused meanwhile.
      if (Clock::now() - lastIdleCheck_ >= std::chrono::milliseconds(100)) {
        lastIdleCheck_ = Clock::now();
        if (const CameraHealth ch = camera_.health(); !ch.connected) {
          spdlog::error("camera lost while idle: {}", ch.lastError.empty() ? "not connected" : ch.lastError);
          publishCameraState(false, ch.lastError.empty() ? "camera lost while idle" : ch.lastError);
          lastOpenTry_ = Clock::now(); // first reconnect attempt after scan.reconnect_interval_s
          continue;
        }
      }
      // Until a command (which rings) or the next health check; a scan without a stream (a camera
      // that failed) is looked at as often as before.
      const uint32_t ticket = rt_.itemsBell().prepareWait();
      if (commandPending_.load(std::memory_order_acquire) || !rt_.running())
        rt_.itemsBell().cancelWait();
      else
        rt_.itemsBell().wait(ticket, scan_ ? 5'000'000 : 100'000'000);
      continue;
    }
    if (scan_->failed()) { // a later stage failed: stop acquiring
      endScan(MsgKind::Abort);
      continue;
    }
    grabOne();
  }
  if (scan_) {
    scan_->fail(FaultCode::Aborted, "daemon shutting down");
    endScan(MsgKind::Abort);
  }
  try {
    camera_.close();
  } catch (const std::exception &) {}
}

} // namespace ici
