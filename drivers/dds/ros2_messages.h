#pragma once
// A finished tile as the ROS 2 messages ROS users expect (docs/dds.md "ROS 2"): an organized
// sensor_msgs/msg/PointCloud2 (x, y, z in metres on the object grid, REP 103; confidence; intensity),
// and sensor_msgs/msg/Image for a plane (height, confidence, albedo, normals). header.stamp is the
// acquisition time of the tile's newest frame, header.frame_id the configured TF frame.
// The samples borrow the tile's planes and this object's point buffer: valid until the next call.
// Thread-bound: owned by the publishing thread.

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/tile_finisher.h"
#include "ros2/sensor_msgs_image.h"
#include "ros2/sensor_msgs_point_cloud2.h"

namespace ici::dds {

// The cloud's point layout: five float32 fields, little-endian.
inline constexpr uint32_t kRos2PointStep = 5 * sizeof(float);

class Ros2Messages {
public:
  explicit Ros2Messages(std::string frameId);
  Ros2Messages(const Ros2Messages &) = delete;
  Ros2Messages &operator=(const Ros2Messages &) = delete;

  // Cell (row i, col j) of the tile is point i·width + j: x = X0 + j·pitch, y = Y0 + i·pitch (mm → m),
  // z = height (mm → m); NaN x, y, z where the height is unknown (is_dense false). confidence in [0, 1];
  // intensity the albedo (texture, 0–255).
  const sensor_msgs_msg_dds__PointCloud2_ &cloud(const Tile &t, int64_t stampNs);
  // One plane (CV_32F → 32FC1, CV_8U → mono8, CV_32FC3 → 32FC3); rows are the tile's rows (+Y).
  const sensor_msgs_msg_dds__Image_ &image(const cv::Mat &plane, int64_t stampNs);

  [[nodiscard]] const std::string &frameId() const { return frameId_; }

private:
  void stamp(std_msgs_msg_dds__Header_ &h, int64_t stampNs);

  std::string frameId_;
  sensor_msgs_msg_dds__PointField_ fields_[5]{};
  std::vector<float> points_; // grows to the largest tile, then reused
  sensor_msgs_msg_dds__PointCloud2_ cloud_{};
  sensor_msgs_msg_dds__Image_ image_{};
};

// The stamp's parts as builtin_interfaces/Time (seconds since the epoch, nanoseconds).
int32_t ros2Seconds(int64_t ns);
uint32_t ros2Nanoseconds(int64_t ns);

} // namespace ici::dds
