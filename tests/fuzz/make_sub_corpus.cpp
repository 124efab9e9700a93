// make_sub_corpus DIR: writes fuzz_sub's seed corpus (tests/fuzz/corpus/sub/, docs/fuzzing.md): samples
// of icid's three topics serialized by Cyclone DDS's own serializer (dds_stream_write_sample, what a
// writer puts on the wire), as records of fuzz_sub's input format (sub_samples.h). Built by the release
// tree (tests/unit/sub.cmake): cmake --build build --target make_sub_corpus && build/bin/make_sub_corpus DIR

#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "tests/fuzz/sub_samples.h"

using namespace ici::subfuzz;

int main(int argc, char **argv) {
  if (argc != 2) {
    std::cerr << "usage: make_sub_corpus DIR\n";
    return 2;
  }
  const std::filesystem::path dir = argv[1];
  std::filesystem::create_directories(dir);
  const Types t;
  auto save = [&](const std::string &name, const std::vector<uint8_t> &bytes) {
    std::ofstream(dir / name, std::ios::binary).write(reinterpret_cast<const char *>(bytes.data()),
                                                       static_cast<std::streamsize>(bytes.size()));
  };
  const std::string id = "20260101T000000Z-0001";
  save("scan_complete_2x2_tiles_2_lights", scanRecords(t, id, 4, 6, 5, 2));
  save("scan_complete_1_tile_no_lights", scanRecords(t, id, 8, 3, 3, 0));
  save("scan_missing_a_tile", scanRecords(t, id, 2, 5, 4, 1, 1));
  {
    std::vector<uint8_t> b;
    TileSample ts = makeTile("cam1", id, 0, 0, 4, 4, 4, 1, true, true);
    appendRecord(b, kTile, t.tile.encode(&ts.s));
    save("tile_alone", b);
    appendRecord(b, kTile, t.tile.encode(&ts.s));
    save("tile_twice", b);
  }
  {
    std::vector<uint8_t> b;
    EventSample s = makeEvent(icid_v1_SCAN_STARTED, "cam1", id, 4, 8, 8, 0);
    appendRecord(b, kScanEvent, t.event.encode(&s.s));
    EventSample f = makeEvent(icid_v1_SCAN_FAILED, "cam1", id, 4, 8, 8, 0);
    appendRecord(b, kScanEvent, t.event.encode(&f.s));
    save("scan_failed", b);
  }
  {
    std::vector<uint8_t> b;
    EventSample e = makeEvent(icid_v1_SCAN_ENDED, "cam1", id, 4, 8, 8, 0);
    appendRecord(b, kScanEvent, t.event.encode(&e.s));
    save("end_event_alone", b);
  }
  {
    std::vector<uint8_t> b;
    icid_v1_Health h = makeHealth("cam1", "scanning");
    appendRecord(b, kHealth, t.health.encode(&h));
    icid_v1_Health h2 = makeHealth("cam2", "fault");
    appendRecord(b, kHealth, t.health.encode(&h2));
    save("health_two_sources", b);
  }
  {
    // Samples that decode but that the checks must refuse.
    std::vector<uint8_t> b;
    TileSample ts = makeTile("cam1", "../etc", 0, 0, 4, 4, 4, 0, false, false);
    appendRecord(b, kTile, t.tile.encode(&ts.s));
    TileSample short_ = makeTile("cam1", id, 0, 0, 4, 4, 4, 0, false, false);
    short_.s.height._length = short_.s.height._maximum = 3;
    appendRecord(b, kTile, t.tile.encode(&short_.s));
    save("tiles_refused", b);
  }
  std::cout << "make_sub_corpus: wrote " << std::distance(std::filesystem::directory_iterator(dir), {})
            << " files to " << dir.string() << "\n";
  return 0;
}
