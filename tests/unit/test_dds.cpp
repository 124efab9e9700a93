// drivers/dds and ici-sub's assembler. The checks a subscriber applies to a peer's samples; the
// built-in loopback configuration; DdsPublisher's tiles, events and health read back by an in-process
// reader of the public IDL types; the ROS 2 sensor_msgs Image and PointCloud2 type names, topics and CDR
// layouts against the ROS 2 message definitions; ScanAssembler's complete and incomplete scans.
// Opens DDS sockets on loopback (domain 40): run it inside `unshare --net` (scripts/test.sh does).

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>

#include <dds/ddsi/ddsi_serdata.h>
#include <gtest/gtest.h>

#include "core/io/result_io.h"
#include "drivers/dds/dds_config.h"
#include "drivers/dds/dds_entities.h"
#include "drivers/dds/dds_publisher.h"
#include "drivers/dds/sample_check.h"
#include "icid/v1/health.h"
#include "icid/v1/scan_event.h"
#include "icid/v1/tile.h"
#include "ros2/sensor_msgs_image.h"
#include "ros2/sensor_msgs_point_cloud2.h"
#include "tests/unit/temp_dir.h"
#include "tools/sub/scan_assembler.h"

namespace {

using namespace std::chrono_literals;
constexpr int kDomain = 40;

std::string slurp(const std::string &path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A valid 4x3 tile sample over caller-owned planes.
struct SampleFixture {
  std::vector<float> plane = std::vector<float>(12, 0.5f);
  icid_v1_Tile s{};
  SampleFixture() {
    std::snprintf(s.source, sizeof s.source, "test");
    std::snprintf(s.scan_id, sizeof s.scan_id, "20260101T000000Z-0001");
    s.tile_side = 4;
    s.grid = {1.0, 2.0, 0.5, 4, 3};
    for (dds_sequence_float *q : {&s.height, &s.confidence}) {
      q->_buffer = plane.data();
      q->_length = q->_maximum = 12;
    }
  }
};

TEST(DdsSampleCheck, AcceptsAValidTileAndNamesWhatIsWrongOtherwise) {
  SampleFixture f;
  EXPECT_EQ(ici::dds::checkTile(f.s), "");
  auto refused = [&](auto mutate) {
    SampleFixture g;
    mutate(g.s);
    return ici::dds::checkTile(g.s);
  };
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.height._length = 11; }).find("height: 11 values for a 4x3 tile (expected 12)"),
            std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.tile_col = -1; }).find("out of range"), std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { std::snprintf(s.scan_id, sizeof s.scan_id, "a/b"); }).find("scan_id: 'a/b'"),
            std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { std::snprintf(s.scan_id, sizeof s.scan_id, ".."); }).find("scan_id"),
            std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.grid.pitch_mm = -1; }).find("grid.pitch_mm: -1"), std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.grid.origin_x_mm = INFINITY; }).find("grid.origin"), std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.grid.width = 5; }).find("exceeds tile_side 4"), std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.texture._length = 3; }).find("texture: 3 values"), std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.normals._length = 12; }).find("normals: 12 values"), std::string::npos);
  EXPECT_NE(refused([](icid_v1_Tile &s) { s.lights._length = 9; }).find("lights: 9 entries"), std::string::npos);
}

TEST(DdsSampleCheck, ScanEvents) {
  icid_v1_ScanEvent e{};
  std::snprintf(e.scan_id, sizeof e.scan_id, "s1");
  e.kind = icid_v1_SCAN_STARTED;
  EXPECT_EQ(ici::dds::checkScanEvent(e), "");
  e.kind = icid_v1_SCAN_ENDED;
  EXPECT_NE(ici::dds::checkScanEvent(e).find("grid.pitch_mm"), std::string::npos);
  e.grid = {0, 0, 0.1, 10, 10};
  EXPECT_NE(ici::dds::checkScanEvent(e).find("tile_side: 0"), std::string::npos);
  e.tile_side = 256;
  EXPECT_EQ(ici::dds::checkScanEvent(e), "");
  const int32_t seven = 7; // a peer's value outside the enum, written as the bytes it would arrive as
  std::memcpy(&e.kind, &seven, sizeof seven);
  EXPECT_NE(ici::dds::checkScanEvent(e).find("kind: 7"), std::string::npos);
}

