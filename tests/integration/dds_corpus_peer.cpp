// dds_corpus_peer DOMAIN FILE...: the fuzz target fuzz_sub's corpus (tests/fuzz/corpus/sub/, records of
// [topic][u32 length][payload], tests/fuzz/sub_samples.h) sent over the bus, byte for byte: each
// payload goes out through dds_writecdr on icid/v1/Tile, ScanEvent or Health, so a subscriber (ici-web
// in tests/integration/web_case.sh) receives what the fuzzer fed its handler: whole scans from made-up
// daemons, shorter and cut-short samples, a publish time that overflows. Waits for a reader of each
// topic first and for the acknowledgements at the end. Prints what it sent.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <thread>
#include <vector>

#include <sys/uio.h>

#include <dds/ddsi/ddsi_serdata.h>

#include "drivers/dds/dds_entities.h"
#include "tests/fuzz/sub_samples.h"

namespace dds = ici::dds;

namespace {

struct Channel {
  dds::Entity topic, writer, localWriter, localReader;
  ddsi_serdata *taken = nullptr; // a sample of our own, taken serialized: its sertype makes serdata
};

} // namespace

int main(int argc, char **argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: dds_corpus_peer DOMAIN FILE...\n");
    return 2;
  }
  const int domain = std::atoi(argv[1]);
  dds::Entity p = dds::createParticipant(domain, "");
  // dds_writecdr needs a serdata of the topic's sertype, which the API hands out only with a sample
  // taken serialized: a writer and a reader of our own in a partition no one else uses.
  dds_qos_t *pq = dds_create_qos();
  dds_qset_partition1(pq, "dds-corpus-peer-local");
  dds::Entity lpub(dds::check(dds_create_publisher(p.get(), pq, nullptr), "publisher"));
  dds::Entity lsub(dds::check(dds_create_subscriber(p.get(), pq, nullptr), "subscriber"));
  dds_delete_qos(pq);

  const dds_topic_descriptor_t *descs[3] = {&icid_v1_Tile_desc, &icid_v1_ScanEvent_desc, &icid_v1_Health_desc};
  const char *names[3] = {dds::kTileTopic, dds::kScanEventTopic, dds::kHealthTopic};
  const dds::Qos qos[3] = {dds::tileQos(64, 1000), dds::stateQos(16, 1000), dds::stateQos(2, 1000)};
  auto tile = ici::subfuzz::makeTile("corpus-peer", "20260101T000000Z-0001", 0, 0, 4, 4, 4, 0, false, false);
  auto event = ici::subfuzz::makeEvent(icid_v1_SCAN_STARTED, "corpus-peer", "20260101T000000Z-0001", 4, 4, 4, 0);
  auto health = ici::subfuzz::makeHealth("corpus-peer", "idle");
  const void *own[3] = {&tile.s, &event.s, &health};
  Channel ch[3];
  for (int i = 0; i < 3; ++i) {
    ch[i].topic = dds::Entity(dds::check(dds_create_topic(p.get(), descs[i], names[i], nullptr, nullptr), "topic"));
    ch[i].writer =
        dds::Entity(dds::check(dds_create_writer(p.get(), ch[i].topic.get(), qos[i].get(), nullptr), "writer"));
    ch[i].localWriter = dds::Entity(
        dds::check(dds_create_writer(lpub.get(), ch[i].topic.get(), qos[i].get(), nullptr), "local writer"));
    ch[i].localReader = dds::Entity(
        dds::check(dds_create_reader(lsub.get(), ch[i].topic.get(), qos[i].get(), nullptr), "local reader"));
    dds::check(dds_write(ch[i].localWriter.get(), own[i]), "local write");
    dds_sample_info_t info{};
    for (int k = 0; k < 100 && dds_takecdr(ch[i].localReader.get(), &ch[i].taken, 1, &info, 0) < 1; ++k)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (!ch[i].taken) {
      std::fprintf(stderr, "dds_corpus_peer: no local %s sample to take the sertype from\n", names[i]);
      return 1;
    }
  }
  // A reader on every topic (the subscriber under test) before anything is sent.
  uint32_t readers = 0;
  for (int k = 0; k < 200; ++k) {
    readers = UINT32_MAX;
    for (auto &c : ch) {
      dds_publication_matched_status_t st{};
      dds_get_publication_matched_status(c.writer.get(), &st);
      readers = std::min(readers, st.current_count);
    }
    if (readers > 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  int records = 0, sent = 0, refused = 0;
  for (int f = 2; f < argc; ++f) {
    std::ifstream in(argv[f], std::ios::binary);
    const std::vector<uint8_t> data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    size_t pos = 0;
    while (pos + 5 <= data.size()) {
      const int topic = data[pos] % 3;
      uint32_t len = 0;
      std::memcpy(&len, data.data() + pos + 1, 4);
      pos += 5;
      const size_t n = std::min<size_t>(len, data.size() - pos);
      ++records;
      iovec iov{const_cast<uint8_t *>(data.data() + pos), n};
      pos += n;
      ddsi_serdata *sd = n ? ddsi_serdata_from_ser_iov(ch[topic].taken->type, SDK_DATA, 1, &iov, n) : nullptr;
      if (!sd) {
        ++refused; // Cyclone's own serdata would not hold these bytes
        continue;
      }
      if (dds_writecdr(ch[topic].writer.get(), sd) == DDS_RETCODE_OK) ++sent; // takes the reference
    }
  }
  for (auto &c : ch) {
    dds_wait_for_acks(c.writer.get(), DDS_SECS(5));
    ddsi_serdata_unref(c.taken);
  }
  std::printf("sent %d of %d corpus records (%d refused by the local serdata) to %u reader(s) per topic\n", sent,
              records, refused, readers);
  return 0;
}
