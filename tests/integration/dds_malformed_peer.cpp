// dds_malformed_peer DOMAIN: a writer of icid/v1/Tile with the right type and wrong content: sizes that
// disagree with the grid, indices out of range, a scan id that climbs out of the output directory, a
// NaN pitch, an empty grid, a zero tile side, short light planes, bad normals, a light name with a
// slash. Waits for a reader (ici-sub) first, then sends one sample of each and waits for the acks.
// Then raw payloads through dds_writecdr, bytes no dds_write would produce: a Tile from a writer of an
// older, shorter Tile that ends before `grid` (legal XCDR2 that Cyclone 0.10's dds_take abort()s on,
// drivers/dds/cdr_sample.h) and a truncated payload.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <thread>
#include <vector>

#include <sys/uio.h>

#include <dds/ddsi/ddsi_serdata.h>

#include "drivers/dds/cdr_sample.h"
#include "drivers/dds/dds_entities.h"
#include "icid/v1/tile.h"

int main(int argc, char **argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: dds_malformed_peer DOMAIN\n");
    return 2;
  }
  namespace dds = ici::dds;
  const int domain = std::atoi(argv[1]);
  dds::Entity p = dds::createParticipant(domain, "");
  dds::Entity t(dds::check(dds_create_topic(p.get(), &icid_v1_Tile_desc, dds::kTileTopic, nullptr, nullptr), "topic"));
  const dds::Qos q = dds::tileQos(16, 100);
  dds::Entity w(dds::check(dds_create_writer(p.get(), t.get(), q.get(), nullptr), "writer"));
  dds_publication_matched_status_t st{};
  for (int i = 0; i < 200 && st.current_count == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    dds_get_publication_matched_status(w.get(), &st);
  }
  std::vector<float> plane(16, 1.0f), shortPlane(10, 1.0f), normals(5, 0.0f);
  icid_v1_LightPlanes light{};
  // A valid 4x4 tile; each case below breaks one thing.
  auto valid = [&] {
    icid_v1_Tile s{};
    std::snprintf(s.source, sizeof s.source, "impostor");
    std::snprintf(s.scan_id, sizeof s.scan_id, "20260101T000000Z-0001");
    s.tile_side = 4;
    s.grid = {0.0, 0.0, 0.1, 4, 4};
    auto seq = [&](dds_sequence_float &f, std::vector<float> &v) {
      f._buffer = v.data();
      f._length = f._maximum = static_cast<uint32_t>(v.size());
    };
    seq(s.height, plane);
    seq(s.confidence, plane);
    return std::make_pair(s, seq);
  };
  std::vector<std::function<void(icid_v1_Tile &)>> cases = {
      [&](icid_v1_Tile &s) { s.height._buffer = shortPlane.data(), s.height._length = s.height._maximum = 10; },
      [&](icid_v1_Tile &s) { s.tile_row = -5; },
      [&](icid_v1_Tile &s) { std::snprintf(s.scan_id, sizeof s.scan_id, "../../etc"); },
      [&](icid_v1_Tile &s) { s.grid.pitch_mm = std::nan(""); },
      [&](icid_v1_Tile &s) { s.grid.width = 0; },
      [&](icid_v1_Tile &s) { s.tile_side = 0; },
      [&](icid_v1_Tile &s) {
        std::snprintf(light.name, sizeof light.name, "C1");
        light.height._buffer = plane.data(), light.height._length = light.height._maximum = 16;
        light.confidence._buffer = shortPlane.data(), light.confidence._length = light.confidence._maximum = 3;
        s.lights._buffer = &light, s.lights._length = s.lights._maximum = 1;
      },
      [&](icid_v1_Tile &s) { s.normals._buffer = normals.data(), s.normals._length = s.normals._maximum = 5; },
      [&](icid_v1_Tile &s) {
        std::snprintf(light.name, sizeof light.name, "../x");
        light.height._buffer = plane.data(), light.height._length = light.height._maximum = 16;
        light.confidence._buffer = plane.data(), light.confidence._length = light.confidence._maximum = 16;
        s.lights._buffer = &light, s.lights._length = s.lights._maximum = 1;
      },
  };
  int sent = 0;
  for (auto &c : cases) {
    auto [s, seq] = valid();
    c(s);
    if (dds_write(w.get(), &s) == DDS_RETCODE_OK) ++sent;
  }
  dds_wait_for_acks(w.get(), DDS_SECS(5));
  std::printf("sent %d malformed samples to %u reader(s)\n", sent, st.current_count);

  // dds_writecdr needs a serdata of the topic's sertype, which the API hands out only with a sample
  // taken serialized: a writer and a reader of our own in a partition no one else uses.
  dds_qos_t *pq = dds_create_qos();
  dds_qset_partition1(pq, "dds-malformed-peer-local");
  dds::Entity lpub(dds::check(dds_create_publisher(p.get(), pq, nullptr), "publisher"));
  dds::Entity lsub(dds::check(dds_create_subscriber(p.get(), pq, nullptr), "subscriber"));
  dds_delete_qos(pq);
  dds::Entity lw(dds::check(dds_create_writer(lpub.get(), t.get(), q.get(), nullptr), "local writer"));
  dds::Entity lr(dds::check(dds_create_reader(lsub.get(), t.get(), q.get(), nullptr), "local reader"));
  auto [good, seq] = valid();
  dds::check(dds_write(lw.get(), &good), "local write");
  ddsi_serdata *taken = nullptr;
  dds_sample_info_t info{};
  for (int i = 0; i < 100 && dds_takecdr(lr.get(), &taken, 1, &info, 0) < 1; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  if (!taken) {
    std::fprintf(stderr, "dds_malformed_peer: no local sample to take the sertype from\n");
    return 1;
  }
  const ddsi_sertype *sertype = taken->type;
  const ici::dds::CdrType cdr(icid_v1_Tile_desc);
  const std::vector<uint8_t> full = cdr.encode(&good);
  // The first 40 bytes after the DHEADER: source, scan_id, part_id, tile_row, tile_col, tile_side; the
  // DHEADER says so, no padding.
  std::vector<uint8_t> older(full.begin(), full.begin() + 8 + 40);
  older[3] = 0;
  const uint32_t len = 40;
  std::memcpy(older.data() + 4, &len, 4);
  int raw = 0;
  iovec iov{older.data(), older.size()};
  if (ddsi_serdata *sd = ddsi_serdata_from_ser_iov(sertype, SDK_DATA, 1, &iov, older.size())) {
    if (dds_writecdr(w.get(), sd) == DDS_RETCODE_OK) ++raw; // takes the reference
  } else {
    // Cyclone 0.10.2's own serdata refuses these 48 bytes (what a receiving Cyclone does with them is
    // what the next sample finds out).
    std::printf("Cyclone refused to serialize the shorter Tile (%zu bytes)\n", older.size());
  }
  // The same shorter Tile on the wire: a serdata of the full tile whose DHEADER is rewritten to 40 bytes
  // (the rest becomes padding the reader skips), as a peer with an older Tile or a hostile one sends it.
  iovec whole{const_cast<uint8_t *>(full.data()), full.size()};
  if (ddsi_serdata *sd = ddsi_serdata_from_ser_iov(sertype, SDK_DATA, 1, &whole, full.size())) {
    ddsrt_iovec_t ref{};
    ddsi_serdata *held = ddsi_serdata_to_ser_ref(sd, 0, full.size(), &ref);
    if (ref.iov_len >= 8) std::memcpy(static_cast<uint8_t *>(ref.iov_base) + 4, &len, 4);
    ddsi_serdata_to_ser_unref(held, &ref);
    uint32_t dheader = 0;
    ddsi_serdata_to_ser(sd, 4, 4, &dheader);
    std::printf("shorter Tile on the wire: %u bytes, DHEADER %u\n", ddsi_serdata_size(sd), dheader);
    if (dds_writecdr(w.get(), sd) == DDS_RETCODE_OK) ++raw;
  }
  ddsi_serdata_unref(taken);
  dds_wait_for_acks(w.get(), DDS_SECS(5));
  std::printf("sent %d raw samples to %u reader(s)\n", raw, st.current_count);
  return 0;
}
