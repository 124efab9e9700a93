#include "daemon/daemon_config.h"

#include <algorithm>
#include <sstream>

#include "config/recon_config.h"
#include "daemon/embedded_config.h"

namespace ici {

using config::ConfigError;
using config::Schema;

namespace {

void declareRing(Schema &s, const std::string &key, RingConfig *r, const std::string &what) {
  s.integer(key + ".capacity", &r->capacity, 2, 1 << 16, "slots of the " + what + " ring");
  s.text(key + ".policy", &r->policy, {"drop", "fault", "block"},
         "when the " + what + " ring is full: drop the item and count it, fault the scan, or block the producer");
}

void declareThread(Schema &s, const std::string &key, StageThreadConfig *t, const std::string &what) {
  s.integer(key + ".cpu", &t->cpu, -1, 1023, "CPU the " + what + " thread is pinned to; -1 = not pinned");
  s.integer(key + ".rt_priority", &t->rtPriority, 0, 99,
            "SCHED_FIFO priority of the " + what + " thread; 0 = normal scheduling (needs CAP_SYS_NICE; a "
            "warning and normal scheduling when not permitted)");
}

std::vector<std::string> splitNames(const std::string &text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    item.erase(0, item.find_first_not_of(' '));
    item.erase(item.find_last_not_of(' ') + 1);
    out.push_back(item);
  }
  return out;
}

void declareRecipe(Schema &s, Recipe *r) {
  s.text("name", &r->name, {}, "the recipe's name (unique, non-empty); its index in the list is Modbus holding 3");
  s.optionalRange("height_range_mm", &r->heightRangeMm,
                  "heights searched [min, max] in mm for scans of this recipe; null = recon.match.height_range_mm");
  s.numbers("region_mm", &r->regionMm, -1e6, 1e6, 0, 4,
            "[x0, y0, x1, y1] in the result grid's object coordinates (mm) judged by the tolerances; [] = the "
            "whole grid. Region cells outside the grid count as uncovered");
  s.optionalNumber("height_min_mm", &r->heightMinMm, -1e6, 1e6,
                   "the robust minimum of the valid heights in the region must be at least this; null = no check");
  s.optionalNumber("height_max_mm", &r->heightMaxMm, -1e6, 1e6,
                   "the robust maximum of the valid heights in the region must be at most this; null = no check");
  s.number("robust_fraction", &r->robustFraction, 0, 0.49,
           "fraction of the valid heights ignored at each end for the robust minimum / maximum (0 = the extremes)");
  s.optionalNumber("coverage_min", &r->coverageMin, 0, 1,
                   "fraction of the region's cells with confidence >= 0.1 must be at least this; null = no check");
  s.optionalNumber("mean_confidence_min", &r->meanConfidenceMin, 0, 1,
                   "mean confidence over the region must be at least this; null = no check");
}

void validateRecipes(const std::vector<Recipe> &recipes) {
  for (size_t i = 0; i < recipes.size(); ++i) {
    const Recipe &r = recipes[i];
    const std::string at = "recipes[" + std::to_string(i) + "].";
    if (r.name.empty()) throw ConfigError(at + "name: must not be empty");
    for (size_t j = 0; j < i; ++j) {
      if (recipes[j].name == r.name)
        throw ConfigError(at + "name: '" + r.name + "' is already the name of recipes[" + std::to_string(j) + "]");
    }
    if (!r.regionMm.empty()) {
      if (r.regionMm.size() != 4) throw ConfigError(at + "region_mm: expected [x0, y0, x1, y1] or []");
      if (!(r.regionMm[2] > r.regionMm[0])) throw ConfigError(at + "region_mm: x1 must be greater than x0");
      if (!(r.regionMm[3] > r.regionMm[1])) throw ConfigError(at + "region_mm: y1 must be greater than y0");
    }
    if (r.heightMinMm && r.heightMaxMm && *r.heightMinMm > *r.heightMaxMm)
      throw ConfigError(at + "height_min_mm: greater than height_max_mm (" + std::to_string(*r.heightMinMm) +
                        " > " + std::to_string(*r.heightMaxMm) + ")");
  }
}

void validate(const DaemonConfig &c) {
  config::validateRecon(c.recon);
  validateCameraConfig(c.camera, "camera");
  validateModbusConfig(c.modbus, "modbus");
  validateDdsConfig(c.dds, "dds");
  const auto &g = c.geometry;
  if (g.lightDirections.size() % 3 != 0)
    throw ConfigError("geometry.light_directions: " + std::to_string(g.lightDirections.size()) +
                      " numbers; expected 3 per light (x, y, up)");
  const size_t lights = g.lightDirections.size() / 3;
  const auto names = splitNames(g.lightNames);
  if (names.size() != lights)
    throw ConfigError("geometry.light_names: " + std::to_string(names.size()) + " names for " +
                      std::to_string(lights) + " light directions");
  for (int l : g.sequence) {
    if (l < 0 || static_cast<size_t>(l) >= lights)
      throw ConfigError("geometry.sequence: light " + std::to_string(l) + " does not exist (" +
                        std::to_string(lights) + " lights)");
  }
  if (!g.principalPointPx.empty() && g.principalPointPx.size() != 2)
    throw ConfigError("geometry.principal_point_px: expected [u0, v0] or []");
  if (c.transport.source == "encoder") validateEncoderConfig(c.transport.encoder, "transport.encoder");
  validateStrobeConfig(c.strobe, static_cast<int>(lights), "strobe");
  if (c.strobe.mode == "camera" && c.camera.driver != "aravis")
    throw ConfigError("strobe.mode: camera routes the lights to a GenICam camera's output lines; camera.driver " +
                      c.camera.driver + " has none (use select with backend sim, or none)");
  if (c.camera.driver == "aravis" && c.transport.frameStepMm == 0.0 && nominalFrameRateHz(c.camera) == 0.0)
    throw ConfigError("transport.frame_step_mm: 0 needs camera.aravis.frame_rate_hz to derive the step from "
                      "transport.speed_mm_s; set one of them");
  if (c.pipeline.matchers < 1) throw ConfigError("pipeline.matchers: at least 1");
  for (const RingConfig *r : {&c.pipeline.estimates, &c.pipeline.rows, &c.pipeline.tiles}) {
    if (r->capacity < 2) throw ConfigError("pipeline rings need at least 2 slots");
  }
  if (c.pipeline.frames.policy == "block")
    throw ConfigError("pipeline.frames.policy: block would stall the camera; use drop or fault");
  if (c.output.dir.empty()) throw ConfigError("output.dir: must not be empty");
  if (c.control.socket.empty()) throw ConfigError("control.socket: must not be empty");
  validateRecipes(c.recipes);
}

} // namespace

