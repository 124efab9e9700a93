#include "tests/support/alloc_counter.h"

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

namespace ici::test {

namespace {

// Constant-initialised and trivial: usable from the first allocation of the process and of every
// thread, with no initialisation guard (which could itself allocate).
thread_local AllocationCount tCount;
std::atomic<uint64_t> gAllocations{0};
std::atomic<uint64_t> gDeallocations{0};
std::atomic<uint64_t> gBytes{0};

void noteAllocation(std::size_t bytes) noexcept {
  ++tCount.allocations;
  tCount.bytes += bytes;
  gAllocations.fetch_add(1, std::memory_order_relaxed);
  gBytes.fetch_add(bytes, std::memory_order_relaxed);
}

void noteDeallocation(void *p) noexcept {
  if (p != nullptr) {
    ++tCount.deallocations;
    gDeallocations.fetch_add(1, std::memory_order_relaxed);
  }
}

// The allocation loop the standard asks of operator new: call the new-handler until it gives up.
void *allocate(std::size_t bytes, std::size_t alignment) noexcept {
  if (bytes == 0) {
    bytes = 1; // new must return a distinct pointer even for zero bytes
  }
  for (;;) {
    void *p = nullptr;
    if (alignment <= alignof(std::max_align_t)) {
      p = std::malloc(bytes);
    } else if (::posix_memalign(&p, alignment, bytes) != 0) {
      p = nullptr;
    }
    if (p != nullptr) {
      noteAllocation(bytes);
      return p;
    }
    std::new_handler handler = std::get_new_handler();
    if (handler == nullptr) {
      return nullptr;
    }
    try {
      handler();
    } catch (...) { // the handler signalled failure by throwing (bad_alloc): the caller rethrows
      return nullptr;
    }
  }
}

void *allocateOrThrow(std::size_t bytes, std::size_t alignment) {
  void *p = allocate(bytes, alignment);
  if (p == nullptr) {
    throw std::bad_alloc();
  }
  return p;
}

void deallocate(void *p) noexcept {
  noteDeallocation(p);
  std::free(p);
}

AllocationCount minus(const AllocationCount &a, const AllocationCount &b) noexcept {
  return {a.allocations - b.allocations, a.deallocations - b.deallocations, a.bytes - b.bytes};
}

} // namespace

AllocationCount threadAllocationCount() noexcept { return tCount; }

AllocationCount globalAllocationCount() noexcept {
  return {gAllocations.load(std::memory_order_relaxed), gDeallocations.load(std::memory_order_relaxed),
          gBytes.load(std::memory_order_relaxed)};
}

AllocationCount AllocationCounter::thread() const noexcept { return minus(threadAllocationCount(), thread0_); }
AllocationCount AllocationCounter::global() const noexcept { return minus(globalAllocationCount(), global0_); }

} // namespace ici::test

using ici::test::allocate;
using ici::test::allocateOrThrow;
using ici::test::deallocate;

constexpr std::size_t kDefaultAlignment = alignof(std::max_align_t);

// The replaceable global allocation functions ([new.delete]); all other forms forward to these.
void *operator new(std::size_t n) { return allocateOrThrow(n, kDefaultAlignment); }
void *operator new[](std::size_t n) { return allocateOrThrow(n, kDefaultAlignment); }
void *operator new(std::size_t n, std::align_val_t a) { return allocateOrThrow(n, static_cast<std::size_t>(a)); }
void *operator new[](std::size_t n, std::align_val_t a) { return allocateOrThrow(n, static_cast<std::size_t>(a)); }
void *operator new(std::size_t n, const std::nothrow_t &) noexcept { return allocate(n, kDefaultAlignment); }
void *operator new[](std::size_t n, const std::nothrow_t &) noexcept { return allocate(n, kDefaultAlignment); }
void *operator new(std::size_t n, std::align_val_t a, const std::nothrow_t &) noexcept {
  return allocate(n, static_cast<std::size_t>(a));
}
void *operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t &) noexcept {
  return allocate(n, static_cast<std::size_t>(a));
}

void operator delete(void *p) noexcept { deallocate(p); }
void operator delete[](void *p) noexcept { deallocate(p); }
void operator delete(void *p, std::size_t) noexcept { deallocate(p); }
void operator delete[](void *p, std::size_t) noexcept { deallocate(p); }
void operator delete(void *p, std::align_val_t) noexcept { deallocate(p); }
void operator delete[](void *p, std::align_val_t) noexcept { deallocate(p); }
void operator delete(void *p, std::size_t, std::align_val_t) noexcept { deallocate(p); }
void operator delete[](void *p, std::size_t, std::align_val_t) noexcept { deallocate(p); }
void operator delete(void *p, const std::nothrow_t &) noexcept { deallocate(p); }
void operator delete[](void *p, const std::nothrow_t &) noexcept { deallocate(p); }
void operator delete(void *p, std::align_val_t, const std::nothrow_t &) noexcept { deallocate(p); }
void operator delete[](void *p, std::align_val_t, const std::nothrow_t &) noexcept { deallocate(p); }
