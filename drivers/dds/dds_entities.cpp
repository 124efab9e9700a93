#include "drivers/dds/dds_entities.h"

#include <map>
#include <mutex>
#include <stdexcept>

#include "drivers/dds/dds_config.h"

namespace ici::dds {

std::string ros2Topic(const std::string &prefix, const std::string &name) { return "rt/" + prefix + "/" + name; }

std::string errorText(dds_return_t rc) { return dds_strretcode(rc); }

dds_entity_t check(dds_entity_t rc, const std::string &what) {
  if (rc < 0) throw std::runtime_error(what + ": " + errorText(rc));
  return rc;
}

Entity createParticipant(int domain, const std::string &configPath, std::string *origin) {
  const DdsXml cfg = resolveDdsXml(configPath);
  if (origin) *origin = cfg.origin;
  if (!cfg.xml.empty()) {
    // One domain per id and process, created with the first participant's XML and kept to the end.
    static std::mutex mutex;
    static std::map<int, dds_entity_t> domains;
    std::lock_guard lock(mutex);
    if (!domains.count(domain)) {
      const dds_entity_t d = dds_create_domain(static_cast<dds_domainid_t>(domain), cfg.xml.c_str());
      if (d < 0 && d != DDS_RETCODE_PRECONDITION_NOT_MET) // PRECONDITION_NOT_MET: it exists already
        throw std::runtime_error("DDS domain " + std::to_string(domain) + " with " + cfg.origin + ": " + errorText(d) +
                                 " (is the XML valid? Cyclone logs the offending element)");
      domains[domain] = d;
    }
  }
  return Entity(check(dds_create_participant(static_cast<dds_domainid_t>(domain), nullptr, nullptr),
                      "DDS participant in domain " + std::to_string(domain) + " (" + cfg.origin + ")"));
}

Qos tileQos(int depth, int maxBlockingMs) {
  Qos q(dds_create_qos());
  dds_qset_reliability(q.get(), DDS_RELIABILITY_RELIABLE, DDS_MSECS(maxBlockingMs));
  dds_qset_durability(q.get(), DDS_DURABILITY_VOLATILE);
  dds_qset_history(q.get(), DDS_HISTORY_KEEP_LAST, depth);
  // Bounded: a reader that does not take its samples loses the oldest, it never grows.
  dds_qset_resource_limits(q.get(), kMaxSources * depth, kMaxSources, depth);
  return q;
}

Qos stateQos(int depth, int maxBlockingMs) {
  Qos q(dds_create_qos());
  dds_qset_reliability(q.get(), DDS_RELIABILITY_RELIABLE, DDS_MSECS(maxBlockingMs));
  dds_qset_durability(q.get(), DDS_DURABILITY_TRANSIENT_LOCAL);
  dds_qset_history(q.get(), DDS_HISTORY_KEEP_LAST, depth);
  return q;
}

} // namespace ici::dds
