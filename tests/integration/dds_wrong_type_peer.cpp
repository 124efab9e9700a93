// dds_wrong_type_peer DOMAIN: writes a differently typed icid::v1::Tile on icid/v1/Tile for two seconds
// and prints how many readers matched it (icid's must not). Links only its own generated type.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include <dds/dds.h>

#include "drivers/dds/dds_config.h"
#include "dds_wrong_tile.h"

int main(int argc, char **argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: dds_wrong_type_peer DOMAIN\n");
    return 2;
  }
  const auto domain = static_cast<dds_domainid_t>(std::atoi(argv[1]));
  const std::string &xml = ici::loopbackDdsXml();
  dds_create_domain(domain, xml.c_str());
  const dds_entity_t p = dds_create_participant(domain, nullptr, nullptr);
  const dds_entity_t t = dds_create_topic(p, &icid_v1_Tile_desc, "icid/v1/Tile", nullptr, nullptr);
  dds_qos_t *q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_MSECS(100));
  const dds_entity_t w = dds_create_writer(p, t, q, nullptr);
  dds_delete_qos(q);
  if (p < 0 || t < 0 || w < 0) {
    std::fprintf(stderr, "dds_wrong_type_peer: cannot create entities\n");
    return 1;
  }
  double values[3] = {1.0, 2.0, 3.0};
  icid_v1_Tile s{};
  std::snprintf(s.source, sizeof s.source, "impostor");
  s.note = const_cast<char *>("not a tile");
  s.height._buffer = values;
  s.height._length = s.height._maximum = 3;
  for (int i = 0; i < 20; ++i) {
    dds_write(w, &s);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  dds_publication_matched_status_t st{};
  dds_get_publication_matched_status(w, &st);
  std::printf("wrote 20 samples of a different Tile type; matched readers: %u\n", st.current_count);
  dds_delete(p);
  return 0;
}