TEST(DdsConfig, TheBuiltInConfigIsTheShippedLoopbackXml) {
  const std::string xml = slurp(std::string(ICI_SOURCE_DIR) + "/config/cyclonedds-loopback.xml");
  EXPECT_EQ(ici::loopbackDdsXml(), xml);
  // The network rule: lo only, no multicast, discovery by unicast to 127.0.0.1.
  EXPECT_NE(xml.find(R"(<NetworkInterface name="lo"/>)"), std::string::npos);
  EXPECT_NE(xml.find("<AllowMulticast>false</AllowMulticast>"), std::string::npos);
  EXPECT_NE(xml.find(R"(<Peer address="127.0.0.1"/>)"), std::string::npos);
  EXPECT_THROW(ici::resolveDdsXml("/nonexistent/cyclone.xml"), std::runtime_error);
}

// Reads one sample of T from `reader` within the timeout into `out` (copied out of the loan).
template <typename Fn>
bool takeOne(dds_entity_t reader, Fn &&use, std::chrono::milliseconds timeout = 5s) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    void *samples[1] = {nullptr};
    dds_sample_info_t info;
    const int n = dds_take(reader, samples, &info, 1, 1);
    if (n > 0) {
      const bool valid = info.valid_data;
      if (valid) use(samples[0]);
      dds_return_loan(reader, samples, n);
      if (valid) return true;
    }
    std::this_thread::sleep_for(5ms);
  }
  return false;
}

bool waitMatched(ici::Publisher &pub) {
  for (int i = 0; i < 400; ++i) {
    if (pub.tileReaders() > 0) return true;
    std::this_thread::sleep_for(10ms);
  }
  return false;
}

ici::Tile testTile(int w, int h, int lights) {
  ici::Tile t;
  t.tileRow = 3;
  t.tileCol = 1;
  t.grid.x0Mm = 10.0;
  t.grid.y0Mm = -2.5;
  t.grid.pitchMm = 0.022;
  t.grid.width = w;
  t.grid.height = h;
  t.height = cv::Mat(h, w, CV_32F);
  cv::randu(t.height, -1.0, 1.0);
  t.height.at<float>(0, 0) = NAN;
  t.confidence = cv::Mat(h, w, CV_32F, cv::Scalar(0.25));
  t.texture = cv::Mat(h, w, CV_8U, cv::Scalar(7));
  t.normals = cv::Mat(h, w, CV_32FC3, cv::Scalar(0, 0, 1));
  for (int l = 0; l < lights; ++l) {
    t.lightHeight.push_back(t.height + static_cast<float>(l));
    t.lightConf.push_back(cv::Mat(h, w, CV_32F, cv::Scalar(0.1 * l)));
  }
  return t;
}

