#pragma once
// A doorbell (an eventcount): threads that found nothing to do sleep on it, threads that change what
// there is to do ring it. A sleeper costs nothing while it sleeps (a futex wait), and ring() costs one
// atomic read-modify-write when nobody sleeps, so a producer rings after every push without a system
// call. No wake-up is lost: a waiter announces itself (prepareWait), checks its condition once more, and
// only then sleeps (wait); a ring() after the announcement either sees it and wakes the waiter, or comes
// before it, and then the waiter's second check sees the change that was rung for.
//
//   const uint32_t ticket = bell.prepareWait();
//   if (ready()) bell.cancelWait(); else bell.wait(ticket, timeoutNs);
//
// Thread-safety: any number of waiters and ringers, from any thread. Allocates, locks and throws nothing.

#include <atomic>
#include <cstdint>

namespace ici {

class Doorbell {
public:
  // Waiter: announce the sleep that follows; the ticket says which rings it has seen.
  [[nodiscard]] uint32_t prepareWait() noexcept {
    // acq_rel on the count, as in ring(): whichever of the two read-modify-writes comes second sees the
    // other's side (the state change that was rung for, or the announced sleeper).
    sleepers_.fetch_add(1, std::memory_order_acq_rel);
    return epoch_.load(std::memory_order_acquire);
  }
  // Waiter, instead of wait(): the condition held after all.
  void cancelWait() noexcept { sleepers_.fetch_sub(1, std::memory_order_relaxed); }
  // Waiter: sleeps unless ring() was called since prepareWait(), at most timeoutNs (> 0); may return
  // early (a signal, a ring meant for another waiter). Ends the announcement.
  void wait(uint32_t ticket, int64_t timeoutNs) noexcept;

  // Wakes every announced waiter. Call after the change that a waiter may be waiting for.
  void ring() noexcept {
    if (sleepers_.fetch_add(0, std::memory_order_acq_rel) == 0) return;
    epoch_.fetch_add(1, std::memory_order_acq_rel);
    wakeAll();
  }

  // Wake-ups that went out (rings that found a sleeper): for the tests and the stage counters.
  [[nodiscard]] uint64_t wakeups() const noexcept { return wakeups_.load(std::memory_order_relaxed); }

private:
  void wakeAll() noexcept;

  std::atomic<uint32_t> epoch_{0}; // the futex word: bumped by every ring that found a sleeper
  std::atomic<uint32_t> sleepers_{0};
  std::atomic<uint64_t> wakeups_{0};
  static_assert(sizeof(std::atomic<uint32_t>) == sizeof(uint32_t) && std::atomic<uint32_t>::is_always_lock_free,
                "the futex word is the atomic's own storage");
};

} // namespace ici
