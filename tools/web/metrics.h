#pragma once
// Prometheus text exposition (format 0.0.4) for ici-web's /metrics: a cumulative histogram and the
// line writers, plus the counters the HTTP side keeps itself. Histogram is thread-compatible (its
// owner's lock guards it); WebCounters are atomics, bumped from any HTTP thread.

#include <atomic>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace ici::web {

// `# HELP` and `# TYPE` lines of one metric family.
void metricFamily(std::string &out, std::string_view name, std::string_view type, std::string_view help);
// One sample: name{labels} value. labels is already `key="value",...` (labelText) or empty.
void metricSample(std::string &out, std::string_view name, std::string_view labels, double value);
// key="value" with the value escaped as the format asks (backslash, double quote, line feed).
std::string labelText(std::string_view key, std::string_view value);

class Histogram {
public:
  explicit Histogram(std::vector<double> upperBounds); // ascending; +Inf is implied
  void observe(double v);
  // The _bucket, _sum and _count samples (the family lines are the caller's).
  void write(std::string &out, std::string_view name, std::string_view labels) const;
  [[nodiscard]] uint64_t count() const { return count_; }

private:
  std::vector<double> bounds_;
  std::vector<uint64_t> counts_; // per bucket, not cumulative; the last is +Inf
  double sum_ = 0.0;
  uint64_t count_ = 0;
};

struct WebCounters {
  std::atomic<uint64_t> streamsOpen{0};    // live event streams now
  std::atomic<uint64_t> streamsServed{0};  // accepted since start
  std::atomic<uint64_t> streamsRefused{0}; // answered 503: max_clients streams were open
  std::atomic<uint64_t> streamsDropped{0}; // ended because a write failed or passed the deadline
  std::atomic<uint64_t> requests{0};       // HTTP requests answered
};

} // namespace ici::web
