#include "daemon/stages/matcher.h"

#include <algorithm>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/clock.h"
#include "core/reconstructor.h"
#include "daemon/thread_plan.h"

namespace ici {

MatcherStage::MatcherStage(int worker, const StageRuntime &rt, const DaemonConfig &config, SlotPool<FrameSlot> &frames,
                           SlotPool<EstimateSlot> &pool, SpscRing<Msg> &out,
                           const std::vector<std::unique_ptr<ForkJoin>> &forks, ForkJoin &tgvFork, StageStats &stats)
    : worker_(worker), rt_(rt), config_(config), frames_(frames), pool_(pool), out_(out), forks_(forks),
      tgvFork_(tgvFork), stats_(stats), policy_(ringPolicy(config.pipeline.estimates)), stacks_(kMaxLights) {
  for (int l = worker; l < kMaxLights; l += config.pipeline.matchers) lightsOf_.push_back(l);
}

void MatcherStage::onStart() {
  StageThreadConfig plan;
  if (static_cast<size_t>(worker_) < config_.pipeline.matcherCpus.size())
    plan.cpu = config_.pipeline.matcherCpus[static_cast<size_t>(worker_)];
  plan.rtPriority = config_.pipeline.matcherRtPriority;
  spdlog::debug("stage matcher{}: {}", worker_, applyThreadPlan(fmt::format("ici-match{}", worker_), plan));
}

// The matcher this one is lent to first (its pairs hold frames back), then the TGV stage's tiles.
bool MatcherStage::onIdle() {
  return (lentTo_ >= 0 && forks_[static_cast<size_t>(lentTo_)]->serve()) || tgvFork_.serve();
}

bool MatcherStage::idleWorkPending() const {
  return (lentTo_ >= 0 && forks_[static_cast<size_t>(lentTo_)]->posted()) || tgvFork_.posted();
}

void MatcherStage::emit(int light, int64_t hostNs, int64_t exposureNs, FrameEstimate &e) {
  std::optional<PoolHandle> h = pool_.tryAcquire();
  if (!h && (policy_ == RingPolicy::Block || rt_.lossless())) h = rt_.acquireBlocking(pool_);
  if (!h) {
    stats_.bump(stats_.drops);
    if (policy_ == RingPolicy::Fault) {
      rt_.fail(*scan_, FaultCode::Overflow, "estimate pool exhausted: integration fell behind");
    }
    return;
  }
  EstimateSlot &slot = pool_.at(*h);
  slot.light = light;
  slot.record = e.record;
  slot.hostNs = hostNs;
  slot.exposureNs = exposureNs;
  slot.firstRow = e.firstRow;
  copyPlane(e.image, slot.buf[0], slot.image);
  copyPlane(e.height, slot.buf[1], slot.height);
  copyPlane(e.confidence, slot.buf[2], slot.confidence);
  copyPlane(e.weight, slot.buf[3], slot.weight);
  if (rt_.pushPolicy(out_, {MsgKind::Frame, *h, scan_}, policy_, scan_, stats_, "estimates"))
    stats_.bump(stats_.out);
  else
    pool_.release(*h);
}

void MatcherStage::onBegin(ScanContext &scan) {
  scan_ = &scan;
  newestExposureNs_ = 0;
  discard_ = false;
  const int lights = static_cast<int>(scan.setup.info.lights.size());
  const int workers = config_.pipeline.matchers;
  // Fewer lights than matchers: matcher k ≥ S has nothing of its own and helps matcher k − S.
  lentTo_ = worker_ >= lights && worker_ - lights < lights ? worker_ - lights : -1;
  ForkJoin *fork =
      worker_ < lights && worker_ + lights < workers ? forks_[static_cast<size_t>(worker_)].get() : nullptr;
  for (const int l : lightsOf_) {
    auto &stack = stacks_[static_cast<size_t>(l)];
    stack = l < lights ? std::make_unique<LightStack>(scan.setup.geometry, scan.setup.params) : nullptr;
    if (stack) stack->setForkJoin(fork);
  }
}

void MatcherStage::onEnd(ScanContext &scan, bool aborted) {
  if (!aborted && !discard_ && !scan.failed()) {
    try {
      for (const int l : lightsOf_) {
        if (auto &st = stacks_[static_cast<size_t>(l)]) {
          const int64_t now = monotonicNs();
          // The flushed estimates' newest frame is the last one pushed: its exposure stamps them.
          st->flush([&, l, now](FrameEstimate &e) { emit(l, now, newestExposureNs_, e); });
        }
      }
    } catch (const std::exception &e) {
      rt_.fail(scan, FaultCode::Reconstruction, e.what());
    }
  }
  for (const int l : lightsOf_) stacks_[static_cast<size_t>(l)].reset();
  scan_ = nullptr;
}

void MatcherStage::onItem(const Msg &m, size_t) {
  FrameSlot &frame = frames_.at(m.handle);
  if (!discard_ && scan_ && !scan_->failed()) {
    auto &stack = stacks_[static_cast<size_t>(frame.record.light)];
    try {
      if (!stack)
        throw ReconError(fmt::format("frame {}: light {} is not in the scan", frame.record.index, frame.record.light));
      const int light = frame.record.light;
      const int64_t hostNs = frame.hostNs, exposureNs = frame.exposureNs;
      newestExposureNs_ = std::max(newestExposureNs_, exposureNs);
      stack->push(scan_->setup.plan.sequence.ordinalOf(frame.record.index), frame.record, frame.image,
                  [&, light, hostNs, exposureNs](FrameEstimate &e) { emit(light, hostNs, exposureNs, e); });
      scan_->framesMatched.fetch_add(1, std::memory_order_relaxed);
    } catch (const std::exception &e) {
      discard_ = true;
      rt_.fail(*scan_, FaultCode::Reconstruction, e.what());
    }
  }
  frames_.release(m.handle);
}

} // namespace ici
