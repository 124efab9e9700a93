#pragma once
// Helpers shared by the readers and writers of core/io (not part of the public API).

#include <charconv>
#include <cmath>
#include <initializer_list>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "core/geometry.h"
#include "core/io/scan_io.h"

namespace ici::io_detail {

// Shortest text that parses back to exactly the same double (std::to_chars round-trip guarantee).
inline std::string formatDouble(double value) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, value);
  return std::string(buf, r.ptr);
}

// A number as it must stand in YAML so that every reader takes it as a number: PyYAML (YAML 1.1) reads
// a float only with a '.' (7e-04 is a string there), so a mantissa without one gets ".0" (7.0e-04).
// Whole numbers stay as they are (5, an int to every reader). Takes formatDouble's shortest text or
// any other decimal text.
inline std::string yamlNumber(std::string text) {
  const size_t e = text.find_first_of("eE");
  if (e != std::string::npos && text.find('.') == std::string::npos) text.insert(e, ".0");
  return text;
}
inline std::string formatYamlDouble(double value) { return yamlNumber(formatDouble(value)); }

// Parses the whole of `text` as a number; false when anything is left over or it does not fit.
template <typename T> bool parseWhole(std::string_view text, T &out) {
  if (text.empty())
    return false;
  const auto r = std::from_chars(text.data(), text.data() + text.size(), out);
  return r.ec == std::errc() && r.ptr == text.data() + text.size();
}

// Builds "FILE:LINE: FIELD: problem" from a yaml-cpp mark (0-based line; -1 when unknown).
inline FormatError yamlError(const std::string &file, const YAML::Mark &mark, const std::string &field,
                             const std::string &problem) {
  std::string where = file;
  if (mark.line >= 0)
    where += ":" + std::to_string(mark.line + 1);
  return FormatError(where + ": " + field + ": " + problem);
}

// Scalar readers with the field path in every error. `parent` is used for the line of a missing key.
class YamlFields {
public:
  explicit YamlFields(std::string file) : file_(std::move(file)) {}

  [[nodiscard]] const std::string &file() const { return file_; }

  [[noreturn]] void fail(const YAML::Node &at, const std::string &field, const std::string &problem) const {
    throw yamlError(file_, at.Mark(), field, problem);
  }

  // A mapping entry that must exist.
  YAML::Node require(const YAML::Node &map, const std::string &key, const std::string &field) const {
    YAML::Node n = map[key];
    if (!n.IsDefined())
      fail(map, field, "missing (required)");
    return n;
  }

  // Rejects keys not in `allowed` and duplicate keys (yaml-cpp silently keeps the first of a duplicate).
  void checkKeys(const YAML::Node &map, const std::string &section,
                 std::initializer_list<std::string_view> allowed) const {
    std::vector<std::string> seen;
    for (const auto &kv : map) {
      const std::string key = kv.first.Scalar();
      bool known = false;
      for (auto a : allowed)
        known = known || key == a;
      const std::string field = section.empty() ? key : section + "." + key;
      if (!known) {
        std::string list;
        for (auto a : allowed)
          list += (list.empty() ? "" : ", ") + std::string(a);
        fail(kv.first, field, "unknown key (expected one of: " + list + ")");
      }
      for (const auto &s : seen)
        if (s == key)
          fail(kv.first, field, "duplicate key");
      seen.push_back(key);
    }
  }

  // Rejects duplicate keys only (for mappings whose unknown keys are allowed).
  void checkNoDuplicates(const YAML::Node &map) const {
    std::vector<std::string> seen;
    for (const auto &kv : map) {
      const std::string key = kv.first.Scalar();
      for (const auto &s : seen)
        if (s == key)
          fail(kv.first, key, "duplicate key");
      seen.push_back(key);
    }
  }

  void requireMap(const YAML::Node &n, const std::string &field) const {
    if (!n.IsMap())
      fail(n, field, "not a mapping (expected {key: value, ...})");
  }

  double getDouble(const YAML::Node &n, const std::string &field) const {
    if (!n.IsScalar())
      fail(n, field, "not a number (expected a finite number)");
    double v = 0.0;
    std::string s = n.Scalar();
    if (!s.empty() && s.front() == '+')
      s.erase(0, 1);
    if (!parseWhole(s, v) || !std::isfinite(v))
      fail(n, field, "'" + n.Scalar() + "' is not a finite number (expected a finite number)");
    return v;
  }

