#pragma once
// Strobe mode `select` (docs/strobe.md) on its own thread: one select(n) per camera frame counter n, in
// counter order, so that light(n)'s line is up before exposure n starts.
//
// With a free-running camera (frame rate known) the exposures follow a clock: select(n) is issued half
// a period before exposure n is due, the schedule re-anchored on every frame that arrives. A frame the
// camera or the link drops was still exposed, and its counter still gets its select; a frame that
// arrives late shifts nothing. With a triggered camera (rate 0) the next exposure's counter is only
// known from the last frame: select(n + 1) follows the arrival of frame n, and a frame lost before the
// host saw it leaves a counter without a select (docs/strobe.md says which wiring to prefer then).
//
// The strobe is driven by this thread alone (Strobe is thread-bound): arm() and disarm() are handed
// over to it. onFrame() is called by the acquisition thread per frame and takes no lock.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <optional>
#include <thread>

#include "daemon/daemon_config.h"
#include "drivers/strobe/strobe.h"

namespace ici {

class StrobeDriver {
public:
  // The longest run of selects issued ahead of the newest frame (frames dropped in a row).
  static constexpr int64_t kMaxAhead = 256;

  StrobeDriver(Strobe &strobe, double frameRateHz, StageThreadConfig plan = {});
  ~StrobeDriver();
  StrobeDriver(const StrobeDriver &) = delete;
  StrobeDriver &operator=(const StrobeDriver &) = delete;

  void start();
  void stop();

  // A scan begins: arms the sequence and selects firstCounter's light at once (before the first
  // exposure). Returns after the strobe thread has done it; false (with the reason in *why) when the
  // strobe refused the sequence.
  bool arm(const StrobeSequence &sequence, int64_t firstCounter, std::string *why = nullptr);
  // Frame `counter` was exposed at exposureNs (CLOCK_MONOTONIC). Allocation- and lock-free.
  void onFrame(int64_t counter, int64_t exposureNs);
  // The scan ended: no more selects; all lines off. Returns after the strobe thread has done it.
  void disarm();

  [[nodiscard]] Strobe &strobe() { return strobe_; }
  // Selects issued later than their due time (the thread was late: that exposure may have had the
  // previous light). Every counter still gets its select, in order.
  [[nodiscard]] uint64_t late() const { return late_.load(std::memory_order_relaxed); }

private:
  enum class Request { None, Arm, Disarm };
  void run();
  bool serve(); // handles a pending arm/disarm; true when one was handled

  Strobe &strobe_;
  const int64_t periodNs_; // 0: triggered camera
  const StageThreadConfig plan_;

  std::thread thread_;
  std::atomic<bool> running_{false};
  std::mutex mutex_; // requests only (arm, disarm), never per frame
  std::condition_variable cv_;
  Request request_ = Request::None;
  std::optional<StrobeSequence> pendingSequence_;
  int64_t pendingFirst_ = 0;
  bool requestDone_ = false;
  bool requestOk_ = false;
  std::string requestError_;

  // Newest frame: a seqlock (even = stable) over the counter and its exposure time.
  std::atomic<uint64_t> anchorVersion_{0};
  std::atomic<int64_t> anchorCounter_{0}, anchorNs_{0};
  std::atomic<bool> haveAnchor_{false};

  // Strobe thread only.
  bool armed_ = false;
  int64_t selected_ = 0; // last counter selected
  std::atomic<uint64_t> late_{0};
};

} // namespace ici
