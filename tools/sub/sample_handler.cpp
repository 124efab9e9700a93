#include "tools/sub/sample_handler.h"

#include <cstring>
#include <exception>

#include <fmt/format.h>

#include "drivers/dds/sample_check.h"

namespace ici {

namespace {

std::string text(const char *s, size_t cap) { return {s, strnlen(s, cap)}; }

// The latency list is for --stats; a subscriber running for days keeps the first this many.
constexpr size_t kMaxLatencies = 1 << 20;

} // namespace

SubSampleHandler::SubSampleHandler(SubOptions o, std::ostream &out, std::ostream &err)
    : o_(std::move(o)), out_(out), err_(err), assembler_(o_.out, o_.graceS, o_.write, o_.maxScanBytes), tileDec_(icid_v1_Tile_desc),
      eventDec_(icid_v1_ScanEvent_desc), healthDec_(icid_v1_Health_desc) {}

bool SubSampleHandler::decode(Decoder &d, const char *topic, const uint8_t *data, size_t size) {
  const std::string bad = d.type.decode(data, size, d.storage.data());
  if (bad.empty()) return true;
  ++undecodable_;
  // Before checks and the source filter: the source is in the bytes that did not decode.
  complain(fmt::format("{} sample of {} bytes: {}", topic, size, bad));
  return false;
}

void SubSampleHandler::onScanEventPayload(const uint8_t *data, size_t size, int64_t monoNs) {
  if (decode(eventDec_, "ScanEvent", data, size))
    onScanEvent(*reinterpret_cast<const icid_v1_ScanEvent *>(eventDec_.storage.data()), monoNs);
}

bool SubSampleHandler::onTilePayload(const uint8_t *data, size_t size, int64_t realNs, int64_t monoNs) {
  return decode(tileDec_, "Tile", data, size) &&
         onTile(*reinterpret_cast<const icid_v1_Tile *>(tileDec_.storage.data()), realNs, monoNs);
}

void SubSampleHandler::onHealthPayload(const uint8_t *data, size_t size) {
  if (decode(healthDec_, "Health", data, size))
    onHealth(*reinterpret_cast<const icid_v1_Health *>(healthDec_.storage.data()));
}

void SubSampleHandler::complain(const std::string &what) {
  ++rejected_;
  if (o_.observer) o_.observer->onRejected(what);
  // One write per line: Cyclone logs to the same stderr from its own threads, and a line written in pieces
  // could be split by one of its lines (dds.bad-peers once read "ici-sub: rejected <Cyclone's line>").
  if (complaints_.size() < 64 && complaints_.emplace(what, 0).second) {
    err_ << (o_.tool + ": rejected " + what + "\n");
    err_.flush();
  }
}

void SubSampleHandler::report(const std::vector<AssembledScan> &done) {
  for (const auto &a : done) {
    out_ << a.line << "\n" << std::flush;
    ++written_;
    if (!a.complete || a.tooLarge) incomplete_ = true;
    if (o_.observer) o_.observer->onWritten(a);
  }
}

void SubSampleHandler::onScanEvent(const icid_v1_ScanEvent &s, int64_t monoNs) {
  const std::string source = text(s.source, sizeof s.source);
  if (!wanted(source)) return;
  if (const std::string bad = dds::checkScanEvent(s); !bad.empty()) {
    complain(fmt::format("scan event from '{}': {}", source, bad));
    return;
  }
  const ScanEventInfo e = dds::scanEventOf(s);
  if (o_.observer) o_.observer->onScanEvent(source, e, s);
  if (o_.events)
    out_ << fmt::format("event {} {}: scan {} part {} {}{}\n", source,
                        e.kind == ScanEventKind::Started ? "started"
                        : e.kind == ScanEventKind::Ended ? "ended"
                                                         : "failed",
                        e.scanId, e.partId, e.status,
                        e.kind == ScanEventKind::Started
                            ? ""
                            : fmt::format(", {} tiles written, {} published, {} dropped", e.tilesWritten,
                                          e.tilesPublished, e.tilesDropped))
         << std::flush;
  try {
    const std::string line = e.kind == ScanEventKind::Started ? assembler_.onStarted(source, e, monoNs)
                                                              : assembler_.onEnded(source, e, monoNs);
    if (!line.empty()) out_ << line << "\n" << std::flush;
  } catch (const std::exception &ex) { // a bound of the assembler (tools/sub/scan_assembler.h)
    complain(fmt::format("scan event from '{}': {}", source, ex.what()));
  }
}

bool SubSampleHandler::onTile(const icid_v1_Tile &s, int64_t realNs, int64_t monoNs) {
  const std::string source = text(s.source, sizeof s.source);
  if (!wanted(source)) return false;
  if (const std::string bad = dds::checkTile(s); !bad.empty()) {
    complain(fmt::format("tile from '{}': {}", source, bad));
    return false;
  }
  ++tilesIn_;
  // In double: a peer's publish_time_ns is any int64, and the difference in int64 can overflow (fuzz_sub).
  if (latencyMs_.size() < kMaxLatencies)
    latencyMs_.push_back((static_cast<double>(realNs) - static_cast<double>(s.publish_time_ns)) / 1e6);
  bytesIn_ += (static_cast<uint64_t>(s.height._length) + s.confidence._length + s.normals._length) * sizeof(float) +
              s.texture._length;
  for (uint32_t l = 0; l < s.lights._length; ++l)
    bytesIn_ += (static_cast<uint64_t>(s.lights._buffer[l].height._length) + s.lights._buffer[l].confidence._length) *
                sizeof(float);
  const Tile view = dds::tileView(s);
  if (o_.observer) o_.observer->onTile(source, s, view, realNs);
  try {
    const std::string line = assembler_.onTile(source, text(s.scan_id, sizeof s.scan_id), s.part_id,
                                               static_cast<int>(s.tile_side), view, dds::lightNames(s), monoNs);
    if (!line.empty()) out_ << line << "\n" << std::flush;
  } catch (const std::exception &e) {
    complain(fmt::format("tile from '{}': {}", source, e.what()));
  }
  return true;
}

void SubSampleHandler::onHealth(const icid_v1_Health &h) {
  const std::string source = text(h.source, sizeof h.source);
  if (!wanted(source)) return;
  if (o_.observer) o_.observer->onHealth(source, h);
  if (!o_.events) return;
  const std::string line = fmt::format("health {}: state {}, scans {}, last scan {}, tiles published {}, dropped {}, "
                                       "readers {}{}",
                                       source, text(h.state, sizeof h.state), h.scans_completed,
                                       text(h.scan_id, sizeof h.scan_id), h.dds_tiles_published, h.dds_tiles_dropped,
                                       h.dds_tile_readers,
                                       h.fault_code == 0 ? std::string()
                                                         : fmt::format(", fault {}: {}", h.fault_code,
                                                                       text(h.fault_message, sizeof h.fault_message)));
  if (lastHealth_.size() < 1024 || lastHealth_.count(source)) {
    std::string &last = lastHealth_[source];
    if (last != line) {
      out_ << line << "\n" << std::flush;
      last = line;
    }
  }
}

void SubSampleHandler::poll(int64_t monoNs) {
  try {
    report(assembler_.poll(monoNs));
  } catch (const std::exception &e) {
    err_ << o_.tool << ": cannot write a scan: " << e.what() << "\n";
    incomplete_ = true;
  }
}

void SubSampleHandler::flush() {
  try {
    report(assembler_.flush());
  } catch (const std::exception &e) {
    err_ << o_.tool << ": cannot write a scan: " << e.what() << "\n";
  }
}

} // namespace ici
