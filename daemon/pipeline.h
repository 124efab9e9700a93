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
// Thread-safety: the public methods are thread-safe (called by the controller and the control servers).

#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/fork_join.h"
#include "core/slot_pool.h"
#include "core/spsc_ring.h"
#include "daemon/daemon_config.h"
#include "daemon/scan_context.h"
#include "daemon/stage_stats.h"
#include "drivers/camera/camera.h"
#include "drivers/dds/publisher.h"
#include "drivers/encoder/encoder.h"
#include "drivers/strobe/strobe.h"

namespace ici {

class ScanOutput;
class StrobeDriver;

enum class MsgKind : uint8_t { Frame, Begin, End, Abort };

// What the rings carry: a handle into the pool of the producing stage, or a scan control message.
struct Msg {
  MsgKind kind = MsgKind::Frame;
  PoolHandle handle = 0;
  ScanContext *scan = nullptr;
};

struct StageSnapshot {
  std::string name;
  uint64_t in = 0, out = 0, drops = 0;
  uint64_t ringHighWater = 0;
  double latencyP50Ms = 0.0, latencyP99Ms = 0.0;
};

// [{"name":..,"in":..,"out":..,"drops":..,"ring_high_water":..,"latency_p50_ms":..,"latency_p99_ms":..},...]
std::string stagesJson(const std::vector<StageSnapshot> &stages);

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

// The line devices besides the camera. Left empty, the pipeline builds what the config asks for
// (transport.source encoder: a ModbusEncoder; strobe.mode select: the strobe backend); tests hand in
// simulated twins.
struct PipelineDevices {
  std::unique_ptr<Encoder> encoder;
  std::unique_ptr<Strobe> strobe;
  std::unique_ptr<Publisher> publisher; // DDS (main.cpp builds it when dds.enabled); null: nothing is published
};

class Pipeline {
public:
  Pipeline(const DaemonConfig &config, std::unique_ptr<Camera> camera, PipelineCallbacks callbacks,
           PipelineDevices devices = {});
  ~Pipeline();
  Pipeline(const Pipeline &) = delete;
  Pipeline &operator=(const Pipeline &) = delete;

  // Starts the stage threads; the acquisition thread opens the camera (and keeps retrying). Opens the
  // strobe lines first: throws StrobeError when they cannot be had (no such chip, line busy).
  void start();
  // Stops and joins the stage threads (the controller drains a running scan first).
  void shutdown();

  // Controller commands; the acquisition thread executes them between frames.
  void beginScan(ScanContext *scan);
  void stopScan();
  void abortScan(const std::string &why);

  [[nodiscard]] bool cameraConnected() const { return cameraConnected_.load(std::memory_order_acquire); }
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
  void requestHealth() { healthRequested_.store(true, std::memory_order_release); }
  // Tile latency: from the newest frame integrated when the tile's last row closed to the tile written.
  [[nodiscard]] const LatencyHistogram &tileLatency() const { return tileLatency_; }

private:
  struct FrameSlot {
    cv::Mat image;
    FrameRecord record;
    int64_t hostNs = 0;
  };
  struct EstimateSlot {
    int light = 0;
    FrameRecord record;
    int64_t hostNs = 0;
    cv::Mat image, height, confidence, weight; // the band's rows: views of buf
    int firstRow = 0;                          // sensor row of the planes' row 0
    cv::Mat buf[4];                            // grow to the largest band
  };
  struct RowSlot {
    GridRow row;
    int64_t lastFrameHostNs = 0;
    FrameStamp firstFrame, lastFrame; // first frame that reached the row; newest when it closed
  };
  struct TileSlot {
    Tile tile;                 // continuous headers over the front of the buffers below
    std::vector<cv::Mat> full; // planes at full tile size, allocated once
    int64_t lastFrameHostNs = 0;
    FrameStamp firstFrame, lastFrame;
  };
  enum class Command { None, Begin, Stop, Abort };

  void acquisitionLoop();
  void demuxLoop();
  void matcherLoop(int worker);
  void integrateLoop();
  void tgvLoop();
  void outputLoop();
  void recorderLoop();
  void publishLoop();
  void publishHealth();

  // Pops the next message from several rings: frames in turn, a control message once it heads all.
  bool popMerged(std::vector<SpscRing<Msg> *> &rings, size_t &cursor, Msg &out, size_t *from = nullptr);
  // Pushes, waiting (and giving up only at shutdown) when the ring is full.
  bool pushBlocking(SpscRing<Msg> &ring, const Msg &msg);
  // Pushes under a ring policy; false when the item was not delivered (dropped or faulted).
  bool pushPolicy(SpscRing<Msg> &ring, const Msg &msg, RingPolicy policy, ScanContext *scan, StageStats &stats,
                  const char *what);
  void idleWait(int &spins);
  void terminalDone(ScanContext *scan);
  void reportFailure(ScanContext *scan);

  bool openCamera();
  void publishCameraState(bool connected, const std::string &error);

  DaemonConfig config_;
  std::unique_ptr<Camera> camera_;
  std::unique_ptr<Encoder> encoder_;
  std::unique_ptr<Strobe> strobe_;
  std::unique_ptr<StrobeDriver> strobeDriver_;
  PipelineCallbacks callbacks_;
  bool lossless_ = false; // a source paced by the pipeline: wait instead of dropping

  static constexpr int kMaxLightRings = 8;
  SlotPool<FrameSlot> framePool_;
  std::vector<std::unique_ptr<SlotPool<EstimateSlot>>> estimatePools_;
  SlotPool<RowSlot> rowPool_;
  SlotPool<TileSlot> tilePool_;
  SpscRing<Msg> framesRing_;
  std::vector<std::unique_ptr<SpscRing<Msg>>> lightRings_;
  std::vector<std::unique_ptr<SpscRing<Msg>>> estimateRings_;
  SpscRing<Msg> rowsRing_;
  SpscRing<Msg> tilesRing_;
  SpscRing<Msg> recordRing_;
  std::unique_ptr<Publisher> publisher_; // declared after tilePool_: its size is read from devices first
  size_t publishQueue_ = 0; // tiles that may wait in publishRing_ (dds.queue); the rest is room for controls
  SpscRing<Msg> publishRing_; // output → publish: tile handles (retained) and the scan's Begin/End
  std::atomic<bool> healthRequested_{false};
  std::atomic<uint64_t> pubTiles_{0}, pubDropped_{0}, pubTimeouts_{0}, pubBytes_{0};

  StageStats acqStats_{"acquisition"}, demuxStats_{"demux"}, integrateStats_{"integrate"}, tgvStats_{"tgv"},
      outputStats_{"output"}, recordStats_{"recorder"}, publishStats_{"publish"};
  std::vector<std::unique_ptr<StageStats>> matcherStats_;
  std::vector<std::unique_ptr<ForkJoin>> matcherForks_; // matcher k's jobs for a lent matcher (k + S)
  LatencyHistogram tileLatency_;

  std::atomic<bool> running_{false};
  std::atomic<bool> commandPending_{false};
  std::mutex commandMutex_;
  Command command_ = Command::None;
  ScanContext *commandScan_ = nullptr;
  std::string commandWhy_;

  std::atomic<bool> cameraConnected_{false};
  mutable std::mutex cameraMutex_; // guards the copies below (written on open/failure only)
  std::string cameraError_;
  std::optional<Sensor> sensor_;
  std::optional<SourceScan> sourceScan_;
  Sensor openSensor_; // the acquisition thread's own copy of sensor_ (read per frame without the lock)

  std::vector<std::thread> threads_;
};

} // namespace ici
