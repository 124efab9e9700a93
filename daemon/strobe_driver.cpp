#include "daemon/strobe_driver.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <spdlog/spdlog.h>

#include "core/clock.h"
#include "daemon/thread_plan.h"

namespace ici {

namespace {
constexpr int64_t kNever = std::numeric_limits<int64_t>::max();
constexpr int64_t kWaitSliceNs = 1'000'000; // longest sleep between looks at requests and frames
} // namespace

StrobeDriver::StrobeDriver(Strobe &strobe, double frameRateHz, StageThreadConfig plan)
    : strobe_(strobe), periodNs_(frameRateHz > 0.0 ? std::llround(1e9 / frameRateHz) : 0), plan_(plan) {}

StrobeDriver::~StrobeDriver() { stop(); }

void StrobeDriver::start() {
  if (running_.exchange(true)) return;
  thread_ = std::thread([this] { run(); });
}

void StrobeDriver::stop() {
  if (!running_.exchange(false)) return;
  cv_.notify_all();
  thread_.join();
  strobe_.disarm();
  armed_ = false;
}

bool StrobeDriver::arm(const StrobeSequence &sequence, int64_t firstCounter, std::string *why) {
  std::unique_lock lock(mutex_);
  request_ = Request::Arm;
  pendingSequence_ = sequence;
  pendingFirst_ = firstCounter;
  requestDone_ = false;
  haveAnchor_.store(false, std::memory_order_release);
  cv_.notify_all();
  cv_.wait(lock, [&] { return requestDone_ || !running_.load(); });
  if (!requestDone_) {
    if (why) *why = "strobe thread not running";
    return false;
  }
  if (!requestOk_ && why) *why = requestError_;
  return requestOk_;
}

void StrobeDriver::disarm() {
  std::unique_lock lock(mutex_);
  request_ = Request::Disarm;
  requestDone_ = false;
  cv_.notify_all();
  cv_.wait(lock, [&] { return requestDone_ || !running_.load(); });
}

void StrobeDriver::onFrame(int64_t counter, int64_t exposureNs) {
  const uint64_t v = anchorVersion_.load(std::memory_order_relaxed);
  anchorVersion_.store(v + 1, std::memory_order_relaxed); // odd: being written
  // Release stores, not a release fence (which ThreadSanitizer cannot model): a reader that sees a new
  // field also sees the odd version above.
  anchorCounter_.store(counter, std::memory_order_release);
  anchorNs_.store(exposureNs, std::memory_order_release);
  anchorVersion_.store(v + 2, std::memory_order_release);
  haveAnchor_.store(true, std::memory_order_release);
}

bool StrobeDriver::serve() {
  std::lock_guard lock(mutex_);
  if (request_ == Request::None) return false;
  if (request_ == Request::Arm) {
    requestOk_ = true;
    requestError_.clear();
    try {
      strobe_.arm(*pendingSequence_);
      selected_ = pendingFirst_;
      if (!strobe_.select(selected_)) {
        requestOk_ = false;
        requestError_ = strobe_.health().lastError;
      }
      armed_ = true;
    } catch (const StrobeError &e) {
      requestOk_ = false;
      requestError_ = e.what();
      armed_ = false;
    }
  } else {
    strobe_.disarm();
    armed_ = false;
  }
  request_ = Request::None;
  requestDone_ = true;
  cv_.notify_all();
  return true;
}

void StrobeDriver::run() {
  spdlog::info("stage strobe: {}", applyThreadPlan("ici-strobe", plan_));
  while (running_.load(std::memory_order_relaxed)) {
    if (serve()) continue;
    if (!armed_) {
      std::unique_lock lock(mutex_);
      cv_.wait_for(lock, std::chrono::milliseconds(5),
                   [&] { return request_ != Request::None || !running_.load(); });
      continue;
    }
    int64_t anchorCounter = 0, anchorNs = 0;
    const bool have = haveAnchor_.load(std::memory_order_acquire);
    if (have) {
      for (;;) { // seqlock read
        const uint64_t v0 = anchorVersion_.load(std::memory_order_acquire);
        // Acquire loads, not an acquire fence: the version re-read below cannot move before them.
        anchorCounter = anchorCounter_.load(std::memory_order_acquire);
        anchorNs = anchorNs_.load(std::memory_order_acquire);
        if ((v0 & 1) == 0 && anchorVersion_.load(std::memory_order_relaxed) == v0) break;
      }
      // A frame far beyond the last select (a camera counter that did not start where expected): go on
      // from the newest. A few behind (this thread was starved) are still selected, late and counted, so
      // every counter keeps exactly one select.
      if (anchorCounter - selected_ > kMaxAhead) selected_ = anchorCounter;
    }
    const int64_t next = selected_ + 1;
    int64_t due = kNever;
    if (have && periodNs_ > 0) {
      if (next - anchorCounter <= kMaxAhead) due = anchorNs + (next - anchorCounter) * periodNs_ - periodNs_ / 2;
    } else if (have && anchorCounter >= next - 1) {
      due = 0; // triggered camera: frame next − 1 has arrived
    }
    const int64_t now = monotonicNs();
    if (due <= now) {
      if (periodNs_ > 0 && now - due > periodNs_ / 2) late_.fetch_add(1, std::memory_order_relaxed);
      strobe_.select(next);
      selected_ = next;
      continue;
    }
    if (due - now < kWaitSliceNs) {
      sleepUntilNs(due);
    } else {
      std::unique_lock lock(mutex_);
      cv_.wait_for(lock, std::chrono::nanoseconds(kWaitSliceNs),
                   [&] { return request_ != Request::None || !running_.load(); });
    }
  }
}

} // namespace ici
