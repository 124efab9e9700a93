#include "core/huge_pages.h"

#include <sys/mman.h>

#include <cstdlib>
#include <new>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>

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
void *hugeAligned(size_t bytes) {
  void *p = nullptr;
  if (posix_memalign(&p, kHugePage, bytes) != 0) return nullptr;
  madvise(p, bytes / kHugePage * kHugePage, MADV_HUGEPAGE); // advice only: 4 KiB pages when it is not taken
  return p;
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
        std::free(u->origdata);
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
  void *p = std::malloc(bytes == 0 ? 1 : bytes); // both kinds are released by free()
  if (!p) throw std::bad_alloc();
  return p;
}

void releaseHugeOrSmall(void *p, size_t) noexcept { std::free(p); }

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
