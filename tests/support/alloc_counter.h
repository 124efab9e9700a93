#pragma once
// Counting the C++ heap: linking ici_test_alloc replaces the global operator new and delete (every
// replaceable form: plain, array, aligned, nothrow, sized) with versions that count per thread and
// for the whole process before calling malloc / free. A test proves "steady state allocates nothing"
// by reading an AllocationCounter over the loop in question.
//
// What is seen: everything that goes through operator new, which includes every cv::Mat allocation
// (OpenCV's allocator news a UMatData header with each buffer), std containers, std::function and
// std::string growth. What is not: C code calling malloc directly.
//
// Thread-safety: the counting operators are thread-safe. An AllocationCounter is thread-bound: its
// thread counts are those of the thread that constructed it.

#include <cstdint>

namespace ici::test {

struct AllocationCount {
  uint64_t allocations = 0;   // successful operator new calls
  uint64_t deallocations = 0; // operator delete calls on a non-null pointer
  uint64_t bytes = 0;         // bytes requested by those allocations
};

// This thread since it started / all threads since the process started.
[[nodiscard]] AllocationCount threadAllocationCount() noexcept;
[[nodiscard]] AllocationCount globalAllocationCount() noexcept;

// Counts from construction on. Read it as often as you like; it keeps counting until destroyed.
class AllocationCounter {
public:
  AllocationCounter() noexcept : thread0_(threadAllocationCount()), global0_(globalAllocationCount()) {}

  // On the constructing thread since construction.
  [[nodiscard]] AllocationCount thread() const noexcept;
  // On all threads since construction (other threads' unrelated work included).
  [[nodiscard]] AllocationCount global() const noexcept;
  // Shorthand: thread().allocations.
  [[nodiscard]] uint64_t allocations() const noexcept { return thread().allocations; }

private:
  AllocationCount thread0_;
  AllocationCount global0_;
};

} // namespace ici::test
