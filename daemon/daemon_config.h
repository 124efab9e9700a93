#pragma once
// The daemon's configuration (DESIGN §6): one YAML file, every key declared once in a typed schema that
// loads, validates (FILE:LINE: key: problem), applies --set overrides and generates docs/config.md.
// config/icid.yaml is the embedded default. Plain values; copy freely.

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "config/schema.h"
#include "core/recon_params.h"
#include "core/scan.h"
#include "core/verdict.h"
#include "drivers/camera/camera_config.h"
#include "drivers/dds/dds_config.h"
#include "drivers/encoder/encoder_config.h"
#include "drivers/plc/modbus_server.h"
#include "drivers/strobe/strobe_config.h"

namespace ici {

// Where one stage thread runs.
struct StageThreadConfig {
  int cpu = -1;       // -1: no pinning
  int rtPriority = 0; // SCHED_FIFO priority 1..99; 0: normal scheduling
};

// What a stage does when its output ring is full.
enum class RingPolicy { Drop, Fault, Block };

struct RingConfig {
  int capacity = 64;
  std::string policy = "drop"; // drop | fault | block
};

// A recipe: a named config profile the PLC selects per scan (Modbus holding 3 = its index in
// DaemonConfig::recipes): the height range the matcher searches and the tolerances the scan is judged
// against (core/verdict.h, docs/modbus.md).
struct Recipe {
  std::string name;                                      // unique, non-empty
  std::optional<std::pair<double, double>> heightRangeMm; // overrides recon.match.height_range_mm
  std::vector<double> regionMm;                          // [] (the whole grid) or [x0, y0, x1, y1]
  std::optional<double> heightMinMm, heightMaxMm, coverageMin, meanConfidenceMin;
  double robustFraction = 0.005;

  [[nodiscard]] Tolerances tolerances() const;
};

inline constexpr size_t kMaxRecipes = 64;

struct DaemonConfig {
  CameraConfig camera;

  // Geometry and lights of a live camera (sim and replay sources describe their own scan).
  struct Geometry {
    double pixelPitchMm = 0.022;
    std::optional<double> projectionCenterMm = 300.0;
    std::vector<double> principalPointPx; // [u0, v0]; empty = sensor centre
    std::vector<double> lightDirections{0.0, -0.6, 0.8, 0.6, 0.0, 0.8, 0.0, 0.6, 0.8, -0.6, 0.0, 0.8};
    std::string lightNames = "C1,C2,C3,C4";
    std::vector<int> sequence;            // light per frame counter modulo its length; empty = 0, 1, .., S−1
    // Where the sequence starts: `counter` = camera frame counter 0 (the strobe controller follows the
    // camera's counter); `acquisition` = the first frame of each scan (a controller restarted with the
    // acquisition; frame indices are then counted from that frame).
    std::string sequenceOrigin = "counter";
  } geometry;

  struct Transport {
    std::string source = "camera"; // nominal | camera | encoder
    double speedMmS = 100.0;       // nominal speed (+: content moves toward +v)
    double frameStepMm = 0.0;      // transport between frames; 0 = speed / camera.aravis.frame_rate_hz
    EncoderConfig encoder;         // source encoder: the stage controller (docs/encoder.md)
    // source encoder: this many frames in a row that advance less than a tenth of a frame step fail the
    // scan (a frozen counter, or a stage that stopped mid-scan); 0 = never.
    int encoderStallFrames = 16;
    // source encoder, a camera on its own clock: host arrival time stamp − this = the exposure's middle.
    double exposureDelayUs = 0.0;
  } transport;

  StrobeConfig strobe; // docs/strobe.md

  struct Scan {
    int maxFrames = 0;               // a scan ends after this many frames; 0 = at stop (or end of a finite source)
    double frameTimeoutS = 5.0;      // no frame for this long while scanning → fault
    double reconnectIntervalS = 1.0; // how often a lost camera is reopened
    double maxDroppedFraction = 0.5; // a scan that lost more of its frames than this fails (frames_lost)
  } scan;

  ReconParams recon;

  struct Pipeline {
    int matchers = 2;         // matching workers; light s runs on worker s mod matchers (idle ones help)
    int framePool = 48;       // camera frame buffers
    int estimatePool = 8;     // per-frame estimate buffers per matcher (between matching and integration)
    int rowPool = 512;        // final grid rows (between integration and TGV)
    int tilePool = 8;         // finished tiles (between TGV and output)
    RingConfig frames{64, "drop"};     // acquisition → demux
    RingConfig lights{32, "drop"};     // demux → matcher, per light
    RingConfig estimates{8, "block"};  // matcher → integrate
    RingConfig rows{512, "block"};     // integrate → TGV
    RingConfig tiles{8, "block"};      // TGV → output
    RingConfig record{64, "drop"};     // acquisition → recorder
    StageThreadConfig acquisition, demux, integrate, tgv, output, recorder;
    StageThreadConfig strobe; // strobe.mode select: the thread that drives the light-select lines
    std::vector<int> matcherCpus; // per worker; empty = not pinned
    int matcherRtPriority = 0;
  } pipeline;

  struct Output {
    std::string dir = "results"; // output.dir/<scan id>/
    bool keepTiles = true;       // keep tiles/ after the result is assembled
  } output;

  struct Record {
    std::string dir; // raw scans as ici-scan/1 under record.dir/<scan id>/ when set
  } record;

  ModbusConfig modbus; // the PLC's Modbus TCP server (docs/modbus.md)

  DdsConfig dds; // publishing over DDS (docs/dds.md)

  struct Control {
    std::string socket = "icid.sock";
    double clientTimeoutS = 30.0;
  } control;

  struct Log {
    std::string level = "info";
  } log;

  // Empty: one implicit recipe 0, the config itself, with no tolerances (verdict none).
  std::vector<Recipe> recipes;
};

// Recipes a scan can select: recipes.size(), or 1 (the implicit recipe 0) when none is configured.
[[nodiscard]] size_t recipeCount(const DaemonConfig &cfg);
// The recipe of index i (< recipeCount): the configured one, or the implicit "default" without tolerances.
[[nodiscard]] Recipe recipeAt(const DaemonConfig &cfg, size_t i);

// Declares every key of the daemon config bound to cfg.
void declareDaemon(config::Schema &schema, DaemonConfig *cfg);

// Loads defaults, then the file (or the embedded config/icid.yaml when path is empty), then --set
// overrides, then cross-field checks. Throws config::ConfigError naming file, line and key.
DaemonConfig loadDaemonConfig(const std::optional<std::string> &path, const std::vector<std::string> &overrides);
// The same on YAML text (`fileName` names it in errors); the fuzz target's entry (tests/fuzz/fuzz_config.cpp).
DaemonConfig parseDaemonConfig(const std::string &text, const std::string &fileName,
                               const std::vector<std::string> &overrides = {});

// The embedded config/icid.yaml.
const std::string &embeddedConfig();

// Markdown reference of every key (docs/config.md is checked against it).
std::string daemonConfigReference();

RingPolicy ringPolicy(const RingConfig &ring);

// A finite source that waits for the pipeline (replay not in real time, sim without a frame rate): the
// acquisition waits for buffers instead of dropping frames.
bool cameraPacedByConsumer(const CameraConfig &camera);
// The camera's configured frame rate (Hz), 0 when unknown (hardware trigger, camera default).
double nominalFrameRateHz(const CameraConfig &camera);

// The ScanInfo of a live camera from the geometry section and the sensor.
ScanInfo liveScanInfo(const DaemonConfig &cfg, const Sensor &sensor);

} // namespace ici
