// libFuzzer target: the Modbus TCP request handler (drivers/plc/modbus_server.h, docs/modbus.md,
// docs/fuzzing.md), the server without its sockets.
//
// The first input byte sets how the fake PLC handler behaves (which calls refuse or throw); the rest is
// a client's byte stream, cut into requests by their MBAP length fields as the server does, each
// answered by one ModbusRequestHandler. Besides the sanitizers, the target checks the contract on every
// reply and traps when it breaks: a reply exactly when the framing is valid, the request's transaction
// and unit id, a length field matching the bytes, the function code or its exception, and a write
// answered with an exception leaving the holding registers as they were.

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <stdexcept>

#include <spdlog/spdlog.h>

#include "drivers/plc/modbus_server.h"

namespace {

using ici::PlcCommandResult;
using ici::PlcResult;
using Reply = ici::ModbusRequestHandler::Reply;

void check(bool ok) {
  if (!ok) __builtin_trap();
}

uint16_t be16(const uint8_t *p) { return static_cast<uint16_t>((p[0] << 8) | p[1]); }

// A daemon in miniature: idle → scanning (start) → idle (stop, abort), fault cleared by reset; the mode
// byte makes some calls refuse or throw.
class FakePlc : public ici::PlcHandler {
public:
  explicit FakePlc(uint8_t mode) : mode_(mode) {}

  PlcCommandResult start(uint32_t partId, uint16_t) override {
    if (mode_ & 1) throw std::runtime_error("start failed");
    if (state_ != 0) return PlcCommandResult::rejected(PlcResult::WrongState, "not idle");
    state_ = 1;
    partId_ = partId;
    return PlcCommandResult::accepted();
  }
  PlcCommandResult stop() override { return finish(); }
  PlcCommandResult abort() override { return finish(); }
  PlcCommandResult reset() override {
    if (mode_ & 2) return PlcCommandResult::rejected(PlcResult::Unavailable);
    state_ = 0;
    return PlcCommandResult::accepted();
  }
  ici::PlcSnapshot snapshot() override {
    if (mode_ & 4) throw std::runtime_error("snapshot failed");
    ici::PlcSnapshot s;
    s.state = state_;
    s.partId = partId_;
    s.framesAcquired = ~uint64_t{0};
    return s;
  }
  bool recipeExists(uint16_t recipe) override {
    if (mode_ & 8) throw std::runtime_error("recipe lookup failed");
    return recipe < 4;
  }

private:
  PlcCommandResult finish() {
    if (state_ != 1) return PlcCommandResult::rejected(PlcResult::WrongState, "not scanning");
    state_ = (mode_ & 16) ? 3 : 0;
    return PlcCommandResult::accepted();
  }

  uint8_t mode_;
  int state_ = 0;
  uint32_t partId_ = 0;
};

std::array<uint16_t, 4> holdingOf(ici::ModbusRequestHandler &h) {
  static constexpr uint8_t kRead[] = {0, 1, 0, 0, 0, 6, 1, 3, 0, 0, 0, 4};
  Reply reply;
  const size_t n = h.handle(kRead, reply);
  check(n == 7 + 2 + 8);
  std::array<uint16_t, 4> out{};
  for (size_t i = 0; i < 4; ++i) out[i] = be16(&reply[9 + 2 * i]);
  return out;
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  static const bool quiet = [] {
    spdlog::set_level(spdlog::level::off); // refused writes are logged; a fuzzer makes millions
    return true;
  }();
  (void)quiet;
  if (size < 1) return 0;
  FakePlc plc(data[0]);
  ici::ModbusRequestCounters counters;
  ici::ModbusRequestHandler handler(plc, counters, "");
  std::span<const uint8_t> stream(data + 1, size - 1);

  while (stream.size() >= ici::ModbusRequestHandler::kMbapBytes) {
    // As the server frames a stream: the length field says where the request ends (or the stream does).
    const size_t want = 6 + size_t{be16(stream.data() + 4)};
    const auto request = stream.first(std::min(want, stream.size()));
    stream = stream.subspan(request.size());

    const bool framed = request.size() >= 8 && request.size() == want && be16(request.data() + 2) == 0 &&
                        request.size() <= ici::ModbusRequestHandler::kMaxAduBytes;
    const uint8_t function = request.size() >= 8 ? request[7] : 0;
    const bool isWrite = framed && (function == 6 || function == 16);
    const auto before = isWrite ? holdingOf(handler) : std::array<uint16_t, 4>{};

    Reply reply;
    reply.fill(0xA5);
    const size_t n = handler.handle(request, reply);
    check((n > 0) == framed);
    if (n == 0) continue;
    check(n >= 9 && n <= reply.size());
    check(reply[0] == request[0] && reply[1] == request[1] && be16(&reply[2]) == 0 && reply[6] == request[6]);
    check(be16(&reply[4]) == n - 6);
    const bool isException = reply[7] == (function | 0x80) && n == 9;
    check(isException || reply[7] == function);
    if (isException) {
      check(reply[8] >= 1 && reply[8] <= 4);
      if (isWrite) check(holdingOf(handler) == before);
    }
  }
  return 0;
}