TEST(DdsPublisher, TilesEventsAndHealthArriveAsPublished) {
  ici::DdsConfig cfg;
  cfg.domain = kDomain;
  cfg.source = "unit";
  ici::DdsPublisher pub(cfg);
  namespace dds = ici::dds;
  dds::Entity p = dds::createParticipant(kDomain, "");
  dds::Entity tt(dds::check(dds_create_topic(p.get(), &icid_v1_Tile_desc, dds::kTileTopic, nullptr, nullptr), "t"));
  dds::Entity et(dds::check(dds_create_topic(p.get(), &icid_v1_ScanEvent_desc, dds::kScanEventTopic, nullptr, nullptr), "e"));
  dds::Entity ht(dds::check(dds_create_topic(p.get(), &icid_v1_Health_desc, dds::kHealthTopic, nullptr, nullptr), "h"));
  const dds::Qos tq = dds::tileQos(8, 100), sq = dds::stateQos(4, 100);
  dds::Entity tr(dds::check(dds_create_reader(p.get(), tt.get(), tq.get(), nullptr), "tr"));
  dds::Entity er(dds::check(dds_create_reader(p.get(), et.get(), sq.get(), nullptr), "er"));
  ASSERT_TRUE(waitMatched(pub)) << "the reader in this process was not discovered";

  const std::vector<ici::Light> lights{{"C1", {0, 0, 1}}, {"C2", {0, 0, 1}}};
  const ici::Tile t = testTile(5, 4, 2);
  ici::TileMeta meta;
  meta.scanId = "20260101T000000Z-0007";
  meta.partId = 9;
  meta.tileSide = 8;
  meta.first = {100, 5'000, 6'000, 1.5};
  meta.last = {140, 9'000, 10'000, 3.5};
  meta.lights = &lights;
  ASSERT_EQ(pub.publishTile(meta, t), ici::WriteResult::Ok);
  bool same = false;
  ASSERT_TRUE(takeOne(tr.get(), [&](void *raw) {
    const auto &s = *static_cast<const icid_v1_Tile *>(raw);
    EXPECT_EQ(dds::checkTile(s), "");
    EXPECT_STREQ(s.source, "unit");
    EXPECT_STREQ(s.scan_id, "20260101T000000Z-0007");
    EXPECT_EQ(s.part_id, 9u);
    EXPECT_EQ(s.tile_row, 3);
    EXPECT_EQ(s.tile_col, 1);
    EXPECT_EQ(s.first_frame.index, 100);
    EXPECT_EQ(s.last_frame.transport_mm, 3.5);
    EXPECT_EQ(dds::lightNames(s), (std::vector<std::string>{"C1", "C2"}));
    const ici::Tile r = dds::tileView(s);
    EXPECT_EQ(r.grid.x0Mm, 10.0);
    EXPECT_EQ(r.grid.pitchMm, 0.022);
    EXPECT_TRUE(std::isnan(r.height.at<float>(0, 0)));
    same = std::memcmp(r.height.data, t.height.data, t.height.total() * 4) == 0 &&
           std::memcmp(r.normals.data, t.normals.data, t.normals.total() * 12) == 0 &&
           std::memcmp(r.lightHeight[1].data, t.lightHeight[1].data, t.height.total() * 4) == 0 &&
           cv::countNonZero(r.texture != t.texture) == 0;
  }));
  EXPECT_TRUE(same) << "the received planes differ from the published ones";

  // An edge tile is a view with a row stride: it must be laid out continuously by the pipeline.
  const ici::Tile big = testTile(8, 8, 0);
  ici::Tile edge = big;
  edge.height = big.height(cv::Rect(0, 0, 5, 4));
  EXPECT_THROW(pub.publishTile(meta, edge), std::logic_error);

  ici::ScanEventInfo e;
  e.kind = ici::ScanEventKind::Ended;
  e.scanId = "20260101T000000Z-0007";
  e.status = "ok";
  e.grid = t.grid;
  e.tileSide = 8;
  e.lights = {"C1", "C2"};
  e.summary = {{"coverage", "0.5"}, {"mean_confidence", "0.25"}};
  e.scanJson = "{\"scan_id\":\"20260101T000000Z-0007\"}\n";
  ASSERT_EQ(pub.publishScanEvent(e), ici::WriteResult::Ok);
  ASSERT_TRUE(takeOne(er.get(), [&](void *raw) {
    const auto &s = *static_cast<const icid_v1_ScanEvent *>(raw);
    EXPECT_EQ(dds::checkScanEvent(s), "");
    const ici::ScanEventInfo r = dds::scanEventOf(s);
    EXPECT_EQ(r.kind, ici::ScanEventKind::Ended);
    EXPECT_EQ(r.verdict, ici::VerdictResult::None);
    EXPECT_EQ(r.lights, e.lights);
    EXPECT_EQ(r.summary, e.summary);
    EXPECT_EQ(r.scanJson, e.scanJson);
    EXPECT_EQ(r.grid.y0Mm, -2.5);
  }));

  // Health is transient-local: a reader created after the write still gets the latest sample.
  ici::HealthInfo h;
  h.state = "idle";
  h.tilesPublished = 42;
  h.stages = {{"output", 1, 2, 3, 4, 0.5, 0.9}};
  ASSERT_EQ(pub.publishHealth(h), ici::WriteResult::Ok);
  dds::Entity hr(dds::check(dds_create_reader(p.get(), ht.get(), sq.get(), nullptr), "hr"));
  ASSERT_TRUE(takeOne(hr.get(), [&](void *raw) {
    const auto &s = *static_cast<const icid_v1_Health *>(raw);
    EXPECT_STREQ(s.state, "idle");
    EXPECT_EQ(s.dds_tiles_published, 42u);
    ASSERT_EQ(s.stages._length, 1u);
    EXPECT_STREQ(s.stages._buffer[0].name, "output");
  })) << "a late reader did not get the last Health sample";
}

