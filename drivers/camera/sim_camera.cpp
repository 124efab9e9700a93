#include "drivers/camera/sim_camera.h"

#include <algorithm>
#include <barrier>
#include <cmath>
#include <thread>

#include "core/clock.h"
#include "core/recon_setup.h"
#include "drivers/encoder/modbus_encoder.h"
#include "sim/renderer.h"

namespace ici {

namespace {
constexpr double kStagePollHz = 100.0;
// Stage mode: exposures the camera holds until they are fetched, as a GigE Vision camera's buffer pool
// does (2 s at 4 frames/s). An exposure older than that is lost.
constexpr int64_t kStageBufferedFrames = 8;
} // namespace

// Splits each frame's rows over the calling thread and `threads − 1` workers that live as long as the
// pool. Two barriers bracket a frame: the job fields are written before the first and read after it;
// the rows are complete when every party has passed the second. Barriers wait on atomics (no lock,
// no allocation per frame).
class SimCamera::RenderPool {
public:
  RenderPool(const sim::Renderer &renderer, int threads)
      : renderer_(renderer), threads_(threads), start_(threads), done_(threads) {
    workers_.reserve(static_cast<size_t>(threads - 1));
    for (int t = 1; t < threads; ++t) workers_.emplace_back([this, t] { work(t); });
  }
  ~RenderPool() {
    quit_ = true;
    start_.arrive_and_wait();
    for (auto &w : workers_) w.join();
  }
  RenderPool(const RenderPool &) = delete;
  RenderPool &operator=(const RenderPool &) = delete;

  // out: created with the renderer's frame type and sensor size.
  void render(const FrameRecord &rec, cv::Mat &out) {
    job_ = &rec;
    out_ = &out;
    start_.arrive_and_wait();
    renderer_.renderFrameRows(rec.transportMm, rec.light, rec.index, out, 0, threads_);
    done_.arrive_and_wait();
  }

private:
  void work(int t) {
    for (;;) {
      start_.arrive_and_wait();
      if (quit_) return;
      renderer_.renderFrameRows(job_->transportMm, job_->light, job_->index, *out_, t, threads_);
      done_.arrive_and_wait();
    }
  }

