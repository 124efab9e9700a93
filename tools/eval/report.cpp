// Human-readable table and machine-readable JSON of ici-eval's numbers.

#include <charconv>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "tools/eval/eval.h"

namespace ici::eval {

namespace {

std::string num(double v, int decimals) {
  if (!std::isfinite(v))
    return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

std::string ratio(double a, double b) {
  if (!std::isfinite(a) || !std::isfinite(b) || b == 0.0)
    return "-";
  return num(a / b, 3);
}

std::string pad(const std::string &s, size_t w) { return s.size() >= w ? s + " " : s + std::string(w - s.size(), ' '); }

class Table {
public:
  void row(const std::string &metric, double ours, const std::optional<double> &sgbm, int decimals) {
    out_ << pad(metric, 40) << pad(num(ours, decimals), 12);
    if (sgbm)
      out_ << pad(num(*sgbm, decimals), 12) << ratio(ours, *sgbm);
    out_ << "\n";
  }
  std::ostringstream &out() { return out_; }

private:
  std::ostringstream out_;
};

// Minimal JSON writer: NaN and infinities become null (JSON has no such numbers).
class Json {
public:
  std::string str() const { return s_; }
  Json &open(const char *key = nullptr) { return begin(key, "{"); }
  Json &close() { return end("}"); }
  Json &openArray(const char *key) { return begin(key, "["); }
  Json &closeArray() { return end("]"); }
  Json &number(const char *key, double v) {
    sep(key);
    if (!std::isfinite(v))
      return raw("null");
    char buf[64];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    return raw(std::string(buf, r.ptr));
  }
  Json &integer(const char *key, long long v) { return sep(key).raw(std::to_string(v)); }
  Json &boolean(const char *key, bool v) { return sep(key).raw(v ? "true" : "false"); }
  Json &string(const char *key, const std::string &v) {
    sep(key);
    std::string q = "\"";
    for (char c : v) {
      if (c == '"' || c == '\\') {
        q += '\\';
        q += c;
      } else if (static_cast<unsigned char>(c) < 0x20) {
        char buf[8];
        std::snprintf(buf, sizeof buf, "\\u%04x", c);
        q += buf;
      } else {
        q += c;
      }
    }
    return raw(q + "\"");
  }

private:
  Json &sep(const char *key) {
    if (!first_)
      s_ += ", ";
    first_ = false;
    if (key) {
      s_ += "\"";
      s_ += key;
      s_ += "\": ";
    }
    return *this;
  }
  Json &raw(const std::string &t) {
    s_ += t;
    return *this;
  }
  Json &begin(const char *key, const char *bracket) {
    sep(key).raw(bracket);
    first_ = true;
    return *this;
  }
  Json &end(const char *bracket) {
    s_ += bracket;
    first_ = false;
    return *this;
  }
  std::string s_;
  bool first_ = true;
};

void metricsJson(Json &j, const char *key, const MethodMetrics &m) {
  j.open(key);
  j.integer("region_pixels", m.regionPixels).integer("seen_pixels", m.seenPixels).integer("finite_pixels", m.finitePixels);
  j.number("completeness_pct", m.completenessPct);
  j.number("rmse_mm", m.rmseMm).number("mae_mm", m.maeMm).number("bias_mm", m.biasMm);
  j.number("median_abs_mm", m.medianAbsMm).number("bad_pct", m.badPct);
  j.openArray("steps");
  for (const auto &s : m.steps) {
    j.open();
    j.string("name", s.name).number("depth_mm", s.depthMm).number("measured_mm", s.measuredMm);
    j.number("error_mm", s.errorMm);
    if (!s.lightMeasuredMm.empty()) {
      j.openArray("light_measured_mm");
      for (double v : s.lightMeasuredMm) j.number(nullptr, v);
      j.closeArray();
    }
    j.close();
  }
  j.closeArray();
  j.integer("normal_pixels", m.normalPixels);
  j.number("normal_mean_deg", m.normalMeanDeg).number("normal_median_deg", m.normalMedianDeg);
  j.integer("high_conf_pixels", m.highConfPixels).number("high_conf_bad_pct", m.highConfBadPct);
  j.integer("mid_conf_pixels", m.midConfPixels).number("mid_conf_bad_pct", m.midConfBadPct);
  j.number("max_fill_distance_cells", m.maxFillDistanceCells).integer("far_fill_pixels", m.farFilledPixels);
  j.integer("reliability_cells", m.reliability.cells).number("ece", m.reliability.ece);
  j.openArray("reliability");
  for (int b = 0; b < kReliabilityBins; ++b) {
    const ReliabilityBin &bin = m.reliability.bins[b];
    j.open();
    j.number("conf_min", b / 10.0).number("conf_max", (b + 1) / 10.0).integer("cells", bin.cells);
    j.number("mean_confidence", bin.meanConfidence).number("within_fraction", bin.withinFraction);
    j.close();
  }
  j.closeArray();
  j.close();
}

std::string opticsText(const Optics &o) {
  std::string kind = o.telecentric() ? "telecentric" : (o.zc() > 0 ? "entocentric" : "hypercentric");
  return "p = " + num(o.pixelPitchMm * 1000.0, 3) +
         " um/px, Zc = " + (o.telecentric() ? std::string("null") : num(o.zc(), 3) + " mm") + " (" + kind +
         "), principal point (" + num(o.u0, 2) + ", " + num(o.v0, 2) + ") px";
}

} // namespace

std::string formatTable(const EvalReport &r) {
  Table t;
  auto &o = t.out();
  o << "ici-eval\n";
  o << "  scan:      " << r.scanPath << " (" << r.sensor.width << "x" << r.sensor.height << ", " << r.sensor.bitDepth
    << "-bit, " << r.frames << " frames, " << r.lights << " lights, transport [" << num(r.transportMinMm, 4) << ", "
    << num(r.transportMaxMm, 4) << "] mm)\n";
  o << "  optics:    " << opticsText(r.optics) << "\n";
  o << "  result:    " << r.resultPath << " (grid " << r.resultGrid.width << "x" << r.resultGrid.height << ", pitch "
    << num(r.resultGrid.pitchMm * 1000.0, 3) << " um, origin (" << num(r.resultGrid.x0Mm, 4) << ", "
    << num(r.resultGrid.y0Mm, 4) << ") mm, status " << r.resultStatus << ")\n";
  o << "  truth:     scene " << (r.scene.empty() ? "?" : r.scene) << ", height range [" << num(r.heightMinMm, 4) << ", "
    << num(r.heightMaxMm, 4) << "] mm\n";
  o << "  region:    X [" << num(r.region.xMinMm, 4) << ", " << num(r.region.xMaxMm, 4) << "] mm, Y ["
    << num(r.region.yMinMm, 4) << ", " << num(r.region.yMaxMm, 4) << "] mm, " << r.region.pixels << " px";
  if (r.region.hiddenPixels > 0)
    o << ", of which " << r.region.hiddenPixels
      << " hidden by the scene from every view of the middle third (not counted in completeness)";
  o << "\n";
  o << "  tolerance: " << num(r.tolMm * 1000.0, 3) << " um"
    << (r.tolSource == "optics" ? " (0.25 px disparity at a baseline of H/3 px)" : " (--tol-mm)") << "\n";
  if (r.sgbm)
    o << "  sgbm:      " << r.sgbmInfo.pairs << " pairs, mean |shift| " << num(r.sgbmInfo.shiftPx, 2)
      << " px, minDisparity " << r.sgbmInfo.minDisparity << ", numDisparities " << r.sgbmInfo.numDisparities << ", "
      << num(r.sgbmInfo.seconds, 2) << " s\n";
  o << "\n" << pad("metric", 40) << pad("ours", 12);
  if (r.sgbm)
    o << pad("SGBM", 12) << "ratio";
  o << "\n";
  const MethodMetrics &a = r.ours;
  const std::optional<MethodMetrics> &b = r.sgbm;
  auto opt = [&](auto f) -> std::optional<double> {
    if (b)
      return f(*b);
    return std::nullopt;
  };
  t.row("completeness % (conf >= 0.1)", a.completenessPct, opt([](auto &m) { return m.completenessPct; }), 2);
  t.row("RMSE um", a.rmseMm * 1e3, opt([](auto &m) { return m.rmseMm * 1e3; }), 2);
  t.row("MAE um", a.maeMm * 1e3, opt([](auto &m) { return m.maeMm * 1e3; }), 2);
  t.row("bias um", a.biasMm * 1e3, opt([](auto &m) { return m.biasMm * 1e3; }), 2);
  t.row("median |error| um", a.medianAbsMm * 1e3, opt([](auto &m) { return m.medianAbsMm * 1e3; }), 2);
  t.row("bad pixels % (|e| > " + num(r.tolMm * 1e3, 2) + " um)", a.badPct, opt([](auto &m) { return m.badPct; }), 2);
  for (size_t i = 0; i < a.steps.size(); ++i) {
    const auto &s = a.steps[i];
    const std::string n = "step " + s.name + " (" + num(s.depthMm * 1e3, 1) + " um)";
    t.row(n + " measured um", s.measuredMm * 1e3, opt([&](auto &m) { return m.steps[i].measuredMm * 1e3; }), 2);
    t.row(n + " error um", s.errorMm * 1e3, opt([&](auto &m) { return m.steps[i].errorMm * 1e3; }), 2);
  }
  if (a.normalPixels > 0) {
    t.row("normal error mean deg", a.normalMeanDeg, std::nullopt, 2);
    t.row("normal error median deg", a.normalMedianDeg, std::nullopt, 2);
  }
  t.row("bad % at conf >= 0.5 (" + std::to_string(a.highConfPixels) + " px)", a.highConfBadPct, std::nullopt, 2);
  t.row("bad % at 0.1 <= conf < 0.5 (" + std::to_string(a.midConfPixels) + " px)", a.midConfBadPct, std::nullopt, 2);
  t.row("max distance to a measured cell (cells)", a.maxFillDistanceCells, std::nullopt, 1);
  t.row("cells > 64 from a measured cell", a.farFilledPixels, std::nullopt, 0);
  t.row("expected calibration error (" + std::to_string(a.reliability.cells) + " px)", a.reliability.ece, std::nullopt,
        3);
  if (r.sgbm)
    o << "(ratio = ours / SGBM; SGBM confidence is 1 wherever it has a height)\n";
  o << "beyond the region (ours; " << r.beyond.truthPixels << " px with truth): "
    << (r.beyond.truthPixels ? num(100.0 * r.beyond.finitePixels / r.beyond.truthPixels, 2) : std::string("-"))
    << " % with a height, bad % at conf >= 0.5 " << num(r.beyond.highConfBadPct, 2) << " (" << r.beyond.highConfPixels
    << " px)\n";
  for (const auto &s : a.steps) {
    if (s.lightMeasuredMm.empty()) continue;
    o << "step " << s.name << " error um per light (its own heights, before fusion and TGV):";
    for (size_t k = 0; k < s.lightMeasuredMm.size(); ++k)
      o << (k ? ", " : " ") << (k < r.lightNames.size() ? r.lightNames[k] : "?") << " "
        << num((s.lightMeasuredMm[k] - s.depthMm) * 1e3, 2);
    o << "\n";
  }
  o << "\nreliability of our confidence (P(|e| <= " << num(r.tolMm * 1e3, 2)
    << " um); cells with a finite height, not hidden)\n";
  o << pad("confidence", 14) << pad("cells", 10) << pad("mean conf", 12) << "within tolerance\n";
  for (int k = 0; k < kReliabilityBins; ++k) {
    const ReliabilityBin &bin = a.reliability.bins[k];
    o << pad(num(k / 10.0, 1) + "-" + num((k + 1) / 10.0, 1), 14) << pad(std::to_string(bin.cells), 10)
      << pad(num(bin.meanConfidence, 3), 12) << num(bin.withinFraction, 3) << "\n";
  }
  return o.str();
}

std::string formatTable(const RepeatReport &r) {
  std::ostringstream o;
  o << "ici-eval --repeat\n";
  o << "  A: " << r.scanA << " -> " << r.resultA << "\n";
  o << "  B: " << r.scanB << " -> " << r.resultB << "\n\n";
  o << pad("metric", 40) << pad("ours", 12) << pad("SGBM", 12) << "ratio\n";
  o << pad("temporal noise um (std (A-B)/sqrt2)", 40) << pad(num(r.oursNoiseMm * 1e3, 3), 12)
    << pad(num(r.sgbmNoiseMm * 1e3, 3), 12) << ratio(r.oursNoiseMm, r.sgbmNoiseMm) << "\n";
  o << pad("pixels", 40) << pad(std::to_string(r.pixels), 12) << std::to_string(r.sgbmPixels) << "\n";
  return o.str();
}

std::string toJson(const EvalReport &r) {
  Json j;
  j.open();
  j.string("tool", "ici-eval").string("scan", r.scanPath).string("result", r.resultPath);
  j.open("geometry");
  j.integer("width", r.sensor.width).integer("height", r.sensor.height).integer("bit_depth", r.sensor.bitDepth);
  j.number("pixel_pitch_mm", r.optics.pixelPitchMm).number("projection_center_mm", r.optics.zc());
  j.number("u0", r.optics.u0).number("v0", r.optics.v0);
  j.integer("frames", r.frames).integer("lights", r.lights);
  j.number("transport_min_mm", r.transportMinMm).number("transport_max_mm", r.transportMaxMm);
  j.close();
  j.open("result_grid");
  j.number("x0_mm", r.resultGrid.x0Mm).number("y0_mm", r.resultGrid.y0Mm).number("pitch_mm", r.resultGrid.pitchMm);
  j.integer("width", r.resultGrid.width).integer("height", r.resultGrid.height);
  j.string("status", r.resultStatus);
  j.close();
  j.string("scene", r.scene).number("height_min_mm", r.heightMinMm).number("height_max_mm", r.heightMaxMm);
  j.number("tol_mm", r.tolMm).string("tol_source", r.tolSource);
  j.open("region");
  j.number("x_min_mm", r.region.xMinMm).number("x_max_mm", r.region.xMaxMm);
  j.number("y_min_mm", r.region.yMinMm).number("y_max_mm", r.region.yMaxMm).integer("pixels", r.region.pixels);
  j.integer("hidden_pixels", r.region.hiddenPixels);
  j.close();
  metricsJson(j, "ours", r.ours);
  j.openArray("light_names");
  for (const std::string &name : r.lightNames) j.string(nullptr, name);
  j.closeArray();
  j.open("beyond_region");
  j.integer("truth_pixels", r.beyond.truthPixels).integer("finite_pixels", r.beyond.finitePixels);
  j.integer("high_conf_pixels", r.beyond.highConfPixels).number("high_conf_bad_pct", r.beyond.highConfBadPct);
  j.close();
  if (r.sgbm) {
    metricsJson(j, "sgbm", *r.sgbm);
    j.open("sgbm_info");
    j.integer("pairs", r.sgbmInfo.pairs).number("mean_shift_px", r.sgbmInfo.shiftPx);
    j.integer("min_disparity", r.sgbmInfo.minDisparity).integer("num_disparities", r.sgbmInfo.numDisparities);
    j.number("seconds", r.sgbmInfo.seconds);
    j.close();
  }
  j.close();
  return j.str() + "\n";
}

std::string toJson(const RepeatReport &r) {
  Json j;
  j.open();
  j.string("tool", "ici-eval --repeat").string("scan_a", r.scanA).string("result_a", r.resultA);
  j.string("scan_b", r.scanB).string("result_b", r.resultB);
  j.integer("pixels", r.pixels).integer("sgbm_pixels", r.sgbmPixels);
  j.number("ours_noise_mm", r.oursNoiseMm).number("sgbm_noise_mm", r.sgbmNoiseMm);
  j.close();
  return j.str() + "\n";
}

} // namespace ici::eval
