#pragma once
// Large cv::Mat buffers on transparent huge pages (docs/profiling.md, "2026-12-23: page faults").
//
// A scan's planes are tens of megabytes each (a slot's frame, the integrator's band, a tile's rasters), and
// each is touched for the first time within the scan: with 4 KiB pages that is one page fault per 4 KiB,
// about a million a full-resolution scan, and the faults cost an eighth of the daemon's CPU on a virtual
// machine. OpenCV's default allocator takes them from malloc, which maps them in 4 KiB pages unless the
// system's THP mode is "always"; this allocator aligns buffers of at least kHugePageMinBytes to 2 MiB and
// asks for huge pages with madvise(MADV_HUGEPAGE), which the common "madvise" mode honours. Smaller buffers
// and everything else are OpenCV's default. Nothing changes in what the buffers hold.

#include <cstddef>

namespace ici {

inline constexpr size_t kHugePageMinBytes = size_t{2} << 20;

// Makes the allocator OpenCV's default for every cv::Mat created afterwards (call it at the start of main,
// before any Mat exists). Idempotent. Returns false and changes nothing when the environment variable
// ICI_HUGE_PAGES is "0" (to compare) or when the kernel has transparent huge pages disabled ("never").
bool useHugePagesForLargeMats();

// From now on, keeps every huge-aligned buffer of 4 MiB or more that is freed (above) for the next request it
// fits, instead of giving it back: a daemon's scans allocate the same planes scan after scan, and on a virtual machine
// the first touch of fresh memory costs 1–2 s per GiB. Bounded: fresh memory is taken only after the kept
// buffers that would push the total past the most ever held are given back, so the peak RSS does not grow.
// The kept buffers stay resident between scans. Returns false and changes nothing when huge pages are off
// (above) or ICI_KEEP_BUFFERS is "0". Idempotent. icid calls it; ici-recon (one scan) does not.
bool keepLargeBuffers();

// What keepLargeBuffers() holds, in bytes of capacity: in use, kept for reuse, and the most ever held
// (in use + kept). All zero before it is on.
struct KeptBufferBytes {
  size_t inUse = 0, kept = 0, peak = 0;
};
KeptBufferBytes keptBufferBytes();

// Memory for std::vector buffers of the planes' scale (the integrator's band of cells): from kHugePageMinBytes
// on 2 MiB-aligned and advised as huge pages, smaller from malloc; throws std::bad_alloc. Released by
// releaseHugeOrSmall. ICI_HUGE_PAGES=0 and THP "never" turn the huge pages off here too.
void *allocateHugeOrSmall(size_t bytes);
void releaseHugeOrSmall(void *p, size_t bytes) noexcept;

template <typename T> struct HugePageAllocator {
  using value_type = T;
  HugePageAllocator() = default;
  template <typename U> HugePageAllocator(const HugePageAllocator<U> &) noexcept {}
  T *allocate(size_t n) { return static_cast<T *>(allocateHugeOrSmall(n * sizeof(T))); }
  void deallocate(T *p, size_t n) noexcept { releaseHugeOrSmall(p, n * sizeof(T)); }
  template <typename U> bool operator==(const HugePageAllocator<U> &) const noexcept { return true; }
};

} // namespace ici