void declareDaemon(Schema &s, DaemonConfig *c) {
  declareCameraConfig(s, &c->camera, "camera");

  s.number("geometry.pixel_pitch_mm", &c->geometry.pixelPitchMm, 1e-6, 10,
           "object-space pixel pitch p at h = 0 (live cameras; sim and replay describe their own scan)");
  s.optionalNumber("geometry.projection_center_mm", &c->geometry.projectionCenterMm, -1e6, 1e6,
                   "signed projection-centre distance Zc (DESIGN §1): > 0 entocentric, < 0 hypercentric, null "
                   "telecentric (cannot measure height)");
  s.numbers("geometry.principal_point_px", &c->geometry.principalPointPx, -1e5, 1e5, 0, 2,
            "[u0, v0] in px; [] = the sensor centre");
  s.numbers("geometry.light_directions", &c->geometry.lightDirections, -1, 1, 3, 3 * 8,
            "unit vectors surface → light, object axes (x, y, up), three numbers per light");
  s.text("geometry.light_names", &c->geometry.lightNames, {}, "comma-separated light names, one per direction");
  s.integers("geometry.sequence", &c->geometry.sequence, 0, 7, 0, 64,
             "light that fires for camera frame counter n: sequence[n mod length]; [] = 0, 1, .., S-1");

  s.text("geometry.sequence_origin", &c->geometry.sequenceOrigin, {"counter", "acquisition"},
         "where the light sequence starts: `counter` = at camera frame counter 0 (a strobe controller that follows "
         "the camera's counter); `acquisition` = at each scan's first frame (a controller restarted with the "
         "acquisition; frame indices are then counted from that frame, and a lost first frame shifts the lights)");
  s.text("transport.source", &c->transport.source, {"nominal", "camera", "encoder"},
         "where each frame's transport position comes from: `nominal` = speed_mm_s x the camera's time stamps; "
         "`camera` = the source's own positions (sim, replay) or, for a live camera, its frame counter x "
         "frame_step_mm (a camera triggered by the stage encoder); `encoder` = the stage encoder over Modbus");
  s.number("transport.speed_mm_s", &c->transport.speedMmS, -1e5, 1e5,
           "nominal transport speed in mm/s (+: content moves toward +v)");
  s.number("transport.frame_step_mm", &c->transport.frameStepMm, -1e3, 1e3,
           "nominal transport between consecutive frames; 0 = speed / camera frame rate");

  declareEncoderConfig(s, &c->transport.encoder, "transport.encoder");
  s.integer("transport.encoder.stall_frames", &c->transport.encoderStallFrames, 0, 1'000'000,
            "source encoder: fail the scan (encoder_lost) when this many frames in a row advance less than a tenth "
            "of a frame step (a frozen counter, or a stage that stopped mid-scan); 0 = never. A frame placed more "
            "than half a frame step behind the furthest one fails it at once (the stage ran backwards)");
  s.number("transport.exposure_delay_us", &c->transport.exposureDelayUs, 0, 1e7,
           "source encoder with a camera on its own clock (aravis): time from the middle of an exposure to the "
           "frame's arrival on the host, subtracted from the arrival time stamp before the encoder is "
           "interpolated (sim cameras report their exposure time themselves)");
  declareStrobeConfig(s, &c->strobe, "strobe");

  s.integer("scan.max_frames", &c->scan.maxFrames, 0, 100'000'000,
            "a scan ends after this many frames; 0 = at stop, or when a finite source (sim, replay) ends");
  s.number("scan.frame_timeout_s", &c->scan.frameTimeoutS, 0.05, 3600,
           "no frame for this long while scanning is a camera fault");
  s.number("scan.reconnect_interval_s", &c->scan.reconnectIntervalS, 0.05, 600,
           "how often a camera that failed is reopened");
  s.number("scan.max_dropped_fraction", &c->scan.maxDroppedFraction, 0, 1,
           "a scan that lost more than this share of its frames (dropped / (acquired + dropped): counter gaps, "
           "incomplete frames, full rings) fails with fault frames_lost instead of publishing a result made of "
           "what is left; 1 = never");

  config::declareRecon(s, &c->recon, "recon");

  auto &p = c->pipeline;
  s.integer("pipeline.matchers", &p.matchers, 1, 8, "matching worker threads; light s runs on worker s mod matchers (a worker with no light in the scan helps another: docs/daemon.md)");
  s.integer("pipeline.frame_pool", &p.framePool, 4, 4096, "camera frame buffers allocated at start");
  s.integer("pipeline.estimate_pool", &p.estimatePool, 2, 1024,
            "per-frame estimate buffers between matching and integration");
  s.integer("pipeline.row_pool", &p.rowPool, 4, 1 << 16, "final grid rows buffered between integration and TGV");
  s.integer("pipeline.tile_pool", &p.tilePool, 2, 1024, "finished tiles buffered between TGV and output");
  declareRing(s, "pipeline.frames", &p.frames, "acquisition → demux");
  declareRing(s, "pipeline.lights", &p.lights, "demux → matcher (one per light)");
  declareRing(s, "pipeline.estimates", &p.estimates, "matcher → integrate");
  declareRing(s, "pipeline.rows", &p.rows, "integrate → TGV");
  declareRing(s, "pipeline.tiles", &p.tiles, "TGV → output");
  declareRing(s, "pipeline.record", &p.record, "acquisition → recorder");
  declareThread(s, "pipeline.acquisition", &p.acquisition, "acquisition");
  declareThread(s, "pipeline.demux", &p.demux, "demux");
  declareThread(s, "pipeline.integrate", &p.integrate, "fuse+integrate");
  declareThread(s, "pipeline.tgv", &p.tgv, "TGV+tile");
  declareThread(s, "pipeline.output", &p.output, "output");
  declareThread(s, "pipeline.recorder", &p.recorder, "recorder");
  declareThread(s, "pipeline.strobe", &p.strobe, "strobe (mode select; give it a real-time priority on a line)");
  s.integers("pipeline.matcher_cpus", &p.matcherCpus, 0, 1023, 0, 8, "CPU per matching worker; [] = not pinned");
  s.integer("pipeline.matcher_rt_priority", &p.matcherRtPriority, 0, 99, "SCHED_FIFO priority of the matchers");

  s.text("output.dir", &c->output.dir, {}, "results go to output.dir/<scan id>/ (DESIGN §3 plus scan.json)");
  s.boolean("output.keep_tiles", &c->output.keepTiles, "keep output.dir/<scan id>/tiles/ after assembly");
  s.text("record.dir", &c->record.dir, {}, "raw scans as ici-scan/1 under record.dir/<scan id>/; empty = off");
  declareModbusConfig(s, &c->modbus, "modbus");
  declareDdsConfig(s, &c->dds, "dds");
  s.text("control.socket", &c->control.socket, {}, "path of the local control socket (ici-ctl)");
  s.number("control.client_timeout_s", &c->control.clientTimeoutS, 0.1, 3600,
           "a control client silent this long is disconnected");
  s.text("log.level", &c->log.level, {"trace", "debug", "info", "warn", "error"}, "journal verbosity");
  s.list<Recipe>("recipes", &c->recipes, kMaxRecipes, declareRecipe,
                 "recipes the PLC selects per scan (Modbus holding 3 = index in this list; docs/modbus.md); [] = one "
                 "implicit recipe 0, this config without tolerances (verdict none)");
}

