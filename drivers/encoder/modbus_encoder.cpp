#include "drivers/encoder/modbus_encoder.h"

#include <pthread.h>
#include <modbus.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>

#include "core/clock.h"

namespace ici {


ModbusEncoder::ModbusEncoder(EncoderConfig config, size_t ringCapacity)
    : config_(std::move(config)), endpoint_(config_.host + ":" + std::to_string(config_.port)), ring_(ringCapacity),
      staleNs_(int64_t{config_.staleMs} * 1'000'000) {}

ModbusEncoder::~ModbusEncoder() { stop(); }

void ModbusEncoder::start() {
  if (running_.exchange(true)) return;
  thread_ = std::thread([this] {
    pthread_setname_np(pthread_self(), "ici-encoder"); // shown by top -H, ps -L
    pollLoop();
  });
}

void ModbusEncoder::stop() {
  running_.store(false);
  if (thread_.joinable()) thread_.join();
  connected_.store(false);
}

void ModbusEncoder::fail(const std::string &what) {
  errors_.fetch_add(1, std::memory_order_relaxed);
  const std::lock_guard lock(errorMutex_);
  lastError_ = what;
  lastErrorNs_.store(monotonicNs(), std::memory_order_relaxed);
}

void ModbusEncoder::pollLoop() {
  modbus_t *ctx = modbus_new_tcp_pi(config_.host.c_str(), std::to_string(config_.port).c_str());
  if (ctx == nullptr) {
    fail(std::string("cannot create a Modbus context: ") + modbus_strerror(errno));
    return;
  }
  modbus_set_slave(ctx, config_.unit);
  // An answer later than stale_ms is of no use to a frame; a longer wait would only delay the reconnect.
  const int timeoutMs = std::max(config_.staleMs, 10);
  modbus_set_response_timeout(ctx, static_cast<uint32_t>(timeoutMs / 1000),
                              static_cast<uint32_t>((timeoutMs % 1000) * 1000));
  const bool input = config_.table == "input";
  const double mmPerCount = static_cast<double>(config_.sign) / config_.countsPerMm;
  const auto periodNs = static_cast<int64_t>(1e9 / config_.pollHz);
  const int64_t maxRoundTripNs = int64_t{config_.maxRoundTripUs} * 1000;
  CounterUnwrapper unwrap;
  bool everConnected = false;
  int64_t next = monotonicNs();

  while (running_.load(std::memory_order_relaxed)) {
    if (!connected_.load(std::memory_order_relaxed)) {
      if (modbus_connect(ctx) != 0) {
        fail("connect: " + std::string(modbus_strerror(errno)));
        sleepUntilNs(monotonicNs() + int64_t{kReconnectMs} * 1'000'000);
        continue;
      }
      if (everConnected) reconnects_.fetch_add(1, std::memory_order_relaxed);
      everConnected = true;
      connected_.store(true, std::memory_order_release);
      next = monotonicNs();
    }
    uint16_t regs[2] = {0, 0};
    const int64_t t0 = monotonicNs();
    const int rc = input ? modbus_read_input_registers(ctx, config_.address, 2, regs)
                         : modbus_read_registers(ctx, config_.address, 2, regs);
    const int64_t t1 = monotonicNs();
    if (rc != 2) {
      const int err = errno;
      fail(std::string(input ? "read input registers: " : "read holding registers: ") +
           (rc < 0 ? modbus_strerror(err) : "short answer"));
      // After a timeout a late answer could be taken for the next request's: start afresh.
      modbus_close(ctx);
      connected_.store(false, std::memory_order_release);
      continue;
    }
    const uint32_t raw = (static_cast<uint32_t>(regs[0]) << 16) | regs[1];
    const int64_t counts = unwrap.update(raw); // unwrapped even when discarded: the next step stays short
    if (t1 - t0 <= maxRoundTripNs) ring_.push(t0 + (t1 - t0) / 2, static_cast<double>(counts) * mmPerCount);
    else discarded_.fetch_add(1, std::memory_order_relaxed);
    const double rttUs = static_cast<double>(t1 - t0) * 1e-3;
    if (rttUs > roundTripUsMax_.load(std::memory_order_relaxed))
      roundTripUsMax_.store(rttUs, std::memory_order_relaxed);

    next += periodNs;
    const int64_t now = monotonicNs();
    if (next < now - periodNs) next = now; // fell behind (slow peer): do not burst to catch up
    sleepUntilNs(next);
  }
  modbus_close(ctx);
  modbus_free(ctx);
}

std::optional<double> ModbusEncoder::positionAt(int64_t monoNs) const {
  return ring_.positionAt(monoNs, staleNs_, std::min(kMaxExtrapolateNs, staleNs_));
}

bool ModbusEncoder::fresh() const {
  const auto s = ring_.newest();
  return s && monotonicNs() - s->monoNs <= staleNs_;
}

EncoderHealth ModbusEncoder::health() const {
  EncoderHealth h;
  h.connected = connected_.load(std::memory_order_acquire);
  h.samples = ring_.count();
  h.errors = errors_.load(std::memory_order_relaxed);
  h.reconnects = reconnects_.load(std::memory_order_relaxed);
  h.discarded = discarded_.load(std::memory_order_relaxed);
  h.roundTripUsMax = roundTripUsMax_.load(std::memory_order_relaxed);
  if (const auto s = ring_.newest()) {
    h.ageMs = (monotonicNs() - s->monoNs) / 1'000'000;
    h.positionMm = s->positionMm;
    h.stale = monotonicNs() - s->monoNs > staleNs_;
  }
  const std::lock_guard lock(errorMutex_);
  h.lastError = lastError_;
  return h;
}

std::string ModbusEncoder::status() const {
  const EncoderHealth h = health();
  std::string s = "encoder " + endpoint_ + ": ";
  if (h.samples == 0) {
    s += h.connected ? "connected, no sample yet" : "not connected";
  } else if (h.stale) {
    s += (h.connected ? "no answer for " : "lost, no answer for ") + std::to_string(h.ageMs) + " ms";
  } else {
    char buf[96];
    std::snprintf(buf, sizeof buf, "ok, %llu samples, %.3f mm", static_cast<unsigned long long>(h.samples),
                  h.positionMm);
    return s + buf;
  }
  // Only a failure since the newest sample explains the present state; an older one was recovered from.
  const auto newest = ring_.newest();
  if (!h.lastError.empty() && (!newest || lastErrorNs_.load(std::memory_order_relaxed) > newest->monoNs))
    s += " (" + h.lastError + ")";
  return s;
}

} // namespace ici
