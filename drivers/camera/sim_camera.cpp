#include "drivers/camera/sim_camera.h"

#include <algorithm>
#include <barrier>
#include <cmath>
#include <thread>

#include "core/clock.h"
#include "tools/sim/renderer.h"

namespace ici {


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
  started_ = true;
}

void SimCamera::stop() { started_ = false; }

void SimCamera::close() {
  started_ = false;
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
  pool_->render(rec, dst);
  meta = recordedMeta(rec, monotonicNs());
  ++next_;
  health_.add(health_.framesCompleted);
  return GrabStatus::Frame;
}

std::optional<SourceScan> SimCamera::sourceScan() const { return source_; }

} // namespace ici