const std::string &embeddedConfig() {
  static const std::string text(kEmbeddedConfig);
  return text;
}

namespace {

// Defaults, then the document, then the overrides, then the cross-field checks.
DaemonConfig loadDocument(const YAML::Node &doc, const std::string &fileName, const std::vector<std::string> &overrides) {
  DaemonConfig c;
  Schema s;
  declareDaemon(s, &c);
  s.load(doc, fileName);
  if (!overrides.empty()) {
    YAML::Node o(YAML::NodeType::Map);
    config::applyOverrides(o, overrides);
    s.load(o, "--set");
  }
  validate(c);
  // strobe.mode camera: the lights hang on the camera's output lines, configured with the camera.
  for (const auto &[feature, value] : cameraStrobeSettings(c.strobe)) c.camera.aravis.features.push_back(feature + "=" + value);
  return c;
}

} // namespace

DaemonConfig loadDaemonConfig(const std::optional<std::string> &path, const std::vector<std::string> &overrides) {
  if (path) return loadDocument(config::loadYamlFile(*path), *path, overrides);
  return parseDaemonConfig(embeddedConfig(), "icid.yaml (embedded)", overrides);
}

DaemonConfig parseDaemonConfig(const std::string &text, const std::string &fileName,
                               const std::vector<std::string> &overrides) {
  return loadDocument(config::parseYaml(text, fileName), fileName, overrides);
}

