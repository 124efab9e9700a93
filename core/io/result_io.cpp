#include "core/io/result_io.h"

#include <algorithm>
#include <fstream>
#include <future>
#include <optional>
#include <set>
#include <sstream>
#include <system_error>
#include <utility>
#include <vector>

#include "core/io/file_batch.h"
#include "core/io/io_util.h"
#include "core/io/preview.h"
#include "core/io/scan_io.h"

namespace ici {

using io_detail::formatYamlDouble;
using io_detail::YamlFields;
using io_detail::yamlQuote;

namespace {

constexpr std::string_view kResultFormat = "ici-result/1";

void checkRaster(const cv::Mat &m, int type, const Grid &g, const std::string &what) {
  if (m.type() != type || m.cols != g.width || m.rows != g.height)
    throw std::invalid_argument("writeResult: " + what + " is " + std::to_string(m.cols) + "x" +
                                std::to_string(m.rows) + " type " + std::to_string(m.type()) + ", expected " +
                                std::to_string(g.width) + "x" + std::to_string(g.height) + " type " +
                                std::to_string(type) + " (the grid)");
}

// The text of a finite decimal number as YAML must write it (io_detail::yamlNumber), or nothing.
std::optional<std::string> yamlNumberText(std::string_view v) {
  double d = 0.0;
  std::string_view s = v;
  if (!s.empty() && s.front() == '-')
    s.remove_prefix(1);
  if (io_detail::parseWhole(s, d) && std::isfinite(d) && !s.empty() && s.front() >= '0' && s.front() <= '9')
    return io_detail::yamlNumber(std::string(v));
  return std::nullopt;
}

// True for the texts a summary number has when it is not finite ("nan", "inf", "-inf", as fmt writes them).
bool nonFiniteNumberText(std::string_view v) {
  if (!v.empty() && (v.front() == '-' || v.front() == '+')) v.remove_prefix(1);
  return v == "nan" || v == "inf";
}

// A summary value is written as a plain YAML number when it is one (with a '.' where it has an exponent,
// so that PyYAML reads a float), as null when it is a number that is not finite (height_min_mm of a result
// without a height: every reader gets "no such number", as from scan.json), as a flow sequence of numbers
// when it is a bracketed list of them ("[1, 2, 4, 8]"), else as a quoted string.
std::string summaryValue(const std::string &v) {
  if (auto n = yamlNumberText(v)) return *n;
  if (nonFiniteNumberText(v)) return "null";
  const auto items = summaryListItems(v);
  if (!items || items->empty()) return yamlQuote(v);
  std::string out = "[";
  for (const std::string_view item : *items) {
    const auto n = yamlNumberText(item);
    if (!n) return yamlQuote(v);
    out += (out.size() > 1 ? ", " : "") + *n;
  }
  return out + "]";
}

std::string formatResultYaml(const Result &r) {
  std::ostringstream o;
  const Grid &g = r.grid;
  o << "format: " << kResultFormat << "\n";
  o << "status: " << r.status << "\n";
  o << "failure: " << yamlQuote(r.failure) << "\n";
  o << "grid: {origin_mm: [" << formatYamlDouble(g.x0Mm) << ", " << formatYamlDouble(g.y0Mm)
    << "], pitch_mm: " << formatYamlDouble(g.pitchMm) << ", size: [" << g.width << ", " << g.height << "]}\n";
  o << "lights: [";
  for (size_t i = 0; i < r.lights.size(); ++i)
    o << (i ? ", " : "") << yamlQuote(r.lights[i].name);
  o << "]\n";
  o << "normals: " << (r.normals.empty() ? "false" : "true") << "\n";
  if (r.summary.empty()) {
    o << "summary: {}\n";
  } else {
    o << "summary:\n";
    for (const auto &[k, v] : r.summary)
      o << "  " << yamlQuote(k) << ": " << summaryValue(v) << "\n";
  }
  return o.str();
}

cv::Mat readRaster(const std::filesystem::path &path, int type, const Grid &g) {
  cv::Mat m = readImage(path);
  if (m.type() != type || m.cols != g.width || m.rows != g.height)
    throw FormatError(path.string() + ": image: " + std::to_string(m.cols) + "x" + std::to_string(m.rows) + " type " +
                      std::to_string(m.type()) + " (expected " + std::to_string(g.width) + "x" +
                      std::to_string(g.height) + " type " + std::to_string(type) + ", the grid of result.yaml)");
  return m;
}

// Encodes and writes the rasters into two batches, each made durable together (one round of fsyncs), and
// commits both. A whole scan's result (hundreds of MB, at the end of a scan, when the pipeline's other
// stages are idle) is shared between this thread and a helper, each raster (largest first) to the one with
// fewer bytes so far; a tile's (a few MB, while the scan still runs) stays on this thread, as does
// everything when no thread can be started.
void writeRasters(const std::vector<std::pair<std::filesystem::path, const cv::Mat *>> &rasters) {
  constexpr size_t kParallelBytes = size_t{32} << 20;
  auto bytesOf = [&](size_t i) { return rasters[i].second->total() * rasters[i].second->elemSize(); };
  std::vector<size_t> order(rasters.size()), helperShare, mineShare;
  size_t total = 0;
  for (size_t i = 0; i < rasters.size(); ++i) {
    order[i] = i;
    total += bytesOf(i);
  }
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return bytesOf(a) > bytesOf(b); });
  size_t mineBytes = 0, helperBytes = 0;
  for (const size_t i : order) {
    const bool toMine = total < kParallelBytes || mineBytes <= helperBytes;
    (toMine ? mineShare : helperShare).push_back(i);
    (toMine ? mineBytes : helperBytes) += bytesOf(i);
  }
  FileBatch mine, helper;
  auto write = [&](FileBatch &batch, const std::vector<size_t> &share) {
    for (const size_t i : share) batch.addImage(rasters[i].first, *rasters[i].second);
  };
  std::future<void> other;
  if (!helperShare.empty()) {
    try {
      other = std::async(std::launch::async, [&] { write(helper, helperShare); });
    } catch (const std::system_error &) { // no thread: all of it here
      mineShare.insert(mineShare.end(), helperShare.begin(), helperShare.end());
      helperShare.clear();
    }
  }
  try {
    write(mine, mineShare);
  } catch (...) {
    if (other.valid()) other.wait(); // it uses this frame's batches; its own error, if any, goes with it
    throw;
  }
  if (other.valid()) other.get();
  mine.commit();
  helper.commit();
}

} // namespace

