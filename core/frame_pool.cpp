#include "core/frame_pool.h"

#include <stdexcept>
#include <string>

namespace ici {

namespace {

cv::Size checkedSize(cv::Size size) {
  if (size.width <= 0 || size.height <= 0) {
    throw std::invalid_argument("FramePool: frame size " + std::to_string(size.width) + "x" +
                                std::to_string(size.height) + " is empty");
  }
  return size;
}

} // namespace

FramePool::FramePool(uint32_t count, cv::Size size, int type)
    : size_(checkedSize(size)), type_(type),
      pool_(count, [&](PoolHandle) { return cv::Mat(size, type, cv::Scalar::all(0)); }) {
  data_.reserve(count);
  for (PoolHandle h = 0; h < count; ++h) {
    data_.push_back(pool_.at(h).data);
  }
}

} // namespace ici
