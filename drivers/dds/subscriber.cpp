#include "drivers/dds/subscriber.h"

#include <algorithm>
#include <vector>

#include <dds/dds.h>
#include <dds/ddsi/ddsi_serdata.h>

#include "drivers/dds/dds_entities.h"
#include "icid/v1/health.h"
#include "icid/v1/scan_event.h"
#include "icid/v1/tile.h"

namespace ici::dds {

struct Subscriber::Impl {
  Entity participant, tileTopic, eventTopic, healthTopic, tileReader, eventReader, healthReader, waitset;
  std::string origin;
  std::vector<uint8_t> bytes; // one sample's payload, reused

  int take(const Entity &reader, const PayloadFn &fn, int max) {
    constexpr int kBatch = 16;
    ddsi_serdata *samples[kBatch];
    dds_sample_info_t infos[kBatch];
    const int n = dds_takecdr(reader.get(), samples, static_cast<uint32_t>(std::min(max, kBatch)), infos, 0);
    for (int i = 0; i < n; ++i) {
      if (infos[i].valid_data) {
        const uint32_t size = ddsi_serdata_size(samples[i]);
        bytes.resize(size);
        if (size) ddsi_serdata_to_ser(samples[i], 0, size, bytes.data());
        fn(bytes.data(), static_cast<size_t>(size));
      }
      ddsi_serdata_unref(samples[i]);
    }
    return n < 0 ? 0 : n;
  }
};

Subscriber::Subscriber(int domain, const std::string &configPath, int tileDepth) : impl_(std::make_unique<Impl>()) {
  Impl &m = *impl_;
  m.participant = createParticipant(domain, configPath, &m.origin);
  const dds_entity_t p = m.participant.get();
  auto topic = [&](const dds_topic_descriptor_t *d, const char *name) {
    return Entity(check(dds_create_topic(p, d, name, nullptr, nullptr), std::string("DDS topic ") + name));
  };
  m.tileTopic = topic(&icid_v1_Tile_desc, kTileTopic);
  m.eventTopic = topic(&icid_v1_ScanEvent_desc, kScanEventTopic);
  m.healthTopic = topic(&icid_v1_Health_desc, kHealthTopic);
  const Qos tq = tileQos(tileDepth, 100), eq = stateQos(16, 100), hq = stateQos(2, 100);
  auto reader = [&](const Entity &t, const Qos &q, const char *name) {
    return Entity(check(dds_create_reader(p, t.get(), q.get(), nullptr), std::string("DDS reader ") + name));
  };
  m.tileReader = reader(m.tileTopic, tq, kTileTopic);
  m.eventReader = reader(m.eventTopic, eq, kScanEventTopic);
  m.healthReader = reader(m.healthTopic, hq, kHealthTopic);
  m.waitset = Entity(check(dds_create_waitset(p), "DDS waitset"));
  for (const Entity *r : {&m.tileReader, &m.eventReader, &m.healthReader}) {
    check(dds_set_status_mask(r->get(), DDS_DATA_AVAILABLE_STATUS), "DDS status mask");
    check(dds_waitset_attach(m.waitset.get(), r->get(), r->get()), "DDS waitset attach");
  }
}

Subscriber::~Subscriber() = default;

const std::string &Subscriber::origin() const { return impl_->origin; }

void Subscriber::wait(int timeoutMs) { dds_waitset_wait(impl_->waitset.get(), nullptr, 0, DDS_MSECS(timeoutMs)); }

int Subscriber::takeScanEvents(const PayloadFn &fn, int max) { return impl_->take(impl_->eventReader, fn, max); }
int Subscriber::takeTiles(const PayloadFn &fn, int max) { return impl_->take(impl_->tileReader, fn, max); }
int Subscriber::takeHealth(const PayloadFn &fn, int max) { return impl_->take(impl_->healthReader, fn, max); }

int Subscriber::tileWriters() const {
  dds_subscription_matched_status_t st{};
  if (dds_get_subscription_matched_status(impl_->tileReader.get(), &st) < 0) return 0;
  return static_cast<int>(st.current_count);
}

} // namespace ici::dds
