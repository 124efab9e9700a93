#pragma once
// An in-process GigE Vision camera for tests: Aravis' GV fake camera (GVCP on UDP 3956 of the given
// address) serving the caller's frames instead of its test pattern. The k-th frame it sends after
// construction is frames[k % frames.size()]; all frames have one size and type (CV_8UC1: Mono8,
// CV_16UC1: Mono16), which become the fake sensor's size and default pixel format. A client must
// select that pixel format; it may select a region of the sensor, and gets that part of each frame. A
// frame requested in another format is sent zero-filled and counted in mismatches().
//
// Only one can exist per address and process (the GVCP port is fixed): tests using it take the ctest
// RESOURCE_LOCK gvcamera. Aravis headers stay in the .cpp.
// Thread-safe: frames are sent from Aravis' fake-camera thread; the accessors may be called from any.

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace ici::test {

struct GvFakeOptions {
  double frameRateHz = 100.0;
  std::string address = "127.0.0.1";
  std::string serial = "ICI0001";
  // Pixel formats removed from the camera's GenICam description (e.g. {"Mono16"}): a camera that
  // does not offer them.
  std::vector<std::string> hiddenPixelFormats;
};

class GvFakeCamera {
public:
  // Throws std::runtime_error when the fake cannot bind the address (another camera holds 3956?).
  explicit GvFakeCamera(std::vector<cv::Mat> frames, const GvFakeOptions &options = {});
  ~GvFakeCamera();
  GvFakeCamera(const GvFakeCamera &) = delete;
  GvFakeCamera &operator=(const GvFakeCamera &) = delete;

  [[nodiscard]] const std::string &address() const { return address_; }
  [[nodiscard]] int width() const { return frames_.front().cols; }
  [[nodiscard]] int height() const { return frames_.front().rows; }
  [[nodiscard]] int bitDepth() const { return frames_.front().depth() == CV_16U ? 16 : 8; }

  [[nodiscard]] int64_t framesServed() const { return served_.load(); }
  [[nodiscard]] int64_t mismatches() const { return mismatches_.load(); }
  // Which served frame (0, 1, ...; index into frames modulo its size) a client's frame id denotes: GigE
  // Vision ids are 16 bits and wrap 65535 → 1, so any id congruent to the wire id modulo 65535 works —
  // AravisCamera's unwrapped FrameMeta::frameId included. -1 before the first frame. Valid over the
  // first 65535 frames.
  [[nodiscard]] int64_t servedIndexOf(int64_t frameId) const;
  // The frame served as index k.
  [[nodiscard]] const cv::Mat &frame(int64_t k) const { return frames_[static_cast<size_t>(k) % frames_.size()]; }

  // Aravis' fill-pattern hook, called on the fake's thread for each frame it sends (an ArvBuffer*).
  void fillFrom(void *arvBuffer, uint32_t pixelFormat);

private:

  std::vector<cv::Mat> frames_;
  std::string address_;
  std::string xmlFile_; // the edited GenICam description, removed with the camera
  void *fake_ = nullptr; // ArvGvFakeCamera
  std::atomic<int64_t> served_{0};
  std::atomic<int64_t> mismatches_{0};
  std::atomic<int64_t> firstId_{-1};
};

} // namespace ici::test
