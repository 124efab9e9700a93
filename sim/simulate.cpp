#include "sim/simulate.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/io/scan_io.h"
#include "sim/renderer.h"

namespace ici::sim {
namespace {

std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

std::string rectYaml(const RectMm &r) {
  return "[" + num(r.x0) + ", " + num(r.y0) + ", " + num(r.x1) + ", " + num(r.y1) + "]";
}

double secondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

} // namespace

std::vector<StepTruth> stepTruth(const SimSpec &spec) {
  const double p = spec.optics.pixelPitchMm;
  const bool tele = spec.optics.telecentric();
  const double zc = spec.optics.zc();
  const double clear = 3.0 * p; // away from the wall itself (the rendered wall is a raster cell wide)
  const double referenceMm = 20.0 * p;
  std::vector<StepTruth> out;
  for (const auto &f : spec.scene.steps) {
    StepTruth t;
    t.name = f.name;
    t.depthMm = -f.heightMm;
    const double d = std::fabs(f.heightMm);
    // The ray through a trench floor point, followed upward, drifts sideways by |x|·d/|Zc|: toward the
    // axis for Zc > 0, away from it for Zc < 0. A wall on that side hides a strip of floor that wide.
    // Along Y the drift changes from frame to frame; the middle third of the rows bounds the part
    // that matters.
    auto hiddenX = [&](double xWall, int outward) -> double {
      if (tele || f.heightMm >= 0.0) return 0.0;
      const double drift = (xWall >= 0 ? 1 : -1) * (zc < 0 ? 1 : -1);
      return drift == outward ? 1.1 * std::fabs(xWall) * d / std::fabs(zc) : 0.0;
    };
    const double hiddenY = tele ? 0.0 : 1.1 * (spec.sensor.height / 6.0) * p * d / std::fabs(zc);
    t.floor = {f.rect.x0 + clear + hiddenX(f.rect.x0, -1), f.rect.y0 + clear + hiddenY,
               f.rect.x1 - clear - hiddenX(f.rect.x1, +1), f.rect.y1 - clear - hiddenY};
    const double gap = clear + hiddenY;
    t.reference.push_back({t.floor.x0, f.rect.y0 - gap - referenceMm, t.floor.x1, f.rect.y0 - gap});
    t.reference.push_back({t.floor.x0, f.rect.y1 + gap, t.floor.x1, f.rect.y1 + gap + referenceMm});
    out.push_back(t);
  }
  return out;
}

Truth makeTruth(const SimSpec &spec, const Scene &scene, const Schedule &schedule) {
  const Optics &o = spec.optics;
  const double p = o.pixelPitchMm;
  Truth t;
  // Columns at the pixel centres of h = 0; rows from the last frame's top row to the first frame's
  // bottom row.
  t.grid.pitchMm = p;
  t.grid.x0Mm = -o.u0 * p;
  t.grid.y0Mm = -o.v0 * p - schedule.transportMaxMm;
  t.grid.width = spec.sensor.width;
  t.grid.height =
      spec.sensor.height + static_cast<int>(std::ceil((schedule.transportMaxMm - schedule.transportMinMm) / p));
  t.height.create(t.grid.height, t.grid.width, CV_32FC1);
  t.albedo.create(t.grid.height, t.grid.width, CV_32FC1);
  for (int i = 0; i < t.grid.height; ++i)
    for (int j = 0; j < t.grid.width; ++j) {
      t.height.at<float>(i, j) = static_cast<float>(scene.heightAt(t.grid.xOf(j), t.grid.yOf(i)));
      t.albedo.at<float>(i, j) = static_cast<float>(scene.albedoAt(t.grid.xOf(j), t.grid.yOf(i)));
    }
  cv::minMaxLoc(t.height, &t.minHeightMm, &t.maxHeightMm);
  t.steps = stepTruth(spec);
  return t;
}

void writeTruth(const std::filesystem::path &scanDir, const SimSpec &spec, const Truth &truth) {
  const auto dir = scanDir / "truth";
  std::filesystem::create_directories(dir);
  writeImageAtomic(dir / "height.tiff", truth.height);
  writeImageAtomic(dir / "albedo.tiff", truth.albedo);
  std::ostringstream y;
  const Grid &g = truth.grid;
  y << "# Ground truth of a simulated scan (ici-sim). Pixel (j, i) centre at (X0 + j q, Y0 + i q).\n"
    << "grid: {origin_mm: [" << num(g.x0Mm) << ", " << num(g.y0Mm) << "], pitch_mm: " << num(g.pitchMm) << ", size: ["
    << g.width << ", " << g.height << "]}\n"
    << "scene: " << spec.scene.type << "\n"
    << "name: " << spec.name << "\n"
    << "seed: " << spec.seed << "\n"
    << "height_range_mm: [" << num(truth.minHeightMm) << ", " << num(truth.maxHeightMm) << "]\n"
    << "feature_region_mm: " << rectYaml(spec.featureRegion) << "\n";
  if (!truth.steps.empty()) {
    y << "steps:   # depth_mm = median(reference) - median(floor)\n";
    for (const auto &s : truth.steps) {
      y << "  - {name: " << s.name << ", depth_mm: " << num(s.depthMm) << ", floor_mm: " << rectYaml(s.floor)
        << ", reference_mm: [";
      for (size_t i = 0; i < s.reference.size(); ++i) y << (i ? ", " : "") << rectYaml(s.reference[i]);
      y << "]}\n";
    }
  }
  writeFileAtomic(dir / "truth.yaml", y.str());
}

std::string simulationYaml(const SimSpec &spec, const Schedule &schedule) {
  std::ostringstream y;
  y << "simulation:\n"
    << "  generator: ici-sim\n"
    << "  name: " << spec.name << "\n"
    << "  scene: " << spec.scene.type << "\n"
    << "  seed: " << spec.seed << "\n"
    << "  frames_total: " << spec.transport.frames << "\n"
    << "  frames_dropped: " << schedule.dropped.size() << "\n"
    << "  parameters:\n";
  std::istringstream in(spec.resolvedYaml);
  for (std::string line; std::getline(in, line);) y << "    " << line << "\n";
  return y.str();
}

SimSummary simulateScan(const SimSpec &spec, const std::filesystem::path &out,
                        const std::function<void(int64_t, int64_t)> &progress, int pngLevel) {
  const auto t0 = std::chrono::steady_clock::now();
  SimSummary summary;
  const Schedule schedule = makeSchedule(spec);
  const Renderer renderer(spec, schedule.transportMinMm, schedule.transportMaxMm);
  summary.precomputeSeconds = secondsSince(t0);

  const auto t1 = std::chrono::steady_clock::now();
  {
    ScanWriter writer(out, spec.scanInfo(), simulationYaml(spec, schedule));
    writer.setPngCompression(pngLevel);
    cv::Mat image;
    const auto total = static_cast<int64_t>(schedule.frames.size());
    for (const FrameRecord &rec : schedule.frames) {
      renderer.renderFrame(rec.transportMm, rec.light, rec.index, image);
      writer.writeFrame(rec, image);
      ++summary.framesWritten;
      if (progress) progress(summary.framesWritten, total);
    }
    writer.close();
  }
  summary.renderSeconds = secondsSince(t1);
  summary.framesDropped = static_cast<int64_t>(schedule.dropped.size());
  writeTruth(out, spec, makeTruth(spec, renderer.scene(), schedule));
  summary.totalSeconds = secondsSince(t0);
  return summary;
}

} // namespace ici::sim
