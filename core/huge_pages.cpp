#include "core/huge_pages.h"

#include <sys/mman.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <mutex>
#include <new>
#include <string>
#include <unordered_map>

#include <opencv2/core.hpp>
#include <opencv2/core/mat.hpp>

namespace ici {
namespace {

constexpr size_t kHugePage = size_t{2} << 20;
constexpr int kOwnBuffer = 1; // UMatData::allocatorFlags_: origdata came from posix_memalign below
constexpr size_t kAutoStep = 0x7fffffff; // OpenCV's CV_AUTOSTEP: a step the caller left to the allocator

// posix_memalign with 2 MiB alignment and the advice on the whole huge pages it holds, or nullptr. The
// tail past the last whole huge page keeps 4 KiB pages: advising it too would make a 2.4 MiB buffer take
// 4 MiB of memory (measured: +20 % peak RSS on the full-size scan).
void *hugeAlignedFresh(size_t bytes) {
  void *p = nullptr;
  if (posix_memalign(&p, kHugePage, bytes) != 0) return nullptr;
  madvise(p, bytes / kHugePage * kHugePage, MADV_HUGEPAGE); // advice only: 4 KiB pages when it is not taken
  return p;
}

// The buffers that keepLargeBuffers() keeps: each freed huge-aligned buffer, by capacity, for the next
// request it fits (capacity within 17/16 of the request, the smallest such). Fresh memory is taken only when
// none fits, and first the kept buffers go back (largest first) until in use + kept + the new one is at
// most the most ever in use: what the process holds never passes its peak need.
class KeptBuffers {
public:
  void *take(size_t bytes) {
    std::lock_guard lock(m_);
    const auto it = free_.lower_bound(bytes);
    if (it != free_.end() && it->first <= bytes + bytes / 16) {
      void *p = it->second;
      capacity_[p] = it->first;
      kept_ -= it->first;
      inUse_ += it->first;
      free_.erase(it);
      return p;
    }
    while (!free_.empty() && inUse_ + kept_ + bytes > peak_) {
      const auto last = std::prev(free_.end());
      kept_ -= last->first;
      std::free(last->second);
      free_.erase(last);
    }
    void *p = hugeAlignedFresh(bytes);
    if (!p) return nullptr;
    capacity_[p] = bytes;
    inUse_ += bytes;
    peak_ = std::max(peak_, inUse_ + kept_);
    return p;
  }
  void give(void *p) {
    std::lock_guard lock(m_);
    const auto it = capacity_.find(p);
    if (it == capacity_.end()) { // not one of ours (taken before keeping began)
      std::free(p);
      return;
    }
    inUse_ -= it->second;
    kept_ += it->second;
    free_.emplace(it->second, p);
    capacity_.erase(it);
  }

