// libFuzzer target: ici-sub's sample decoding (docs/dds.md, docs/fuzzing.md). The attack surface is the
// bytes a peer on the bus sends: each record of the input (format in sub_samples.h) is one serialized
// sample of icid/v1/Tile, ScanEvent or Health, decoded as Cyclone DDS decodes a received sample
// (dds_stream_normalize, then dds_stream_read_sample into the idlc-generated struct: drivers/dds/
// cdr_sample.h), and what decodes is handed to ici-sub's per-sample handler (tools/sub/sample_handler.h:
// the checks of drivers/dds/sample_check.h, the source filter, the ScanAssembler) exactly as ici-sub's
// readers hand it over; the clock advances 0.5 s a record, and at the end every ended scan is assembled.
// Result files are not written (write=false: the assembly's bookkeeping runs, the TIFF writing does
// not); instead every plane of an accepted tile is read through the cv::Mat views ici-sub builds over
// the sample's buffers, so a size check that lets a short buffer through is an ASan report.
// ici-web's LiveView (tools/web/live_view.h) is the handler's observer, as in ici-web: every accepted
// tile is decimated and encoded for the live stream, and at the end its snapshot, status, recent scans
// and metrics are formatted.

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <sstream>
#include <vector>

#include <opencv2/core.hpp>

#include "drivers/dds/sample_check.h"
#include "tests/fuzz/sub_samples.h"
#include "tools/sub/sample_handler.h"
#include "tools/web/live_view.h"

namespace {

const ici::subfuzz::Types &types() {
  static const ici::subfuzz::Types t;
  return t;
}

volatile uint8_t sink;

void touch(const cv::Mat &m) {
  if (m.empty()) return;
  const size_t n = m.total() * m.elemSize();
  uint8_t acc = 0;
  for (size_t i = 0; i < n; ++i) acc = static_cast<uint8_t>(acc ^ m.data[i]);
  sink = acc;
}

// A sample of the type, decoded into 8-byte aligned zeroed storage, released at scope exit.
class Decoded {
public:
  explicit Decoded(const ici::dds::CdrType &t) : t_(t), storage_(t.sampleSize() / 8 + 1, 0) {}
  ~Decoded() { t_.release(storage_.data()); }
  Decoded(const Decoded &) = delete;
  Decoded &operator=(const Decoded &) = delete;
  bool decode(const uint8_t *p, size_t n) { return t_.decode(p, n, storage_.data()).empty(); }
  template <class T> const T &as() const { return *reinterpret_cast<const T *>(storage_.data()); }

private:
  const ici::dds::CdrType &t_;
  std::vector<uint64_t> storage_;
};

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  const auto &t = types();
  std::ostringstream out, err;
  ici::SubOptions o;
  o.out = "/nonexistent/fuzz_sub";
  o.graceS = 1.0;
  o.events = true;
  o.write = false;
  o.maxScanBytes = uint64_t{256} << 20; // within libFuzzer's -rss_limit_mb (2048)
  ici::web::WebConfig wc;
  wc.maxTilePx = 16; // decimate tiles of more than 16 cells a side
  ici::web::LiveView view(wc, "/nonexistent/fuzz_web");
  o.observer = &view;
  ici::SubSampleHandler handler(o, out, err);
  int64_t now = 1'000'000'000;
  size_t pos = 0;
  while (pos + 5 <= size) {
    const uint8_t topic = data[pos] % 3;
    uint32_t len = 0;
    std::memcpy(&len, data + pos + 1, 4); // little-endian on every target this builds for
    pos += 5;
    const size_t n = std::min<size_t>(len, size - pos);
    const uint8_t *p = data + pos;
    pos += n;
    if (topic == ici::subfuzz::kTile) {
      Decoded d(t.tile);
      if (d.decode(p, n)) {
        const auto &s = d.as<icid_v1_Tile>();
        if (ici::dds::checkTile(s).empty()) {
          const ici::Tile view = ici::dds::tileView(s);
          for (const cv::Mat *m : {&view.height, &view.confidence, &view.texture, &view.normals}) touch(*m);
          for (const auto &m : view.lightHeight) touch(m);
          for (const auto &m : view.lightConf) touch(m);
        }
        handler.onTile(s, now, now);
      }
    } else if (topic == ici::subfuzz::kScanEvent) {
      Decoded d(t.event);
      if (d.decode(p, n)) handler.onScanEvent(d.as<icid_v1_ScanEvent>(), now);
    } else {
      Decoded d(t.health);
      if (d.decode(p, n)) handler.onHealth(d.as<icid_v1_Health>());
    }
    now += 500'000'000;
    handler.poll(now);
    // Keep the handler's printed lines from piling up over a long input.
    if (out.tellp() > (1 << 16)) out.str("");
  }
  handler.poll(now + 3'600'000'000'000);
  handler.flush();
  view.tick(now);
  std::vector<ici::web::Message> snapshot;
  uint64_t cursor = 0;
  view.snapshot(snapshot, cursor);
  size_t bytes = view.statusJson().size() + view.scansJson().size() + view.metricsText().size();
  for (const auto &m : snapshot) bytes += m->size();
  sink = static_cast<uint8_t>(bytes);
  return 0;
}
