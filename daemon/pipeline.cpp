#include "daemon/pipeline.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "daemon/stages/acquisition.h"
#include "daemon/stages/demux.h"
#include "daemon/stages/integrate.h"
#include "daemon/stages/matcher.h"
#include "daemon/stages/output.h"
#include "daemon/stages/publish.h"
#include "daemon/stages/recorder.h"
#include "daemon/stages/tgv.h"
#include "daemon/strobe_driver.h"

namespace ici {

const char *faultName(FaultCode code) {
  switch (code) {
  case FaultCode::None: return "none";
  case FaultCode::CameraLost: return "camera_lost";
  case FaultCode::CameraTimeout: return "camera_timeout";
  case FaultCode::CameraUnavailable: return "camera_unavailable";
  case FaultCode::Overflow: return "overflow";
  case FaultCode::Reconstruction: return "reconstruction";
  case FaultCode::Output: return "output";
  case FaultCode::Record: return "record";
  case FaultCode::Aborted: return "aborted";
  case FaultCode::Internal: return "internal";
  case FaultCode::EncoderLost: return "encoder_lost";
  case FaultCode::Strobe: return "strobe";
  case FaultCode::Interrupted: return "interrupted";
  case FaultCode::FramesLost: return "frames_lost";
  }
  return "unknown";
}

Pipeline::Pipeline(const DaemonConfig &config, std::unique_ptr<Camera> camera, PipelineCallbacks callbacks,
                   PipelineDevices devices)
    : config_(config), camera_(std::move(camera)), encoder_(std::move(devices.encoder)),
      strobe_(std::move(devices.strobe)), publisher_(std::move(devices.publisher)), callbacks_(std::move(callbacks)),
      runtime_(cameraPacedByConsumer(config.camera), callbacks_.scanFailed, callbacks_.scanFinished),
      framePool_(static_cast<uint32_t>(config.pipeline.framePool), [](PoolHandle) { return FrameSlot{}; }),
      rowPool_(static_cast<uint32_t>(config.pipeline.rowPool), [](PoolHandle) { return RowSlot{}; }),
      // Tiles queued for the publisher hold their slot: the pool is larger by that queue, so the TGV
      // stage never waits on DDS.
      tilePool_(static_cast<uint32_t>(config.pipeline.tilePool + (publisher_ ? config.dds.queue : 0)),
                [](PoolHandle) { return TileSlot{}; }),
      framesRing_(static_cast<size_t>(config.pipeline.frames.capacity)),
      rowsRing_(static_cast<size_t>(config.pipeline.rows.capacity)),
      tilesRing_(static_cast<size_t>(config.pipeline.tiles.capacity)),
      recordRing_(static_cast<size_t>(config.pipeline.record.capacity)),
      publishRing_(static_cast<size_t>(config.dds.queue) + 4), publishTally_(std::make_unique<PublishTally>()) {
  if (!camera_) throw std::invalid_argument("pipeline: no camera");
  if (config.transport.source == "encoder" && !encoder_)
    throw std::invalid_argument("pipeline: transport.source is encoder but no encoder was built (daemon/devices.h)");
  if (config.strobe.mode == "select" && !strobe_)
    throw std::invalid_argument("pipeline: strobe.mode is select but no strobe was built (daemon/devices.h)");
  // spdlog's registry is created on first use: make that happen here, before the stage threads log.
  spdlog::default_logger();
  const int workers = config.pipeline.matchers;
  for (int l = 0; l < MatcherStage::kMaxLights; ++l)
    lightRings_.push_back(std::make_unique<SpscRing<Msg>>(static_cast<size_t>(config.pipeline.lights.capacity)));
  for (int k = 0; k < workers; ++k) {
    estimateRings_.push_back(std::make_unique<SpscRing<Msg>>(static_cast<size_t>(config.pipeline.estimates.capacity)));
    estimatePools_.push_back(std::make_unique<SlotPool<EstimateSlot>>(
        static_cast<uint32_t>(config.pipeline.estimatePool), [](PoolHandle) { return EstimateSlot{}; }));
    matcherStats_.push_back(std::make_unique<StageStats>(fmt::format("matcher{}", k)));
    matcherForks_.push_back(std::make_unique<ForkJoin>());
    // The lent matcher sleeps on items: a posted job and a freed estimate slot must wake who waits.
    matcherForks_.back()->setDoorbell(&runtime_.itemsBell());
    estimatePools_.back()->setDoorbell(&runtime_.roomBell());
  }
  // Idle matchers sleep on items: posted TGV tiles must wake them.
  tgvFork_.setDoorbell(&runtime_.itemsBell());
  framePool_.setDoorbell(&runtime_.roomBell());
  rowPool_.setDoorbell(&runtime_.roomBell());
  tilePool_.setDoorbell(&runtime_.roomBell());
  if (strobe_)
    strobeDriver_ = std::make_unique<StrobeDriver>(*strobe_, nominalFrameRateHz(config.camera), config.pipeline.strobe);

  // The stages and their wiring: what each reads, where its Begin/End go, whether it is terminal.
  acquisition_ =
      std::make_unique<AcquisitionStage>(runtime_, config_, *camera_, encoder_.get(), strobeDriver_.get(), framePool_,
                                         framesRing_, recordRing_, acqStats_, callbacks_.acquisitionEnded);
  demux_ = std::make_unique<DemuxStage>(runtime_, config_, framePool_, lightRings_, demuxStats_);
  StageWiring demuxWiring{{&framesRing_}, {}, &demuxStats_, false};
  for (auto &r : lightRings_) demuxWiring.controlOutputs.push_back(r.get());
  runners_.push_back({demux_.get(), demuxWiring});
  for (int k = 0; k < workers; ++k) {
    const auto ku = static_cast<size_t>(k);
    matchers_.push_back(std::make_unique<MatcherStage>(k, runtime_, config_, framePool_, *estimatePools_[ku],
                                                       *estimateRings_[ku], matcherForks_, tgvFork_,
                                                       *matcherStats_[ku]));
    StageWiring w{{}, {estimateRings_[ku].get()}, matcherStats_[ku].get(), false};
    for (const int l : matchers_.back()->lightsOf()) w.inputs.push_back(lightRings_[static_cast<size_t>(l)].get());
    runners_.push_back({matchers_.back().get(), w});
  }
  integrate_ =
      std::make_unique<IntegrateStage>(runtime_, config_, estimatePools_, rowPool_, rowsRing_, integrateStats_);
  StageWiring integrateWiring{{}, {&rowsRing_}, &integrateStats_, false};
  for (auto &r : estimateRings_) integrateWiring.inputs.push_back(r.get());
  runners_.push_back({integrate_.get(), integrateWiring});
  tgv_ = std::make_unique<TgvStage>(runtime_, config_, rowPool_, tilePool_, tilesRing_, tgvFork_, tgvStats_);
  runners_.push_back({tgv_.get(), {{&rowsRing_}, {&tilesRing_}, &tgvStats_, false}});
  SpscRing<Msg> *publishRing = publisher_ ? &publishRing_ : nullptr;
  output_ =
      std::make_unique<OutputStage>(runtime_, config_, tilePool_, publishRing, static_cast<size_t>(config.dds.queue),
                                    *publishTally_, publishStats_, outputStats_, [this] { return stages(); });
  StageWiring outputWiring{{&tilesRing_}, {}, &outputStats_, true};
  if (publishRing) outputWiring.controlOutputs.push_back(publishRing);
  runners_.push_back({output_.get(), outputWiring});
  recorder_ = std::make_unique<RecorderStage>(runtime_, config_, framePool_, recordStats_);
  runners_.push_back({recorder_.get(), {{&recordRing_}, {}, &recordStats_, true}});
  if (publisher_) {
    publish_ = std::make_unique<PublishStage>(runtime_, config_, *publisher_, tilePool_, *publishTally_, publishStats_,
                                              callbacks_.health);
    runners_.push_back({publish_.get(), {{&publishRing_}, {}, &publishStats_, true}});
  }
}

Pipeline::~Pipeline() { shutdown(); }

void Pipeline::start() {
  if (runtime_.running()) return;
  if (strobe_) {
    strobe_->open(); // throws StrobeError: the daemon does not start without its lights
    strobeDriver_->start();
    spdlog::info("strobe: {} ({} lights, mode select)", strobe_->name(), strobe_->lightCount());
  }
  if (encoder_) encoder_->start(); // samples from now on, so a scan starts with a known position
  runtime_.setRunning(true);
  threads_.emplace_back([this] { acquisition_->run(); });
  for (Runner &r : runners_) threads_.emplace_back([this, &r] { runStage(runtime_, r.wiring, *r.handler); });
}

void Pipeline::shutdown() {
  // The controller drains a running scan first (abort, then wait for its files); this only stops.
  if (!runtime_.running()) return;
  runtime_.setRunning(false);
  for (auto &t : threads_) t.join();
  threads_.clear();
  if (strobeDriver_) strobeDriver_->stop();
  if (strobe_) strobe_->close();
  if (encoder_) encoder_->stop();
}

uint64_t Pipeline::strobeLate() const { return strobeDriver_ ? strobeDriver_->late() : 0; }

void Pipeline::beginScan(ScanContext *scan) { acquisition_->beginScan(scan); }
void Pipeline::stopScan() { acquisition_->stopScan(); }
void Pipeline::abortScan(const std::string &why) { acquisition_->abortScan(why); }

bool Pipeline::cameraConnected() const { return acquisition_->cameraConnected(); }
CameraHealth Pipeline::cameraHealth() const { return camera_->health(); }
std::string Pipeline::cameraError() const { return acquisition_->cameraError(); }
std::optional<Sensor> Pipeline::sensor() const { return acquisition_->sensor(); }
std::optional<SourceScan> Pipeline::sourceScan() const { return acquisition_->sourceScan(); }

void Pipeline::requestHealth() {
  if (publish_) publish_->requestHealth();
}

const LatencyHistogram &Pipeline::tileLatency() const { return output_->tileLatency(); }

std::vector<StageSnapshot> Pipeline::stages() const {
  std::vector<StageSnapshot> out;
  out.push_back(snapshotOf(acqStats_));
  out.push_back(snapshotOf(demuxStats_));
  for (const auto &m : matcherStats_) out.push_back(snapshotOf(*m));
  out.push_back(snapshotOf(integrateStats_));
  out.push_back(snapshotOf(tgvStats_));
  out.push_back(snapshotOf(outputStats_));
  out.push_back(snapshotOf(recordStats_));
  if (publisher_) out.push_back(snapshotOf(publishStats_));
  return out;
}

PublishCounters Pipeline::publishCounters() const {
  PublishCounters c;
  c.tilesPublished = publishTally_->tiles.load(std::memory_order_relaxed);
  c.tilesDropped = publishTally_->dropped.load(std::memory_order_relaxed);
  c.writeTimeouts = publishTally_->timeouts.load(std::memory_order_relaxed);
  c.bytesPublished = publishTally_->bytes.load(std::memory_order_relaxed);
  c.tileReaders = publisher_ ? publisher_->tileReaders() : 0;
  return c;
}

} // namespace ici