  KeptBufferBytes bytes() {
    std::lock_guard lock(m_);
    return {inUse_, kept_, peak_};
  }

private:
  std::mutex m_;
  std::multimap<size_t, void *> free_;          // kept, by capacity
  std::unordered_map<void *, size_t> capacity_; // in use
  size_t inUse_ = 0, kept_ = 0, peak_ = 0;
};

std::atomic<KeptBuffers *> kept{nullptr};

// Kept from this size on: keeping the 2–4 MiB ones too lifted a single scan's peak RSS by 6 % (measured
// while icid's mmap threshold was 4 MiB, so that malloc's heap would have reused them; docs/daemon.md).
constexpr size_t kKeptMinBytes = size_t{4} << 20;

void *hugeAligned(size_t bytes) {
  KeptBuffers *k = kept.load(std::memory_order_acquire);
  return k && bytes >= kKeptMinBytes ? k->take(bytes) : hugeAlignedFresh(bytes);
}
void freeHugeAligned(void *p) {
  if (KeptBuffers *k = kept.load(std::memory_order_acquire))
    k->give(p);
  else
    std::free(p);
}

// OpenCV's standard allocation (continuous steps from the element size), with the large buffers taken
// 2 MiB-aligned and advised as huge pages.
class HugePageMatAllocator final : public cv::MatAllocator {
public:
  cv::UMatData *allocate(int dims, const int *sizes, int type, void *data0, size_t *step, cv::AccessFlag,
                         cv::UMatUsageFlags) const override {
    size_t total = CV_ELEM_SIZE(type);
    for (int i = dims - 1; i >= 0; --i) {
      if (step) {
        if (data0 && step[i] != kAutoStep)
          total = step[i];
        else
          step[i] = total;
      }
      total *= static_cast<size_t>(sizes[i]);
    }
    auto *u = new cv::UMatData(this);
    u->size = total;
    if (data0) {
      u->data = u->origdata = static_cast<uchar *>(data0);
      u->flags |= cv::UMatData::USER_ALLOCATED;
      return u;
    }
    if (total >= kHugePageMinBytes) {
      if (void *p = hugeAligned(total)) {
        u->data = u->origdata = static_cast<uchar *>(p);
        u->allocatorFlags_ = kOwnBuffer;
        return u;
      }
    }
    u->data = u->origdata = static_cast<uchar *>(cv::fastMalloc(total));
    return u;
  }

  bool allocate(cv::UMatData *u, cv::AccessFlag, cv::UMatUsageFlags) const override { return u != nullptr; }

  void deallocate(cv::UMatData *u) const override {
    if (!u) return;
    CV_Assert(u->urefcount == 0 && u->refcount == 0);
    if (!(u->flags & cv::UMatData::USER_ALLOCATED)) {
      if (u->allocatorFlags_ & kOwnBuffer)
        freeHugeAligned(u->origdata);
      else
        cv::fastFree(u->origdata);
      u->origdata = nullptr;
    }
    delete u;
  }
};

bool thpAvailable() {
  std::ifstream f("/sys/kernel/mm/transparent_hugepage/enabled");
  const std::string mode((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  return !mode.empty() && mode.find("[never]") == std::string::npos;
}

} // namespace

bool hugePagesWanted() {
  static const bool wanted = [] {
    const char *env = std::getenv("ICI_HUGE_PAGES");
    return !(env && std::strcmp(env, "0") == 0) && thpAvailable();
  }();
  return wanted;
}

void *allocateHugeOrSmall(size_t bytes) {
  if (bytes >= kHugePageMinBytes && hugePagesWanted()) {
    if (void *p = hugeAligned(bytes)) return p;
  }
  void *p = std::malloc(bytes == 0 ? 1 : bytes);
  if (!p) throw std::bad_alloc();
  return p;
}

void releaseHugeOrSmall(void *p, size_t bytes) noexcept {
  if (bytes >= kHugePageMinBytes && hugePagesWanted())
    freeHugeAligned(p); // (a huge allocation that fell back to malloc is not kept: give() frees it)
  else
    std::free(p);
}

bool keepLargeBuffers() {
  static const bool on = [] {
    const char *env = std::getenv("ICI_KEEP_BUFFERS");
    if (!hugePagesWanted() || (env && std::strcmp(env, "0") == 0)) return false;
    // Never destroyed: buffers are freed after main returns too, and what it keeps stays reachable from
    // `kept` until the process ends (so LeakSanitizer does not count it as leaked).
    kept.store(new KeptBuffers, std::memory_order_release);
    return true;
  }();
  return on;
}

KeptBufferBytes keptBufferBytes() {
  KeptBuffers *k = kept.load(std::memory_order_acquire);
  return k ? k->bytes() : KeptBufferBytes{};
}

bool useHugePagesForLargeMats() {
  static const bool installed = [] {
    if (!hugePagesWanted()) return false;
    static HugePageMatAllocator allocator; // outlives every Mat: never destroyed before exit's static teardown
    cv::Mat::setDefaultAllocator(&allocator);
    return true;
  }();
  return installed;
}

} // namespace ici
