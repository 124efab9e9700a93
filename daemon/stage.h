#pragma once
// One way to be a pipeline stage (docs/architecture.md). A stage is a StageHandler: it says what to do
// with a scan's Begin, with each item and with the scan's End or Abort. runStage() is the one loop that
// every consuming stage runs on its own thread: it pops from the stage's input rings (a control message
// only once it heads all of them), forwards Begin/End/Abort to the stage's control outputs after the
// handler has seen them, waits when there is nothing to do, counts items and their latency, and tells
// the daemon when a terminal stage is done with a scan. The handler only does the stage's work and
// pushes its own items on, through StageRuntime's ring policies.
//
// Thread-safety: a StageHandler belongs to the one thread that runs it. StageRuntime is shared by every
// stage thread; its members are safe to call from any of them.

#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/doorbell.h"
#include "core/slot_pool.h"
#include "core/spsc_ring.h"
#include "daemon/daemon_config.h"
#include "daemon/scan_context.h"
#include "daemon/stage_stats.h"

namespace ici {

enum class MsgKind : uint8_t { Frame, Begin, End, Abort };

// What the rings carry: a handle into the pool of the producing stage, or a scan control message.
struct Msg {
  MsgKind kind = MsgKind::Frame;
  PoolHandle handle = 0;
  ScanContext *scan = nullptr;
};

// What every stage thread shares: the running flag, the waiting and pushing policies, the two doorbells
// that idle stages sleep on, and the two callbacks a stage may raise (a scan failed; a terminal stage
// finished a scan).
class StageRuntime {
public:
  StageRuntime(bool lossless, std::function<void(ScanContext &)> scanFailed,
               std::function<void(ScanContext &)> scanFinished)
      : lossless_(lossless), scanFailed_(std::move(scanFailed)), scanFinished_(std::move(scanFinished)) {}

  [[nodiscard]] bool running() const { return running_.load(std::memory_order_relaxed); }
  // Stopping wakes every sleeping stage, so that each sees it at once.
  void setRunning(bool on) {
    running_.store(on);
    wakeAll();
  }
  // A source paced by the pipeline (replay, sim): stages wait instead of dropping.
  [[nodiscard]] bool lossless() const { return lossless_; }

  // The doorbells. items: something to consume appeared (a push, a posted job, a command, stop); a
  // stage with nothing to pop sleeps on it. room: something to produce into appeared (a pop, a freed
  // pool slot); a stage whose ring or pool is full sleeps on it. A stage rings after each such change
  // (ringing costs one atomic operation while nobody sleeps), so a sleeper wakes when its work arrives.
  void wakeItems() const { items_.ring(); }
  void wakeRoom() const { room_.ring(); }
  void wakeAll() const {
    items_.ring();
    room_.ring();
  }
  [[nodiscard]] Doorbell &itemsBell() const { return items_; }
  [[nodiscard]] Doorbell &roomBell() const { return room_; }
  // Nothing to do: spin briefly (a frame is usually close behind), yield, then sleep on `bell` until it
  // rings or timeoutNs passes. ready() is the caller's condition, checked once more after the sleep is
  // announced, so that a ring between the caller's last look and the sleep is not lost. The caller loops:
  // it re-checks its condition after every return.
  static constexpr int64_t kIdleTimeoutNs = 100'000'000; // a safety net and the pace of periodic work
  template <class Ready>
  void idleWait(int &spins, Doorbell &bell, Ready &&ready, int64_t timeoutNs = kIdleTimeoutNs) const {
    if (++spins < 64) return;
    if (spins < 128) {
      std::this_thread::yield();
      return;
    }
    spins = 128; // stays asleep-ready without overflowing
    const uint32_t ticket = bell.prepareWait();
    if (ready() || !running())
      bell.cancelWait();
    else
      bell.wait(ticket, timeoutNs);
  }
  // Pushes, waiting (and giving up only at shutdown) when the ring is full.
  bool pushBlocking(SpscRing<Msg> &ring, const Msg &msg) const;
  // Pushes under a ring policy; false when the item was not delivered (dropped, counted in stats.drops,
  // or the scan faulted).
  bool pushPolicy(SpscRing<Msg> &ring, const Msg &msg, RingPolicy policy, ScanContext *scan, StageStats &stats,
                  const char *what) const;
  // Waits for a free slot of a pool while running (pools whose items are never dropped).
  template <class Pool> std::optional<PoolHandle> acquireBlocking(Pool &pool) const {
    std::optional<PoolHandle> h = pool.tryAcquire();
    int spins = 0;
    while (!h && running()) {
      idleWait(spins, room_, [&pool] { return pool.available() > 0; });
      h = pool.tryAcquire();
    }
    return h;
  }

