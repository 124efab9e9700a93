#include "drivers/camera/replay_camera.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include <opencv2/imgcodecs.hpp>

#include "core/clock.h"
#include "core/io/scan_io.h"
#include "core/recon_setup.h"

namespace ici {


ReplayCamera::ReplayCamera(ReplayConfig config) : config_(std::move(config)) {}

ReplayCamera::~ReplayCamera() { close(); }

void ReplayCamera::open() {
  close();
  const std::string what = "replay " + config_.path;
  if (config_.path.empty()) throw CameraError("replay: camera.replay.path is not set");
  try {
    reader_ = std::make_unique<ScanReader>(config_.path);
  } catch (const FormatError &e) {
    health_.setError(what + ": " + e.what());
    throw CameraError(what + ": " + e.what());
  }
  SourceScan source;
  source.info = reader_->info();
  source.frameCount = static_cast<int64_t>(reader_->frames().size());
  try {
    source.plan = planFromFrames(source.info, reader_->frames());
  } catch (const ReconError &e) {
    reader_.reset();
    health_.setError(what + ": " + e.what());
    throw CameraError(what + ": the scan cannot be reconstructed: " + e.what());
  }
  source_ = source;
  paths_.clear();
  paths_.reserve(reader_->frames().size());
  for (const FrameRecord &rec : reader_->frames()) paths_.push_back(reader_->framePath(rec.index).string());
  failed_ = false;
  if (opens_++ > 0) health_.add(health_.reconnects);
  health_.connected = true;
  health_.clearError();
}

Sensor ReplayCamera::sensor() const { return reader_ ? reader_->info().sensor : Sensor{}; }

void ReplayCamera::start() {
  if (!reader_) throw CameraError("replay " + config_.path + ": start() before open()");
  next_ = 0;
  startNs_ = monotonicNs();
  started_ = true;
}

void ReplayCamera::stop() { started_ = false; }

void ReplayCamera::close() {
  started_ = false;
  reader_.reset();
  source_.reset();
  health_.connected = false;
}

GrabStatus ReplayCamera::fail(std::string message) {
  failed_ = true;
  health_.connected = false;
  health_.setError(std::move(message));
  return GrabStatus::Error;
}

std::string ReplayCamera::readFrame(size_t i) {
  const std::string &path = paths_[i];
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return path + ": cannot open: " + std::strerror(errno);
  struct stat st {};
  std::string error;
  if (::fstat(fd, &st) != 0) error = path + ": cannot stat: " + std::strerror(errno);
  else {
    // resize() keeps the capacity: after the largest frame so far, no allocation.
    bytes_.resize(static_cast<size_t>(st.st_size));
    size_t done = 0;
    while (done < bytes_.size()) {
      const ssize_t n = ::read(fd, bytes_.data() + done, bytes_.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        error = path + ": cannot read: " + (n < 0 ? std::strerror(errno) : "file shrank while reading");
        break;
      }
      done += static_cast<size_t>(n);
    }
  }
  ::close(fd);
  if (!error.empty()) return error;
  if (bytes_.empty()) return path + ": empty file";
  try {
    // With a destination of the right size and type, imdecode decodes into it without reallocating.
    const cv::Mat encoded(1, static_cast<int>(bytes_.size()), CV_8UC1, bytes_.data());
    cv::imdecode(encoded, cv::IMREAD_UNCHANGED, &decoded_);
  } catch (const cv::Exception &e) {
    return path + ": cannot decode: " + e.what();
  }
  const Sensor s = reader_->info().sensor;
  const int type = s.bitDepth == 16 ? CV_16UC1 : CV_8UC1;
  if (decoded_.empty()) return path + ": not a readable PNG image";
  if (decoded_.type() != type || decoded_.cols != s.width || decoded_.rows != s.height)
    return path + ": image is " + std::to_string(decoded_.cols) + "x" + std::to_string(decoded_.rows) + " " +
           (decoded_.depth() == CV_16U ? "16" : "8") + "-bit with " + std::to_string(decoded_.channels()) +
           " channel(s) (expected " + std::to_string(s.width) + "x" + std::to_string(s.height) + " " +
           std::to_string(s.bitDepth) + "-bit grayscale, as scan.yaml says)";
  return {};
}

GrabStatus ReplayCamera::grab(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) {
  if (failed_) return GrabStatus::Error;
  if (!started_) {
    health_.setError("replay " + config_.path + ": grab() before start()");
    return GrabStatus::Error;
  }
  const auto &frames = reader_->frames();
  if (next_ >= frames.size()) return GrabStatus::EndOfStream;
  const FrameRecord &rec = frames[next_];
  if (config_.realtime) {
    const int64_t dueNs = startNs_ + (rec.timestampNs - frames.front().timestampNs);
    const int64_t deadlineNs = monotonicNs() + std::chrono::nanoseconds(timeout).count();
    if (dueNs > deadlineNs) {
      sleepUntilNs(deadlineNs);
      return GrabStatus::Timeout;
    }
    sleepUntilNs(dueNs);
  }
  if (std::string error = readFrame(next_); !error.empty())
    return fail("replay " + config_.path + ": frame " + std::to_string(rec.index) + ": " + error);
  const Sensor s = reader_->info().sensor;
  dst.create(s.height, s.width, decoded_.type());
  decoded_.copyTo(dst);
  meta = recordedMeta(rec, monotonicNs());
  ++next_;
  health_.add(health_.framesCompleted);
  return GrabStatus::Frame;
}

std::optional<SourceScan> ReplayCamera::sourceScan() const { return source_; }

} // namespace ici
