// ici-export RESULT OUT.ply|OUT.pcd|OUT.csv [--min-confidence C]
// A result directory (DESIGN §3) as a point cloud in the object grid's coordinates (core/io/cloud_export.h).

#include <charconv>
#include <cmath>
#include <exception>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "core/io/cloud_export.h"
#include "core/io/result_io.h"
#include "core/io/scan_io.h"

namespace {

constexpr const char *kUsage = R"(usage: ici-export RESULT OUT.ply|OUT.pcd|OUT.csv [--min-confidence C] [--quiet]

Writes the result directory RESULT as a point cloud, in the format of OUT's extension:
  .ply  binary little-endian PLY, one vertex per exported cell
  .pcd  organized PCD (WIDTH x HEIGHT = the grid), binary, NaN where a cell is not exported
  .csv  a header line, then one line per exported cell
Fields: x y z (mm), confidence, intensity (the texture, if the result has one), nx ny nz (if it has
normals). x = X0 + col*pitch, y = Y0 + row*pitch (the object grid of result.yaml), z = height (mm, +
toward the camera). A cell is exported when its height is known and its confidence >= C (> 0 always).

  --min-confidence C   leave out cells with confidence below C (0..1, default 0)
  --quiet              print nothing on success

A failed or incomplete result is refused (exit 1) and no OUT is written. docs/formats.md, Point clouds.
)";

bool parseConfidence(const std::string &text, double &out) {
  const auto r = std::from_chars(text.data(), text.data() + text.size(), out);
  return r.ec == std::errc() && r.ptr == text.data() + text.size() && out >= 0.0 && out <= 1.0;
}

} // namespace

int main(int argc, char **argv) {
  std::vector<std::string> positional;
  ici::CloudOptions options;
  bool quiet = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--min-confidence") {
      if (i + 1 >= argc) {
        std::cerr << "ici-export: --min-confidence needs a value (0..1)\n";
        return 2;
      }
      const std::string v = argv[++i];
      if (!parseConfidence(v, options.minConfidence)) {
        std::cerr << "ici-export: --min-confidence '" << v << "' (expected a number in 0..1)\n";
        return 2;
      }
    } else if (a == "--quiet") {
      quiet = true;
    } else if (a.size() > 1 && a[0] == '-') {
      std::cerr << "ici-export: unknown option '" << a << "'\n" << kUsage;
      return 2;
    } else {
      positional.push_back(a);
    }
  }
  if (positional.size() != 2) {
    std::cerr << "ici-export: expected RESULT and OUT\n" << kUsage;
    return 2;
  }
  const std::filesystem::path resultDir = positional[0], outFile = positional[1];
  const auto format = ici::cloudFormatOf(outFile);
  if (!format) {
    std::cerr << "ici-export: " << outFile.string() << ": unknown extension '" << outFile.extension().string()
              << "' (expected .ply, .pcd or .csv)\n";
    return 2;
  }
  ici::Result result;
  try {
    result = ici::readResult(resultDir);
  } catch (const std::exception &e) {
    std::cerr << "ici-export: " << resultDir.string() << " is not a complete result: " << e.what() << "\n";
    return 1;
  }
  if (result.status != "ok") {
    std::cerr << "ici-export: " << resultDir.string() << ": the result's status is " << result.status
              << (result.failure.empty() ? std::string() : " (" + result.failure + ")")
              << ": nothing to export, no file written\n";
    return 1;
  }
  try {
    const size_t n = ici::exportCloud(outFile, result, options);
    if (!quiet)
      std::cout << outFile.string() << ": " << n << " points (" << ici::cloudFormatName(*format) << ", of "
                << result.grid.width << "x" << result.grid.height << " cells)\n";
  } catch (const std::exception &e) {
    std::cerr << "ici-export: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
