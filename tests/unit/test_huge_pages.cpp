// The large-buffer allocator (core/huge_pages.h): huge-aligned buffers, and the buffers keepLargeBuffers()
// keeps for reuse with what they hold bounded by the most ever held.

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>

#include <opencv2/core.hpp>

#include "core/huge_pages.h"

namespace {

using namespace ici;
constexpr size_t kMiB = size_t{1} << 20;

TEST(KeptBuffers, AFreedBufferServesTheNextRequestItFitsAndTheTotalNeverPassesThePeak) {
  if (!useHugePagesForLargeMats() || !keepLargeBuffers()) GTEST_SKIP() << "no transparent huge pages here";
  const KeptBufferBytes start = keptBufferBytes();

  // Freed, then asked for again (the same size, or a little less): the same memory, not fresh pages.
  void *a = allocateHugeOrSmall(8 * kMiB);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(a) % (2 * kMiB), 0u);
  std::memset(a, 1, 8 * kMiB);
  releaseHugeOrSmall(a, 8 * kMiB);
  EXPECT_EQ(keptBufferBytes().kept, start.kept + 8 * kMiB);
  void *b = allocateHugeOrSmall(8 * kMiB - 256 * 1024);
  EXPECT_EQ(b, a);
  EXPECT_EQ(keptBufferBytes().kept, start.kept);

  // A kept buffer more than 17/16 of the request is not taken for it: other memory.
  void *c = allocateHugeOrSmall(4 * kMiB);
  EXPECT_NE(c, a);
  releaseHugeOrSmall(b, 8 * kMiB - 256 * 1024);
  releaseHugeOrSmall(c, 4 * kMiB);
  const KeptBufferBytes held = keptBufferBytes();
  EXPECT_EQ(held.kept, start.kept + 12 * kMiB);
  EXPECT_EQ(held.inUse, start.inUse);

  // A request nothing fits first gives back kept buffers, so that in use + kept stays within the peak.
  void *d = allocateHugeOrSmall(held.peak - held.inUse);
  const KeptBufferBytes after = keptBufferBytes();
  EXPECT_LE(after.inUse + after.kept, held.peak);
  EXPECT_EQ(after.peak, held.peak);
  releaseHugeOrSmall(d, held.peak - held.inUse);

  // cv::Mat planes go the same way: a plane freed and made again at its size gets its memory back.
  uchar *first = nullptr;
  size_t keptBefore = 0;
  {
    cv::Mat m(1024, 1024, CV_32F); // 4 MiB
    first = m.data;
    keptBefore = keptBufferBytes().kept;
  }
  EXPECT_EQ(keptBufferBytes().kept, keptBefore + 4 * kMiB);
  cv::Mat again(1024, 1024, CV_32F);
  EXPECT_EQ(again.data, first);
  EXPECT_EQ(keptBufferBytes().kept, keptBefore);
}

} // namespace