  // Fails the scan (the first fault is the one kept: ScanContext::fail) and tells the daemon.
  void fail(ScanContext &scan, FaultCode code, const std::string &why) const {
    scan.fail(code, why);
    reportFailure(&scan);
  }
  // Hands a filled slot of pool on, waiting for room (items that are never dropped), and counts it out;
  // at shutdown the slot goes back to the pool instead.
  template <class Pool>
  void handOn(SpscRing<Msg> &ring, Pool &pool, PoolHandle h, ScanContext *scan, StageStats &stats) const {
    if (pushBlocking(ring, {MsgKind::Frame, h, scan}))
      stats.bump(stats.out);
    else
      pool.release(h);
  }
  // The scan failed (ScanContext::fail was called): the daemon learns it once.
  void reportFailure(ScanContext *scan) const;
  // A terminal stage (output, recorder, publish) is done with the scan; the last one finishes it.
  void terminalDone(ScanContext *scan) const;

private:
  std::atomic<bool> running_{false};
  bool lossless_ = false;
  mutable Doorbell items_, room_;
  std::function<void(ScanContext &)> scanFailed_, scanFinished_;
};

// A stage's work. Called on the stage's thread only, by runStage.
class StageHandler {
public:
  virtual ~StageHandler() = default;
  // Once, before the first message: thread name and placement (applyThreadPlan), per-thread state.
  virtual void onStart() {}
  // Every pass of the loop, before the pop: periodic work that must not wait for input.
  virtual void onTick() {}
  // Nothing to pop: other work (a lent matcher serves its peer's jobs). True when it did some.
  virtual bool onIdle() { return false; }
  // Whether onIdle() has work now (checked before the stage sleeps; who posts that work rings items).
  [[nodiscard]] virtual bool idleWorkPending() const { return false; }
  // Monotonic ns by which onTick() must run again, however idle the stage (INT64_MAX: no deadline).
  [[nodiscard]] virtual int64_t nextTickNs() const { return INT64_MAX; }
  // A scan's Begin, before it is forwarded.
  virtual void onBegin(ScanContext &scan) = 0;
  // One item, from input ring `from` (an index into StageWiring::inputs); the handler releases its handle.
  virtual void onItem(const Msg &m, size_t from) = 0;
  // The scan's End (aborted false) or Abort (true), before it is forwarded.
  virtual void onEnd(ScanContext &scan, bool aborted) = 0;
};

struct StageWiring {
  std::vector<SpscRing<Msg> *> inputs;         // popped in turn; a control message once it heads them all
  std::vector<SpscRing<Msg> *> controlOutputs; // Begin/End/Abort are forwarded here (waiting for room)
  StageStats *stats = nullptr;                 // in, ring high-water mark and latency (the handler: out, drops)
  bool terminal = false;                       // done with a scan after its End/Abort (terminalDone)
};

// Runs a stage until the runtime stops running.
void runStage(StageRuntime &rt, const StageWiring &wiring, StageHandler &handler);

// Pops the next message from several rings: frames in turn from cursor on, a control message once it heads
// all of them (they were broadcast together). from: the ring it came from.
bool popMerged(const std::vector<SpscRing<Msg> *> &rings, size_t &cursor, Msg &out, size_t *from = nullptr);

} // namespace ici
