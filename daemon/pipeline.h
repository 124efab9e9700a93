#pragma once
// The streaming pipeline of DESIGN §5: one thread per stage, bounded SPSC rings of handles between them,
// buffers from pools allocated before the first frame.
//
//   camera ─► acquisition ─[frames]─► demux ─[light s]─► matcher k (lights s ≡ k mod M) ─[estimates k]─►
//            │                                    fuse+integrate ─[rows]─► TGV+tile ─[tiles]─► output
//            └─[record]─► recorder (when record.dir is set)                            └─[publish]─► DDS publisher
//
// A scan with fewer lights S than matchers M lends the idle matchers k ≥ S to matcher k − S: they match
// the reverse direction of its pairs (core/fork_join.h), so one light still keeps two cores busy.
//
// Scans travel as Begin … frames … End (or Abort) messages carrying their ScanContext. A stage with several
// input rings hands a control message on only once it heads all of them, so every stage sees the whole
// scan before its end. Steady state allocates, locks and throws nothing: the acquisition thread reads
// controller commands behind an atomic flag; frames wait in the rings; full rings follow their policy
// (drop and count, fault the scan, or block the producer).
//
// This file and pipeline.cpp own the pools, the rings and the threads, and wire the stages
// (daemon/stages/, one file each) to them; every consuming stage runs the one loop of daemon/stage.h.
// docs/architecture.md is the map.
//
// Thread-safety: the public methods are thread-safe (called by the controller and the control servers).

#include <atomic>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/fork_join.h"
#include "core/slot_pool.h"
#include "core/spsc_ring.h"
#include "daemon/daemon_config.h"
#include "daemon/scan_context.h"
#include "daemon/stage.h"
#include "daemon/stage_stats.h"
#include "daemon/stages/slots.h"
#include "drivers/camera/camera.h"
#include "drivers/dds/publisher.h"
#include "drivers/encoder/encoder.h"
#include "drivers/strobe/strobe.h"

namespace ici {

class AcquisitionStage;
class DemuxStage;
class MatcherStage;
class IntegrateStage;
class TgvStage;
class OutputStage;
class RecorderStage;
class PublishStage;
class StrobeDriver;
struct PublishTally;

struct PipelineCallbacks {
  std::function<void(ScanContext &)> acquisitionEnded; // the scan's last frame was taken (→ processing)
  std::function<void(ScanContext &)> scanFinished;     // results and recording are complete (→ idle/fault)
  std::function<void(ScanContext &)> scanFailed;       // a stage reported a fault (first report only)
  std::function<HealthInfo()> health;                  // the daemon's counters, for the Health topic
};

// The publish stage's counters (cumulative since start).
struct PublishCounters {
  uint64_t tilesPublished = 0, tilesDropped = 0, writeTimeouts = 0, bytesPublished = 0;
  uint32_t tileReaders = 0;
};

// The line devices besides the camera, built from the config in one place (daemon/devices.h) or handed in
// by tests as simulated twins. The pipeline builds none itself: a config that asks for a device it was not
// given (transport.source encoder without an encoder, strobe.mode select without a strobe) is refused.
struct PipelineDevices {
  std::unique_ptr<Encoder> encoder;     // transport.source encoder
  std::unique_ptr<Strobe> strobe;       // strobe.mode select
  std::unique_ptr<Publisher> publisher; // null: nothing is published
};

class Pipeline {
public:
  Pipeline(const DaemonConfig &config, std::unique_ptr<Camera> camera, PipelineCallbacks callbacks,
           PipelineDevices devices = {});
  ~Pipeline();
  Pipeline(const Pipeline &) = delete;
  Pipeline &operator=(const Pipeline &) = delete;

  // Opens the strobe's lines (throws StrobeError when they cannot be had: no such chip, line busy),
  // starts the encoder's sampling and the stage threads; the acquisition thread opens the camera (and
  // keeps retrying).
  void start();
  // Stops and joins the stage threads (the controller drains a running scan first), then the devices.
  void shutdown();

