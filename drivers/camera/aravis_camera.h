#pragma once
// A GenICam camera through Aravis 0.8: GigE Vision opened directly by its IP address (never by
// discovery), or USB3 Vision / any Aravis device by its device id. Aravis is wrapped here once: this
// header exposes no Aravis or GLib type.
//
// open() connects, configures (pixel format, ROI, exposure, gain, frame rate or hardware trigger,
// transport) and allocates the stream's fixed set of buffers; start()/stop() start and stop the
// acquisition; grab() pops the next buffer, copies a complete frame into the caller's Mat and always
// gives the buffer back to the stream. Incomplete buffers are counted and not delivered.
//
// A vanished camera — the control channel lost (no heartbeat answer), or, in free-running mode, no
// complete frame for no_frame_timeout_ms — turns grab() into GrabStatus::Error until close(); close()
// then open() reconnects once the camera answers again (counted in CameraHealth::reconnects).
// Health counters are monotonic over the object's life: they survive reconnects.
//
// Thread-bound: one acquisition thread drives it; health() alone may be called from any thread.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "drivers/camera/camera.h"

namespace ici {

struct AravisConfig {
  std::string address;  // IPv4 address of a GigE Vision camera, e.g. "192.168.10.2"
  std::string deviceId; // or a USB3 Vision camera's Aravis device id ("Vendor-Model-Serial"), if address is empty
  std::string pixelFormat = "Mono8"; // Mono8 | Mono16
  // Region of interest in sensor pixels; width/height 0 = the rest of the sensor from the offset.
  int roiX = 0;
  int roiY = 0;
  int roiWidth = 0;
  int roiHeight = 0;
  std::optional<double> exposureUs; // unset: leave the camera's
  std::optional<double> gainDb;     // unset: leave the camera's
  double frameRateHz = 0.0;         // free-running rate; 0 = leave the camera's
  std::string trigger = "free";     // free | hardware
  std::string triggerSource = "Line0";
  int bufferCount = 16;
  // GigE Vision transport.
  bool packetResend = true;
  int socketBufferBytes = 16 << 20; // fixed receive socket buffer; 0 = Aravis sizes it to one payload
  bool packetSocket = false;        // Aravis' packet-socket receiver (needs CAP_NET_RAW); off = plain UDP
  int packetSize = 0;               // GVSP packet size in bytes; 0 = negotiate the largest that passes
  int packetTimeoutMs = 0;          // wait for a missing packet before asking a resend; 0 = Aravis default
  int frameRetentionMs = 0;         // give up on an incomplete frame after; 0 = Aravis default
  int noFrameTimeoutMs = 3000;      // free-running: no complete frame for this long = camera gone; 0 = off
  // GenICam features set in order after the image and acquisition settings, "Name=Value" each (the
  // daemon appends the strobe's LineSelector/LineSource settings of strobe.mode camera).
  std::vector<std::string> features;
};

class AravisCamera final : public Camera {
public:
  explicit AravisCamera(AravisConfig config);
  ~AravisCamera() override;
  AravisCamera(const AravisCamera &) = delete;
  AravisCamera &operator=(const AravisCamera &) = delete;

  // Throws CameraError naming the camera and the cause ("127.0.0.1: no GigE Vision camera answers",
  // "pixel format Mono16 not supported by Aravis Fake; it offers: Mono8, RGB8").
  void open() override;
  [[nodiscard]] Sensor sensor() const override;
  void start() override;
  void stop() override;
  void close() override;
  GrabStatus grab(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) override;
  [[nodiscard]] std::string lastError() const override;
  [[nodiscard]] CameraHealth health() const override;

  // The address or device id: how messages name this camera.
  [[nodiscard]] const std::string &name() const;
  // Vendor and model as the camera reports them; empty before the first open().
  [[nodiscard]] std::string model() const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

} // namespace ici