// CDR as ROS 2 writes sensor_msgs/msg/Image (XCDR1, little-endian, after the 4-byte encapsulation
// header): Header {Time {int32 sec, uint32 nanosec}, string frame_id}, uint32 height, uint32 width,
// string encoding, uint8 is_bigendian, uint32 step, sequence<uint8> data.
class Cdr {
public:
  void align(size_t n) {
    while (bytes_.size() % n) bytes_.push_back(0);
  }
  void u32(uint32_t v) {
    align(4);
    for (int i = 0; i < 4; ++i) bytes_.push_back(static_cast<uint8_t>(v >> (8 * i)));
  }
  void u8(uint8_t v) { bytes_.push_back(v); }
  void str(const std::string &s) {
    u32(static_cast<uint32_t>(s.size() + 1));
    bytes_.insert(bytes_.end(), s.begin(), s.end());
    bytes_.push_back(0);
  }
  void raw(const void *p, size_t n) {
    u32(static_cast<uint32_t>(n));
    bytes_.insert(bytes_.end(), static_cast<const uint8_t *>(p), static_cast<const uint8_t *>(p) + n);
  }
  [[nodiscard]] const std::vector<uint8_t> &bytes() const { return bytes_; }

private:
  std::vector<uint8_t> bytes_;
};

// The first raw sample a reader of `desc` on `name` takes (the CDR bytes as they came off the wire).
std::vector<uint8_t> takeRaw(dds_entity_t reader) {
  std::vector<uint8_t> got;
  const auto end = std::chrono::steady_clock::now() + 5s;
  while (got.empty() && std::chrono::steady_clock::now() < end) {
    ddsi_serdata *sd = nullptr;
    dds_sample_info_t info;
    if (dds_takecdr(reader, &sd, 1, &info, DDS_ANY_STATE) == 1) {
      got.resize(ddsi_serdata_size(sd));
      ddsi_serdata_to_ser(sd, 0, got.size(), got.data());
      ddsi_serdata_unref(sd);
    } else {
      std::this_thread::sleep_for(5ms);
    }
  }
  return got;
}

// A ROS 2 subscriber's view of the bus: one reader per topic, matched with the daemon's writers.
struct Ros2Readers {
  ici::dds::Entity participant = ici::dds::createParticipant(kDomain, "");
  std::vector<ici::dds::Entity> topics, readers;
  dds_entity_t add(const dds_topic_descriptor_t &desc, const std::string &name, const char *typeName) {
    namespace dds = ici::dds;
    topics.emplace_back(dds::check(dds_create_topic(participant.get(), &desc, name.c_str(), nullptr, nullptr), name));
    char got[128] = {};
    EXPECT_GT(dds_get_type_name(topics.back().get(), got, sizeof got), 0); // the length of the name
    EXPECT_STREQ(got, typeName);
    EXPECT_EQ(desc.m_nkeys, 0u) << "ROS 2 message types are keyless";
    const dds::Qos q = dds::tileQos(8, 100);
    readers.emplace_back(dds::check(dds_create_reader(participant.get(), topics.back().get(), q.get(), nullptr), name));
    for (int i = 0; i < 400; ++i) {
      dds_subscription_matched_status_t st{};
      dds_get_subscription_matched_status(readers.back().get(), &st);
      if (st.current_count > 0) break;
      std::this_thread::sleep_for(10ms);
    }
    return readers.back().get();
  }
};

// XCDR1, little-endian: the 4-byte encapsulation header 00 01 00 00 (options: padding count), the body
// padded to 4 bytes.
void expectXcdr1Body(const std::vector<uint8_t> &got, std::vector<uint8_t> expect, const char *what) {
  ASSERT_GE(got.size(), 4u) << "no " << what << " sample arrived";
  EXPECT_EQ(got[0], 0x00) << what;
  EXPECT_EQ(got[1], 0x01) << what << ": plain CDR little-endian (XCDR1), what ROS 2 readers expect";
  std::vector<uint8_t> body(got.begin() + 4, got.end());
  while (body.size() > expect.size() && body.size() % 4 == 0 && expect.size() % 4) expect.push_back(0);
  EXPECT_EQ(body, expect) << what;
}

