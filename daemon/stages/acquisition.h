#pragma once
// The acquisition stage (DESIGN §5, §6): the source of the pipeline. It owns the camera's use: opens it
// (and keeps retrying, also while idle, where its own health notices a camera that went away), starts
// and stops it per scan, grabs each frame into a pooled buffer, gives it its light (from the frame
// counter) and its transport position (nominal, the camera's own, or the stage encoder:
// daemon/encoder_placement.h), drives the strobe schedule, and hands the frame to demux (and the
// recorder). Controller commands (begin, stop, abort) arrive behind an atomic flag and run between frames.
//
// Thread-safety: run() on the acquisition thread; the command and camera-state methods from any thread.

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "core/slot_pool.h"
#include "daemon/encoder_placement.h"
#include "daemon/stage.h"
#include "daemon/stages/slots.h"
#include "drivers/camera/camera.h"

namespace ici {

class StrobeDriver;

class AcquisitionStage {
public:
  // encoder: null unless transport.source is encoder; strobe: null unless strobe.mode is select.
  // acquisitionEnded: the scan's last frame was taken (the daemon moves it to processing).
  AcquisitionStage(const StageRuntime &rt, const DaemonConfig &config, Camera &camera, const Encoder *encoder,
                   StrobeDriver *strobe, SlotPool<FrameSlot> &frames, SpscRing<Msg> &framesRing,
                   SpscRing<Msg> &recordRing, StageStats &stats, std::function<void(ScanContext &)> acquisitionEnded);

  // The stage's loop, until the runtime stops running; closes the camera at the end.
  void run();

  // Controller commands; run() executes them between frames.
  void beginScan(ScanContext *scan);
  void stopScan();
  void abortScan(const std::string &why);

  [[nodiscard]] bool cameraConnected() const { return cameraConnected_.load(std::memory_order_acquire); }
  [[nodiscard]] std::string cameraError() const;
  [[nodiscard]] std::optional<Sensor> sensor() const;
  [[nodiscard]] std::optional<SourceScan> sourceScan() const;

private:
  using Clock = std::chrono::steady_clock;
  enum class Command { None, Begin, Stop, Abort };

  bool openCamera();
  void publishCameraState(bool connected, const std::string &error);
  void takeCommand();
  void beginNext(ScanContext *next);
  void grabOne();
  // Hands the scan's end on (End or Abort) and stops the camera.
  void endScan(MsgKind kind);
  // scan.max_frames counts frames the camera delivered, kept or dropped.
  void endIfComplete();
  // A camera that failed or fell silent during a scan is closed and reopened before the next one.
  void failCamera(FaultCode code, const std::string &why);
  // The frame's transport position; false when the scan has been failed for it.
  bool place(FrameRecord &rec, const FrameMeta &meta, int64_t exposureNs);

  const StageRuntime &rt_;
  const DaemonConfig &config_;
  Camera &camera_;
  const Encoder *encoder_;
  StrobeDriver *strobe_;
  SlotPool<FrameSlot> &frames_;
  SpscRing<Msg> &framesRing_, &recordRing_;
  StageStats &stats_;
  std::function<void(ScanContext &)> acquisitionEnded_;
  std::optional<EncoderPlacement> encoderPlacement_;

  // Commands (any thread → this one).
  std::atomic<bool> commandPending_{false};
  std::mutex commandMutex_;
  Command command_ = Command::None;
  ScanContext *commandScan_ = nullptr;
  std::string commandWhy_;

  // Camera state (this thread writes; readers take the lock).
  std::atomic<bool> cameraConnected_{false};
  mutable std::mutex cameraMutex_; // guards the copies below (written on open/failure only)
  std::string cameraError_ = "opening the camera";
  std::optional<Sensor> sensor_;
  std::optional<SourceScan> sourceScan_;
  Sensor openSensor_; // this thread's own copy of sensor_ (read per frame without the lock)

  // The running scan (this thread only).
  ScanContext *scan_ = nullptr;
  bool streaming_ = false;
  int64_t firstIndex_ = 0, lastIndex_ = 0, firstTsNs_ = 0;
  bool haveFirst_ = false;
  int64_t nextCounter_ = 0; // the strobe's guess of the next scan's first counter
  int64_t indexOrigin_ = 0;
  Clock::time_point lastOpenTry_, lastIdleCheck_, lastFrame_;
  cv::Mat scratch_; // receives frames that are dropped for lack of a buffer
  const RingPolicy framesPolicy_, recordPolicy_;
  const bool nominal_, fromEncoder_, fromAcquisition_;
  const int64_t exposureDelayNs_;
};

} // namespace ici
