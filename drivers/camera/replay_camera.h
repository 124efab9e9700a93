#pragma once
// Plays a recorded ici-scan/1 directory (core/io/scan_io.h) as a camera: every frame of frames.csv in
// order, with its recorded index, time stamp, transport position and light, then EndOfStream. With
// `realtime` the frames come at the recorded pace (time stamp differences on CLOCK_MONOTONIC), else as
// fast as grab() is called. A frame file that is missing or does not decode to the scan's sensor is a
// GrabStatus::Error naming the file. start() rewinds to the first frame.
//
// PNG decoding allocates inside libpng/OpenCV; the file bytes and the decoded image go to buffers that
// are reused from frame to frame.
// Thread-bound: one acquisition thread drives it; health() alone may be called from any thread.

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "drivers/camera/camera.h"
#include "drivers/camera/health_counters.h"

namespace ici {

class ScanReader;

struct ReplayConfig {
  std::string path;      // the scan directory (scan.yaml, frames.csv, frames/)
  bool realtime = false; // pace by the recorded time stamps
};

class ReplayCamera final : public Camera {
public:
  explicit ReplayCamera(ReplayConfig config);
  ~ReplayCamera() override;
  ReplayCamera(const ReplayCamera &) = delete;
  ReplayCamera &operator=(const ReplayCamera &) = delete;

  // Reads scan.yaml and frames.csv. Throws CameraError with the reader's FILE:LINE: FIELD message.
  void open() override;
  [[nodiscard]] Sensor sensor() const override;
  void start() override;
  void stop() override;
  void close() override;
  GrabStatus grab(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) override;
  [[nodiscard]] std::string lastError() const override { return health_.error(); }
  [[nodiscard]] CameraHealth health() const override { return health_.snapshot(); }
  [[nodiscard]] std::optional<SourceScan> sourceScan() const override;

private:
  GrabStatus fail(std::string message);
  // Reads and decodes one frame file into decoded_; returns the error text, empty on success.
  std::string readFrame(size_t i);

  ReplayConfig config_;
  std::unique_ptr<ScanReader> reader_;
  std::vector<std::string> paths_; // per frame, built at open()
  std::optional<SourceScan> source_;
  std::vector<unsigned char> bytes_; // the PNG file, reused
  cv::Mat decoded_;                  // reused
  bool started_ = false;
  bool failed_ = false;
  size_t next_ = 0;
  int64_t startNs_ = 0;
  int opens_ = 0;
  camera_detail::HealthCounters health_;
};

} // namespace ici