std::string daemonConfigReference() {
  DaemonConfig c;
  Schema s;
  declareDaemon(s, &c);
  return s.reference();
}

Tolerances Recipe::tolerances() const {
  Tolerances t;
  if (regionMm.size() == 4) t.regionMm = std::array<double, 4>{regionMm[0], regionMm[1], regionMm[2], regionMm[3]};
  t.heightMinMm = heightMinMm;
  t.heightMaxMm = heightMaxMm;
  t.robustFraction = robustFraction;
  t.coverageMin = coverageMin;
  t.meanConfidenceMin = meanConfidenceMin;
  return t;
}

size_t recipeCount(const DaemonConfig &cfg) { return std::max<size_t>(cfg.recipes.size(), 1); }

Recipe recipeAt(const DaemonConfig &cfg, size_t i) {
  if (cfg.recipes.empty()) return Recipe{.name = "default"};
  return cfg.recipes.at(i);
}

RingPolicy ringPolicy(const RingConfig &ring) {
  if (ring.policy == "fault") return RingPolicy::Fault;
  if (ring.policy == "block") return RingPolicy::Block;
  return RingPolicy::Drop;
}

bool cameraPacedByConsumer(const CameraConfig &camera) {
  return (camera.driver == "replay" && !camera.replay.realtime) || (camera.driver == "sim" && camera.sim.frameRateHz == 0.0);
}

double nominalFrameRateHz(const CameraConfig &camera) {
  if (camera.driver == "aravis") return camera.aravis.trigger == "free" ? camera.aravis.frameRateHz : 0.0;
  if (camera.driver == "sim") return camera.sim.frameRateHz;
  return 0.0;
}

ScanInfo liveScanInfo(const DaemonConfig &cfg, const Sensor &sensor) {
  ScanInfo info;
  info.sensor = sensor;
  const auto &g = cfg.geometry;
  info.optics.pixelPitchMm = g.pixelPitchMm;
  info.optics.projectionCenterMm = g.projectionCenterMm;
  info.optics.u0 = g.principalPointPx.empty() ? (sensor.width - 1) / 2.0 : g.principalPointPx[0];
  info.optics.v0 = g.principalPointPx.empty() ? (sensor.height - 1) / 2.0 : g.principalPointPx[1];
  const auto names = splitNames(g.lightNames);
  for (size_t l = 0; l < names.size(); ++l)
    info.lights.push_back({names[l], {g.lightDirections[3 * l], g.lightDirections[3 * l + 1], g.lightDirections[3 * l + 2]}});
  return info;
}

} // namespace ici
