#pragma once
// ici-sub's per-sample half (docs/dds.md): what it does with each sample a reader took, without the
// reader. A sample is checked (drivers/dds/sample_check.h; a bad one is complained about once per
// distinct reason and counted), filtered by source, and handed to the ScanAssembler; the lines worth
// printing go to `out`, complaints to `err`. main.cpp feeds it from its DDS readers, the fuzz target
// tests/fuzz/fuzz_sub.cpp from bytes decoded by Cyclone's deserializer; ici-web (tools/web/) the same, with
// a SampleObserver that sees every accepted sample for its live view. Thread-bound.

#include <cstdint>
#include <filesystem>
#include <map>
#include <ostream>
#include <string>
#include <vector>

#include "drivers/dds/cdr_sample.h"
#include "icid/v1/health.h"
#include "icid/v1/scan_event.h"
#include "icid/v1/tile.h"
#include "tools/sub/scan_assembler.h"

namespace ici {

// What a tool sees of the samples the handler accepted (decoded, checked, from a wanted source), beside
// their assembly; every call is on the handler's thread, after the sample was checked. The sample and
// the view borrow the decoder's buffers for the call only.
class SampleObserver {
public:
  virtual ~SampleObserver() = default;
  virtual void onScanEvent(const std::string & /*source*/, const ScanEventInfo & /*e*/,
                           const icid_v1_ScanEvent & /*s*/) {}
  // realNs: CLOCK_REALTIME at receipt.
  virtual void onTile(const std::string & /*source*/, const icid_v1_Tile & /*s*/, const Tile & /*view*/,
                      int64_t /*realNs*/) {}
  virtual void onHealth(const std::string & /*source*/, const icid_v1_Health & /*h*/) {}
  // A scan's result directory was written (out/<scan id>/), complete or not.
  virtual void onWritten(const AssembledScan & /*a*/) {}
  // A sample was refused: what was wrong (the complaint, printed once per distinct reason).
  virtual void onRejected(const std::string & /*what*/) {}
};

struct SubOptions {
  std::filesystem::path out = ".";
  std::string source; // only this daemon; "" every daemon
  double graceS = 2.0;
  bool events = false; // print every scan event and each change of a daemon's health
  bool write = true;   // write result directories
  uint64_t maxScanBytes = ScanAssembler::kDefaultMaxScanBytes; // one scan's result rasters in memory
  SampleObserver *observer = nullptr;                          // borrowed; outlives the handler
  std::string tool = "ici-sub";                                // names the program in the complaints on `err`
};

class SubSampleHandler {
public:
  SubSampleHandler(SubOptions o, std::ostream &out, std::ostream &err);

  // realNs: CLOCK_REALTIME at receipt (latency); monoNs: CLOCK_MONOTONIC (grace periods).
  void onScanEvent(const icid_v1_ScanEvent &s, int64_t monoNs);
  // Returns whether the tile was accepted (checked and not filtered out).
  bool onTile(const icid_v1_Tile &s, int64_t realNs, int64_t monoNs);
  void onHealth(const icid_v1_Health &h);
  // The same for a serialized sample as it came off the wire (dds_takecdr: encapsulation header and
  // CDR), decoded with dds::CdrType instead of Cyclone's dds_take, whose deserializer abort()s on some
  // legal samples (drivers/dds/cdr_sample.h). A payload that does not decode is complained about with
  // the reason and counted (undecodable(), also in rejected()), never passed on.
  void onScanEventPayload(const uint8_t *data, size_t size, int64_t monoNs);
  bool onTilePayload(const uint8_t *data, size_t size, int64_t realNs, int64_t monoNs);
  void onHealthPayload(const uint8_t *data, size_t size);
  // Writes the scans that are complete or out of grace; flush() every ended scan (at exit).
  void poll(int64_t monoNs);
  void flush();

  [[nodiscard]] int written() const { return written_; }
  [[nodiscard]] bool incomplete() const { return incomplete_; }
  [[nodiscard]] uint64_t rejected() const { return rejected_; }
  [[nodiscard]] uint64_t undecodable() const { return undecodable_; }
  [[nodiscard]] uint64_t tilesIn() const { return tilesIn_; }
  [[nodiscard]] uint64_t bytesIn() const { return bytesIn_; }
  [[nodiscard]] const std::vector<double> &latencyMs() const { return latencyMs_; }
  [[nodiscard]] const ScanAssembler &assembler() const { return assembler_; }

private:
  void complain(const std::string &what);
  void report(const std::vector<AssembledScan> &done);
  [[nodiscard]] bool wanted(const std::string &source) const { return o_.source.empty() || source == o_.source; }

  // One decoded sample of a topic type in zeroed, 8-byte aligned storage, reused from payload to payload.
  struct Decoder {
    explicit Decoder(const dds_topic_descriptor_t &d) : type(d), storage(type.sampleSize() / 8 + 1, 0) {}
    ~Decoder() { type.release(storage.data()); }
    Decoder(const Decoder &) = delete;
    Decoder &operator=(const Decoder &) = delete;
    dds::CdrType type;
    std::vector<uint64_t> storage;
  };
  // Decodes into d's storage; "" or the complaint already made.
  bool decode(Decoder &d, const char *topic, const uint8_t *data, size_t size);

  SubOptions o_;
  std::ostream &out_, &err_;
  ScanAssembler assembler_;
  std::map<std::string, int> complaints_;          // distinct complaints printed (at most 64)
  std::map<std::string, std::string> lastHealth_;  // per source: what was printed last
  std::vector<double> latencyMs_;
  Decoder tileDec_, eventDec_, healthDec_;
  uint64_t undecodable_ = 0, rejected_ = 0, tilesIn_ = 0, bytesIn_ = 0;
  int written_ = 0;
  bool incomplete_ = false;
};

} // namespace ici
