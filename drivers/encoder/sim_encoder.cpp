#include "drivers/encoder/sim_encoder.h"

#include <algorithm>
#include <cstdio>

#include "drivers/encoder/modbus_encoder.h"
#include "core/clock.h"

namespace ici {


SimEncoder::SimEncoder(Profile profile, double pollHz, int staleMs, size_t ringCapacity)
    : profile_(std::move(profile)), pollHz_(pollHz), staleNs_(int64_t{staleMs} * 1'000'000), ring_(ringCapacity) {}

SimEncoder::~SimEncoder() { stop(); }

void SimEncoder::start() {
  if (running_.exchange(true)) return;
  startNs_.store(monotonicNs(), std::memory_order_release);
  thread_ = std::thread([this] { sampleLoop(); });
}

void SimEncoder::stop() {
  running_.store(false);
  if (thread_.joinable()) thread_.join();
}

void SimEncoder::sampleLoop() {
  const auto periodNs = static_cast<int64_t>(1e9 / pollHz_);
  const int64_t t0 = startNs_.load(std::memory_order_acquire);
  int64_t next = t0;
  while (running_.load(std::memory_order_relaxed)) {
    if (answering_.load(std::memory_order_relaxed)) {
      const int64_t now = monotonicNs();
      ring_.push(now, profile_(static_cast<double>(now - t0) * 1e-9));
    }
    next += periodNs;
    const int64_t now = monotonicNs();
    if (next < now - periodNs) next = now;
    sleepUntilNs(next);
  }
}

std::optional<double> SimEncoder::positionAt(int64_t monoNs) const {
  return ring_.positionAt(monoNs, staleNs_, std::min(ModbusEncoder::kMaxExtrapolateNs, staleNs_));
}

bool SimEncoder::fresh() const {
  const auto s = ring_.newest();
  return s && monotonicNs() - s->monoNs <= staleNs_;
}

EncoderHealth SimEncoder::health() const {
  EncoderHealth h;
  h.connected = running_.load(std::memory_order_relaxed) && answering_.load(std::memory_order_relaxed);
  h.samples = ring_.count();
  if (const auto s = ring_.newest()) {
    h.ageMs = (monotonicNs() - s->monoNs) / 1'000'000;
    h.positionMm = s->positionMm;
    h.stale = monotonicNs() - s->monoNs > staleNs_;
  }
  if (!answering_.load(std::memory_order_relaxed)) h.lastError = "simulated outage";
  return h;
}

std::string SimEncoder::status() const {
  const EncoderHealth h = health();
  if (h.samples == 0) return "encoder sim: no sample yet";
  if (h.stale) return "encoder sim: no answer for " + std::to_string(h.ageMs) + " ms";
  char buf[96];
  std::snprintf(buf, sizeof buf, "encoder sim: ok, %llu samples, %.3f mm", static_cast<unsigned long long>(h.samples),
                h.positionMm);
  return buf;
}

} // namespace ici
