#include "drivers/dds/ros2_messages.h"

#include <bit>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace ici::dds {

namespace {

// sensor_msgs/msg/PointField FLOAT32.
constexpr uint8_t kPointFieldFloat32 = 7;

static_assert(std::endian::native == std::endian::little, "the ROS 2 samples are written little-endian");

const char *encodingOf(const cv::Mat &m) {
  switch (m.type()) {
  case CV_32FC1: return "32FC1";
  case CV_8UC1: return "mono8";
  case CV_32FC3: return "32FC3";
  default: throw std::logic_error("ROS 2 image: a plane of an unexpected OpenCV type");
  }
}

} // namespace

int32_t ros2Seconds(int64_t ns) {
  return static_cast<int32_t>(ns >= 0 ? ns / 1'000'000'000 : (ns + 1) / 1'000'000'000 - 1);
}
uint32_t ros2Nanoseconds(int64_t ns) {
  const int64_t r = ns % 1'000'000'000;
  return static_cast<uint32_t>(r >= 0 ? r : r + 1'000'000'000);
}

Ros2Messages::Ros2Messages(std::string frameId) : frameId_(std::move(frameId)) {
  static const char *const kNames[5] = {"x", "y", "z", "confidence", "intensity"};
  for (uint32_t i = 0; i < 5; ++i) {
    fields_[i].name = const_cast<char *>(kNames[i]);
    fields_[i].offset = i * static_cast<uint32_t>(sizeof(float));
    fields_[i].datatype = kPointFieldFloat32;
    fields_[i].count = 1;
  }
  cloud_.fields._buffer = fields_;
  cloud_.fields._length = cloud_.fields._maximum = 5;
  cloud_.fields._release = false;
  cloud_.is_bigendian = false;
  cloud_.point_step = kRos2PointStep;
  cloud_.is_dense = false;
  cloud_.data._release = false;
  image_.is_bigendian = 0;
  image_.data._release = false;
}

void Ros2Messages::stamp(std_msgs_msg_dds__Header_ &h, int64_t stampNs) {
  h.stamp.sec = ros2Seconds(stampNs);
  h.stamp.nanosec = ros2Nanoseconds(stampNs);
  h.frame_id = frameId_.data();
}

const sensor_msgs_msg_dds__PointCloud2_ &Ros2Messages::cloud(const Tile &t, int64_t stampNs) {
  const int rows = t.height.rows, cols = t.height.cols;
  const size_t n = static_cast<size_t>(rows) * static_cast<size_t>(cols);
  if (points_.size() < 5 * n) points_.resize(5 * n);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const Grid &g = t.grid;
  float *p = points_.data();
  for (int i = 0; i < rows; ++i) {
    const float *h = t.height.ptr<float>(i);
    const float *c = t.confidence.empty() ? nullptr : t.confidence.ptr<float>(i);
    const uint8_t *a = t.texture.empty() ? nullptr : t.texture.ptr<uint8_t>(i);
    const double yM = (g.y0Mm + i * g.pitchMm) * 1e-3;
    for (int j = 0; j < cols; ++j, p += 5) {
      if (std::isnan(h[j])) {
        p[0] = p[1] = p[2] = nan;
      } else {
        p[0] = static_cast<float>((g.x0Mm + j * g.pitchMm) * 1e-3);
        p[1] = static_cast<float>(yM);
        p[2] = static_cast<float>(static_cast<double>(h[j]) * 1e-3);
      }
      p[3] = c ? c[j] : 0.0f;
      p[4] = a ? static_cast<float>(a[j]) : 0.0f;
    }
  }
  stamp(cloud_.header, stampNs);
  cloud_.height = static_cast<uint32_t>(rows);
  cloud_.width = static_cast<uint32_t>(cols);
  cloud_.row_step = kRos2PointStep * static_cast<uint32_t>(cols);
  cloud_.data._buffer = reinterpret_cast<uint8_t *>(points_.data());
  cloud_.data._length = cloud_.data._maximum = static_cast<uint32_t>(n * kRos2PointStep);
  return cloud_;
}

const sensor_msgs_msg_dds__Image_ &Ros2Messages::image(const cv::Mat &plane, int64_t stampNs) {
  if (!plane.isContinuous()) throw std::logic_error("ROS 2 image: tile plane is not continuous");
  stamp(image_.header, stampNs);
  image_.height = static_cast<uint32_t>(plane.rows);
  image_.width = static_cast<uint32_t>(plane.cols);
  image_.encoding = const_cast<char *>(encodingOf(plane));
  image_.step = static_cast<uint32_t>(static_cast<size_t>(plane.cols) * plane.elemSize());
  image_.data._buffer = const_cast<uint8_t *>(plane.data);
  image_.data._length = image_.data._maximum = static_cast<uint32_t>(plane.total() * plane.elemSize());
  return image_;
}

} // namespace ici::dds
