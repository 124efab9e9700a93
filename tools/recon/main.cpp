// ici-recon SCAN OUT [--config F] [--set key=value]...
// Offline reconstruction of an ici-scan/1 directory into a result directory (DESIGN §3).

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "config/recon_config.h"
#include "core/huge_pages.h"
#include "core/io/result_io.h"
#include "core/io/scan_io.h"
#include "core/reconstructor.h"

namespace {

constexpr const char *kUsage = R"(usage: ici-recon SCAN OUT [--config F] [--set key=value]... [--quiet]

Reconstructs the ici-scan/1 directory SCAN into the result directory OUT (height.tiff,
confidence.tiff, texture.png, normals.tiff, lights/, result.yaml).

  --config F        reconstruction config (YAML); keys in docs/recon-config.md
  --set key=value   override one config key (repeatable), e.g. --set tgv.iterations=100
  --quiet           no progress bar
  --print-config-reference   print the config key reference (Markdown) and exit
)";

void progress(size_t done, size_t total, double seconds) {
  constexpr int kWidth = 40;
  const double f = total ? static_cast<double>(done) / static_cast<double>(total) : 1.0;
  const int filled = static_cast<int>(f * kWidth);
  std::fprintf(stderr, "\r[%.*s%*s] %3d%%  %zu/%zu frames  %.1f fps", filled,
               "========================================", kWidth - filled, "", static_cast<int>(f * 100), done, total,
               seconds > 0 ? static_cast<double>(done) / seconds : 0.0);
  std::fflush(stderr);
}

} // namespace

int main(int argc, char **argv) {
  ici::useHugePagesForLargeMats(); // as the daemon: the planes on 2 MiB pages (core/huge_pages.h)
  std::vector<std::string> positional, sets;
  std::optional<std::string> configPath;
  bool quiet = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--print-config-reference") {
      ici::ReconParams p;
      ici::config::Schema s;
      ici::config::declareRecon(s, &p);
      std::cout << s.reference();
      return 0;
    } else if (a == "--config" && i + 1 < argc) {
      configPath = argv[++i];
    } else if (a == "--set" && i + 1 < argc) {
      sets.emplace_back(argv[++i]);
    } else if (a == "--quiet") {
      quiet = true;
    } else if (!a.empty() && a[0] == '-') {
      std::cerr << "ici-recon: unknown option '" << a << "'\n" << kUsage;
      return 2;
    } else {
      positional.push_back(a);
    }
  }
  if (positional.size() != 2) {
    std::cerr << "ici-recon: expected SCAN and OUT\n" << kUsage;
    return 2;
  }
  spdlog::set_level(spdlog::level::warn);
  const std::filesystem::path scanDir = positional[0];
  const std::filesystem::path outDir = positional[1];
  try {
    const ici::ReconParams params = ici::config::loadReconConfig(configPath, sets);
    ici::ScanReader reader(scanDir);
    const ici::ScanPlan plan = ici::planFromFrames(reader.info(), reader.frames());
    ici::Reconstructor recon(reader.info(), plan, params);

    const auto t0 = std::chrono::steady_clock::now();
    auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
    const bool bar = !quiet && isatty(STDERR_FILENO);
    const size_t total = reader.frames().size();
    size_t done = 0;
    for (const auto &rec : reader.frames()) {
      recon.addFrame(rec, reader.readFrame(rec));
      ++done;
      if (bar && (done % 4 == 0 || done == total)) progress(done, total, elapsed());
    }
    if (bar) std::fputc('\n', stderr);
    ici::Result result = recon.finish();
    const double seconds = elapsed();
    result.summary["seconds"] = fmt::format("{:.3f}", seconds);
    result.summary["frames_per_second"] = fmt::format("{:.2f}", static_cast<double>(total) / seconds);
    ici::writeResult(outDir, result);

    // A result with no finite height (a part nothing anchors) has no range to print.
    const std::string &hMin = result.summary["height_min_mm"], &hMax = result.summary["height_max_mm"];
    const std::string range =
        std::isfinite(std::stod(hMin)) ? fmt::format("height {} .. {} mm", hMin, hMax) : std::string("no height");
    std::cout << fmt::format(
        "ici-recon: {} frames in {:.2f} s ({:.1f} frames/s), grid {}x{} @ {:.4g} mm, coverage {:.1f}%, mean "
        "confidence {:.3f}, {} -> {}\n",
        total, seconds, static_cast<double>(total) / seconds, result.grid.width, result.grid.height,
        result.grid.pitchMm, 100.0 * std::stod(result.summary["coverage"]),
        std::stod(result.summary["mean_confidence"]), range, outDir.string());
    return 0;
  } catch (const ici::config::ConfigError &e) {
    std::cerr << "ici-recon: config: " << e.what() << "\n";
    return 2;
  } catch (const ici::FormatError &e) {
    std::cerr << "ici-recon: bad scan: " << e.what() << "\n";
    return 2;
  } catch (const ici::ReconError &e) {
    std::cerr << "ici-recon: cannot reconstruct " << scanDir.string() << ": " << e.what() << "\n";
    return 3;
  } catch (const std::exception &e) {
    std::cerr << "ici-recon: " << e.what() << "\n";
    return 1;
  }
}
