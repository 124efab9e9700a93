// ici-eval: scores a result directory against the scan's ground truth and a StereoSGBM baseline.
// Usage: see kUsage and docs/eval.md.

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "core/io/scan_io.h"
#include "tools/eval/eval.h"

namespace {

constexpr const char *kUsage =
    "usage: ici-eval SCAN RESULT [options]\n"
    "       ici-eval --repeat SCAN_A RESULT_A SCAN_B RESULT_B [options]\n"
    "options:\n"
    "  --tol-mm X               bad-pixel tolerance (default: 0.25 px disparity at a baseline of H/3)\n"
    "  --json FILE              also write every number as JSON to FILE\n"
    "  --cells-out FILE         write the reliability table's cells, one 'confidence,within' line each\n"
    "                           (within: 1 when |error| <= tolerance; the confidence fit reads them)\n"
    "  --no-sgbm                skip the StereoSGBM baseline\n"
    "  --sgbm-stride N          use every N-th frame of each light as an SGBM reference (default 1)\n"
    "  --threads N              SGBM worker threads (default: all cores)\n"
    "  --height-range-mm A B    SGBM disparity range from these heights instead of the truth's\n";

[[noreturn]] void usage(const std::string &why) {
  std::cerr << "ici-eval: " << why << "\n" << kUsage;
  std::exit(2);
}

double toDouble(const std::string &opt, const std::string &s) {
  try {
    size_t n = 0;
    const double v = std::stod(s, &n);
    if (n == s.size())
      return v;
  } catch (const std::exception &) {
  }
  usage(opt + ": '" + s + "' is not a number");
}

} // namespace

int main(int argc, char **argv) {
  std::vector<std::string> pos;
  ici::eval::EvalOptions opts;
  std::string jsonPath, cellsPath;
  bool repeat = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc)
        usage(a + " needs a value");
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--repeat") {
      repeat = true;
    } else if (a == "--tol-mm") {
      opts.tolMm = toDouble(a, value());
    } else if (a == "--json") {
      jsonPath = value();
    } else if (a == "--cells-out") {
      cellsPath = value();
    } else if (a == "--no-sgbm") {
      opts.sgbm = false;
    } else if (a == "--sgbm-stride") {
      opts.sgbmStride = static_cast<int>(toDouble(a, value()));
      if (opts.sgbmStride < 1)
        usage("--sgbm-stride must be >= 1");
    } else if (a == "--threads") {
      opts.threads = static_cast<int>(toDouble(a, value()));
    } else if (a == "--height-range-mm") {
      const double lo = toDouble(a, value());
      const double hi = toDouble(a, value());
      if (!(lo <= hi))
        usage("--height-range-mm: min > max");
      opts.heightRangeMm = std::make_pair(lo, hi);
    } else if (a.size() > 1 && a[0] == '-') {
      usage("unknown option " + a);
    } else {
      pos.push_back(a);
    }
  }
  if (pos.size() != (repeat ? 4u : 2u))
    usage(repeat ? "--repeat needs 4 paths" : "needs SCAN and RESULT");
  try {
    std::string json;
    if (repeat) {
      const auto rep = ici::eval::evaluateRepeat(pos[0], pos[1], pos[2], pos[3], opts);
      std::cout << ici::eval::formatTable(rep);
      json = ici::eval::toJson(rep);
    } else {
      const auto rep = ici::eval::evaluate(pos[0], pos[1], opts);
      std::cout << ici::eval::formatTable(rep);
      json = ici::eval::toJson(rep);
      if (!cellsPath.empty()) {
        std::string cells = "confidence,within\n";
        for (const auto &[c, ok] : rep.ours.reliabilityCells) cells += fmt::format("{:.6g},{}\n", c, ok ? 1 : 0);
        ici::writeFileAtomic(cellsPath, cells);
      }
    }
    if (!jsonPath.empty())
      ici::writeFileAtomic(jsonPath, json);
  } catch (const std::exception &e) {
    std::cerr << "ici-eval: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
