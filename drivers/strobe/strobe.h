#pragma once
// The strobe interface (DESIGN §4.1): the lights fire in a fixed sequence over the camera's frame
// counter. Every backend (gpiod, sim) has the same lifecycle (the Device one, drivers/device.h)
//
//   open() → arm(sequence) → select(n) / fire(n)… → disarm() → close()     (open() again after an error)
//
// select(n) drives the light-select lines for frame counter n between exposures: the line of the
// previous selection falls, light(n)'s rises, then settle_us passes before the exposure may start.
// fire(n, us) is a host-timed pulse (rise, hold, fall) for rigs where the host itself fires the light.
// One pulse per call, on exactly one line: the light follows the counter passed in, never the order
// of calls. Steady state (select/fire) allocates, locks and throws nothing; a failed line write is
// counted and kept in health().
// Thread-bound: one thread (the acquisition thread) drives a Strobe; health() may be called from any.

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>

#include "drivers/device.h"
#include "drivers/strobe/strobe_sequence.h"

namespace ici {

// A strobe that cannot be opened or configured ("/dev/gpiochip0: no such GPIO chip").
class StrobeError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

struct StrobeHealth {
  bool configured = false;
  bool armed = false;
  uint64_t pulses = 0;       // select() and fire() calls that drove a line
  uint64_t errors = 0;       // failed line writes
  int64_t lastCounter = -1;  // frame counter of the last pulse
  std::string lastError;
};

class Strobe : public Device {
public:
  Strobe(int lightCount, int settleUs) : lightCount_(lightCount), settleUs_(settleUs) {}

  // Opens the lines, all off. Throws StrobeError.
  void open() final;
  // Takes the sequence (its lights must be < lightCount). Throws StrobeError when not configured or
  // when the sequence names a light without a line.
  void arm(const StrobeSequence &sequence);
  // False (and counted) when not armed or a line write failed.
  bool select(int64_t frameCounter);
  bool fire(int64_t frameCounter, int pulseUs);
  // All lines off; the sequence is forgotten. Safe to call at any time.
  void disarm();
  // Releases the lines (after disarm()).
  void close() final;

  [[nodiscard]] StrobeHealth health() const;
  [[nodiscard]] DeviceHealth deviceHealth() const override;
  [[nodiscard]] int lightCount() const { return lightCount_; }
  [[nodiscard]] virtual std::string name() const = 0;

protected:
  virtual void openLines() = 0;  // throws StrobeError
  virtual void closeLines() = 0; // never throws
  // Drives one light's line (true = lit, whatever the polarity). False on failure, with the reason in
  // *why (a static string: the steady state builds no text).
  virtual bool setLine(int light, bool on, int64_t frameCounter, const char **why) = 0;

private:
  bool drive(int light, bool on, int64_t frameCounter);
  void noteError(const char *why);

  int lightCount_;
  int settleUs_;
  std::optional<StrobeSequence> sequence_;
  int litLight_ = -1; // the line currently up, -1 none

  std::atomic<bool> configured_{false}, armed_{false};
  std::atomic<uint64_t> pulses_{0}, errors_{0};
  std::atomic<int64_t> lastCounter_{-1};
  std::atomic<const char *> lastError_{nullptr}; // static strings only
  mutable std::mutex errorMutex_;                // configure-time errors (built text)
  std::string configureError_;
};

} // namespace ici
