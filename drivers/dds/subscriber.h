#pragma once
// A reader of icid's three topics (docs/dds.md) for the subscribing tools (ici-sub, ici-web): one
// participant, a reader per topic with the topic's QoS, and a waitset over the three. Samples are
// taken serialized (dds_takecdr) and handed over as bytes: Cyclone DDS 0.10's deserializer abort()s
// on some legal samples from a peer, so the caller decodes them (drivers/dds/cdr_sample.h).
// Thread-bound: one thread waits and takes. Includes no Cyclone header.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace ici::dds {

class Subscriber {
public:
  // Called once per sample with data: its payload (encapsulation header and CDR).
  using PayloadFn = std::function<void(const uint8_t *data, size_t size)>;

  // Throws std::runtime_error naming what could not be created (participant, topic, reader).
  // tileDepth: tiles the reader keeps while this process is busy (keep-last).
  Subscriber(int domain, const std::string &configPath, int tileDepth);
  ~Subscriber();
  Subscriber(const Subscriber &) = delete;
  Subscriber &operator=(const Subscriber &) = delete;

  // Where the DDS configuration came from (for the start-up line).
  [[nodiscard]] const std::string &origin() const;
  // Blocks until a reader has data or timeoutMs passed.
  void wait(int timeoutMs);
  // Take up to `max` samples of a topic; each returns how many were taken (with or without data).
  int takeScanEvents(const PayloadFn &fn, int max = 16);
  int takeTiles(const PayloadFn &fn, int max = 16);
  int takeHealth(const PayloadFn &fn, int max = 16);
  // Tile writers matched now (one per daemon publishing on the domain).
  [[nodiscard]] int tileWriters() const;

private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

} // namespace ici::dds
