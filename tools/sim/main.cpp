// ici-sim SCENE OUT [options]: renders an ici-scan/1 scan with ground truth (docs/simulator.md).

#include <unistd.h>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "sim/sim_spec.h"
#include "sim/simulate.h"

namespace {

void usage(FILE *to) {
  std::fprintf(to,
               "usage: ici-sim SCENE OUT [options]      SCENE: a preset name (ici-sim --list) or a scene YAML file\n"
               "       ici-sim --list                   print the presets\n"
               "options:\n"
               "  --seed N            texture (photo, placement), noise, jitter and drop seed (default 1)\n"
               "  --bits 8|16         output bit depth\n"
               "  --no-noise          no shot or read noise\n"
               "  --frames N          number of frame indices (dropped ones included)\n"
               "  --jitter F          relative speed jitter amplitude (0..0.9)\n"
               "  --drop F            fraction of dropped frames (0..0.9)\n"
               "  --telecentric       telecentric optics (no parallax: ici-recon must refuse the scan)\n"
               "  --threads N         render threads (default 2)\n"
               "  --set key=value     set any scene YAML key, e.g. --set scene.height_mm=0.3\n"
               "  --scene-file F      merge a scene YAML file over the preset\n"
               "  --png-compression N zlib level of the frames' PNGs, 0 (none, fastest to read) .. 9\n"
               "  --quiet             no progress output\n");
}

bool endsWith(const std::string &s, const std::string &suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

} // namespace

int main(int argc, char **argv) {
  std::vector<std::string> positional, files, overrides;
  bool quiet = false;
  int pngLevel = -1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char *what) -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "ici-sim: %s needs %s\n", a.c_str(), what);
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      usage(stdout);
      return 0;
    } else if (a == "--list") {
      for (const auto &[name, description] : ici::sim::presetList())
        std::printf("%-24s %s\n", name.c_str(), description.c_str());
      return 0;
    } else if (a == "--seed") overrides.push_back("seed=" + value("a number"));
    else if (a == "--bits") overrides.push_back("sensor.bits=" + value("8 or 16"));
    else if (a == "--no-noise") overrides.push_back("sensor.noise=false");
    else if (a == "--frames") overrides.push_back("transport.frames=" + value("a count"));
    else if (a == "--jitter") overrides.push_back("transport.jitter=" + value("a fraction"));
    else if (a == "--drop") overrides.push_back("transport.drop=" + value("a fraction"));
    else if (a == "--telecentric") overrides.push_back("optics.projection_center_mm=null");
    else if (a == "--threads") overrides.push_back("render.threads=" + value("a count"));
    else if (a == "--set") overrides.push_back(value("key=value"));
    else if (a == "--scene-file") files.push_back(value("a YAML file"));
    else if (a == "--png-compression") {
      const std::string v = value("a level 0..9");
      if (v.size() != 1 || v[0] < '0' || v[0] > '9') {
        std::fprintf(stderr, "ici-sim: --png-compression: '%s' is not a level 0..9\n", v.c_str());
        return 2;
      }
      pngLevel = v[0] - '0';
    } else if (a == "--quiet") quiet = true;
    else if (a.size() > 1 && a[0] == '-') {
      std::fprintf(stderr, "ici-sim: unknown option %s\n", a.c_str());
      usage(stderr);
      return 2;
    } else positional.push_back(a);
  }
  if (positional.size() != 2) {
    usage(stderr);
    return 2;
  }
  std::string preset = positional[0];
  if (endsWith(preset, ".yaml") || endsWith(preset, ".yml")) {
    files.insert(files.begin(), preset);
    preset = "custom";
  }
  const std::filesystem::path out = positional[1];

  ici::sim::SimSpec spec;
  try {
    spec = ici::sim::buildSpec(preset, files, overrides);
    if (spec.name == "custom")
      spec.name = preset != "custom" ? preset : std::filesystem::path(files.front()).stem().string();
  } catch (const std::exception &e) {
    std::fprintf(stderr, "ici-sim: %s\n", e.what());
    return 2;
  }
  try {
    // On a terminal the progress line rewrites itself; into a log it is one line per step.
    const bool tty = isatty(STDERR_FILENO) != 0;
    const auto progress = [&](int64_t done, int64_t total) {
      if (!quiet && (done % 20 == 0 || done == total))
        std::fprintf(stderr, tty ? "\rici-sim: %lld/%lld frames" : "ici-sim: %lld/%lld frames\n",
                     static_cast<long long>(done), static_cast<long long>(total));
      if (!quiet && tty && done == total) std::fprintf(stderr, "\n");
    };
    const auto s = ici::sim::simulateScan(spec, out, progress, pngLevel);
    std::printf("ici-sim: %s -> %s: %lld frames (%lld dropped), %dx%d %d-bit, %zu lights, precompute %.2f s, "
                "render %.2f s, total %.2f s\n",
                spec.name.c_str(), out.string().c_str(), static_cast<long long>(s.framesWritten),
                static_cast<long long>(s.framesDropped), spec.sensor.width, spec.sensor.height, spec.sensor.bitDepth,
                spec.lights.size(), s.precomputeSeconds, s.renderSeconds, s.totalSeconds);
  } catch (const std::exception &e) {
    std::fprintf(stderr, "ici-sim: %s\n", e.what());
    return 1;
  }
  return 0;
}