void writeResult(const std::filesystem::path &out, const Result &result) { writeResult(out, result, PreviewOptions{}); }

void writeResult(const std::filesystem::path &out, const Result &result, const PreviewOptions &preview) {
  const Grid &g = result.grid;
  if (result.status != "ok" && result.status != "failed")
    throw std::invalid_argument("writeResult: status '" + result.status + "' (expected ok or failed)");
  if (!(g.pitchMm > 0.0) || !std::isfinite(g.pitchMm) || !std::isfinite(g.x0Mm) || !std::isfinite(g.y0Mm))
    throw std::invalid_argument("writeResult: grid pitch must be > 0 and the origin finite");
  if (g.width < 0 || g.height < 0 || g.width > kMaxGridSide || g.height > kMaxGridSide)
    throw std::invalid_argument("writeResult: grid size out of range");
  const bool ok = result.status == "ok";
  if (ok || !result.height.empty())
    checkRaster(result.height, CV_32FC1, g, "height");
  if (ok || !result.confidence.empty())
    checkRaster(result.confidence, CV_32FC1, g, "confidence");
  if (!result.texture.empty())
    checkRaster(result.texture, CV_8UC1, g, "texture");
  if (!result.normals.empty())
    checkRaster(result.normals, CV_32FC3, g, "normals");
  std::set<std::string> names;
  for (const auto &l : result.lights) {
    if (!io_detail::validLightName(l.name) || !names.insert(l.name).second)
      throw std::invalid_argument("writeResult: light name '" + l.name + "' invalid or duplicate");
    checkRaster(l.height, CV_32FC1, g, "lights/height_" + l.name);
    checkRaster(l.confidence, CV_32FC1, g, "lights/confidence_" + l.name);
  }

  std::filesystem::create_directories(out);
  // result.yaml marks a complete directory: take it away first so a reader never pairs it with
  // half-rewritten rasters, and remove what an earlier result left that this one does not have.
  std::filesystem::remove(out / "result.yaml");
  // The rasters, each made durable before it gets its final name (writeRasters).
  std::vector<std::pair<std::filesystem::path, const cv::Mat *>> rasters;
  auto writeOrRemove = [&](const std::filesystem::path &p, const cv::Mat &m) {
    if (m.empty())
      std::filesystem::remove(p);
    else
      rasters.emplace_back(p, &m);
  };
  writeOrRemove(out / "height.tiff", result.height);
  writeOrRemove(out / "confidence.tiff", result.confidence);
  writeOrRemove(out / "texture.png", result.texture);
  writeOrRemove(out / "normals.tiff", result.normals);
  const auto lightsDir = out / "lights";
  if (std::filesystem::is_directory(lightsDir)) {
    for (const auto &e : std::filesystem::directory_iterator(lightsDir)) {
      const std::string f = e.path().filename().string();
      bool keep = false;
      for (const auto &n : names)
        keep = keep || f == "height_" + n + ".tiff" || f == "confidence_" + n + ".tiff";
      const bool ours =
          (f.rfind("height_", 0) == 0 || f.rfind("confidence_", 0) == 0) && e.path().extension() == ".tiff";
      if (ours && !keep)
        std::filesystem::remove(e.path());
    }
  }
  if (!result.lights.empty())
    std::filesystem::create_directories(lightsDir);
  for (const auto &l : result.lights) {
    rasters.emplace_back(lightsDir / ("height_" + l.name + ".tiff"), &l.height);
    rasters.emplace_back(lightsDir / ("confidence_" + l.name + ".tiff"), &l.confidence);
  }
  writeRasters(rasters);
  // The preview is drawn from what was just written; a result without a height (a failed scan) has none.
  if (result.height.empty() || g.width == 0 || g.height == 0)
    std::filesystem::remove(out / "preview.png");
  else
    writePreview(out / "preview.png", result, preview);
  writeFileAtomic(out / "result.yaml", formatResultYaml(result));
}

