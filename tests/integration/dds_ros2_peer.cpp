// dds_ros2_peer DOMAIN PREFIX FRAME_ID RESULTS_DIR TIMEOUT_S: a ROS 2 subscriber of icid's point clouds in
// its own process. It reads rt/PREFIX/points as rmw_cyclonedds would hand the bytes to a ROS 2 node (the
// raw CDR of sensor_msgs/msg/PointCloud2, decoded here by hand from the message definition, not by
// icid's serializer), prints "matched" once the daemon's writer is discovered, and collects clouds until
// the scan's end event (icid/v1/ScanEvent) and every published tile's cloud have arrived. Then it checks
// each cloud against the daemon's result directory RESULTS_DIR/<scan id>: the layout (fields x, y, z,
// confidence, intensity as float32, organized, not dense), x, y, z in metres on the object grid, NaN
// where the height is unknown, confidence and intensity the result's, every cell in exactly one cloud,
// frame_id FRAME_ID, and header.stamp an acquisition time: within the scan's acquisition (scan.json's
// started_at .. + acquisition_s), never the publish time of the tiles finished after it. Exit 0 or 1.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <dds/ddsi/ddsi_serdata.h>
#include <fmt/format.h>

#include "core/io/result_io.h"
#include "drivers/dds/dds_entities.h"
#include "icid/v1/scan_event.h"
#include "ros2/sensor_msgs_point_cloud2.h"

