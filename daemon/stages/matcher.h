#pragma once
// A matcher stage (DESIGN §4.2, §5): matcher k takes the lights s ≡ k (mod matchers), matches each frame
// over its band (core/light_stack.h) and hands the band's estimates on. A scan with fewer lights S than
// matchers lends the idle matcher k ≥ S to matcher k − S: it serves that matcher's reverse-direction jobs
// (core/fork_join.h). A matcher with no frame to match helps the TGV stage with its tiles (tgvFork).
// Thread: ici-match<k>.

#include <memory>
#include <vector>

#include "core/fork_join.h"
#include "core/light_stack.h"
#include "core/slot_pool.h"
#include "daemon/stage.h"
#include "daemon/stages/slots.h"

namespace ici {

class MatcherStage final : public StageHandler {
public:
  static constexpr int kMaxLights = ici::kMaxLights; // light rings (the most lights a scan may have)

  // forks: every matcher's ForkJoin (this one's own jobs, and the one it helps when lent); tgvFork: the TGV
  // stage's, served whenever this matcher has nothing else to do.
  MatcherStage(int worker, const StageRuntime &rt, const DaemonConfig &config, SlotPool<FrameSlot> &frames,
               SlotPool<EstimateSlot> &pool, SpscRing<Msg> &out, const std::vector<std::unique_ptr<ForkJoin>> &forks,
               ForkJoin &tgvFork, StageStats &stats);

  // The light rings this worker reads, in the order of lightsOf().
  [[nodiscard]] const std::vector<int> &lightsOf() const { return lightsOf_; }

  void onStart() override;
  bool onIdle() override;
  [[nodiscard]] bool idleWorkPending() const override;
  void onBegin(ScanContext &scan) override;
  void onItem(const Msg &m, size_t from) override;
  void onEnd(ScanContext &scan, bool aborted) override;

private:
  // One frame's estimates into a pooled slot and on to integration (under the estimates ring's policy).
  void emit(int light, int64_t hostNs, int64_t exposureNs, FrameEstimate &e);

  const int worker_;
  const StageRuntime &rt_;
  const DaemonConfig &config_;
  SlotPool<FrameSlot> &frames_;
  SlotPool<EstimateSlot> &pool_;
  SpscRing<Msg> &out_;
  const std::vector<std::unique_ptr<ForkJoin>> &forks_;
  ForkJoin &tgvFork_;
  StageStats &stats_;
  const RingPolicy policy_;
  std::vector<int> lightsOf_;
  std::vector<std::unique_ptr<LightStack>> stacks_; // per light ring; null when the light is not in the scan
  ScanContext *scan_ = nullptr;
  bool discard_ = false;
  int64_t newestExposureNs_ = 0; // of this scan's newest frame (monotonic)
  int lentTo_ = -1; // the matcher this one is lent to while its own lights are not in the scan
};

} // namespace ici