Result parseResultYaml(const std::string &text, const std::string &fileName) {
  const YAML::Node root = io_detail::loadYaml(text, fileName);
  const YamlFields f(fileName);
  if (!root.IsMap())
    f.fail(root, "result.yaml", "document is not a mapping (expected grid/status/summary)");
  f.checkNoDuplicates(root);
  Result r;
  if (const YAML::Node fmt = root["format"]; fmt.IsDefined()) {
    if (f.getString(fmt, "format") != kResultFormat)
      f.fail(fmt, "format", "'" + fmt.Scalar() + "' (expected " + std::string(kResultFormat) + ")");
  }
  if (const YAML::Node st = root["status"]; st.IsDefined()) {
    r.status = f.getString(st, "status");
    if (r.status != "ok" && r.status != "failed")
      f.fail(st, "status", "'" + r.status + "' (expected ok or failed)");
  }
  if (const YAML::Node fl = root["failure"]; fl.IsDefined() && !fl.IsNull())
    r.failure = f.getString(fl, "failure");

  r.grid = io_detail::parseGridBlock(f, root, 0, kMaxGridSide);

  if (const YAML::Node lights = root["lights"]; lights.IsDefined() && !lights.IsNull()) {
    if (!lights.IsSequence() || lights.size() > static_cast<size_t>(kMaxLights))
      f.fail(lights, "lights", "not a list of up to " + std::to_string(kMaxLights) + " names (expected [C1, ...])");
    for (size_t i = 0; i < lights.size(); ++i) {
      const std::string field = "lights[" + std::to_string(i) + "]";
      LightPlanes lp;
      lp.name = f.getString(lights[i], field);
      if (!io_detail::validLightName(lp.name))
        f.fail(lights[i], field, "'" + lp.name + "' (expected a light name of A-Z a-z 0-9 _ - .)");
      r.lights.push_back(lp);
    }
  }
  if (const YAML::Node s = root["summary"]; s.IsDefined() && !s.IsNull()) {
    f.requireMap(s, "summary");
    for (const auto &kv : s) {
      const std::string key = kv.first.Scalar();
      if (kv.second.IsSequence()) { // a list of numbers: kept as its text, "[1, 2, 4, 8]"
        std::string list = "[";
        for (size_t i = 0; i < kv.second.size(); ++i)
          list += (i ? ", " : "") + f.getString(kv.second[i], "summary." + key + "[" + std::to_string(i) + "]");
        r.summary[key] = list + "]";
      } else if (kv.second.IsNull()) { // a number that was not finite (see summaryValue)
        r.summary[key] = "nan";
      } else {
        r.summary[key] = f.getString(kv.second, "summary." + key);
      }
    }
  }
  return r;
}

Result readResult(const std::filesystem::path &dir) {
  const auto yamlPath = dir / "result.yaml";
  std::error_code ec;
  if (!std::filesystem::is_regular_file(yamlPath, ec))
    throw FormatError(yamlPath.string() + ": file: missing (expected a complete result directory)");
  std::string text;
  {
    if (std::filesystem::file_size(yamlPath) > kMaxScanYamlBytes)
      throw FormatError(yamlPath.string() + ": file: too large");
    std::ifstream in(yamlPath, std::ios::binary);
    std::ostringstream ss;
    ss << in.rdbuf();
    text = ss.str();
  }
  Result r = parseResultYaml(text, yamlPath.string());
  const Grid &g = r.grid;
  const bool ok = r.status == "ok";
  auto optional = [&](const std::filesystem::path &p, int type, bool required) -> cv::Mat {
    if (!required && !std::filesystem::exists(p))
      return {};
    return readRaster(p, type, g);
  };
  r.height = optional(dir / "height.tiff", CV_32FC1, ok);
  r.confidence = optional(dir / "confidence.tiff", CV_32FC1, ok);
  r.texture = optional(dir / "texture.png", CV_8UC1, false);
  r.normals = optional(dir / "normals.tiff", CV_32FC3, false);
  for (auto &lp : r.lights) {
    lp.height = readRaster(dir / "lights" / ("height_" + lp.name + ".tiff"), CV_32FC1, g);
    lp.confidence = readRaster(dir / "lights" / ("confidence_" + lp.name + ".tiff"), CV_32FC1, g);
  }
  return r;
}

} // namespace ici