TEST(DdsRos2, ImagesAndPointCloudFollowTheRos2Definitions) {
  ici::DdsConfig cfg;
  cfg.domain = kDomain;
  cfg.source = "unit";
  cfg.ros2 = true;
  cfg.ros2Prefix = "line1/icid";
  cfg.ros2FrameId = "line1_scanner";
  ici::DdsPublisher pub(cfg);
  EXPECT_EQ(ici::dds::ros2Topic("line1/icid", "height"), "rt/line1/icid/height");
  Ros2Readers r;
  const dds_entity_t height =
      r.add(sensor_msgs_msg_dds__Image__desc, "rt/line1/icid/height", "sensor_msgs::msg::dds_::Image_");
  const dds_entity_t albedo =
      r.add(sensor_msgs_msg_dds__Image__desc, "rt/line1/icid/albedo", "sensor_msgs::msg::dds_::Image_");
  const dds_entity_t normals =
      r.add(sensor_msgs_msg_dds__Image__desc, "rt/line1/icid/normals", "sensor_msgs::msg::dds_::Image_");
  const dds_entity_t points =
      r.add(sensor_msgs_msg_dds__PointCloud2__desc, "rt/line1/icid/points", "sensor_msgs::msg::dds_::PointCloud2_");
  const ici::Tile t = testTile(3, 2, 0);
  ici::TileMeta meta;
  meta.scanId = "S1";
  meta.tileSide = 4;
  // The newest frame's exposure (host clock): the stamp of every ROS 2 message of the tile, not the
  // publish time nor the arrival.
  const int64_t exposureNs = 1'766'000'000'123'456'789;
  meta.last = {140, 9'000, exposureNs + 2'000'000, 3.5, exposureNs};
  ASSERT_EQ(pub.publishTile(meta, t), ici::WriteResult::Ok);

  auto header = [&](Cdr &c) {
    c.u32(1'766'000'000); // stamp.sec
    c.u32(123'456'789);   // stamp.nanosec
    c.str("line1_scanner");
  };
  // sensor_msgs/Image: Header, uint32 height, uint32 width, string encoding, uint8 is_bigendian,
  // uint32 step, uint8[] data.
  auto image = [&](const cv::Mat &m, const char *encoding) {
    Cdr c;
    header(c);
    c.u32(static_cast<uint32_t>(m.rows));
    c.u32(static_cast<uint32_t>(m.cols));
    c.str(encoding);
    c.u8(0);
    c.u32(static_cast<uint32_t>(m.cols * m.elemSize()));
    c.raw(m.data, m.total() * m.elemSize());
    return c.bytes();
  };
  expectXcdr1Body(takeRaw(height), image(t.height, "32FC1"), "height");
  expectXcdr1Body(takeRaw(albedo), image(t.texture, "mono8"), "albedo");
  expectXcdr1Body(takeRaw(normals), image(t.normals, "32FC3"), "normals");

  // sensor_msgs/PointCloud2: Header, uint32 height, uint32 width, PointField[] fields {string name,
  // uint32 offset, uint8 datatype (FLOAT32 = 7), uint32 count}, bool is_bigendian, uint32 point_step,
  // uint32 row_step, uint8[] data, bool is_dense. An organized cloud: row i, column j of the tile is
  // point i*width + j; x, y, z in metres, NaN where the height is unknown.
  Cdr c;
  header(c);
  c.u32(2);
  c.u32(3);
  c.u32(5);
  uint32_t offset = 0;
  for (const char *name : {"x", "y", "z", "confidence", "intensity"}) {
    c.str(name);
    c.u32(offset);
    c.u8(7);
    c.u32(1);
    offset += 4;
  }
  c.u8(0);
  c.u32(20);
  c.u32(60);
  std::vector<float> pts;
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 3; ++j) {
      const float h = t.height.at<float>(i, j);
      const bool known = !std::isnan(h);
      pts.push_back(known ? static_cast<float>((10.0 + j * 0.022) / 1000) : NAN);
      pts.push_back(known ? static_cast<float>((-2.5 + i * 0.022) / 1000) : NAN);
      pts.push_back(known ? static_cast<float>(h / 1000.0) : NAN);
      pts.push_back(0.25f);
      pts.push_back(7.0f);
    }
  }
  c.raw(pts.data(), pts.size() * sizeof(float));
  c.u8(0);
  const std::vector<uint8_t> cloud = takeRaw(points);
  expectXcdr1Body(cloud, c.bytes(), "point cloud");
  // Read back as a ROS 2 subscriber would: the point at row 1, column 2 (x, y, z in metres).
  float p12[5];
  const size_t dataAt = 4 + c.bytes().size() - 1 - pts.size() * sizeof(float);
  ASSERT_GE(cloud.size(), dataAt + sizeof pts[0] * pts.size());
  std::memcpy(p12, cloud.data() + dataAt + (1 * 3 + 2) * 20, sizeof p12);
  EXPECT_NEAR(p12[0], 0.010044, 1e-8);
  EXPECT_NEAR(p12[1], -0.002478, 1e-8);
  EXPECT_NEAR(p12[2], t.height.at<float>(1, 2) * 1e-3, 1e-9);
  float p00[3];
  std::memcpy(p00, cloud.data() + dataAt, sizeof p00);
  EXPECT_TRUE(std::isnan(p00[0]) && std::isnan(p00[1]) && std::isnan(p00[2]))
      << "the unknown cell (0, 0) is a NaN point";
}

