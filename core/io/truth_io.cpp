#include "core/io/truth_io.h"

#include <fstream>
#include <sstream>

#include "core/io/io_util.h"
#include "core/io/result_io.h"
#include "core/io/scan_io.h"

namespace ici {

using io_detail::formatYamlDouble;
using io_detail::YamlFields;
using io_detail::yamlQuote;

namespace {

std::string formatRect(const RectMm &r) {
  // Appends rather than `"[" + std::string`: GCC 12 -O3 raises a false -Wrestrict on the latter.
  std::string s = "[";
  for (size_t i = 0; i < r.size(); ++i) {
    if (i)
      s += ", ";
    s += formatYamlDouble(r[i]);
  }
  s += "]";
  return s;
}

RectMm parseRect(const YamlFields &f, const YAML::Node &n, const std::string &field) {
  const auto v = f.getDoubles(n, field, 4);
  return {v[0], v[1], v[2], v[3]};
}

} // namespace

std::string formatTruthYaml(const Truth &t) {
  std::ostringstream o;
  o << "grid: {origin_mm: [" << formatYamlDouble(t.grid.x0Mm) << ", " << formatYamlDouble(t.grid.y0Mm)
    << "], pitch_mm: " << formatYamlDouble(t.grid.pitchMm) << ", size: [" << t.grid.width << ", " << t.grid.height
    << "]}\n";
  o << "scene: " << yamlQuote(t.scene) << "\n";
  o << "height_range_mm: [" << formatYamlDouble(t.heightMinMm) << ", " << formatYamlDouble(t.heightMaxMm) << "]\n";
  if (!t.steps.empty()) {
    o << "steps:\n";
    for (const auto &s : t.steps) {
      o << "  - {name: " << yamlQuote(s.name) << ", depth_mm: " << formatYamlDouble(s.depthMm)
        << ", floor_mm: " << formatRect(s.floorMm) << ", reference_mm: [";
      for (size_t i = 0; i < s.referenceMm.size(); ++i)
        o << (i ? ", " : "") << formatRect(s.referenceMm[i]);
      o << "]}\n";
    }
  }
  return o.str();
}

Truth parseTruthYaml(const std::string &text, const std::string &fileName) {
  const YAML::Node root = io_detail::loadYaml(text, fileName);
  const YamlFields f(fileName);
  if (!root.IsMap())
    f.fail(root, "truth.yaml", "document is not a mapping (expected grid/scene/height_range_mm)");
  f.checkNoDuplicates(root);
  Truth t;
  t.grid = io_detail::parseGridBlock(f, root, 1, kMaxGridSide);
  if (const YAML::Node s = root["scene"]; s.IsDefined() && !s.IsNull())
    t.scene = f.getString(s, "scene");
  const YAML::Node range = f.require(root, "height_range_mm", "height_range_mm");
  const auto r = f.getDoubles(range, "height_range_mm", 2);
  if (r[0] > r[1])
    f.fail(range, "height_range_mm", "min > max (expected [min, max])");
  t.heightMinMm = r[0];
  t.heightMaxMm = r[1];
  if (const YAML::Node steps = root["steps"]; steps.IsDefined() && !steps.IsNull()) {
    if (!steps.IsSequence())
      f.fail(steps, "steps", "not a list (expected a list of {name, depth_mm, ...})");
    for (size_t i = 0; i < steps.size(); ++i) {
      const std::string field = "steps[" + std::to_string(i) + "]";
      const YAML::Node s = steps[i];
      f.requireMap(s, field);
      f.checkKeys(s, field, {"name", "depth_mm", "floor_mm", "reference_mm"});
      TruthStep st;
      st.name = f.getString(f.require(s, "name", field + ".name"), field + ".name");
      st.depthMm = f.getDouble(f.require(s, "depth_mm", field + ".depth_mm"), field + ".depth_mm");
      st.floorMm = parseRect(f, f.require(s, "floor_mm", field + ".floor_mm"), field + ".floor_mm");
      const YAML::Node refs = f.require(s, "reference_mm", field + ".reference_mm");
      if (!refs.IsSequence() || refs.size() == 0)
        f.fail(refs, field + ".reference_mm", "not a non-empty list of rectangles (expected [[x0,y0,x1,y1], ...])");
      for (size_t k = 0; k < refs.size(); ++k)
        st.referenceMm.push_back(parseRect(f, refs[k], field + ".reference_mm[" + std::to_string(k) + "]"));
      t.steps.push_back(st);
    }
  }
  return t;
}

void writeTruth(const std::filesystem::path &truthDir, const Truth &t) {
  if (t.height.type() != CV_32FC1 || t.height.cols != t.grid.width || t.height.rows != t.grid.height)
    throw std::invalid_argument("writeTruth: height must be CV_32FC1 of the grid's size");
  if (!(t.grid.pitchMm > 0.0) || !(t.heightMinMm <= t.heightMaxMm))
    throw std::invalid_argument("writeTruth: grid pitch must be > 0 and height range ordered");
  std::filesystem::create_directories(truthDir);
  std::filesystem::remove(truthDir / "truth.yaml");
  writeImageAtomic(truthDir / "height.tiff", t.height);
  writeFileAtomic(truthDir / "truth.yaml", formatTruthYaml(t));
}

Truth readTruth(const std::filesystem::path &truthDir) {
  const auto yamlPath = truthDir / "truth.yaml";
  std::error_code ec;
  if (!std::filesystem::is_regular_file(yamlPath, ec))
    throw FormatError(yamlPath.string() + ": file: missing (expected the scan's ground truth, written by ici-sim)");
  if (std::filesystem::file_size(yamlPath) > kMaxScanYamlBytes)
    throw FormatError(yamlPath.string() + ": file: too large");
  std::ifstream in(yamlPath, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  Truth t = parseTruthYaml(ss.str(), yamlPath.string());
  const auto hPath = truthDir / "height.tiff";
  t.height = readImage(hPath);
  if (t.height.type() != CV_32FC1 || t.height.cols != t.grid.width || t.height.rows != t.grid.height)
    throw FormatError(hPath.string() + ": image: " + std::to_string(t.height.cols) + "x" +
                      std::to_string(t.height.rows) + " type " + std::to_string(t.height.type()) + " (expected " +
                      std::to_string(t.grid.width) + "x" + std::to_string(t.grid.height) +
                      " float32, the grid of truth.yaml)");
  return t;
}

} // namespace ici
