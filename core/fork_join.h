#pragma once
// Two independent jobs of one stage on two threads, without a thread of its own: the owner posts one
// job and runs the other; a helper that a stage lends (a matching worker with no light of its own in
// this scan) runs the posted job when it polls serve(). If no helper has claimed the posted job by the
// time the owner is done with its own, the owner runs it too, so run() never waits on a helper that
// is busy or absent, and the results do not depend on who ran what. Never allocates.
// One owner thread; any number of helper threads may poll serve(). A helper that sleeps while nothing is
// posted gives the fork its doorbell (setDoorbell), which run() rings when it posts.

#include <atomic>
#include <cstdint>
#include <exception>

#include "core/doorbell.h"
#include "core/function_ref.h"

namespace ici {

class ForkJoin {
public:
  // Runs `here` on the calling thread and `there` on a helper (or here, after `here`); returns when
  // both are done. An exception from either is rethrown here, `here`'s first.
  void run(FunctionRef<void()> here, FunctionRef<void()> there) {
    job_ = &there;
    error_ = nullptr;
    state_.store(kPosted, std::memory_order_release);
    if (bell_) bell_->ring();
    std::exception_ptr hereError;
    try {
      here();
    } catch (...) {
      hereError = std::current_exception();
    }
    int expected = kPosted;
    if (state_.compare_exchange_strong(expected, kClaimed, std::memory_order_acq_rel)) {
      try {
        there();
      } catch (...) {
        error_ = std::current_exception();
      }
    } else {
      for (int s = state_.load(std::memory_order_acquire); s != kDone; s = state_.load(std::memory_order_acquire))
        state_.wait(s, std::memory_order_acquire);
    }
    job_ = nullptr;
    state_.store(kIdle, std::memory_order_relaxed);
    if (hereError) std::rethrow_exception(hereError);
    if (error_) std::rethrow_exception(error_);
  }

  // Helper side: runs the posted job if no one has claimed it yet. Returns whether it ran one.
  bool serve() {
    if (state_.load(std::memory_order_relaxed) != kPosted) return false;
    int expected = kPosted;
    if (!state_.compare_exchange_strong(expected, kClaimed, std::memory_order_acq_rel)) return false;
    try {
      (*job_)();
    } catch (...) {
      error_ = std::current_exception();
    }
    served_.fetch_add(1, std::memory_order_relaxed);
    state_.store(kDone, std::memory_order_release);
    state_.notify_one();
    return true;
  }

  // Helper side: whether a job waits for a helper now (a hint: serve() decides).
  [[nodiscard]] bool posted() const { return state_.load(std::memory_order_relaxed) == kPosted; }
  // Before the threads start: the doorbell that run() rings when it posts (nullptr: none).
  void setDoorbell(Doorbell *bell) { bell_ = bell; }

  // How many jobs helpers have run (for the stage's counters and the tests).
  [[nodiscard]] uint64_t served() const { return served_.load(std::memory_order_relaxed); }

private:
  enum : int { kIdle, kPosted, kClaimed, kDone };
  std::atomic<int> state_{kIdle};
  const FunctionRef<void()> *job_ = nullptr;
  std::exception_ptr error_;
  std::atomic<uint64_t> served_{0};
  Doorbell *bell_ = nullptr;
};

} // namespace ici