TEST(DdsRos2, FrameIdMustBeATfFrame) {
  for (const char *bad : {"", "/icid", "icid/", "a//b", "1icid", "ic id", "icid.frame"}) {
    ici::DdsConfig c;
    c.ros2FrameId = bad;
    EXPECT_THROW(ici::validateDdsConfig(c, "dds"), ici::config::ConfigError) << "'" << bad << "'";
  }
  for (const char *good : {"icid", "line1/icid", "base_link", "cam_0"}) {
    ici::DdsConfig c;
    c.ros2FrameId = good;
    EXPECT_NO_THROW(ici::validateDdsConfig(c, "dds")) << good;
  }
  try {
    ici::DdsConfig c;
    c.ros2FrameId = "/icid";
    ici::validateDdsConfig(c, "dds");
  } catch (const ici::config::ConfigError &e) {
    EXPECT_NE(std::string(e.what()).find("dds.ros2_frame_id: '/icid'"), std::string::npos) << e.what();
  }
}

// Scan S1 of one light, a 6x4 grid in 4x4 tiles: tile (0,0) 4 wide, (0,1) 2 wide, both sent to `a`.
// Returns its end event (status ok).
ici::ScanEventInfo sendSixByFourScan(ici::ScanAssembler &a, const ici::ScanEventInfo &start) {
  for (int col = 0; col < 2; ++col) {
    ici::Tile t = testTile(col == 0 ? 4 : 2, 4, 1);
    t.tileRow = 0;
    t.tileCol = col;
    t.grid.x0Mm = col * 4 * t.grid.pitchMm;
    t.grid.y0Mm = 0;
    t.normals.release();
    a.onTile("d", "S1", 3, 4, t, {"C1"}, 0);
  }
  ici::ScanEventInfo end = start;
  end.kind = ici::ScanEventKind::Ended;
  end.status = "ok";
  end.grid.pitchMm = 0.022;
  end.grid.width = 6;
  end.grid.height = 4;
  end.lights = {"C1"};
  return end;
}

