#include "drivers/strobe/strobe.h"

#include <time.h>

#include "core/clock.h"

namespace ici {

void Strobe::open() {
  if (configured_.load()) return;
  try {
    openLines();
  } catch (const StrobeError &e) {
    const std::lock_guard lock(errorMutex_);
    configureError_ = e.what();
    errors_.fetch_add(1, std::memory_order_relaxed);
    throw;
  }
  configured_.store(true);
  for (int l = 0; l < lightCount_; ++l) drive(l, false, -1);
  litLight_ = -1;
}

void Strobe::arm(const StrobeSequence &sequence) {
  if (!configured_.load()) throw StrobeError(name() + ": arm before configure");
  for (int i = 0; i < sequence.period(); ++i) {
    const int light = sequence.lights().pattern()[static_cast<size_t>(i)];
    if (light < 0 || light >= lightCount_)
      throw StrobeError(name() + ": the sequence fires light " + std::to_string(light) + " but only " +
                        std::to_string(lightCount_) + " lines are configured");
  }
  sequence_.emplace(sequence);
  armed_.store(true);
}

bool Strobe::drive(int light, bool on, int64_t frameCounter) {
  const char *why = nullptr;
  if (setLine(light, on, frameCounter, &why)) return true;
  noteError(why != nullptr ? why : "line write failed");
  return false;
}

void Strobe::noteError(const char *why) {
  errors_.fetch_add(1, std::memory_order_relaxed);
  lastError_.store(why, std::memory_order_relaxed);
}

bool Strobe::select(int64_t frameCounter) {
  if (!armed_.load(std::memory_order_relaxed)) {
    noteError("select while not armed");
    return false;
  }
  const int light = sequence_->lightFor(frameCounter);
  bool ok = true;
  // Every frame gets its own pulse, also when the same light follows itself: the controller sees an
  // edge per frame, and a line left high cannot be mistaken for a selection.
  if (litLight_ >= 0) ok = drive(litLight_, false, frameCounter) && ok;
  litLight_ = -1;
  if (!drive(light, true, frameCounter)) return false;
  litLight_ = light;
  pulses_.fetch_add(1, std::memory_order_relaxed);
  lastCounter_.store(frameCounter, std::memory_order_relaxed);
  if (settleUs_ > 0) sleepForNs(int64_t{settleUs_} * 1000);
  return ok;
}

bool Strobe::fire(int64_t frameCounter, int pulseUs) {
  if (!armed_.load(std::memory_order_relaxed)) {
    noteError("fire while not armed");
    return false;
  }
  if (litLight_ >= 0 && !drive(litLight_, false, frameCounter)) return false;
  litLight_ = -1;
  const int light = sequence_->lightFor(frameCounter);
  if (!drive(light, true, frameCounter)) return false;
  sleepForNs(int64_t{pulseUs} * 1000);
  const bool ok = drive(light, false, frameCounter);
  pulses_.fetch_add(1, std::memory_order_relaxed);
  lastCounter_.store(frameCounter, std::memory_order_relaxed);
  return ok;
}

void Strobe::disarm() {
  if (configured_.load() && litLight_ >= 0) drive(litLight_, false, lastCounter_.load());
  litLight_ = -1;
  armed_.store(false);
  sequence_.reset();
}

void Strobe::close() {
  disarm();
  if (configured_.exchange(false)) closeLines();
}

DeviceHealth Strobe::deviceHealth() const {
  const StrobeHealth h = health();
  DeviceHealth d;
  d.ok = h.configured && h.errors == 0;
  d.summary = name() + ": " + (h.configured ? (h.armed ? "armed" : "open") : "closed") + ", " +
              std::to_string(h.pulses) + " pulses, " + std::to_string(h.errors) + " errors" +
              (h.lastError.empty() ? "" : " (last: " + h.lastError + ")");
  return d;
}

StrobeHealth Strobe::health() const {
  StrobeHealth h;
  h.configured = configured_.load();
  h.armed = armed_.load();
  h.pulses = pulses_.load(std::memory_order_relaxed);
  h.errors = errors_.load(std::memory_order_relaxed);
  h.lastCounter = lastCounter_.load(std::memory_order_relaxed);
  if (const char *e = lastError_.load(std::memory_order_relaxed)) h.lastError = e;
  const std::lock_guard lock(errorMutex_);
  if (h.lastError.empty()) h.lastError = configureError_;
  return h;
}

} // namespace ici
