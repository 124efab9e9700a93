#pragma once
// The camera frame buffers (DESIGN §5): N images of one size and type, allocated and touched at
// start-up, lent to the pipeline by handle. A SlotPool of cv::Mat; its protocol and thread-safety
// (one acquiring thread, retain/release from any holder) are those of SlotPool.
//
// A holder writes into at(h) in place (copyTo into a Mat of the same size and type, a driver's grab
// into its data): assigning another Mat to it or letting OpenCV reallocate it would break the
// "allocated once" promise, and release() asserts in debug builds that the buffer is still the one
// the pool made.

#include <cassert>
#include <cstdint>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "core/slot_pool.h"

namespace ici {

class FramePool {
public:
  // `count` buffers of `size` and `type` (e.g. CV_8UC1, CV_16UC1), zero-filled so every page is
  // resident before the first frame. Throws std::invalid_argument for an empty size or a count
  // outside 1..SlotPool::kMaxSlots; cv::Exception when OpenCV cannot allocate.
  FramePool(uint32_t count, cv::Size size, int type);

  [[nodiscard]] std::optional<PoolHandle> tryAcquire() noexcept { return pool_.tryAcquire(); }
  void retain(PoolHandle h) noexcept { pool_.retain(h); }
  void release(PoolHandle h) noexcept {
    assert(pool_.at(h).data == data_[h] && "a holder reallocated a pooled frame");
    pool_.release(h);
  }
  [[nodiscard]] cv::Mat &at(PoolHandle h) noexcept { return pool_.at(h); }
  [[nodiscard]] const cv::Mat &at(PoolHandle h) const noexcept { return pool_.at(h); }

  [[nodiscard]] uint32_t capacity() const noexcept { return pool_.capacity(); }
  [[nodiscard]] uint32_t available() const noexcept { return pool_.available(); }
  [[nodiscard]] uint32_t useCount(PoolHandle h) const noexcept { return pool_.useCount(h); }
  [[nodiscard]] cv::Size frameSize() const noexcept { return size_; }
  [[nodiscard]] int type() const noexcept { return type_; }

private:
  cv::Size size_;
  int type_;
  SlotPool<cv::Mat> pool_;
  std::vector<const uchar *> data_; // each buffer's pixels as allocated (the debug check in release())
};

} // namespace ici
