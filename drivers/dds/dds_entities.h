#pragma once
// Cyclone DDS plumbing shared by the daemon's publisher, ici-sub and the tests: topic names, the QoS of
// each topic (docs/dds.md), participants created from the dds.config XML, and RAII for entities.
// Includes the Cyclone C API: only drivers/dds, ici-sub and DDS tests include this header.

#include <memory>
#include <string>

#include <dds/dds.h>

namespace ici::dds {

inline constexpr const char *kTileTopic = "icid/v1/Tile";
inline constexpr const char *kScanEventTopic = "icid/v1/ScanEvent";
inline constexpr const char *kHealthTopic = "icid/v1/Health";
// rt/<prefix>/<name>: ROS 2's DDS name of topic /<prefix>/<name>.
std::string ros2Topic(const std::string &prefix, const std::string &name);

// Cyclone's text for a return code.
std::string errorText(dds_return_t rc);

// An owned entity (participant, topic, reader, writer): deleted with its children when destroyed.
class Entity {
public:
  Entity() = default;
  explicit Entity(dds_entity_t e) : e_(e) {}
  ~Entity() { reset(); }
  Entity(Entity &&o) noexcept : e_(o.e_) { o.e_ = 0; }
  Entity &operator=(Entity &&o) noexcept {
    if (this != &o) {
      reset();
      e_ = o.e_;
      o.e_ = 0;
    }
    return *this;
  }
  Entity(const Entity &) = delete;
  Entity &operator=(const Entity &) = delete;
  void reset() {
    if (e_ > 0) dds_delete(e_);
    e_ = 0;
  }
  [[nodiscard]] dds_entity_t get() const { return e_; }

private:
  dds_entity_t e_ = 0;
};

// Throws std::runtime_error "what: Cyclone's reason" when rc (an entity handle or return code) is < 0.
dds_entity_t check(dds_entity_t rc, const std::string &what);

// A participant in `domain`, configured by the XML file `configPath` ("" = CYCLONEDDS_URI when set,
// else the built-in loopback XML; see resolveDdsXml). The domain is created once per process with that
// XML (a second participant in the same process and domain shares it). `origin` (optional) receives
// where the configuration came from.
Entity createParticipant(int domain, const std::string &configPath, std::string *origin = nullptr);

struct QosDeleter {
  void operator()(dds_qos_t *q) const { dds_delete_qos(q); }
};
using Qos = std::unique_ptr<dds_qos_t, QosDeleter>;

// Daemons (instances) one reader keeps apart; more are refused by the resource limits.
inline constexpr int kMaxSources = 64;

// Tiles: reliable, volatile, keep-last `depth`; a writer waits at most maxBlockingMs for acknowledgements.
Qos tileQos(int depth, int maxBlockingMs);
// Scan events and health: reliable, transient-local, keep-last `depth` per daemon (writers keep 1).
Qos stateQos(int depth, int maxBlockingMs);

} // namespace ici::dds
