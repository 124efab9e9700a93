#include "drivers/dds/dds_publisher.h"

#include <time.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <stdexcept>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "drivers/dds/dds_entities.h"
#include "drivers/dds/ros2_messages.h"
#include "icid/v1/health.h"
#include "icid/v1/scan_event.h"
#include "icid/v1/tile.h"

namespace ici {

namespace {

int64_t realtimeNowNs() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// Bounded IDL strings are char[N + 1]: copy, truncated, always terminated.
template <size_t N>
void put(char (&dst)[N], std::string_view src) {
  const size_t n = std::min(src.size(), N - 1);
  std::memcpy(dst, src.data(), n);
  dst[n] = '\0';
}

// A sequence that borrows a plane: Cyclone serialises from it and never frees it (_release false).
// Planes are continuous (the pipeline's tile buffers are laid out that way; checked).
template <typename Seq, typename T>
void borrow(Seq &seq, const cv::Mat &m) {
  if (m.empty()) {
    seq._maximum = seq._length = 0;
    seq._buffer = nullptr;
  } else {
    if (!m.isContinuous()) throw std::logic_error("DDS publisher: tile plane is not continuous");
    const auto n = static_cast<uint32_t>(m.total() * m.channels());
    seq._maximum = seq._length = n;
    seq._buffer = reinterpret_cast<T *>(const_cast<uchar *>(m.data));
  }
  seq._release = false;
}

icid_v1_GridSpec gridSpec(const Grid &g) {
  return {g.x0Mm, g.y0Mm, g.pitchMm, static_cast<uint32_t>(std::max(0, g.width)),
          static_cast<uint32_t>(std::max(0, g.height))};
}

icid_v1_FrameRef frameRef(const FrameStamp &f) { return {f.index, f.cameraNs, f.hostRealNs, f.transportMm}; }

WriteResult resultOf(dds_return_t rc, const char *what) {
  if (rc == DDS_RETCODE_OK) return WriteResult::Ok;
  if (rc == DDS_RETCODE_TIMEOUT) return WriteResult::Timeout;
  spdlog::warn("DDS {} write: {}", what, dds::errorText(rc));
  return WriteResult::Error;
}

} // namespace

struct DdsPublisher::Impl {
  DdsConfig config;
  std::string source, origin;
  dds::Entity participant;
  dds::Entity tileTopic, eventTopic, healthTopic;
  dds::Entity tileWriter, eventWriter, healthWriter;
  // ROS 2 (dds.ros2): the PointCloud2 and the Image topics, each with its writer.
  enum RosTopic { Points, Height, Confidence, Albedo, Normals, RosTopics };
  dds::Entity rosTopic[RosTopics], rosWriter[RosTopics];
  // Reused samples: publishing a tile allocates nothing of ours once the largest tile was seen.
  icid_v1_Tile tile{};
  icid_v1_LightPlanes lights[8]{};
  std::unique_ptr<dds::Ros2Messages> ros;
};

DdsPublisher::DdsPublisher(const DdsConfig &config) : impl_(std::make_unique<Impl>()) {
  Impl &m = *impl_;
  m.config = config;
  m.source = config.source.empty() ? defaultDdsSource() : config.source;
  m.participant = dds::createParticipant(config.domain, config.config, &m.origin);
  const dds_entity_t p = m.participant.get();
  auto topic = [&](const dds_topic_descriptor_t *desc, const std::string &name) {
    return dds::Entity(dds::check(dds_create_topic(p, desc, name.c_str(), nullptr, nullptr), "DDS topic " + name));
  };
  m.tileTopic = topic(&icid_v1_Tile_desc, dds::kTileTopic);
  m.eventTopic = topic(&icid_v1_ScanEvent_desc, dds::kScanEventTopic);
  m.healthTopic = topic(&icid_v1_Health_desc, dds::kHealthTopic);
  const dds::Qos tq = dds::tileQos(config.tileHistory, config.maxBlockingMs);
  const dds::Qos sq = dds::stateQos(1, 100);
  auto writer = [&](const dds::Entity &t, const dds::Qos &q, const std::string &name) {
    return dds::Entity(dds::check(dds_create_writer(p, t.get(), q.get(), nullptr), "DDS writer " + name));
  };
  m.tileWriter = writer(m.tileTopic, tq, dds::kTileTopic);
  m.eventWriter = writer(m.eventTopic, sq, dds::kScanEventTopic);
  m.healthWriter = writer(m.healthTopic, sq, dds::kHealthTopic);
  if (config.ros2) {
    // ROS 2 (rmw_cyclonedds) speaks plain CDR (XCDR1): say so, whatever Cyclone's default becomes.
    const dds::Qos rq = dds::tileQos(config.tileHistory, config.maxBlockingMs);
    const dds_data_representation_id_t xcdr1[] = {DDS_DATA_REPRESENTATION_XCDR1};
    dds_qset_data_representation(rq.get(), 1, xcdr1);
    const char *const names[Impl::RosTopics] = {"points", "height", "confidence", "albedo", "normals"};
    for (int i = 0; i < Impl::RosTopics; ++i) {
      const std::string name = dds::ros2Topic(config.ros2Prefix, names[i]);
      m.rosTopic[i] =
          topic(i == Impl::Points ? &sensor_msgs_msg_dds__PointCloud2__desc : &sensor_msgs_msg_dds__Image__desc, name);
      m.rosWriter[i] = writer(m.rosTopic[i], rq, name);
    }
    m.ros = std::make_unique<dds::Ros2Messages>(config.ros2FrameId);
  }
  put(m.tile.source, m.source);
  m.tile.lights._buffer = m.lights;
  m.tile.lights._release = false;
  spdlog::info("DDS: domain {}, {}, source '{}', topics {} {} {}{}", config.domain, m.origin, m.source, dds::kTileTopic,
               dds::kScanEventTopic, dds::kHealthTopic,
               config.ros2 ? fmt::format(", ROS 2 rt/{}/points, /height, /confidence, /albedo, /normals in frame '{}'",
                                         config.ros2Prefix, config.ros2FrameId)
                           : "");
}

DdsPublisher::~DdsPublisher() = default;

const std::string &DdsPublisher::configOrigin() const { return impl_->origin; }
const std::string &DdsPublisher::source() const { return impl_->source; }

uint32_t DdsPublisher::tileReaders() const {
  dds_publication_matched_status_t st{};
  if (dds_get_publication_matched_status(impl_->tileWriter.get(), &st) < 0) return 0;
  return st.current_count;
}

WriteResult DdsPublisher::publishTile(const TileMeta &meta, const Tile &t) {
  Impl &m = *impl_;
  icid_v1_Tile &s = m.tile;
  put(s.scan_id, meta.scanId);
  s.part_id = meta.partId;
  s.tile_row = t.tileRow;
  s.tile_col = t.tileCol;
  s.tile_side = static_cast<uint32_t>(std::max(0, meta.tileSide));
  s.grid = gridSpec(t.grid);
  borrow<dds_sequence_float, float>(s.height, t.height);
  borrow<dds_sequence_float, float>(s.confidence, t.confidence);
  borrow<dds_sequence_octet, uint8_t>(s.texture, t.texture);
  borrow<dds_sequence_float, float>(s.normals, t.normals);
  const size_t lights = std::min<size_t>({t.lightHeight.size(), t.lightConf.size(), 8});
  for (size_t l = 0; l < lights; ++l) {
    icid_v1_LightPlanes &lp = m.lights[l];
    put(lp.name, meta.lights && l < meta.lights->size() ? std::string_view((*meta.lights)[l].name) : std::string_view());
    borrow<dds_sequence_float, float>(lp.height, t.lightHeight[l]);
    borrow<dds_sequence_float, float>(lp.confidence, t.lightConf[l]);
  }
  s.lights._length = s.lights._maximum = static_cast<uint32_t>(lights);
  s.first_frame = frameRef(meta.first);
  s.last_frame = frameRef(meta.last);
  s.publish_time_ns = realtimeNowNs();
  const WriteResult r = resultOf(dds_write(m.tileWriter.get(), &s), "tile");

  if (m.ros && r != WriteResult::Error) {
    // header.stamp: the acquisition time of the tile's newest frame (its exposure on the host clock);
    // its arrival where the exposure is unknown, the publish time where neither is.
    const int64_t stampNs = meta.last.exposureRealNs ? meta.last.exposureRealNs
                            : meta.last.hostRealNs   ? meta.last.hostRealNs
                                                     : s.publish_time_ns;
    resultOf(dds_write(m.rosWriter[Impl::Points].get(), &m.ros->cloud(t, stampNs)), "ROS 2 point cloud");
    for (const auto &[topic, plane] : {std::pair{Impl::Height, &t.height}, std::pair{Impl::Confidence, &t.confidence},
                                       std::pair{Impl::Albedo, &t.texture}, std::pair{Impl::Normals, &t.normals}}) {
      if (plane->empty()) continue; // normals: only where photometric stereo ran
      resultOf(dds_write(m.rosWriter[topic].get(), &m.ros->image(*plane, stampNs)), "ROS 2 image");
    }
  }
  return r;
}

WriteResult DdsPublisher::publishScanEvent(const ScanEventInfo &e) {
  Impl &m = *impl_;
  icid_v1_ScanEvent s{};
  put(s.source, m.source);
  s.kind = e.kind == ScanEventKind::Started ? icid_v1_SCAN_STARTED
           : e.kind == ScanEventKind::Ended ? icid_v1_SCAN_ENDED
                                            : icid_v1_SCAN_FAILED;
  put(s.scan_id, e.scanId);
  s.part_id = e.partId;
  s.time_ns = e.timeNs ? e.timeNs : realtimeNowNs();
  s.started_at_ns = e.startedAtNs;
  put(s.status, e.status);
  s.fault_code = e.faultCode;
  put(s.fault_name, e.faultName);
  put(s.fault_message, e.faultMessage);
  s.verdict = e.verdict == VerdictResult::Pass ? icid_v1_VERDICT_PASS
              : e.verdict == VerdictResult::Fail ? icid_v1_VERDICT_FAIL
                                           : icid_v1_VERDICT_NONE;
  put(s.verdict_reason, e.verdictReason);
  s.grid = gridSpec(e.grid);
  s.tile_side = static_cast<uint32_t>(std::max(0, e.tileSide));
  s.frames_acquired = e.framesAcquired;
  s.frames_dropped = e.framesDropped;
  s.tiles_written = e.tilesWritten;
  s.tiles_published = e.tilesPublished;
  s.tiles_dropped = e.tilesDropped;
  // sequence<string<64>>: Cyclone maps it to an array of char[65].
  std::vector<std::array<char, 65>> bounded(std::min<size_t>(e.lights.size(), 8));
  for (size_t i = 0; i < bounded.size(); ++i) put(*reinterpret_cast<char(*)[65]>(bounded[i].data()), e.lights[i]);
  s.lights._length = s.lights._maximum = static_cast<uint32_t>(bounded.size());
  s.lights._buffer = reinterpret_cast<decltype(s.lights._buffer)>(bounded.data());
  s.lights._release = false;
  s.normals = e.normals;
  std::vector<icid_v1_KeyValue> kv;
  for (const auto &[k, v] : e.summary) {
    if (kv.size() == 256) break;
    icid_v1_KeyValue x{};
    put(x.key, k);
    put(x.value, v);
    kv.push_back(x);
  }
  s.summary._length = s.summary._maximum = static_cast<uint32_t>(kv.size());
  s.summary._buffer = kv.data();
  s.summary._release = false;
  s.scan_json = const_cast<char *>(e.scanJson.c_str());
  return resultOf(dds_write(m.eventWriter.get(), &s), "scan event");
}

WriteResult DdsPublisher::publishHealth(const HealthInfo &h) {
  Impl &m = *impl_;
  icid_v1_Health s{};
  put(s.source, m.source);
  s.time_ns = h.timeNs ? h.timeNs : realtimeNowNs();
  put(s.state, h.state);
  s.fault_code = h.faultCode;
  put(s.fault_message, h.faultMessage);
  s.uptime_s = h.uptimeS;
  s.commands_accepted = h.commandsAccepted;
  s.commands_rejected = h.commandsRejected;
  s.scans_completed = h.scansCompleted;
  put(s.scan_id, h.scanId);
  s.part_id = h.partId;
  s.frames_acquired = h.framesAcquired;
  s.frames_dropped = h.framesDropped;
  s.tiles = h.tiles;
  s.mean_confidence = h.meanConfidence;
  s.coverage = h.coverage;
  s.camera_connected = h.cameraConnected;
  s.camera_frames_completed = h.cameraFramesCompleted;
  s.camera_frames_incomplete = h.cameraFramesIncomplete;
  s.camera_missing_packets = h.cameraMissingPackets;
  s.camera_reconnects = h.cameraReconnects;
  s.dds_tiles_published = h.tilesPublished;
  s.dds_tiles_dropped = h.tilesDropped;
  s.dds_write_timeouts = h.writeTimeouts;
  s.dds_bytes_published = h.bytesPublished;
  s.dds_tile_readers = h.tileReaders;
  s.tile_latency_p50_ms = h.tileLatencyP50Ms;
  s.tile_latency_p99_ms = h.tileLatencyP99Ms;
  std::vector<icid_v1_StageHealth> stages;
  for (const auto &st : h.stages) {
    if (stages.size() == 32) break;
    icid_v1_StageHealth x{};
    put(x.name, st.name);
    x.items_in = st.in;
    x.items_out = st.out;
    x.drops = st.drops;
    x.ring_high_water = st.ringHighWater;
    x.latency_p50_ms = st.latencyP50Ms;
    x.latency_p99_ms = st.latencyP99Ms;
    stages.push_back(x);
  }
  s.stages._length = s.stages._maximum = static_cast<uint32_t>(stages.size());
  s.stages._buffer = stages.data();
  s.stages._release = false;
  return resultOf(dds_write(m.healthWriter.get(), &s), "health");
}

} // namespace ici