  const sim::Renderer &renderer_;
  const int threads_;
  std::barrier<> start_;
  std::barrier<> done_;
  // Written by the grabbing thread before start_, read by the workers after it.
  const FrameRecord *job_ = nullptr;
  cv::Mat *out_ = nullptr;
  bool quit_ = false;
  std::vector<std::thread> workers_;
};

SimCamera::SimCamera(SimCameraConfig config) : config_(std::move(config)) {}

SimCamera::~SimCamera() { close(); }

void SimCamera::open() {
  close();
  const std::string what = "sim camera '" + config_.scene + "'";
  try {
    spec_ = sim::buildSpec(config_.scene, {}, config_.overrides);
    if (spec_.name == "custom") spec_.name = config_.scene;
    schedule_ = sim::makeSchedule(spec_);
    renderer_ = std::make_unique<sim::Renderer>(spec_, schedule_.transportMinMm, schedule_.transportMaxMm);
  } catch (const sim::SpecError &e) {
    health_.setError(what + ": " + e.what());
    throw CameraError(what + ": " + e.what());
  }
  SourceScan source;
  source.info = spec_.scanInfo(); // what ici-sim writes into scan.yaml
  source.frameCount = static_cast<int64_t>(schedule_.frames.size());
  try {
    source.plan = planFromFrames(source.info, schedule_.frames);
  } catch (const ReconError &e) {
    renderer_.reset();
    health_.setError(what + ": " + e.what());
    throw CameraError(what + ": the schedule cannot be reconstructed: " + e.what());
  }
  source_ = source;
  if (config_.stage == "encoder" && !stage_) {
    // The simulated world needs the stage's motion, not the fine timing the daemon's own encoder
    // client works for: sampling it at 100 Hz keeps the load on a (Python) stage server low.
    EncoderConfig stage = config_.stageEncoder;
    stage.pollHz = std::min(stage.pollHz, kStagePollHz);
    stage.staleMs = std::max(stage.staleMs, 1000);
    stage_ = std::make_unique<ModbusEncoder>(stage);
    stage_->start(); // connects on its own thread; grab() waits for its first position
  }
  const int threads = config_.renderThreads > 0 ? config_.renderThreads : spec_.render.threads;
  pool_ = std::make_unique<RenderPool>(*renderer_, std::clamp(threads, 1, std::max(1, spec_.sensor.height)));
  if (opens_++ > 0) health_.add(health_.reconnects);
  health_.connected = true;
  health_.clearError();
}

Sensor SimCamera::sensor() const { return {spec_.sensor.width, spec_.sensor.height, spec_.sensor.bitDepth}; }

void SimCamera::start() {
  if (!renderer_) throw CameraError("sim camera '" + config_.scene + "': start() before open()");
  next_ = 0;
  startNs_ = monotonicNs();
  stageIndex_ = schedule_.frames.empty() ? 0 : schedule_.frames.front().index;
  stageOriginMm_.reset();
  stageSpeedMmPerNs_ = 0.0;
  stageLastNs_ = 0;
  started_ = true;
}

void SimCamera::stop() { started_ = false; }

void SimCamera::close() {
  started_ = false;
  if (stage_) stage_->stop();
  stage_.reset();
  pool_.reset(); // before the renderer it borrows
  renderer_.reset();
  source_.reset();
  health_.connected = false;
}

GrabStatus SimCamera::grab(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) {
  if (!started_) {
    health_.setError("sim camera '" + config_.scene + "': grab() before start()");
    return GrabStatus::Error;
  }
  if (stage_) return grabOnStage(dst, meta, timeout);
  if (next_ >= schedule_.frames.size()) return GrabStatus::EndOfStream;
  const FrameRecord &rec = schedule_.frames[next_];
  if (config_.frameRateHz > 0.0) {
    // Paced by frame index: a dropped frame leaves its slot empty, as on the line.
    const auto sinceFirst = static_cast<double>(rec.index - schedule_.frames.front().index);
    const int64_t dueNs = startNs_ + std::llround(sinceFirst * 1e9 / config_.frameRateHz);
    const int64_t deadlineNs = monotonicNs() + std::chrono::nanoseconds(timeout).count();
    if (dueNs > deadlineNs) {
      sleepUntilNs(deadlineNs);
      return GrabStatus::Timeout;
    }
    sleepUntilNs(dueNs);
  }
  dst.create(spec_.sensor.height, spec_.sensor.width, renderer_->frameType());
  const int64_t exposureNs = monotonicNs();
  pool_->render(rec, dst);
  meta = recordedMeta(rec, monotonicNs());
  meta.exposureMonoNs = exposureNs;
  ++next_;
  health_.add(health_.framesCompleted);
  return GrabStatus::Frame;
}

// Stage mode. The camera exposes on its own clock (start + k / rate) whether or not anyone grabs and
// holds its last kStageBufferedFrames exposures: an older exposure not fetched yet is lost (a gap in the
// counter), as on a line camera whose buffers are full. The object position is the stage's at the
// exposure, also for a frame fetched late (the encoder client keeps seconds of history); when the
// stage's encoder stops answering the stage is assumed to keep its last speed (the motion does not stop
// because its reader did).
GrabStatus SimCamera::grabOnStage(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) {
  const double periodNs = 1e9 / config_.frameRateHz;
  const int64_t first = schedule_.frames.front().index;
  auto dueOf = [&](int64_t k) { return startNs_ + std::llround(static_cast<double>(k - first) * periodNs); };
  const int64_t now = monotonicNs();
  const int64_t exposed = // the newest exposure so far
      now < startNs_ ? first - 1 : first + static_cast<int64_t>(std::floor(static_cast<double>(now - startNs_) / periodNs));
  stageIndex_ = std::max(stageIndex_, exposed - kStageBufferedFrames + 1);
  const int64_t dueNs = dueOf(stageIndex_);
  if (dueNs > now + std::chrono::nanoseconds(timeout).count()) {
    sleepForNs(std::chrono::nanoseconds(timeout).count());
    return GrabStatus::Timeout;
  }
  sleepUntilNs(dueNs);
  // The encoder's sample after the exposure arrives within a poll period or two.
  std::optional<double> pos = stage_->positionAt(dueNs);
  for (int i = 0; !pos && i < 50 && stage_->fresh(); ++i) {
    sleepForNs(1'000'000);
    pos = stage_->positionAt(dueNs);
  }
  if (pos) {
    if (stageLastNs_ != 0 && dueNs > stageLastNs_)
      stageSpeedMmPerNs_ = (*pos - stageLastMm_) / static_cast<double>(dueNs - stageLastNs_);
  } else if (stageOriginMm_) {
    pos = stageLastMm_ + stageSpeedMmPerNs_ * static_cast<double>(dueNs - stageLastNs_);
  } else {
    ++stageIndex_; // no position yet: nothing to expose against
    health_.setError("sim camera '" + config_.scene + "': stage encoder: " + stage_->status());
    return GrabStatus::Timeout;
  }
  stageLastMm_ = *pos;
  stageLastNs_ = dueNs;
  if (!stageOriginMm_) stageOriginMm_ = *pos;
  FrameRecord rec;
  rec.index = stageIndex_;
  rec.timestampNs = dueNs; // this camera's clock is the host's (as with a PTP-synchronised camera)
  rec.transportMm = schedule_.frames.front().transportMm + (*pos - *stageOriginMm_);
  rec.light = static_cast<int>(stageIndex_ % static_cast<int64_t>(spec_.lights.size()));
  if (rec.transportMm > schedule_.transportMaxMm || rec.transportMm < schedule_.transportMinMm)
    return GrabStatus::EndOfStream; // the object has passed (or the stage runs backwards)
  dst.create(spec_.sensor.height, spec_.sensor.width, renderer_->frameType());
  pool_->render(rec, dst);
  meta = recordedMeta(rec, monotonicNs());
  meta.exposureMonoNs = dueNs;
  ++stageIndex_;
  health_.add(health_.framesCompleted);
  return GrabStatus::Frame;
}

std::optional<SourceScan> SimCamera::sourceScan() const { return source_; }

} // namespace ici
