#include "drivers/camera/aravis_camera.h"

#include <arv.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <vector>

#include <spdlog/spdlog.h>

#include "drivers/camera/health_counters.h"
#include "core/clock.h"

namespace ici {
namespace {


// GigE Vision 1.x block ids are 16 bits and skip 0 when they wrap (65535 → 1); GEV 2 extended ids
// are 64 bits.
constexpr uint64_t kShortIdLimit = 0xFFFF;

// Owns a GError* for one call: `call(..., err.out())`, then `if (err) ...`.
class GErrorSlot {
public:
  GErrorSlot() = default;
  ~GErrorSlot() { g_clear_error(&error_); }
  GErrorSlot(const GErrorSlot &) = delete;
  GErrorSlot &operator=(const GErrorSlot &) = delete;
  GError **out() {
    g_clear_error(&error_);
    return &error_;
  }
  explicit operator bool() const { return error_ != nullptr; }
  [[nodiscard]] std::string message() const { return error_ && error_->message ? error_->message : "unknown error"; }

private:
  GError *error_ = nullptr;
};

std::string joined(const char **items, guint n) {
  std::string s;
  for (guint i = 0; i < n; ++i) s += (i ? ", " : "") + std::string(items[i] ? items[i] : "?");
  return s;
}

bool contains(const char **items, guint n, const std::string &value) {
  for (guint i = 0; i < n; ++i)
    if (items[i] && value == items[i]) return true;
  return false;
}

bool isIpv4(const std::string &address) {
  GInetAddress *a = g_inet_address_new_from_string(address.c_str());
  if (!a) return false;
  const bool v4 = g_inet_address_get_family(a) == G_SOCKET_FAMILY_IPV4;
  g_object_unref(a);
  return v4;
}

} // namespace

struct AravisCamera::Impl {
  explicit Impl(AravisConfig c) : cfg(std::move(c)), name(cfg.address.empty() ? cfg.deviceId : cfg.address) {}

  AravisConfig cfg;
  std::string name;
  std::string model;
  ArvCamera *camera = nullptr;
  ArvStream *stream = nullptr;
  gulong lostHandler = 0;
  // Set from Aravis' heartbeat thread.
  std::atomic<bool> controlLost{false};
  Sensor sensor;
  ArvPixelFormat pixelFormat = ARV_PIXEL_FORMAT_MONO_8;
  size_t bytesPerPixel = 1;
  bool started = false;
  bool failed = false; // sticky until close()
  int opens = 0;
  int64_t lastCompleteNs = 0;
  // Frame id unwrapping (see kShortIdLimit).
  bool haveId = false;
  uint64_t lastRawId = 0;
  int64_t frameId = 0;
  // Counters of the streams closed so far; the live stream's are added on top.
  uint64_t baseUnderruns = 0, baseMissing = 0, baseResent = 0;
  camera_detail::HealthCounters health;

  [[noreturn]] void fail(const std::string &what) {
    health.setError(name + ": " + what);
    throw CameraError(name + ": " + what);
  }

  GrabStatus lose(const std::string &what) {
    failed = true;
    health.connected = false;
    health.setError(name + ": " + what);
    spdlog::error("camera {}: {}", name, what);
    return GrabStatus::Error;
  }

  static void onControlLost(ArvDevice * /*device*/, gpointer self) {
    static_cast<Impl *>(self)->controlLost.store(true, std::memory_order_relaxed);
  }

  // Copies the stream's own counters into the health snapshot.
  void updateStats() {
    if (!stream) return;
    guint64 completed = 0, failures = 0, underruns = 0;
    arv_stream_get_statistics(stream, &completed, &failures, &underruns);
    health.underruns.store(baseUnderruns + underruns, std::memory_order_relaxed);
    if (ARV_IS_GV_STREAM(stream)) {
      guint64 resent = 0, missing = 0;
      arv_gv_stream_get_statistics(ARV_GV_STREAM(stream), &resent, &missing);
      health.missingPackets.store(baseMissing + missing, std::memory_order_relaxed);
      health.resentPackets.store(baseResent + resent, std::memory_order_relaxed);
    }
  }

  void release() {
    if (stream) {
      updateStats();
      baseUnderruns = health.underruns.load();
      baseMissing = health.missingPackets.load();
      baseResent = health.resentPackets.load();
      g_object_unref(stream); // joins the receive thread and frees its buffers
      stream = nullptr;
    }
    if (camera) {
      if (lostHandler) g_signal_handler_disconnect(arv_camera_get_device(camera), lostHandler);
      lostHandler = 0;
      g_object_unref(camera); // gives up control of the device
      camera = nullptr;
    }
    started = false;
    health.connected = false;
  }

