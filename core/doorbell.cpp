#include "core/doorbell.h"

#include <climits>
#include <ctime>

#include <linux/futex.h>
#include <sys/syscall.h>
#include <unistd.h>

namespace ici {

namespace {

// The futex word is the atomic's storage (static_assert in the header); the kernel reads it only to
// compare it with the ticket, atomically with queueing the waiter.
uint32_t *futexWord(std::atomic<uint32_t> &a) { return reinterpret_cast<uint32_t *>(&a); }

} // namespace

void Doorbell::wait(uint32_t ticket, int64_t timeoutNs) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(timeoutNs / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(timeoutNs % 1'000'000'000);
  // Returns at once (EAGAIN) when a ring bumped the epoch after the ticket was taken; ETIMEDOUT and
  // EINTR are ordinary returns too: the caller re-checks its condition either way.
  syscall(SYS_futex, futexWord(epoch_), FUTEX_WAIT_PRIVATE, ticket, &ts, nullptr, 0);
  sleepers_.fetch_sub(1, std::memory_order_relaxed);
}

void Doorbell::wakeAll() noexcept {
  wakeups_.fetch_add(1, std::memory_order_relaxed);
  syscall(SYS_futex, futexWord(epoch_), FUTEX_WAKE_PRIVATE, INT_MAX, nullptr, nullptr, 0);
}

} // namespace ici
