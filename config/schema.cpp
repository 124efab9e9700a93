#include "config/schema.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

namespace ici::config {
namespace {

std::string where(const std::string &file, const YAML::Node &node, const std::string &key) {
  const YAML::Mark m = node.Mark();
  std::ostringstream s;
  s << file;
  if (m.line >= 0) s << ":" << (m.line + 1);
  s << ": " << key;
  return s.str();
}

[[noreturn]] void fail(const std::string &at, const std::string &problem) { throw ConfigError(at + ": " + problem); }

double asNumber(const YAML::Node &n, const std::string &at) {
  if (!n.IsScalar()) fail(at, "expected a number");
  try {
    const double v = n.as<double>();
    if (!std::isfinite(v)) fail(at, "expected a finite number, got '" + n.Scalar() + "'");
    return v;
  } catch (const YAML::Exception &) {
    fail(at, "expected a number, got '" + n.Scalar() + "'");
  }
}

long long asInteger(const YAML::Node &n, const std::string &at) {
  if (!n.IsScalar()) fail(at, "expected an integer");
  try {
    return n.as<long long>();
  } catch (const YAML::Exception &) {
    fail(at, "expected an integer, got '" + n.Scalar() + "'");
  }
}

std::string fmtNum(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

template <class T> std::string listText(const std::vector<T> &v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + fmtNum(static_cast<double>(v[i]));
  return s + "]";
}

} // namespace

namespace {

// A bounded number bound to a double or a float target.
template <class T>
Schema::Field numberField(const std::string &key, T *target, double min, double max, const std::string &doc) {
  return {key, "number in [" + fmtNum(min) + ", " + fmtNum(max) + "]", fmtNum(*target), doc,
          [=](const YAML::Node &n, const std::string &at) {
            const double v = asNumber(n, at);
            if (v < min || v > max)
              fail(at, "value " + n.Scalar() + " out of range (expected " + fmtNum(min) + " .. " + fmtNum(max) + ")");
            *target = static_cast<T>(v);
          }};
}

} // namespace

void Schema::number(const std::string &key, double *target, double min, double max, const std::string &doc) {
  fields_.push_back(numberField(key, target, min, max, doc));
}

void Schema::number(const std::string &key, float *target, double min, double max, const std::string &doc) {
  fields_.push_back(numberField(key, target, min, max, doc));
}

void Schema::integer(const std::string &key, int *target, int min, int max, const std::string &doc) {
  fields_.push_back({key, "integer in [" + std::to_string(min) + ", " + std::to_string(max) + "]",
                     std::to_string(*target), doc, [=](const YAML::Node &n, const std::string &at) {
                       const long long v = asInteger(n, at);
                       if (v < min || v > max)
                         fail(at, "value " + n.Scalar() + " out of range (expected " + std::to_string(min) +
                                      " .. " + std::to_string(max) + ")");
                       *target = static_cast<int>(v);
                     }});
}

void Schema::integerOr(const std::string &key, int *target, int min, int max, const std::string &word, int wordValue,
                       const std::string &doc) {
  const std::string def = *target == wordValue ? "`" + word + "`" : std::to_string(*target);
  fields_.push_back({key, "integer in [" + std::to_string(min) + ", " + std::to_string(max) + "] or `" + word + "`",
                     def, doc, [=](const YAML::Node &n, const std::string &at) {
                       if (n.IsScalar() && n.Scalar() == word) {
                         *target = wordValue;
                         return;
                       }
                       if (!n.IsScalar()) fail(at, "expected an integer or '" + word + "'");
                       long long v = 0;
                       try {
                         v = n.as<long long>();
                       } catch (const YAML::Exception &) {
                         fail(at, "expected an integer or '" + word + "', got '" + n.Scalar() + "'");
                       }
                       if (v < min || v > max)
                         fail(at, "value " + n.Scalar() + " out of range (expected " + std::to_string(min) +
                                      " .. " + std::to_string(max) + ", or " + word + ")");
                       *target = static_cast<int>(v);
                     }});
}

void Schema::boolean(const std::string &key, bool *target, const std::string &doc) {
  fields_.push_back({key, "boolean", *target ? "true" : "false", doc,
                     [=](const YAML::Node &n, const std::string &at) {
                       if (!n.IsScalar()) fail(at, "expected true or false");
                       try {
                         *target = n.as<bool>();
                       } catch (const YAML::Exception &) {
                         fail(at, "expected true or false, got '" + n.Scalar() + "'");
                       }
                     }});
}

void Schema::text(const std::string &key, std::string *target, const std::vector<std::string> &allowed,
                  const std::string &doc) {
  std::string type = "string";
  if (!allowed.empty()) {
    type = "one of";
    for (const auto &a : allowed) type += " `" + a + "`";
  }
  fields_.push_back({key, type, "`" + *target + "`", doc, [=](const YAML::Node &n, const std::string &at) {
                       if (!n.IsScalar()) fail(at, "expected a string");
                       const std::string v = n.Scalar();
                       if (!allowed.empty() && std::find(allowed.begin(), allowed.end(), v) == allowed.end()) {
                         std::string exp;
                         for (const auto &a : allowed) exp += (exp.empty() ? "" : ", ") + a;
                         fail(at, "'" + v + "' is not allowed (expected one of " + exp + ")");
                       }
                       *target = v;
                     }});
}

void Schema::numbers(const std::string &key, std::vector<double> *target, double min, double max, size_t minCount,
                     size_t maxCount, const std::string &doc) {
  fields_.push_back({key,
                     "list of " + std::to_string(minCount) + ".." + std::to_string(maxCount) + " numbers in [" +
                         fmtNum(min) + ", " + fmtNum(max) + "]",
                     listText(*target), doc, [=](const YAML::Node &n, const std::string &at) {
                       if (!n.IsSequence()) fail(at, "expected a list of numbers");
                       if (n.size() < minCount || n.size() > maxCount)
                         fail(at, "expected " + std::to_string(minCount) + " to " + std::to_string(maxCount) +
                                      " entries, got " + std::to_string(n.size()));
                       std::vector<double> out;
                       for (const auto &e : n) {
                         const double v = asNumber(e, at);
                         if (v < min || v > max)
                           fail(at, "entry " + e.Scalar() + " out of range (expected " + fmtNum(min) + " .. " +
                                        fmtNum(max) + ")");
                         out.push_back(v);
                       }
                       *target = out;
                     }});
}

void Schema::integers(const std::string &key, std::vector<int> *target, int min, int max, size_t minCount,
                      size_t maxCount, const std::string &doc) {
  fields_.push_back({key,
                     "list of " + std::to_string(minCount) + ".." + std::to_string(maxCount) + " integers in [" +
                         std::to_string(min) + ", " + std::to_string(max) + "]",
                     listText(*target), doc, [=](const YAML::Node &n, const std::string &at) {
                       if (!n.IsSequence()) fail(at, "expected a list of integers");
                       if (n.size() < minCount || n.size() > maxCount)
                         fail(at, "expected " + std::to_string(minCount) + " to " + std::to_string(maxCount) +
                                      " entries, got " + std::to_string(n.size()));
                       std::vector<int> out;
                       for (const auto &e : n) {
                         const long long v = asInteger(e, at);
                         if (v < min || v > max)
                           fail(at, "entry " + e.Scalar() + " out of range (expected " + std::to_string(min) +
                                        " .. " + std::to_string(max) + ")");
                         out.push_back(static_cast<int>(v));
                       }
                       *target = out;
                     }});
}

void Schema::texts(const std::string &key, std::vector<std::string> *target, size_t maxCount,
                   const std::string &doc) {
  std::string def = "[";
  for (size_t i = 0; i < target->size(); ++i) def += (i ? ", " : "") + (*target)[i];
  def += "]";
  fields_.push_back({key, "list of up to " + std::to_string(maxCount) + " strings", def, doc,
                     [=](const YAML::Node &n, const std::string &at) {
                       if (!n.IsSequence()) fail(at, "expected a list of strings");
                       if (n.size() > maxCount)
                         fail(at, "expected at most " + std::to_string(maxCount) + " entries, got " +
                                      std::to_string(n.size()));
                       std::vector<std::string> out;
                       for (const auto &e : n) {
                         if (!e.IsScalar()) fail(at, "expected a list of strings");
                         out.push_back(e.Scalar());
                       }
                       *target = out;
                     }});
}

void Schema::optionalRange(const std::string &key, std::optional<std::pair<double, double>> *target,
                           const std::string &doc) {
  std::string def = target->has_value() ? "[" + fmtNum((*target)->first) + ", " + fmtNum((*target)->second) + "]"
                                        : "null";
  fields_.push_back({key, "null or [min, max]", def, doc, [=](const YAML::Node &n, const std::string &at) {
                       if (n.IsNull()) {
                         target->reset();
                         return;
                       }
                       if (!n.IsSequence() || n.size() != 2) fail(at, "expected null or [min, max]");
                       const double a = asNumber(n[0], at);
                       const double b = asNumber(n[1], at);
                       if (!(a < b)) fail(at, "expected min < max");
                       *target = std::make_pair(a, b);
                     }});
}

void Schema::optionalNumber(const std::string &key, std::optional<double> *target, double min, double max,
                            const std::string &doc) {
  fields_.push_back({key, "null or number in [" + fmtNum(min) + ", " + fmtNum(max) + "]",
                     target->has_value() ? fmtNum(**target) : "null", doc,
                     [=](const YAML::Node &n, const std::string &at) {
                       if (n.IsNull()) {
                         target->reset();
                         return;
                       }
                       const double v = asNumber(n, at);
                       if (v < min || v > max)
                         fail(at, "value " + n.Scalar() + " out of range (expected " + fmtNum(min) + " .. " +
                                      fmtNum(max) + ")");
                       *target = v;
                     }});
}

void Schema::addList(const std::string &key, size_t maxCount, const std::string &doc, std::vector<Field> items,
                     ListLoader load) {
  for (auto &f : items) f.apply = nullptr; // bound to a scratch entry: for the reference only
  Field f{key, "list of up to " + std::to_string(maxCount) + " mappings (keys below)", "[]", doc, nullptr, nullptr,
          std::move(items)};
  f.applyList = [maxCount, load = std::move(load)](const YAML::Node &n, const std::string &fileName,
                                                      const std::string &display) {
    if (n.IsNull()) {
      load(YAML::Node(YAML::NodeType::Sequence), fileName, display);
      return;
    }
    if (!n.IsSequence()) fail(where(fileName, n, display), "expected a list of mappings");
    if (n.size() > maxCount)
      fail(where(fileName, n, display),
           "expected at most " + std::to_string(maxCount) + " entries, got " + std::to_string(n.size()));
    load(n, fileName, display);
  };
  fields_.push_back(std::move(f));
}

void Schema::loadEntry(const YAML::Node &node, const std::string &fileName, const std::string &display) const {
  if (!node.IsMap()) fail(where(fileName, node, display), "expected a mapping of keys");
  walk(node, "", fileName, display);
}

// prefix: the key path inside this schema; display: what errors call the schema's root (a list entry).
void Schema::walk(const YAML::Node &node, const std::string &prefix, const std::string &fileName,
                  const std::string &display) const {
  for (const auto &kv : node) {
    const std::string name = kv.first.Scalar();
    const std::string key = prefix.empty() ? name : prefix + "." + name;
    const std::string shown = display.empty() ? key : display + "." + key;
    const auto field = std::find_if(fields_.begin(), fields_.end(), [&](const Field &f) { return f.key == key; });
    if (field != fields_.end()) {
      if (field->applyList)
        field->applyList(kv.second, fileName, shown);
      else
        field->apply(kv.second, where(fileName, kv.first, shown));
      continue;
    }
    const bool isSection = std::any_of(fields_.begin(), fields_.end(),
                                       [&](const Field &f) { return f.key.rfind(key + ".", 0) == 0; });
    if (!isSection) fail(where(fileName, kv.first, shown), "unknown key");
    if (kv.second.IsNull()) continue;
    if (!kv.second.IsMap()) fail(where(fileName, kv.first, shown), "expected a mapping of keys");
    walk(kv.second, key, fileName, display);
  }
}

void Schema::load(const YAML::Node &root, const std::string &fileName) const {
  if (!root || root.IsNull()) return;
  if (!root.IsMap()) fail(where(fileName, root, "(document)"), "expected a mapping of keys");
  walk(root, "", fileName);
}

std::string Schema::reference() const {
  std::ostringstream s;
  s << "| key | type | default | meaning |\n| --- | --- | --- | --- |\n";
  for (const auto &f : fields_) {
    s << "| `" << f.key << "` | " << f.type << " | " << f.defaultText << " | " << f.doc << " |\n";
    for (const auto &i : f.items)
      s << "| `" << f.key << "[]." << i.key << "` | " << i.type << " | " << i.defaultText << " | " << i.doc << " |\n";
  }
  return s.str();
}

YAML::Node parseYaml(const std::string &text, const std::string &fileName) {
  try {
    return YAML::Load(text);
  } catch (const YAML::ParserException &e) {
    throw ConfigError(fileName + ":" + std::to_string(e.mark.line + 1) + ": YAML syntax error: " + e.msg);
  }
}

YAML::Node loadYamlFile(const std::string &path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot open config file");
  std::stringstream buf;
  buf << in.rdbuf();
  return parseYaml(buf.str(), path);
}

void applyOverrides(YAML::Node &root, const std::vector<std::string> &overrides) {
  if (!root || root.IsNull()) root = YAML::Node(YAML::NodeType::Map);
  for (const auto &o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos || eq == 0) throw ConfigError("--set " + o + ": expected key=value");
    const std::string key = o.substr(0, eq);
    YAML::Node value = parseYaml(o.substr(eq + 1), "--set " + key);
    std::vector<std::string> parts;
    std::stringstream ks(key);
    for (std::string part; std::getline(ks, part, '.');) {
      if (part.empty()) throw ConfigError("--set " + o + ": empty key component");
      parts.push_back(part);
    }
    // yaml-cpp nodes are handles: walk down by re-binding references to child nodes.
    std::vector<YAML::Node> chain{root};
    for (size_t i = 0; i + 1 < parts.size(); ++i) {
      YAML::Node child = chain.back()[parts[i]];
      if (!child.IsMap()) {
        if (child.IsDefined() && !child.IsNull())
          throw ConfigError("--set " + o + ": '" + parts[i] + "' is not a section");
        chain.back()[parts[i]] = YAML::Node(YAML::NodeType::Map);
        child = chain.back()[parts[i]];
      }
      chain.push_back(child);
    }
    chain.back()[parts.back()] = value;
  }
}

} // namespace ici::config