  void connect();
  void stopLeftoverAcquisition();
  void configureTransport();
  void configureImage();
  void configureAcquisition();
  void createStream();
};

void AravisCamera::Impl::connect() {
  GErrorSlot err;
  if (!cfg.address.empty()) {
    if (!isIpv4(cfg.address)) fail("camera.aravis.address is not an IPv4 address");
    // An IP address opens the device directly (one GVCP exchange with that address), no discovery.
    camera = arv_camera_new(cfg.address.c_str(), err.out());
    if (!camera) fail("no GigE Vision camera answers (" + err.message() + ")");
  } else {
    if (cfg.deviceId.empty()) fail("neither camera.aravis.address nor camera.aravis.device_id is set");
    // Looking a GigE Vision camera up by id means a broadcast discovery on every interface: only
    // USB3 Vision is searched by id; GigE Vision cameras are opened by address.
    arv_disable_interface("GigEVision");
    camera = arv_camera_new(cfg.deviceId.c_str(), err.out());
    arv_enable_interface("GigEVision");
    if (!camera) fail("no USB3 Vision camera with this device id (" + err.message() + ")");
  }
  const char *vendor = arv_camera_get_vendor_name(camera, nullptr);
  const char *modelName = arv_camera_get_model_name(camera, nullptr);
  model = std::string(vendor ? vendor : "") + (vendor && modelName ? " " : "") + (modelName ? modelName : "");
  if (model.empty()) model = "the camera";
}

void AravisCamera::Impl::stopLeftoverAcquisition() {
  // A controller that went away mid-acquisition (this daemon before a reconnect, one that crashed)
  // can leave the camera acquiring: many cameras then refuse the settings below (TLParamsLocked), and
  // Aravis' fake keeps sending to the old controller's stream port. Stop it before anything else; a
  // camera that was not acquiring ignores the command.
  GErrorSlot err;
  arv_camera_stop_acquisition(camera, err.out());
  if (err) spdlog::debug("camera {}: stopping a leftover acquisition: {}", name, err.message());
}

void AravisCamera::Impl::configureTransport() {
  if (!arv_camera_is_gv_device(camera)) return;
  // The packet socket needs CAP_NET_RAW and bypasses the firewall; plain UDP sockets are the default.
  arv_camera_gv_set_stream_options(camera, cfg.packetSocket ? ARV_GV_STREAM_OPTION_NONE
                                                            : ARV_GV_STREAM_OPTION_PACKET_SOCKET_DISABLED);
  GErrorSlot err;
  if (cfg.packetSize > 0) {
    arv_camera_gv_set_packet_size_adjustment(camera, ARV_GV_PACKET_SIZE_ADJUSTMENT_NEVER);
    arv_camera_gv_set_packet_size(camera, cfg.packetSize, err.out());
    if (err) fail("packet size " + std::to_string(cfg.packetSize) + " rejected by " + model + ": " + err.message());
  } else {
    const guint size = arv_camera_gv_auto_packet_size(camera, err.out());
    if (err) spdlog::warn("camera {}: packet size negotiation failed ({}); keeping the camera's", name, err.message());
    else spdlog::info("camera {}: packet size {} bytes", name, size);
  }
}

void AravisCamera::Impl::configureImage() {
  GErrorSlot err;
  if (cfg.pixelFormat != "Mono8" && cfg.pixelFormat != "Mono16")
    fail("pixel format " + cfg.pixelFormat + " is not one icid reads (Mono8, Mono16)");
  guint n = 0;
  const char **formats = arv_camera_dup_available_pixel_formats_as_strings(camera, &n, err.out());
  if (err) fail("cannot list the pixel formats of " + model + ": " + err.message());
  const bool offered = contains(formats, n, cfg.pixelFormat);
  const std::string offers = joined(formats, n);
  g_free(formats);
  if (!offered) fail("pixel format " + cfg.pixelFormat + " not supported by " + model + "; it offers: " + offers);
  arv_camera_set_pixel_format_from_string(camera, cfg.pixelFormat.c_str(), err.out());
  if (err) fail("cannot set pixel format " + cfg.pixelFormat + ": " + err.message());
  pixelFormat = cfg.pixelFormat == "Mono16" ? ARV_PIXEL_FORMAT_MONO_16 : ARV_PIXEL_FORMAT_MONO_8;
  bytesPerPixel = cfg.pixelFormat == "Mono16" ? 2 : 1;

  gint sensorW = 0, sensorH = 0;
  arv_camera_get_sensor_size(camera, &sensorW, &sensorH, err.out());
  if (err) fail("cannot read the sensor size: " + err.message());
  const int w = cfg.roiWidth > 0 ? cfg.roiWidth : sensorW - cfg.roiX;
  const int h = cfg.roiHeight > 0 ? cfg.roiHeight : sensorH - cfg.roiY;
  const std::string roi = std::to_string(cfg.roiX) + "," + std::to_string(cfg.roiY) + " " + std::to_string(w) +
                          "x" + std::to_string(h);
  if (w <= 0 || h <= 0 || cfg.roiX + w > sensorW || cfg.roiY + h > sensorH)
    fail("ROI " + roi + " does not fit the " + std::to_string(sensorW) + "x" + std::to_string(sensorH) +
         " sensor of " + model);
  arv_camera_set_region(camera, cfg.roiX, cfg.roiY, w, h, err.out());
  if (err) fail("ROI " + roi + " rejected by " + model + ": " + err.message());
  gint x = 0, y = 0, gw = 0, gh = 0;
  arv_camera_get_region(camera, &x, &y, &gw, &gh, err.out());
  if (err) fail("cannot read back the ROI: " + err.message());
  // A camera rounds to its increments; the optics in the config assume the region asked for.
  if (x != cfg.roiX || y != cfg.roiY || gw != w || gh != h)
    fail("ROI " + roi + " not accepted by " + model + " (it set " + std::to_string(x) + "," + std::to_string(y) +
         " " + std::to_string(gw) + "x" + std::to_string(gh) + "; width step " +
         std::to_string(arv_camera_get_width_increment(camera, nullptr)) + ")");
  sensor = {gw, gh, cfg.pixelFormat == "Mono16" ? 16 : 8};

  if (cfg.exposureUs) {
    if (arv_camera_is_exposure_auto_available(camera, nullptr))
      arv_camera_set_exposure_time_auto(camera, ARV_AUTO_OFF, nullptr);
    arv_camera_set_exposure_time(camera, *cfg.exposureUs, err.out());
    if (err) fail("exposure " + std::to_string(*cfg.exposureUs) + " us rejected by " + model + ": " + err.message());
  }
  if (cfg.gainDb) {
    if (!arv_camera_is_gain_available(camera, nullptr))
      fail("camera.aravis.gain_db is set but " + model + " has no gain");
    if (arv_camera_is_gain_auto_available(camera, nullptr)) arv_camera_set_gain_auto(camera, ARV_AUTO_OFF, nullptr);
    arv_camera_set_gain(camera, *cfg.gainDb, err.out());
    if (err) fail("gain " + std::to_string(*cfg.gainDb) + " dB rejected by " + model + ": " + err.message());
  }
}

void AravisCamera::Impl::configureAcquisition() {
  GErrorSlot err;
  arv_camera_set_acquisition_mode(camera, ARV_ACQUISITION_MODE_CONTINUOUS, err.out());
  if (err) fail("cannot select continuous acquisition: " + err.message());
  if (cfg.trigger == "hardware") {
    guint n = 0;
    const char **sources = arv_camera_dup_available_trigger_sources(camera, &n, err.out());
    if (err) fail("cannot list the trigger sources of " + model + ": " + err.message());
    const bool offered = contains(sources, n, cfg.triggerSource);
    const std::string offers = joined(sources, n);
    g_free(sources);
    if (!offered)
      fail("trigger source " + cfg.triggerSource + " not offered by " + model + "; it offers: " + offers);
    // FrameStart on the rising edge of the line, every other trigger off.
    arv_camera_set_trigger(camera, cfg.triggerSource.c_str(), err.out());
    if (err) fail("cannot set the hardware trigger on " + cfg.triggerSource + ": " + err.message());
  } else {
    arv_camera_clear_triggers(camera, err.out());
    if (err) spdlog::warn("camera {}: cannot clear the triggers ({})", name, err.message());
    if (cfg.frameRateHz > 0.0) {
      arv_camera_set_frame_rate(camera, cfg.frameRateHz, err.out());
      if (err)
        fail("frame rate " + std::to_string(cfg.frameRateHz) + " Hz rejected by " + model + ": " + err.message());
    }
  }
  // One at a time, in order: a selector (LineSelector) must be set before the features it selects.
  for (const std::string &f : cfg.features) {
    GErrorSlot ferr;
    if (!arv_device_set_features_from_string(arv_camera_get_device(camera), f.c_str(), ferr.out()) || ferr)
      fail("feature " + f + " rejected by " + model + ": " + (ferr ? ferr.message() : std::string("unknown feature")));
  }
}

void AravisCamera::Impl::createStream() {
  GErrorSlot err;
  const guint payload = arv_camera_get_payload(camera, err.out());
  if (err || payload == 0) fail("cannot read the payload size: " + err.message());
  stream = arv_camera_create_stream(camera, nullptr, nullptr, err.out());
  if (!stream) fail("cannot open the stream channel: " + err.message());
  if (ARV_IS_GV_STREAM(stream)) {
    g_object_set(stream, "packet-resend",
                 cfg.packetResend ? ARV_GV_STREAM_PACKET_RESEND_ALWAYS : ARV_GV_STREAM_PACKET_RESEND_NEVER, nullptr);
    if (cfg.socketBufferBytes > 0)
      g_object_set(stream, "socket-buffer", ARV_GV_STREAM_SOCKET_BUFFER_FIXED, "socket-buffer-size",
                   cfg.socketBufferBytes, nullptr);
    else g_object_set(stream, "socket-buffer", ARV_GV_STREAM_SOCKET_BUFFER_AUTO, nullptr);
    if (cfg.packetTimeoutMs > 0)
      g_object_set(stream, "packet-timeout", static_cast<guint>(cfg.packetTimeoutMs) * 1000u, nullptr); // µs
    if (cfg.frameRetentionMs > 0)
      g_object_set(stream, "frame-retention", static_cast<guint>(cfg.frameRetentionMs) * 1000u, nullptr); // µs
  }
  // The whole buffer set, once: grab() only cycles these.
  for (int i = 0; i < cfg.bufferCount; ++i) arv_stream_push_buffer(stream, arv_buffer_new_allocate(payload));
}

AravisCamera::AravisCamera(AravisConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {}

AravisCamera::~AravisCamera() { close(); }

void AravisCamera::open() {
  close();
  Impl &d = *impl_;
  d.failed = false;
  d.controlLost = false;
  try {
    d.connect();
    d.stopLeftoverAcquisition();
    d.configureTransport();
    d.configureImage();
    d.configureAcquisition();
    d.createStream();
  } catch (...) {
    d.release();
    throw;
  }
  d.lostHandler = g_signal_connect(arv_camera_get_device(d.camera), "control-lost",
                                   G_CALLBACK(&Impl::onControlLost), &d);
  if (d.opens++ > 0) d.health.add(d.health.reconnects);
  d.health.connected = true;
  d.health.clearError();
  spdlog::info("camera {}: {} open, {}x{} {}, {} buffers", d.name, d.model, d.sensor.width, d.sensor.height,
               d.cfg.pixelFormat, d.cfg.bufferCount);
}

Sensor AravisCamera::sensor() const { return impl_->sensor; }

void AravisCamera::start() {
  Impl &d = *impl_;
  if (!d.camera) throw CameraError(d.name + ": start() before open()");
  // Frames left over from a previous start() are stale: give their buffers back first.
  while (ArvBuffer *b = arv_stream_try_pop_buffer(d.stream)) arv_stream_push_buffer(d.stream, b);
  d.haveId = false;
  GErrorSlot err;
  arv_camera_start_acquisition(d.camera, err.out());
  if (err) d.fail("cannot start the acquisition: " + err.message());
  d.lastCompleteNs = monotonicNs();
  d.started = true;
}

void AravisCamera::stop() {
  Impl &d = *impl_;
  if (!d.camera || !d.started) return;
  d.started = false;
  // A camera that no longer answers its control channel cannot stop; asking only waits out the retries.
  if (d.controlLost.load(std::memory_order_relaxed)) return;
  GErrorSlot err;
  arv_camera_stop_acquisition(d.camera, err.out());
  if (err) spdlog::warn("camera {}: stopping the acquisition failed: {}", d.name, err.message());
}

void AravisCamera::close() {
  stop();
  impl_->release();
}

GrabStatus AravisCamera::grab(cv::Mat &dst, FrameMeta &meta, std::chrono::milliseconds timeout) {
  Impl &d = *impl_;
  if (d.failed) return GrabStatus::Error;
  if (!d.started) {
    d.health.setError(d.name + ": grab() before start()");
    return GrabStatus::Error;
  }
  const int64_t deadlineNs = monotonicNs() + std::chrono::nanoseconds(timeout).count();
  for (;;) {
    if (d.controlLost.load(std::memory_order_relaxed))
      return d.lose("control channel lost: the camera stopped answering (gone, powered off or unplugged?)");
    const int64_t remainingUs = std::max<int64_t>(0, (deadlineNs - monotonicNs()) / 1000);
    ArvBuffer *b = arv_stream_timeout_pop_buffer(d.stream, static_cast<guint64>(remainingUs));
    if (!b) {
      d.updateStats();
      const int64_t quietMs = (monotonicNs() - d.lastCompleteNs) / 1'000'000;
      // With a hardware trigger silence is normal (no part on the line); free-running it is not.
      if (d.cfg.trigger == "free" && d.cfg.noFrameTimeoutMs > 0 && quietMs >= d.cfg.noFrameTimeoutMs)
        return d.lose("no complete frame for " + std::to_string(quietMs) +
                      " ms while free-running (camera gone, or its stream does not reach this host)");
      return GrabStatus::Timeout;
    }
    const int64_t hostNs = monotonicNs();
    bool complete = arv_buffer_get_status(b) == ARV_BUFFER_STATUS_SUCCESS &&
                    arv_buffer_get_image_pixel_format(b) == d.pixelFormat &&
                    arv_buffer_get_image_width(b) == d.sensor.width &&
                    arv_buffer_get_image_height(b) == d.sensor.height;
    const uint8_t *data = nullptr;
    size_t size = 0;
    gint padX = 0, padY = 0;
    const size_t rowBytes = static_cast<size_t>(d.sensor.width) * d.bytesPerPixel;
    if (complete) {
      data = static_cast<const uint8_t *>(arv_buffer_get_image_data(b, &size));
      arv_buffer_get_image_padding(b, &padX, &padY);
      const size_t stride = rowBytes + static_cast<size_t>(std::max(0, padX));
      complete = data && size >= stride * static_cast<size_t>(d.sensor.height - 1) + rowBytes;
    }
    if (!complete) {
      d.health.add(d.health.framesIncomplete);
      arv_stream_push_buffer(d.stream, b);
      d.updateStats();
      continue; // keep waiting within the timeout
    }
    dst.create(d.sensor.height, d.sensor.width, d.sensor.bitDepth == 16 ? CV_16UC1 : CV_8UC1);
    const size_t stride = rowBytes + static_cast<size_t>(std::max(0, padX));
    for (int r = 0; r < d.sensor.height; ++r)
      std::memcpy(dst.ptr(r), data + static_cast<size_t>(r) * stride, rowBytes);
    const uint64_t raw = arv_buffer_get_frame_id(b);
    meta.timestampNs = static_cast<int64_t>(arv_buffer_get_timestamp(b));
    arv_stream_push_buffer(d.stream, b);

    if (!d.haveId) d.frameId = static_cast<int64_t>(raw);
    else if (raw > kShortIdLimit || d.lastRawId > kShortIdLimit)
      d.frameId += static_cast<int64_t>(raw - d.lastRawId);
    else d.frameId += static_cast<int64_t>((raw + kShortIdLimit - d.lastRawId) % kShortIdLimit);
    d.haveId = true;
    d.lastRawId = raw;
    meta.frameId = d.frameId;
    meta.hostTimestampNs = hostNs;
    meta.transportMm.reset();
    meta.light.reset();
    d.lastCompleteNs = hostNs;
    d.health.add(d.health.framesCompleted);
    d.updateStats();
    return GrabStatus::Frame;
  }
}

std::string AravisCamera::lastError() const { return impl_->health.error(); }

CameraHealth AravisCamera::health() const {
  CameraHealth h = impl_->health.snapshot();
  // The heartbeat runs while the device is open, scanning or not: a camera lost while idle shows here.
  if (h.connected && impl_->controlLost.load(std::memory_order_relaxed)) {
    h.connected = false;
    h.lastError = impl_->name + ": control channel lost: the camera stopped answering (gone, powered off or unplugged?)";
  }
  return h;
}

const std::string &AravisCamera::name() const { return impl_->name; }

std::string AravisCamera::model() const { return impl_->model; }

} // namespace ici