  // Controller commands; the acquisition thread executes them between frames.
  void beginScan(ScanContext *scan);
  void stopScan();
  void abortScan(const std::string &why);

  [[nodiscard]] bool cameraConnected() const;
  [[nodiscard]] CameraHealth cameraHealth() const;
  [[nodiscard]] std::string cameraError() const;
  // Sensor and (for finite sources) the scan the camera plays; set once the camera is open.
  [[nodiscard]] std::optional<Sensor> sensor() const;
  [[nodiscard]] std::optional<SourceScan> sourceScan() const;

  // The stage encoder (transport.source encoder) and the strobe (strobe.mode select); nullptr when unused.
  [[nodiscard]] const Encoder *encoder() const { return encoder_.get(); }
  [[nodiscard]] const Strobe *strobe() const { return strobe_.get(); }
  [[nodiscard]] uint64_t strobeLate() const;

  [[nodiscard]] std::vector<StageSnapshot> stages() const;
  // Publishing (DDS): whether a publisher is attached, its counters, and a health sample soon.
  [[nodiscard]] bool publishing() const { return publisher_ != nullptr; }
  [[nodiscard]] PublishCounters publishCounters() const;
  void requestHealth();
  // Tile latency: from the newest frame integrated when the tile's last row closed to the tile written.
  [[nodiscard]] const LatencyHistogram &tileLatency() const;

private:
  // A consuming stage and the thread that runs it (runStage).
  struct Runner {
    StageHandler *handler = nullptr;
    StageWiring wiring;
  };

  DaemonConfig config_;
  std::unique_ptr<Camera> camera_;
  std::unique_ptr<Encoder> encoder_;
  std::unique_ptr<Strobe> strobe_;
  std::unique_ptr<StrobeDriver> strobeDriver_;
  std::unique_ptr<Publisher> publisher_;
  PipelineCallbacks callbacks_;
  StageRuntime runtime_;

  // Pools (buffers allocated before the first frame) and the rings between the stages.
  SlotPool<FrameSlot> framePool_;
  std::vector<std::unique_ptr<SlotPool<EstimateSlot>>> estimatePools_; // one per matcher
  SlotPool<RowSlot> rowPool_;
  SlotPool<TileSlot> tilePool_;
  SpscRing<Msg> framesRing_;                                  // acquisition → demux
  std::vector<std::unique_ptr<SpscRing<Msg>>> lightRings_;    // demux → matcher (light s → s mod matchers)
  std::vector<std::unique_ptr<SpscRing<Msg>>> estimateRings_; // matcher k → integrate
  SpscRing<Msg> rowsRing_;                                    // integrate → TGV
  SpscRing<Msg> tilesRing_;                                   // TGV → output
  SpscRing<Msg> recordRing_;                                  // acquisition → recorder
  SpscRing<Msg> publishRing_; // output → publish: tile handles (retained) and the scan's Begin/End

  StageStats acqStats_{"acquisition"}, demuxStats_{"demux"}, integrateStats_{"integrate"}, tgvStats_{"tgv"},
      outputStats_{"output"}, recordStats_{"recorder"}, publishStats_{"publish"};
  std::vector<std::unique_ptr<StageStats>> matcherStats_;
  std::vector<std::unique_ptr<ForkJoin>> matcherForks_; // matcher k's jobs for a lent matcher (k + S)
  ForkJoin tgvFork_; // the TGV stage's tiles for a matcher with nothing to match (core/tile_finisher.h)
  std::unique_ptr<PublishTally> publishTally_;

  // The stages, each run by one thread.
  std::unique_ptr<AcquisitionStage> acquisition_;
  std::unique_ptr<DemuxStage> demux_;
  std::vector<std::unique_ptr<MatcherStage>> matchers_;
  std::unique_ptr<IntegrateStage> integrate_;
  std::unique_ptr<TgvStage> tgv_;
  std::unique_ptr<OutputStage> output_;
  std::unique_ptr<RecorderStage> recorder_;
  std::unique_ptr<PublishStage> publish_; // null without a publisher
  std::vector<Runner> runners_;

  std::vector<std::thread> threads_;
};

} // namespace ici
