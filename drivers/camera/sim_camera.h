#pragma once
// The simulated twin of the line camera: renders each frame when grab() asks for it with the simulator
// (sim/), following the scene's frame schedule — its transport positions, lights, time stamps and
// dropped frames (frame ids with gaps) — and ends the stream after the last frame. The pixels are
// bit-identical to what `ici-sim SCENE OUT --set ...` writes for the same scene and overrides.
//
// open() builds the scene (the radiance rasters: the expensive part) and the render threads; a frame
// then allocates nothing: the grabbing thread and render_threads − 1 long-lived workers split its rows.
// start() rewinds to the first frame, so every scan plays the whole schedule.
// Thread-bound: one acquisition thread drives it; health() alone may be called from any thread.

#include <memory>
#include <string>
#include <vector>

#include "drivers/camera/camera.h"
#include "drivers/camera/health_counters.h"
#include "drivers/encoder/encoder_config.h"
#include "sim/schedule.h"
#include "sim/sim_spec.h"

namespace ici {

namespace sim {
class Renderer;
}

struct SimCameraConfig {
  std::string scene = "ei-pyramid";   // an ici-sim preset (ici-sim --list)
  std::vector<std::string> overrides; // "key.path=value", as ici-sim --set
  double frameRateHz = 0.0;           // 0: as fast as grab() is called; else paced on CLOCK_MONOTONIC
  int renderThreads = 0;              // 0: the scene's render.threads
  // `schedule`: frames follow the scene's own transport schedule. `encoder`: the scene rides a real
  // stage: frame k is exposed at start + k / frame_rate_hz and rendered at the position the stage's
  // encoder (stageEncoder, a Modbus TCP server) reports for that instant, relative to the first frame;
  // the stream ends when the object has passed (the schedule's transport range).
  std::string stage = "schedule";
  EncoderConfig stageEncoder;
};

class Encoder;

class SimCamera final : public Camera {
public:
  explicit SimCamera(SimCameraConfig config);
  ~SimCamera() override;
  SimCamera(const SimCamera &) = delete;
  SimCamera &operator=(const SimCamera &) = delete;

  // Throws CameraError naming the scene and the bad key (from the simulator's own check).
  void open() override;
  [[nodiscard]] Sensor sensor() const override;
  void start() override;
  void stop() override;
  void close() override;
  GrabStatus grab(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) override;
  [[nodiscard]] std::string lastError() const override { return health_.error(); }
  [[nodiscard]] CameraHealth health() const override { return health_.snapshot(); }
  [[nodiscard]] std::optional<SourceScan> sourceScan() const override;

  // The scene and schedule being played; valid after open().
  [[nodiscard]] const sim::SimSpec &spec() const { return spec_; }
  [[nodiscard]] const sim::Schedule &schedule() const { return schedule_; }

private:
  class RenderPool;
  GrabStatus grabOnStage(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout);

  SimCameraConfig config_;
  sim::SimSpec spec_;
  sim::Schedule schedule_;
  std::unique_ptr<sim::Renderer> renderer_;
  std::unique_ptr<RenderPool> pool_;
  std::optional<SourceScan> source_;
  bool started_ = false;
  size_t next_ = 0;     // into schedule_.frames
  int64_t startNs_ = 0; // CLOCK_MONOTONIC at start()
  int opens_ = 0;
  camera_detail::HealthCounters health_;
  // Stage mode (config_.stage == "encoder").
  std::unique_ptr<Encoder> stage_;
  int64_t stageIndex_ = 0;       // counter of the next exposure
  std::optional<double> stageOriginMm_; // encoder position of the first frame
  double stageLastMm_ = 0.0, stageSpeedMmPerNs_ = 0.0; // for an encoder that stops answering
  int64_t stageLastNs_ = 0;
};

} // namespace ici
