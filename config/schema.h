#pragma once
// A typed schema for YAML configuration: every key the program accepts is declared once with its type,
// range, default and documentation; loading rejects unknown keys, wrong types and out-of-range values
// with FILE:LINE and the key, and the same declarations generate the config reference (docs/).
// Thread-bound; a Schema binds to one target object for the duration of a load.

#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <yaml-cpp/yaml.h>

namespace ici::config {

class ConfigError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

class Schema {
public:
  struct Field {
    std::string key;  // dotted path, e.g. "match.search_px"
    std::string type; // human-readable type for the reference
    std::string defaultText;
    std::string doc;
    std::function<void(const YAML::Node &, const std::string &where)> apply;
    // A list of mappings (list()): loads the sequence itself, naming each entry key[i]; apply is unset.
    std::function<void(const YAML::Node &, const std::string &fileName, const std::string &key)> applyList;
    std::vector<Field> items; // the keys of one entry, for the reference only (never applied)
  };

  void number(const std::string &key, double *target, double min, double max, const std::string &doc);
  void number(const std::string &key, float *target, double min, double max, const std::string &doc);
  void integer(const std::string &key, int *target, int min, int max, const std::string &doc);
  // An integer in [min, max], or `word` (stored as wordValue, outside the range).
  void integerOr(const std::string &key, int *target, int min, int max, const std::string &word, int wordValue,
                 const std::string &doc);
  void boolean(const std::string &key, bool *target, const std::string &doc);
  void text(const std::string &key, std::string *target, const std::vector<std::string> &allowed,
            const std::string &doc);
  void numbers(const std::string &key, std::vector<double> *target, double min, double max, size_t minCount,
               size_t maxCount, const std::string &doc);
  void integers(const std::string &key, std::vector<int> *target, int min, int max, size_t minCount,
                size_t maxCount, const std::string &doc);
  // A list of strings (each a scalar), at most maxCount of them.
  void texts(const std::string &key, std::vector<std::string> *target, size_t maxCount, const std::string &doc);
  // null or [min, max] with min < max.
  void optionalRange(const std::string &key, std::optional<std::pair<double, double>> *target,
                     const std::string &doc);
  // null or a number in [min, max].
  void optionalNumber(const std::string &key, std::optional<double> *target, double min, double max,
                      const std::string &doc);

  // A list of at most maxCount mappings, each loaded by an item schema that declareItem(schema, &entry)
  // builds with keys relative to the entry ("name", "region_mm"); an entry starts from T{}'s values.
  // null or [] = no entries. Errors name the entry: "FILE:LINE: recipes[2].height_min_mm: problem". The
  // reference lists the entry's keys as `recipes[].name`. Cross-field checks are the caller's (validate).
  template <class T>
  void list(const std::string &key, std::vector<T> *target, size_t maxCount,
            std::function<void(Schema &, T *)> declareItem, const std::string &doc) {
    T example{};
    Schema item;
    declareItem(item, &example);
    addList(key, maxCount, doc, item.fields_,
            [target, declareItem](const YAML::Node &seq, const std::string &fileName, const std::string &at) {
              std::vector<T> out(seq.size());
              for (size_t i = 0; i < seq.size(); ++i) {
                Schema s;
                declareItem(s, &out[i]);
                s.loadEntry(seq[i], fileName, at + "[" + std::to_string(i) + "]");
              }
              *target = std::move(out);
            });
  }

  // Applies a parsed document: unknown keys, wrong types, out-of-range values throw ConfigError
  // "FILE:LINE: KEY: problem (expected ...)".
  void load(const YAML::Node &root, const std::string &fileName) const;

  // Markdown table of every key: key | type | default | meaning.
  [[nodiscard]] std::string reference() const;
  [[nodiscard]] const std::vector<Field> &fields() const { return fields_; }

private:
  using ListLoader = std::function<void(const YAML::Node &, const std::string &, const std::string &)>;
  void addList(const std::string &key, size_t maxCount, const std::string &doc, std::vector<Field> items,
               ListLoader load);
  // Loads one list entry (a mapping) whose keys are reported as `display`.KEY.
  void loadEntry(const YAML::Node &node, const std::string &fileName, const std::string &display) const;
  void walk(const YAML::Node &node, const std::string &prefix, const std::string &fileName,
            const std::string &display = {}) const;
  std::vector<Field> fields_;
};

// Parses YAML text (errors name the file and line).
YAML::Node parseYaml(const std::string &text, const std::string &fileName);
YAML::Node loadYamlFile(const std::string &path);

// Applies "a.b.c=value" overrides (value parsed as YAML) to a document, creating maps as needed.
// Throws ConfigError naming the override when it is malformed.
void applyOverrides(YAML::Node &root, const std::vector<std::string> &overrides);

} // namespace ici::config
