#pragma once
// The transport.encoder section of the daemon config (DESIGN §6 fixes host, port, unit, table,
// address, counts_per_mm; the rest is documented in docs/encoder.md). Plain values.

#include <string>

#include "config/schema.h"

namespace ici {

struct EncoderConfig {
  std::string host = "127.0.0.1";
  int port = 502;
  int unit = 1;                   // Modbus unit (slave) id
  std::string table = "holding";  // holding | input
  int address = 0;                // 0-based register of the int32's high word
  double countsPerMm = 1000.0;    // counts per mm of stage travel
  double pollHz = 1000.0;         // requests per second (≥ 500)
  int sign = 1;                   // +1 / -1: counts increasing = content moving toward +v (DESIGN §1)
  int staleMs = 50;               // no fresh sample for this long = fault
  int maxRoundTripUs = 2000;      // a sample whose request took longer is discarded (its time is uncertain)
  std::string fallback = "fault"; // fault | nominal: what the daemon does with a stale encoder
};

// Declares every key under `prefix` (the daemon passes "transport.encoder"), bound to cfg; the
// defaults are cfg's current values.
void declareEncoderConfig(config::Schema &schema, EncoderConfig *cfg,
                          const std::string &prefix = "transport.encoder");

// Checks the schema cannot express. Throws config::ConfigError naming the key.
void validateEncoderConfig(const EncoderConfig &cfg, const std::string &prefix = "transport.encoder");

} // namespace ici