TEST(ScanAssembler, WritesACompleteScanAndNamesTheTilesAMissingOne) {
  ici::test::TempDir tmp("icid_sub");
  ici::ScanAssembler a(tmp.path(), 0.0);
  ici::ScanEventInfo start;
  start.scanId = "S1";
  start.partId = 3;
  start.tileSide = 4;
  EXPECT_NE(a.onStarted("d", start, 0).find("started"), std::string::npos);
  ici::ScanEventInfo end = sendSixByFourScan(a, start);
  end.summary = {{"coverage", "1"}};
  end.scanJson = "{}\n";
  a.onEnded("d", end, 0);
  auto done = a.poll(1);
  ASSERT_EQ(done.size(), 1u);
  EXPECT_TRUE(done[0].complete) << done[0].line;
  const ici::Result r = ici::readResult(tmp.path() / "S1");
  EXPECT_EQ(r.status, "ok");
  EXPECT_EQ(r.height.cols, 6);
  EXPECT_EQ(r.summary.at("coverage"), "1");
  EXPECT_TRUE(std::filesystem::exists(tmp.path() / "S1" / "scan.json"));

  // Scan S2 ends with one of its two tiles: written as failed, the missing tile named.
  start.scanId = "S2";
  a.onStarted("d", start, 0);
  ici::Tile t = testTile(4, 4, 1);
  t.tileRow = 0;
  t.tileCol = 0;
  t.grid.x0Mm = t.grid.y0Mm = 0;
  t.normals.release();
  a.onTile("d", "S2", 3, 4, t, {"C1"}, 0);
  end.scanId = "S2";
  a.onEnded("d", end, 0);
  done = a.poll(1);
  ASSERT_EQ(done.size(), 1u);
  EXPECT_FALSE(done[0].complete);
  EXPECT_EQ(done[0].missing, std::vector<std::string>{"r00000_c001"});
  EXPECT_NE(done[0].line.find("INCOMPLETE, 1/2 tiles"), std::string::npos) << done[0].line;
  const ici::Result r2 = ici::readResult(tmp.path() / "S2");
  EXPECT_EQ(r2.status, "failed");
  EXPECT_NE(r2.failure.find("missing r00000_c001"), std::string::npos) << r2.failure;
  // A tile of a scan already written is late: ignored, counted.
  a.onTile("d", "S2", 3, 4, t, {"C1"}, 0);
  EXPECT_EQ(a.lateTiles(), 1u);
  // The last event of a scan this subscriber never saw is history: reported, nothing written.
  end.scanId = "S0";
  EXPECT_NE(a.onEnded("d", end, 0).find("before this subscriber"), std::string::npos);
  EXPECT_TRUE(a.poll(1).empty());
  EXPECT_FALSE(std::filesystem::exists(tmp.path() / "S0"));
}

// A scan whose result rasters would not fit the assembler's memory bound is written as failed, naming
// its size; its tiles stay in tiles/. The peer's case (fuzz_sub's out-of-memory finding): 1x1 tiles
// in a 65536² grid of 4096-cell tiles, 256 tiles in all, announce 68 GiB of rasters.
TEST(ScanAssembler, AScanTooLargeToAssembleIsFailedWithItsTilesKept) {
  ici::test::TempDir tmp("icid_sub");
  ici::ScanAssembler a(tmp.path(), 0.0, true, 400); // bytes: a 6x4 grid of one light needs 24 * 17 = 408
  ici::ScanEventInfo start;
  start.scanId = "S1";
  start.tileSide = 4;
  a.onStarted("d", start, 0);
  ici::ScanEventInfo end = sendSixByFourScan(a, start);
  EXPECT_EQ(ici::ScanAssembler::resultBytes(end), 24u * 17u);
  a.onEnded("d", end, 0);
  auto done = a.poll(1);
  ASSERT_EQ(done.size(), 1u);
  EXPECT_TRUE(done[0].complete);
  EXPECT_TRUE(done[0].tooLarge);
  EXPECT_EQ(done[0].status, "failed");
  EXPECT_NE(done[0].line.find("too large to assemble: 6x4 cells, 1 per-light planes"), std::string::npos) << done[0].line;
  const ici::Result r = ici::readResult(tmp.path() / "S1");
  EXPECT_EQ(r.status, "failed");
  EXPECT_NE(r.failure.find("--max-scan-mib"), std::string::npos) << r.failure;
  EXPECT_TRUE(std::filesystem::exists(tmp.path() / "S1" / "tiles"));

  ici::ScanAssembler big(tmp.path(), 0.0, false); // the default bound, nothing written
  start.scanId = "S2";
  start.tileSide = 4096;
  big.onStarted("d", start, 0);
  for (int row = 0; row < 16; ++row)
    for (int col = 0; col < 16; ++col) {
      ici::Tile t = testTile(1, 1, 1);
      t.tileRow = row;
      t.tileCol = col;
      t.normals.release();
      big.onTile("d", "S2", 3, 4096, t, {"C1"}, 0);
    }
  end.scanId = "S2";
  end.tileSide = 4096;
  end.grid.width = end.grid.height = 65536;
  EXPECT_GT(ici::ScanAssembler::resultBytes(end), ici::ScanAssembler::kDefaultMaxScanBytes);
  big.onEnded("d", end, 0);
  done = big.poll(1);
  ASSERT_EQ(done.size(), 1u);
  EXPECT_TRUE(done[0].tooLarge) << done[0].line;
  EXPECT_NE(done[0].line.find("69632 MiB"), std::string::npos) << done[0].line;
}

} // namespace
