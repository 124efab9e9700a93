#pragma once
// The reconstruction config (YAML): schema, loader and reference. Keys are documented in
// docs/recon-config.md, which a test checks against this schema.

#include <optional>
#include <string>
#include <vector>

#include "config/schema.h"
#include "core/recon_params.h"

namespace ici::config {

// Declares every reconstruction key under `prefix` ("" for a stand-alone recon config, "recon" inside
// the daemon config), bound to `params`.
void declareRecon(Schema &schema, ReconParams *params, const std::string &prefix = "");

// Loads the defaults, then the file (if any), then the --set overrides. Throws ConfigError.
ReconParams loadReconConfig(const std::optional<std::string> &path, const std::vector<std::string> &overrides);

// Cross-field checks that a schema cannot express (window sides odd, baselines ascending...).
void validateRecon(const ReconParams &params);

} // namespace ici::config
