#include "drivers/camera/camera_config.h"

namespace ici {

void declareCameraConfig(config::Schema &s, CameraConfig *c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  s.text(k + "driver", &c->driver, {"sim", "replay", "aravis"},
         "camera backend: `sim` renders a simulated scan, `replay` plays a recorded ici-scan/1 directory, "
         "`aravis` is a GigE Vision / USB3 Vision camera");

  AravisConfig *a = &c->aravis;
  const std::string ka = k + "aravis.";
  s.text(ka + "address", &a->address, {},
         "IPv4 address of the GigE Vision camera, opened directly (no discovery); empty = use device_id");
  s.text(ka + "device_id", &a->deviceId, {},
         "USB3 Vision camera's Aravis device id (Vendor-Model-Serial, see arv-tool-0.8), used when address is "
         "empty; GigE Vision cameras are opened by address only");
  s.text(ka + "pixel_format", &a->pixelFormat, {"Mono8", "Mono16"}, "sensor pixel format");
  s.integer(ka + "roi.x", &a->roiX, 0, 65535, "ROI left column, sensor pixels");
  s.integer(ka + "roi.y", &a->roiY, 0, 65535, "ROI top row, sensor pixels");
  s.integer(ka + "roi.width", &a->roiWidth, 0, 65535, "ROI width in pixels; 0 = to the right edge of the sensor");
  s.integer(ka + "roi.height", &a->roiHeight, 0, 65535, "ROI height in pixels; 0 = to the bottom of the sensor");
  s.optionalNumber(ka + "exposure_us", &a->exposureUs, 1, 1e7,
                   "exposure time in microseconds (auto exposure off); null = leave the camera's");
  s.optionalNumber(ka + "gain_db", &a->gainDb, -20, 60, "analog gain in dB (auto gain off); null = leave the camera's");
  s.number(ka + "frame_rate_hz", &a->frameRateHz, 0, 100000,
           "free-running frame rate; 0 = leave the camera's (ignored with trigger: hardware)");
  s.text(ka + "trigger", &a->trigger, {"free", "hardware"},
         "`free`: the camera runs at its frame rate; `hardware`: one frame per rising edge on trigger_source");
  s.text(ka + "trigger_source", &a->triggerSource, {}, "trigger input line for trigger: hardware, e.g. Line0");
  s.integer(ka + "buffer_count", &a->bufferCount, 2, 1024,
            "stream buffers allocated at open (frames the host may fall behind before underruns)");
  s.boolean(ka + "packet_resend", &a->packetResend,
            "ask the camera to resend missing GVSP packets (on, as GigE links are deployed: a lost packet "
            "costs a resend, not the frame); false = a frame that lost a packet is dropped and counted");
  s.integer(ka + "socket_buffer_bytes", &a->socketBufferBytes, 0, 1 << 30,
            "fixed UDP receive buffer of the stream socket (the kernel caps it at net.core.rmem_max); "
            "0 = one payload (Aravis auto)");
  s.boolean(ka + "packet_socket", &a->packetSocket,
            "use Aravis' packet-socket receiver (needs CAP_NET_RAW); off = ordinary UDP socket");
  s.integer(ka + "packet_size", &a->packetSize, 0, 65535,
            "GVSP packet size in bytes (e.g. 8192 with jumbo frames); 0 = negotiate the largest that passes");
  s.integer(ka + "packet_timeout_ms", &a->packetTimeoutMs, 0, 10000,
            "wait for a missing packet before requesting a resend; 0 = Aravis default");
  s.integer(ka + "frame_retention_ms", &a->frameRetentionMs, 0, 60000,
            "drop an incomplete frame after this long; 0 = Aravis default");
  s.texts(ka + "features", &a->features, 64,
          "GenICam features set after the other settings, in order, as \"Name=Value\" (e.g. [\"LineSelector=Line1\", "
          "\"LineMode=Output\"]); strobe.mode camera appends its line settings");
  s.integer(ka + "no_frame_timeout_ms", &a->noFrameTimeoutMs, 0, 600000,
            "free-running: no complete frame for this long is a camera failure; 0 = never");

  SimCameraConfig *m = &c->sim;
  const std::string km = k + "sim.";
  s.text(km + "scene", &m->scene, {}, "ici-sim preset rendered on the fly (ici-sim --list)");
  s.texts(km + "overrides", &m->overrides, 64,
          "scene parameters as ici-sim --set key=value strings, e.g. [\"transport.frames=64\"]");
  s.number(km + "frame_rate_hz", &m->frameRateHz, 0, 100000,
           "frame pace on the host clock; 0 = as fast as the pipeline takes them");
  s.integer(km + "render_threads", &m->renderThreads, 0, 256, "threads rendering a frame; 0 = the scene's");
  s.text(km + "stage", &m->stage, {"schedule", "encoder"},
         "`schedule` = frames follow the scene's own transport schedule; `encoder` = the scene rides a real stage: "
         "each frame is exposed at the frame rate and rendered at the position the stage encoder "
         "(" + km + "stage_encoder.*) reports for that instant (a simulated camera over a pymodbus stage)");
  declareEncoderConfig(s, &m->stageEncoder, km + "stage_encoder");

  const std::string kr = k + "replay.";
  s.text(kr + "path", &c->replay.path, {}, "ici-scan/1 directory to play");
  s.boolean(kr + "realtime", &c->replay.realtime,
            "pace frames by their recorded time stamps; false = as fast as the pipeline takes them");
}

void validateCameraConfig(const CameraConfig &c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  if (c.driver == "aravis" && c.aravis.address.empty() && c.aravis.deviceId.empty())
    throw config::ConfigError(k + "aravis.address: driver aravis needs an address (or " + k + "aravis.device_id)");
  if (c.driver == "aravis" && c.aravis.trigger == "hardware" && c.aravis.triggerSource.empty())
    throw config::ConfigError(k + "aravis.trigger_source: trigger hardware needs a source line");
  if (c.driver == "replay" && c.replay.path.empty())
    throw config::ConfigError(k + "replay.path: driver replay needs the scan directory");
  if (c.driver == "sim" && c.sim.stage == "encoder") {
    if (c.sim.frameRateHz <= 0.0)
      throw config::ConfigError(k + "sim.frame_rate_hz: stage encoder needs a frame rate (the camera exposes on its own "
                                "clock while the stage moves)");
    validateEncoderConfig(c.sim.stageEncoder, k + "sim.stage_encoder");
  }
  if (c.driver == "sim" && c.sim.scene.empty()) throw config::ConfigError(k + "sim.scene: must name a preset");
}

} // namespace ici
