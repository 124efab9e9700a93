// dds_malformed_peer DOMAIN: a writer of icid/v1/Tile with the right type and wrong content: sizes that
// disagree with the grid, indices out of range, a scan id that climbs out of the output directory, a
// NaN pitch, an empty grid, a zero tile side, short light planes, bad normals, a light name with a
// slash. Waits for a reader (ici-sub) first, then sends one sample of each and waits for the acks.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <thread>
#include <vector>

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
  return 0;
}
