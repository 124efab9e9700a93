#pragma once
// The result directory of DESIGN §3: writing and reading it (the values are core/result.h's).

#include <filesystem>
#include <string>

#include "core/io/preview.h"
#include "core/result.h"

namespace ici {

// Writes OUT/height.tiff, confidence.tiff, texture.png, normals.tiff (if any), lights/, preview.png (when
// there is a height: core/io/preview.h), result.yaml. result.yaml is written last, so its presence marks a
// complete directory.
void writeResult(const std::filesystem::path &out, const Result &result);
// The same with preview.png drawn with `preview` (stored tiles: smaller panels, core/io/tile_dirs.h).
void writeResult(const std::filesystem::path &out, const Result &result, const PreviewOptions &preview);
// Reads a result directory. Throws FormatError naming the file.
Result readResult(const std::filesystem::path &dir);
// Parses result.yaml text (grid, status, failure, light names, summary; no rasters).
Result parseResultYaml(const std::string &text, const std::string &fileName);

} // namespace ici
