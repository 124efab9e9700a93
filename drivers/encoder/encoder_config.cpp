#include "drivers/encoder/encoder_config.h"

#include <cmath>

namespace ici {

void declareEncoderConfig(config::Schema &s, EncoderConfig *c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  s.text(k + "host", &c->host, {}, "IPv4 address or host name of the stage controller (Modbus TCP server)");
  s.integer(k + "port", &c->port, 1, 65535, "Modbus TCP port of the stage controller");
  s.integer(k + "unit", &c->unit, 0, 247, "Modbus unit (slave) id of the position register");
  s.text(k + "table", &c->table, {"holding", "input"}, "register table holding the position");
  s.integer(k + "address", &c->address, 0, 65534,
            "0-based address of the position: int32 counts in two registers, high word first");
  s.number(k + "counts_per_mm", &c->countsPerMm, 1e-6, 1e9, "encoder counts per mm of stage travel");
  s.number(k + "poll_hz", &c->pollHz, 500, 20000, "position requests per second");
  s.integer(k + "sign", &c->sign, -1, 1,
            "+1 or -1: the direction of increasing counts relative to transport +v (DESIGN §1)");
  s.integer(k + "stale_ms", &c->staleMs, 1, 10000,
            "no fresh sample for this long = encoder stale (a fault, or the fallback)");
  s.integer(k + "max_round_trip_us", &c->maxRoundTripUs, 100, 1000000,
            "discard a sample whose request/response took longer: its time stamp (the midpoint) is uncertain by "
            "half the round trip; discarded samples are counted");
  s.text(k + "fallback", &c->fallback, {"fault", "nominal"},
         "a stale encoder during a scan: `fault` fails the scan; `nominal` goes on at transport.speed_mm_s "
         "(logged and counted)");
}

void validateEncoderConfig(const EncoderConfig &c, const std::string &prefix) {
  const std::string k = prefix.empty() ? "" : prefix + ".";
  if (c.sign != 1 && c.sign != -1) throw config::ConfigError(k + "sign: must be +1 or -1 (got 0)");
  if (c.host.empty()) throw config::ConfigError(k + "host: must name the stage controller");
  if (!std::isfinite(c.countsPerMm) || c.countsPerMm <= 0)
    throw config::ConfigError(k + "counts_per_mm: must be positive");
}

} // namespace ici
