// libFuzzer target: the config loaders on arbitrary text (docs/fuzzing.md).
//
// The input is one YAML document, loaded as a daemon config (icid --config) and as a reconstruction
// config (ici-recon --config); its lines are also applied as --set overrides (key=value) to the
// embedded default. Bad input must end in config::ConfigError, whose message names the key; any other
// exception escapes and aborts, and so does a sanitizer report: both are findings.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "config/recon_config.h"
#include "config/schema.h"
#include "daemon/daemon_config.h"

namespace {

constexpr size_t kMaxOverrides = 16;

std::vector<std::string> lines(const std::string &text) {
  std::vector<std::string> out;
  size_t pos = 0;
  while (pos < text.size() && out.size() < kMaxOverrides) {
    size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    out.push_back(text.substr(pos, end - pos));
    pos = end + 1;
  }
  return out;
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  const std::string text(reinterpret_cast<const char *>(data), size);
  try {
    (void)ici::parseDaemonConfig(text, "fuzz.yaml");
  } catch (const ici::config::ConfigError &) {
  }
  try {
    ici::ReconParams params;
    ici::config::Schema schema;
    ici::config::declareRecon(schema, &params);
    schema.load(ici::config::parseYaml(text, "fuzz.yaml"), "fuzz.yaml");
    ici::config::validateRecon(params);
  } catch (const ici::config::ConfigError &) {
  }
  if (text.find('=') == std::string::npos) return 0; // no override: spare the embedded config's parse
  try {
    (void)ici::parseDaemonConfig(ici::embeddedConfig(), "icid.yaml (embedded)", lines(text));
  } catch (const ici::config::ConfigError &) {
  }
  return 0;
}
