#include "daemon/stage.h"

#include <algorithm>
#include <chrono>
#include <thread>

#include <fmt/format.h>

#include "core/clock.h"
#include "daemon/control/json.h"

namespace ici {

bool StageRuntime::pushBlocking(SpscRing<Msg> &ring, const Msg &msg) const {
  int spins = 0;
  while (!ring.tryPush(msg)) {
    if (!running()) return false;
    idleWait(spins, room_, [&ring] { return ring.size() < ring.capacity(); });
  }
  wakeItems();
  return true;
}

bool StageRuntime::pushPolicy(SpscRing<Msg> &ring, const Msg &msg, RingPolicy policy, ScanContext *scan,
                              StageStats &stats, const char *what) const {
  if (ring.tryPush(msg)) {
    wakeItems();
    return true;
  }
  if (policy == RingPolicy::Block || lossless_) return pushBlocking(ring, msg);
  if (policy == RingPolicy::Fault) {
    fail(*scan, FaultCode::Overflow,
         fmt::format("{} ring full (capacity {}): the pipeline fell behind", what, ring.capacity()));
  }
  stats.bump(stats.drops);
  return false;
}

void StageRuntime::reportFailure(ScanContext *scan) const {
  if (scanFailed_) scanFailed_(*scan);
}

void StageRuntime::terminalDone(ScanContext *scan) const {
  if (scan->terminalStagesLeft.fetch_sub(1) == 1 && scanFinished_) scanFinished_(*scan);
}

namespace {

// Whether popMerged would return a message: a frame heads a ring, or a control message heads all.
bool poppable(const std::vector<SpscRing<Msg> *> &rings) {
  bool all = true;
  for (auto *r : rings) {
    const Msg *front = r->front();
    if (front && front->kind == MsgKind::Frame) return true;
    all = all && front;
  }
  return all;
}

} // namespace

bool popMerged(const std::vector<SpscRing<Msg> *> &rings, size_t &cursor, Msg &out, size_t *from) {
  const size_t n = rings.size();
  size_t controls = 0;
  for (size_t i = 0; i < n; ++i) {
    SpscRing<Msg> &r = *rings[(cursor + i) % n];
    Msg *front = r.front();
    if (!front) continue;
    if (front->kind == MsgKind::Frame) {
      out = *front;
      r.popFront();
      if (from) *from = (cursor + i) % n;
      cursor = (cursor + i + 1) % n;
      return true;
    }
    ++controls;
  }
  if (controls < n) return false;
  out = *rings[0]->front();
  for (auto *r : rings) r->popFront();
  return true;
}

void runStage(StageRuntime &rt, const StageWiring &w, StageHandler &h) {
  h.onStart();
  StageStats &stats = *w.stats;
  size_t cursor = 0;
  int spins = 0;
  Msg m;
  while (rt.running()) {
    h.onTick();
    size_t from = 0;
    if (!popMerged(w.inputs, cursor, m, &from)) {
      if (h.onIdle()) {
        spins = 0;
        continue;
      }
      const int64_t tick = h.nextTickNs();
      const int64_t timeout = tick == INT64_MAX
                                  ? StageRuntime::kIdleTimeoutNs
                                  : std::clamp<int64_t>(tick - monotonicNs(), 1, StageRuntime::kIdleTimeoutNs);
      rt.idleWait(
          spins, rt.itemsBell(), [&] { return poppable(w.inputs) || h.idleWorkPending(); }, timeout);
      continue;
    }
    rt.wakeRoom(); // a producer may wait for the slot this pop freed
    spins = 0;
    uint64_t hw = 0;
    for (auto *r : w.inputs) hw = std::max<uint64_t>(hw, r->highWaterMark());
    stats.ringHighWater.store(hw, std::memory_order_relaxed);
    if (m.kind == MsgKind::Frame) {
      stats.bump(stats.in);
      const int64_t t0 = monotonicNs();
      h.onItem(m, from);
      stats.latency.record(monotonicNs() - t0);
      continue;
    }
    if (m.kind == MsgKind::Begin)
      h.onBegin(*m.scan);
    else
      h.onEnd(*m.scan, m.kind == MsgKind::Abort);
    for (auto *out : w.controlOutputs) rt.pushBlocking(*out, m);
    if (w.terminal && m.kind != MsgKind::Begin) rt.terminalDone(m.scan);
  }
}

std::string stagesJson(const std::vector<StageSnapshot> &stages) {
  std::string out = "[";
  for (size_t i = 0; i < stages.size(); ++i) {
    const auto &s = stages[i];
    json::ObjectBuilder w;
    w.add("name", s.name)
        .add("in", static_cast<int64_t>(s.in))
        .add("out", static_cast<int64_t>(s.out))
        .add("drops", static_cast<int64_t>(s.drops))
        .add("ring_high_water", static_cast<int64_t>(s.ringHighWater))
        .add("latency_p50_ms", s.latencyP50Ms)
        .add("latency_p99_ms", s.latencyP99Ms);
    out += (i ? "," : "") + w.str();
  }
  return out + "]";
}

} // namespace ici