  long long getInt(const YAML::Node &n, const std::string &field) const {
    if (!n.IsScalar())
      fail(n, field, "not an integer (expected an integer)");
    long long v = 0;
    std::string s = n.Scalar();
    if (!s.empty() && s.front() == '+')
      s.erase(0, 1);
    if (!parseWhole(s, v))
      fail(n, field, "'" + n.Scalar() + "' is not an integer (expected an integer)");
    return v;
  }

  long long getIntIn(const YAML::Node &n, const std::string &field, long long lo, long long hi) const {
    const long long v = getInt(n, field);
    if (v < lo || v > hi)
      fail(n, field,
           std::to_string(v) + " out of range (expected " + std::to_string(lo) + ".." + std::to_string(hi) + ")");
    return v;
  }

  std::string getString(const YAML::Node &n, const std::string &field) const {
    if (!n.IsScalar())
      fail(n, field, "not a string (expected a scalar)");
    return n.Scalar();
  }

  // A sequence of exactly `count` finite numbers.
  std::vector<double> getDoubles(const YAML::Node &n, const std::string &field, size_t count) const {
    if (!n.IsSequence() || n.size() != count)
      fail(n, field,
           "not a list of " + std::to_string(count) + " numbers (expected [" +
               std::string(count == 2 ? "a, b" : "a, b, c") + "])");
    std::vector<double> out;
    for (size_t i = 0; i < count; ++i)
      out.push_back(getDouble(n[i], field + "[" + std::to_string(i) + "]"));
    return out;
  }

private:
  std::string file_;
};

// Parses the `grid: {origin_mm: [X0, Y0], pitch_mm: q, size: [w, h]}` block shared by result.yaml and
// truth.yaml (DESIGN §3). Sides must lie in [minSide, maxSide].
inline Grid parseGridBlock(const YamlFields &f, const YAML::Node &root, int minSide, int maxSide) {
  const YAML::Node grid = f.require(root, "grid", "grid");
  f.requireMap(grid, "grid");
  f.checkKeys(grid, "grid", {"origin_mm", "pitch_mm", "size"});
  Grid g;
  const auto origin = f.getDoubles(f.require(grid, "origin_mm", "grid.origin_mm"), "grid.origin_mm", 2);
  g.x0Mm = origin[0];
  g.y0Mm = origin[1];
  const YAML::Node pitch = f.require(grid, "pitch_mm", "grid.pitch_mm");
  g.pitchMm = f.getDouble(pitch, "grid.pitch_mm");
  if (!(g.pitchMm > 0.0)) f.fail(pitch, "grid.pitch_mm", formatDouble(g.pitchMm) + " (expected > 0)");
  const YAML::Node size = f.require(grid, "size", "grid.size");
  if (!size.IsSequence() || size.size() != 2) f.fail(size, "grid.size", "not [w, h] (expected [width, height])");
  g.width = static_cast<int>(f.getIntIn(size[0], "grid.size[0]", minSide, maxSide));
  g.height = static_cast<int>(f.getIntIn(size[1], "grid.size[1]", minSide, maxSide));
  return g;
}

// Parses YAML text, turning a syntax error into a FormatError with file and line.
inline YAML::Node loadYaml(const std::string &text, const std::string &file) {
  try {
    return YAML::Load(text);
  } catch (const YAML::ParserException &e) {
    throw yamlError(file, e.mark, "yaml", e.msg + " (expected valid YAML)");
  }
}

// Light names become file names (lights/height_<name>.tiff), so they are kept to a safe alphabet.
inline bool validLightName(const std::string &name) {
  if (name.empty() || name.size() > 64 || name.front() == '.')
    return false;
  for (char c : name) {
    const bool ok =
        (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-' || c == '.';
    if (!ok)
      return false;
  }
  return true;
}

// A double-quoted YAML string, so any text survives a round trip.
inline std::string yamlQuote(std::string_view s) {
  std::string out = "\"";
  for (char c : s) {
    const auto u = static_cast<unsigned char>(c);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (u < 0x20) {
      static const char *kHex = "0123456789abcdef";
      out += "\\x";
      out += kHex[u >> 4];
      out += kHex[u & 15];
    } else {
      out += c;
    }
  }
  return out + "\"";
}

} // namespace ici::io_detail