namespace {

// XCDR1 little-endian reader over a payload's body (after the 4-byte encapsulation header); alignment
// is relative to the body's start.
class Reader {
public:
  Reader(const uint8_t *d, size_t n) : d_(d), n_(n) {}
  uint32_t u32() {
    align(4);
    need(4);
    uint32_t v;
    std::memcpy(&v, d_ + pos_, 4);
    pos_ += 4;
    return v;
  }
  uint8_t u8() {
    need(1);
    return d_[pos_++];
  }
  std::string str() {
    const uint32_t len = u32(); // including the terminating NUL
    need(len);
    if (len == 0 || d_[pos_ + len - 1] != 0) throw std::runtime_error("string without its NUL");
    std::string s(reinterpret_cast<const char *>(d_ + pos_), len - 1);
    pos_ += len;
    return s;
  }
  const uint8_t *bytes(size_t len) {
    need(len);
    const uint8_t *p = d_ + pos_;
    pos_ += len;
    return p;
  }

private:
  void align(size_t a) { pos_ = (pos_ + a - 1) / a * a; }
  void need(size_t k) const {
    if (pos_ + k > n_) throw std::runtime_error(fmt::format("CDR ends at {} where {} more bytes are needed", pos_, k));
  }
  const uint8_t *d_;
  size_t n_;
  size_t pos_ = 0;
};

struct Cloud {
  int64_t stampNs = 0, sourceNs = 0;
  std::string frameId;
  uint32_t height = 0, width = 0;
  std::vector<float> points; // 5 per point
};

Cloud parse(const std::vector<uint8_t> &payload) {
  if (payload.size() < 4 || payload[0] != 0x00 || payload[1] != 0x01)
    throw std::runtime_error("encapsulation is not plain CDR little-endian (XCDR1)");
  Reader r(payload.data() + 4, payload.size() - 4);
  Cloud c;
  const auto sec = static_cast<int32_t>(r.u32());
  const uint32_t nsec = r.u32();
  if (nsec >= 1'000'000'000u) throw std::runtime_error(fmt::format("stamp.nanosec {}", nsec));
  c.stampNs = static_cast<int64_t>(sec) * 1'000'000'000 + nsec;
  c.frameId = r.str();
  c.height = r.u32();
  c.width = r.u32();
  const uint32_t nFields = r.u32();
  const char *const names[] = {"x", "y", "z", "confidence", "intensity"};
  if (nFields != 5) throw std::runtime_error(fmt::format("{} fields (expected 5)", nFields));
  for (uint32_t i = 0; i < nFields; ++i) {
    const std::string name = r.str();
    const uint32_t offset = r.u32();
    const uint8_t datatype = r.u8();
    const uint32_t count = r.u32();
    if (name != names[i] || offset != 4 * i || datatype != 7 /* FLOAT32 */ || count != 1)
      throw std::runtime_error(
          fmt::format("field {}: {} offset {} datatype {} count {}", i, name, offset, datatype, count));
  }
  if (r.u8() != 0) throw std::runtime_error("is_bigendian");
  const uint32_t pointStep = r.u32(), rowStep = r.u32();
  if (pointStep != 20 || rowStep != 20 * c.width)
    throw std::runtime_error(fmt::format("point_step {} row_step {} (width {})", pointStep, rowStep, c.width));
  const uint32_t n = r.u32();
  if (n != static_cast<uint64_t>(rowStep) * c.height)
    throw std::runtime_error(fmt::format("{} data bytes for {} rows of {}", n, c.height, rowStep));
  c.points.resize(n / 4);
  std::memcpy(c.points.data(), r.bytes(n), n);
  if (r.u8() != 0) throw std::runtime_error("is_dense true (an organized cloud with NaN points is not dense)");
  return c;
}

std::string slurp(const std::string &path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A number member of scan.json ("key": value).
double jsonNumber(const std::string &text, const std::string &key) {
  const size_t at = text.find("\"" + key + "\"");
  if (at == std::string::npos) throw std::runtime_error("scan.json has no " + key);
  return std::strtod(text.c_str() + text.find(':', at) + 1, nullptr);
}

} // namespace

int main(int argc, char **argv) {
  if (argc != 6) {
    std::fprintf(stderr, "usage: dds_ros2_peer DOMAIN PREFIX FRAME_ID RESULTS_DIR TIMEOUT_S\n");
    return 2;
  }
  namespace dds = ici::dds;
  using namespace std::chrono_literals;
  const int domain = std::atoi(argv[1]);
  const std::string prefix = argv[2], frameId = argv[3], results = argv[4];
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(std::atoi(argv[5]));
  try {
    dds::Entity p = dds::createParticipant(domain, "");
    const std::string name = dds::ros2Topic(prefix, "points");
    dds::Entity pt(dds::check(
        dds_create_topic(p.get(), &sensor_msgs_msg_dds__PointCloud2__desc, name.c_str(), nullptr, nullptr), name));
    const dds::Qos tq = dds::tileQos(1024, 100);
    dds::Entity pr(dds::check(dds_create_reader(p.get(), pt.get(), tq.get(), nullptr), "points reader"));
    dds::Entity et(dds::check(
        dds_create_topic(p.get(), &icid_v1_ScanEvent_desc, dds::kScanEventTopic, nullptr, nullptr), "events"));
    const dds::Qos sq = dds::stateQos(4, 100);
    dds::Entity er(dds::check(dds_create_reader(p.get(), et.get(), sq.get(), nullptr), "event reader"));
    for (dds_subscription_matched_status_t st{}; st.current_count == 0;
         dds_get_subscription_matched_status(pr.get(), &st)) {
      if (std::chrono::steady_clock::now() > deadline)
        throw std::runtime_error("the daemon's " + name + " writer was not discovered");
      std::this_thread::sleep_for(20ms);
    }
    std::printf("matched\n");
    std::fflush(stdout);

    std::vector<Cloud> clouds;
    std::string scanId;
    int64_t tiles = -1, startedNs = 0;
    while (tiles < 0 || static_cast<int64_t>(clouds.size()) < tiles) {
      if (std::chrono::steady_clock::now() > deadline)
        throw std::runtime_error(
            fmt::format("timed out with {} clouds (scan end {})", clouds.size(), tiles < 0 ? "not seen" : "seen"));
      bool any = false;
      ddsi_serdata *sd = nullptr;
      dds_sample_info_t info;
      while (dds_takecdr(pr.get(), &sd, 1, &info, DDS_ANY_STATE) == 1) {
        any = true;
        std::vector<uint8_t> bytes(ddsi_serdata_size(sd));
        ddsi_serdata_to_ser(sd, 0, bytes.size(), bytes.data());
        ddsi_serdata_unref(sd);
        if (!info.valid_data) continue;
        Cloud c = parse(bytes);
        c.sourceNs = info.source_timestamp;
        clouds.push_back(std::move(c));
      }
      void *buf[1] = {nullptr};
      dds_sample_info_t ei;
      while (dds_take(er.get(), buf, &ei, 1, 1) == 1) {
        any = true;
        const auto &e = *static_cast<const icid_v1_ScanEvent *>(buf[0]);
        if (ei.valid_data && e.kind != icid_v1_SCAN_STARTED) {
          scanId = e.scan_id;
          tiles = static_cast<int64_t>(e.tiles_published);
          startedNs = e.started_at_ns;
          std::printf("scan %s ended: %lld tiles published\n", e.scan_id, static_cast<long long>(tiles));
        }
        dds_return_loan(er.get(), buf, 1);
        buf[0] = nullptr;
      }
      if (!any) std::this_thread::sleep_for(5ms);
    }
    if (tiles == 0) throw std::runtime_error("the scan published no tile");

    const ici::Result res = ici::readResult(results + "/" + scanId);
    const std::string scanJson = slurp(results + "/" + scanId + "/scan.json");
    const ici::Grid &g = res.grid;
    // The stamp window: the scan's start (the end event's started_at_ns) and scan.json's acquisition_s.
    const double acquisitionS = jsonNumber(scanJson, "acquisition_s");
    std::vector<int> owner(static_cast<size_t>(g.width) * g.height, -1);
    int64_t minStamp = INT64_MAX, maxStamp = INT64_MIN;
    size_t known = 0;
    for (size_t k = 0; k < clouds.size(); ++k) {
      const Cloud &c = clouds[k];
      if (c.frameId != frameId)
        throw std::runtime_error(fmt::format("cloud {}: frame_id '{}' (expected '{}')", k, c.frameId, frameId));
      if (c.stampNs > c.sourceNs)
        throw std::runtime_error(
            fmt::format("cloud {}: stamped {} ns after it was written", k, c.stampNs - c.sourceNs));
      minStamp = std::min(minStamp, c.stampNs);
      maxStamp = std::max(maxStamp, c.stampNs);
      // Where the tile lies: its first known point names the result cell of point (i, j).
      long row0 = -1, col0 = -1;
      for (size_t q = 0; q < c.points.size() / 5 && row0 < 0; ++q) {
        const float *pp = &c.points[q * 5];
        if (std::isnan(pp[0])) continue;
        const long i = static_cast<long>(q / c.width), j = static_cast<long>(q % c.width);
        col0 = std::lround((pp[0] * 1e3 - g.x0Mm) / g.pitchMm) - j;
        row0 = std::lround((pp[1] * 1e3 - g.y0Mm) / g.pitchMm) - i;
      }
      if (row0 < 0) continue; // a tile with nothing known: its cells are checked as NaN below, when unowned
      for (uint32_t i = 0; i < c.height; ++i) {
        for (uint32_t j = 0; j < c.width; ++j) {
          const long r = row0 + i, col = col0 + j;
          if (r < 0 || col < 0 || r >= g.height || col >= g.width)
            throw std::runtime_error(fmt::format("cloud {}: point ({}, {}) is cell ({}, {}), outside the {}x{} result",
                                                 k, i, j, r, col, g.width, g.height));
          int &o = owner[static_cast<size_t>(r) * g.width + col];
          if (o >= 0) throw std::runtime_error(fmt::format("cell ({}, {}) in clouds {} and {}", r, col, o, k));
          o = static_cast<int>(k);
          const float *pp = &c.points[(static_cast<size_t>(i) * c.width + j) * 5];
          const float h = res.height.at<float>(static_cast<int>(r), static_cast<int>(col));
          const std::string at = fmt::format("cloud {} point ({}, {}) = cell ({}, {})", k, i, j, r, col);
          if (std::isnan(h)) {
            if (!(std::isnan(pp[0]) && std::isnan(pp[1]) && std::isnan(pp[2])))
              throw std::runtime_error(at + ": unknown height but not a NaN point");
          } else {
            ++known;
            const double xMm = g.x0Mm + col * g.pitchMm, yMm = g.y0Mm + r * g.pitchMm;
            if (std::abs(pp[0] * 1e3 - xMm) > 1e-4 || std::abs(pp[1] * 1e3 - yMm) > 1e-4 ||
                std::abs(pp[2] * 1e3 - h) > 1e-5)
              throw std::runtime_error(fmt::format("{}: ({}, {}, {}) m, the result says ({}, {}, {}) mm", at, pp[0],
                                                   pp[1], pp[2], xMm, yMm, h));
          }
          if (pp[3] != res.confidence.at<float>(static_cast<int>(r), static_cast<int>(col)))
            throw std::runtime_error(fmt::format("{}: confidence {} (result {})", at, pp[3],
                                                 res.confidence.at<float>(static_cast<int>(r), static_cast<int>(col))));
          if (pp[4] != static_cast<float>(res.texture.at<uint8_t>(static_cast<int>(r), static_cast<int>(col))))
            throw std::runtime_error(fmt::format("{}: intensity {} (texture {})", at, pp[4],
                                                 res.texture.at<uint8_t>(static_cast<int>(r), static_cast<int>(col))));
        }
      }
    }
    size_t unowned = 0;
    for (size_t q = 0; q < owner.size(); ++q) {
      if (owner[q] >= 0) continue;
      ++unowned;
      if (!std::isnan(res.height.at<float>(static_cast<int>(q / g.width), static_cast<int>(q % g.width))))
        throw std::runtime_error(
            fmt::format("cell ({}, {}) is known in the result and in no cloud", q / g.width, q % g.width));
    }
    if (known == 0) throw std::runtime_error("no known point in any cloud");
    // The stamps are exposures of this scan's frames: after its start, within its acquisition. (A
    // publish-time stamp fails: the last tiles are finished after the acquisition has ended.)
    const int64_t acquisitionEndNs = startedNs + static_cast<int64_t>(std::llround(acquisitionS * 1e9)) + 1000;
    if (minStamp < startedNs)
      throw std::runtime_error(fmt::format("a cloud stamped {} ns before the scan started", startedNs - minStamp));
    if (maxStamp > acquisitionEndNs)
      throw std::runtime_error(
          fmt::format("a cloud stamped {:.3f} ms after the acquisition ended (a publish time, not an "
                      "acquisition time)",
                      static_cast<double>(maxStamp - acquisitionEndNs) / 1e6));
    std::printf("%zu clouds, %zu known points, %zu cells in no cloud (all unknown); frame_id %s; stamps "
                "%.3f..%.3f s after the start, acquisition %.3f s; last cloud written %.3f s after the start\n",
                clouds.size(), known, unowned, frameId.c_str(), static_cast<double>(minStamp - startedNs) / 1e9,
                static_cast<double>(maxStamp - startedNs) / 1e9, acquisitionS,
                static_cast<double>(clouds.back().sourceNs - startedNs) / 1e9);
    return 0;
  } catch (const std::exception &e) {
    std::fprintf(stderr, "dds_ros2_peer: %s\n", e.what());
    return 1;
  }
}
