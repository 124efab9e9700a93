#include "sim/sim_spec.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "sim/noise.h"

namespace ici::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------------------------------------
// Presets. Reduced presets (320×240) keep the viewing angles of the full sensor (2320×1728): Zc and
// the transport per frame scale with the field of view (factor 240/1728), so a scan has as many frames
// per field of view as the full-resolution scan. Lateral feature sizes scale with the field of view
// too (factor `k`); heights do not, so disparities at a baseline of a third of the field agree.

struct PresetGeometry {
  int width, height;
  double pitchMm, zcFullMm, fullSpeedMmS, fps;
  int lights;
  double elevationDeg;
  int frames;
};

constexpr PresetGeometry kEi{320, 240, 0.022, 100.0, 73.0, 200.0, 4, 53.130102354156, 160};
constexpr PresetGeometry kSensors{320, 240, 0.0007, -4.8, 12.096, 1200.0, 6, 60.0, 170};

std::string fmt(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.15g", v);
  return buf;
}

std::string geometryYaml(const std::string &name, const PresetGeometry &g, bool full) {
  const double f = full ? 1.0 : 240.0 / 1728.0; // field-of-view ratio reduced / full
  std::ostringstream o;
  o << "name: " << name << "\n"
    << "sensor: {width: " << (full ? 2320 : g.width) << ", height: " << (full ? 1728 : g.height) << "}\n"
    << "optics: {pixel_pitch_mm: " << fmt(g.pitchMm) << ", projection_center_mm: " << fmt(g.zcFullMm * f) << "}\n"
    << "lights: {count: " << g.lights << ", elevation_deg: " << fmt(g.elevationDeg) << "}\n"
    << "transport: {frames: " << g.frames << ", fps: " << fmt(g.fps) << ", speed_mm_s: " << fmt(g.fullSpeedMmS * f)
    << "}\n";
  if (full) o << "render: {supersample: 1, fine_pitch_px: " << fmt(1.0 / 1.5) << "}\n";
  return o.str();
}

struct PresetDef {
  const char *name;
  const char *description;
  const PresetGeometry *geometry;
  // Scene YAML for lateral scale k (1 reduced, 7.2 full).
  std::string (*scene)(double k);
};

std::string sceneFlat(double) { return "scene: {type: flat}\n"; }
std::string scenePyramid(double k) { return "scene: {type: pyramid, height_mm: 0.4, size_mm: " + fmt(2.0 * k) + "}\n"; }
std::string sceneRelief(double k) {
  return "texture: {contrast: 0.08}\nscene: {type: relief, height_mm: 0.15, wavelength_px: " + fmt(24.0 * k) + "}\n";
}
std::string sceneSphere(double k) {
  return "transport: {jitter: 0.15, drop: 0.02}\n"
         "scene: {type: sphere, height_mm: 0.35, size_mm: " +
         fmt(2.0 * k) + ", plate_tilt: [" + fmt(0.02 / k) + ", " + fmt(-0.012 / k) + "]}\n";
}
std::string sceneEiSteps(double k) {
  return "scene: {type: steps, steps: {heights_mm: [0.05, 0.2, -0.1], width_px: " + fmt(22.0 * k) +
         ", length_px: " + fmt(200.0 * k) + ", gap_px: " + fmt(12.0 * k) + "}}\n";
}
std::string sceneTrenches(double k) {
  // Deep, narrow trenches shadow their floors from every light at 60° elevation; a microscope's
  // scattered light keeps them textured, hence more ambient.
  return "render: {ambient: 0.25}\n"
         "scene: {type: steps, steps: {heights_mm: [-0.025, -0.1, -0.05], width_px: " +
         fmt(26.0 * k) + ", length_px: " + fmt(180.0 * k) + ", gap_px: " + fmt(8.0 * k) + "}}\n";
}

// Photographic presets: a photo from Debian's opencv-doc samples as the albedo (chosen, placed, scaled,
// rotated and its gain set by the seed), the part placed by the seed, a textureless band across the
// transport. Rendered by the same renderer; meant to look like real parts, not like our noise texture.
std::string photoTexture(double k, double contrast, bool band) {
  std::string t = "texture: {source: photo, mean: 0.5, contrast: " + fmt(contrast);
  if (band)
    t += ", textureless_px: [[" + fmt(-90.0 * k) + ", " + fmt(28.0 * k) + ", " + fmt(90.0 * k) + ", " + fmt(44.0 * k) +
         "]]";
  return t + "}\n";
}
std::string scenePhotoFlat(double k) { return photoTexture(k, 1.0, false) + "scene: {type: flat}\n"; }
std::string scenePhotoPyramid(double k) {
  return photoTexture(k, 1.0, true) + "scene: {type: pyramid, height_mm: 0.4, size_mm: " + fmt(2.0 * k) +
         ", placement_jitter_px: " + fmt(6.0 * k) + "}\n";
}
std::string scenePhotoRelief(double k) {
  // The relief itself is drawn from the seed (no placement needed).
  return photoTexture(k, 0.2, true) + "scene: {type: relief, height_mm: 0.15, wavelength_px: " + fmt(24.0 * k) + "}\n";
}
std::string scenePhotoSphere(double k) {
  return photoTexture(k, 1.0, true) + "transport: {jitter: 0.15, drop_list: [77]}\n" +
         "scene: {type: sphere, height_mm: 0.35, size_mm: " + fmt(2.0 * k) + ", plate_tilt: [" + fmt(0.02 / k) + ", " +
         fmt(-0.012 / k) + "], placement_jitter_px: " + fmt(6.0 * k) + "}\n";
}
std::string scenePhotoTrenches(double k) {
  // Trenches 25/50/100 µm (20 px = 14 µm wide: aspect depth:width 1.8, 3.6, 7.1) below the axis, and a
  // 200 µm one (40 px = 28 µm wide, aspect 7.1) off the axis above it: deeper than the default search range.
  const double p = kSensors.pitchMm;
  return "render: {ambient: 0.25}\n" + photoTexture(k, 1.0, false) + "scene: {type: steps, center_mm: [0, " +
         fmt(-50.0 * k * p) + "], placement_jitter_px: " + fmt(4.0 * k) +
         ", steps: {heights_mm: [-0.025, -0.05, -0.1], width_px: " + fmt(20.0 * k) + ", length_px: " + fmt(80.0 * k) +
         ", gap_px: " + fmt(8.0 * k) + "}, features: [{name: trench_200um, height_mm: -0.2, rect_mm: [" +
         fmt(8.0 * k * p) + ", " + fmt(40.0 * k * p) + ", " + fmt(48.0 * k * p) + ", " + fmt(85.0 * k * p) + "]}]}\n";
}

const PresetDef kPresets[] = {
    {"ei-flat", "EI 2021 geometry, textured flat plate at h = 0", &kEi, sceneFlat},
    {"ei-pyramid", "EI 2021 geometry, 0.4 mm pyramid on a textured plate", &kEi, scenePyramid},
    {"ei-relief", "EI 2021 geometry, 0.15 mm embossed relief on a weakly textured plate", &kEi, sceneRelief},
    {"ei-sphere-jitter", "EI 2021 geometry, sphere cap on a tilted plane, ±15% speed jitter, 2% dropped frames", &kEi,
     sceneSphere},
    {"ei-steps", "EI 2021 geometry, steps 50/200 µm and a 100 µm trench", &kEi, sceneEiSteps},
    {"sensors-trenches", "Sensors 2022 hypercentric microscope, trenches 25/100/50 µm deep", &kSensors, sceneTrenches},
    {"photo-flat", "EI 2021 geometry, flat plate with a photographic texture (temporal noise)", &kEi, scenePhotoFlat},
    {"photo-pyramid", "EI 2021 geometry, 0.4 mm pyramid, photographic texture, a textureless band", &kEi,
     scenePhotoPyramid},
    {"photo-relief", "EI 2021 geometry, 0.15 mm embossed relief, weak photographic texture, a textureless band", &kEi,
     scenePhotoRelief},
    {"photo-sphere-jitter", "EI 2021 geometry, sphere cap, photographic texture, ±15% speed jitter, a dropped frame",
     &kEi, scenePhotoSphere},
    {"photo-trenches", "Sensors 2022 hypercentric, photographic texture, trenches 25/50/100 µm and 200 µm off-axis",
     &kSensors, scenePhotoTrenches},
};

const PresetDef *findPreset(const std::string &name, bool &full) {
  full = false;
  std::string base = name;
  const std::string suffix = "-full";
  if (base.size() > suffix.size() && base.compare(base.size() - suffix.size(), suffix.size(), suffix) == 0) {
    base.resize(base.size() - suffix.size());
    full = true;
  }
  for (const auto &p : kPresets)
    if (base == p.name) return &p;
  return nullptr;
}

// ---------------------------------------------------------------------------------------------
// YAML helpers

YAML::Node mergeNodes(const YAML::Node &base, const YAML::Node &over) {
  if (!base.IsMap() || !over.IsMap()) return YAML::Clone(over);
  YAML::Node out = YAML::Clone(base);
  for (const auto &kv : over) {
    const auto key = kv.first.as<std::string>();
    if (out[key])
      out[key] = mergeNodes(out[key], kv.second);
    else
      out[key] = YAML::Clone(kv.second);
  }
  return out;
}

YAML::Node loadYaml(const std::string &text, const std::string &what) {
  try {
    YAML::Node n = YAML::Load(text);
    if (n.IsNull()) return YAML::Node(YAML::NodeType::Map);
    if (!n.IsMap()) throw SpecError(what + ": expected a YAML mapping at the top level");
    return n;
  } catch (const YAML::Exception &e) {
    throw SpecError(what + ":" + std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

void applyOverride(YAML::Node &root, const std::string &assignment) {
  const auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0) throw SpecError("--set " + assignment + ": expected key.path=value");
  const std::string path = assignment.substr(0, eq);
  YAML::Node value;
  try {
    value = YAML::Load(assignment.substr(eq + 1));
  } catch (const YAML::Exception &e) {
    throw SpecError("--set " + path + ": value is not valid YAML: " + e.msg);
  }
  std::vector<std::string> parts;
  std::stringstream ss(path);
  for (std::string part; std::getline(ss, part, '.');) parts.push_back(part);
  // yaml-cpp nodes are handles: walk by reassigning a handle to each child.
  std::vector<YAML::Node> chain{root};
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    YAML::Node child = chain.back()[parts[i]];
    if (!child || !child.IsMap()) {
      chain.back()[parts[i]] = YAML::Node(YAML::NodeType::Map);
      child = chain.back()[parts[i]];
    }
    chain.push_back(child);
  }
  chain.back()[parts.back()] = value;
}

// Reads keys of one mapping with range checks, and rejects keys it was never asked about.
class Section {
public:
  Section(const YAML::Node &node, std::string path) : node_(node), path_(std::move(path)) {
    if (node_ && !node_.IsMap() && !node_.IsNull()) throw SpecError(path_ + ": expected a mapping");
  }

  [[nodiscard]] bool has(const std::string &key) {
    seen_.insert(key);
    return node_ && node_.IsMap() && node_[key] && !node_[key].IsNull();
  }
  [[nodiscard]] YAML::Node raw(const std::string &key) {
    seen_.insert(key);
    return node_ && node_.IsMap() ? node_[key] : YAML::Node();
  }
  [[nodiscard]] std::string key(const std::string &k) const { return path_.empty() ? k : path_ + "." + k; }

  double num(const std::string &k, double def, double lo, double hi) {
    if (!has(k)) return def;
    double v = 0;
    try {
      v = node_[k].as<double>();
    } catch (const YAML::Exception &) {
      throw SpecError(key(k) + ": expected a number, got '" + scalar(k) + "'");
    }
    if (!(v >= lo && v <= hi) || !std::isfinite(v))
      throw SpecError(key(k) + ": " + fmt(v) + " out of range (expected " + fmt(lo) + " .. " + fmt(hi) + ")");
    return v;
  }
  int integer(const std::string &k, int def, int lo, int hi) {
    if (!has(k)) return def;
    long long v = 0;
    try {
      v = node_[k].as<long long>();
    } catch (const YAML::Exception &) {
      throw SpecError(key(k) + ": expected an integer, got '" + scalar(k) + "'");
    }
    if (v < lo || v > hi)
      throw SpecError(key(k) + ": " + std::to_string(v) + " out of range (expected " + std::to_string(lo) + " .. " +
                      std::to_string(hi) + ")");
    return static_cast<int>(v);
  }
  bool boolean(const std::string &k, bool def) {
    if (!has(k)) return def;
    try {
      return node_[k].as<bool>();
    } catch (const YAML::Exception &) {
      throw SpecError(key(k) + ": expected true or false, got '" + scalar(k) + "'");
    }
  }
  std::string str(const std::string &k, const std::string &def) {
    if (!has(k)) return def;
    if (!node_[k].IsScalar()) throw SpecError(key(k) + ": expected a string");
    return node_[k].as<std::string>();
  }
  std::vector<double> numbers(const std::string &k, size_t minCount, size_t maxCount) {
    if (!has(k)) return {};
    const YAML::Node n = node_[k];
    if (!n.IsSequence() || n.size() < minCount || n.size() > maxCount)
      throw SpecError(key(k) + ": expected a list of " + std::to_string(minCount) +
                      (maxCount != minCount ? ".." + std::to_string(maxCount) : std::string()) + " numbers");
    std::vector<double> out;
    for (size_t i = 0; i < n.size(); ++i) {
      try {
        out.push_back(n[i].as<double>());
      } catch (const YAML::Exception &) {
        throw SpecError(key(k) + "[" + std::to_string(i) + "]: expected a number");
      }
      if (!std::isfinite(out.back())) throw SpecError(key(k) + "[" + std::to_string(i) + "]: not finite");
    }
    return out;
  }
  void finish() const {
    if (!node_ || !node_.IsMap()) return;
    for (const auto &kv : node_) {
      const auto k = kv.first.as<std::string>();
      if (!seen_.count(k)) throw SpecError(key(k) + ": unknown key");
    }
  }

private:
  std::string scalar(const std::string &k) const {
    return node_[k].IsScalar() ? node_[k].Scalar() : std::string("<not a scalar>");
  }

  const YAML::Node node_; // const: lookups of missing keys must not insert them
  std::string path_;
  std::set<std::string> seen_;
};

std::string stepName(double heightMm) {
  const long um = std::lround(std::fabs(heightMm) * 1000.0);
  return std::string(heightMm < 0 ? "trench_" : "step_") + std::to_string(um) + "um";
}

SimSpec parseSpec(const YAML::Node &root) {
  SimSpec s;
  Section top(root, "");
  s.name = top.str("name", s.name);
  {
    const int seedValue = top.integer("seed", 1, 0, 2147483647);
    s.seed = static_cast<uint64_t>(seedValue);
    s.noiseSeed = static_cast<uint64_t>(top.integer("noise_seed", 0, 0, 2147483647));
  }

  Section sensor(top.raw("sensor"), "sensor");
  s.sensor.width = sensor.integer("width", s.sensor.width, 8, 16384);
  s.sensor.height = sensor.integer("height", s.sensor.height, 8, 16384);
  s.sensor.bitDepth = sensor.integer("bits", s.sensor.bitDepth, 8, 16);
  if (s.sensor.bitDepth != 8 && s.sensor.bitDepth != 16) throw SpecError("sensor.bits: expected 8 or 16");
  s.sensor.fullWellE = sensor.num("full_well_e", s.sensor.fullWellE, 1.0, 1e7);
  s.sensor.readNoiseE = sensor.num("read_noise_e", s.sensor.readNoiseE, 0.0, 1e5);
  s.sensor.exposure = sensor.num("exposure", s.sensor.exposure, 0.0, 100.0);
  s.sensor.noise = sensor.boolean("noise", s.sensor.noise);
  sensor.finish();

  Section optics(top.raw("optics"), "optics");
  s.optics.pixelPitchMm = optics.num("pixel_pitch_mm", 0.022, 1e-6, 10.0);
  if (optics.has("projection_center_mm")) {
    const double zc = optics.num("projection_center_mm", 0.0, -1e9, 1e9);
    if (std::fabs(zc) < 1e-9) throw SpecError("optics.projection_center_mm: 0 is not a valid Zc (null = telecentric)");
    s.optics.projectionCenterMm = zc;
  } else if (optics.raw("projection_center_mm") && optics.raw("projection_center_mm").IsNull()) {
    s.optics.projectionCenterMm.reset(); // explicit null: telecentric
  } else {
    s.optics.projectionCenterMm = 100.0 * 240.0 / 1728.0;
  }
  optics.finish();
  s.optics.u0 = (s.sensor.width - 1) / 2.0;
  s.optics.v0 = (s.sensor.height - 1) / 2.0;

  Section lights(top.raw("lights"), "lights");
  if (lights.has("directions")) {
    const YAML::Node dirs = lights.raw("directions");
    if (!dirs.IsSequence() || dirs.size() < 1 || dirs.size() > 8)
      throw SpecError("lights.directions: expected a list of 1..8 [x, y, z] vectors");
    for (size_t i = 0; i < dirs.size(); ++i) {
      YAML::Node wrap;
      wrap["d"] = dirs[i];
      Section one(wrap, "lights.directions[" + std::to_string(i) + "]");
      const auto d = one.numbers("d", 3, 3);
      const double norm = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      if (!(d[2] > 0.0) || !(norm > 0.0))
        throw SpecError("lights.directions[" + std::to_string(i) + "]: expected z > 0 (a light above the surface)");
      Light l;
      l.name = "L" + std::to_string(i + 1);
      l.direction = {d[0] / norm, d[1] / norm, d[2] / norm};
      s.lights.push_back(l);
    }
    (void)lights.has("count");
  } else {
    const int count = lights.integer("count", 4, 1, 8);
    const double elevation = lights.num("elevation_deg", 53.130102354156, 1.0, 90.0) * kPi / 180.0;
    const double azimuth0 = lights.num("azimuth0_deg", 0.0, -360.0, 360.0) * kPi / 180.0;
    for (int i = 0; i < count; ++i) {
      // Azimuth 0 puts the light at −Y (upstream), e.g. [0, −0.6, 0.8]; the others follow evenly.
      const double az = azimuth0 + 2.0 * kPi * i / count;
      Light l;
      l.name = "L" + std::to_string(i + 1);
      l.direction = {std::cos(elevation) * std::sin(az), -std::cos(elevation) * std::cos(az), std::sin(elevation)};
      for (double &c : l.direction)
        if (std::fabs(c) < 1e-12) c = 0.0; // exact zeros read better in scan.yaml than 6e-17
      s.lights.push_back(l);
    }
  }
  (void)lights.has("elevation_deg");
  (void)lights.has("azimuth0_deg");
  lights.finish();

  Section transport(top.raw("transport"), "transport");
  s.transport.frames = transport.integer("frames", s.transport.frames, 2, 10000000);
  s.transport.fps = transport.num("fps", s.transport.fps, 1e-3, 1e7);
  s.transport.speedMmS = transport.num("speed_mm_s", s.transport.speedMmS, 1e-9, 1e6);
  s.transport.jitter = transport.num("jitter", s.transport.jitter, 0.0, 0.9);
  s.transport.drop = transport.num("drop", s.transport.drop, 0.0, 0.9);
  if (transport.has("drop_list")) {
    for (double d : transport.numbers("drop_list", 0, 10000000)) {
      if (d < 0 || d != std::floor(d)) throw SpecError("transport.drop_list: expected frame indices (integers >= 0)");
      s.transport.dropList.push_back(static_cast<int64_t>(d));
    }
  }
  transport.finish();

  Section render(top.raw("render"), "render");
  s.render.supersample = render.integer("supersample", s.render.supersample, 1, 8);
  s.render.finePitchPx = render.num("fine_pitch_px", s.render.finePitchPx, 0.05, 2.0);
  s.render.ambient = render.num("ambient", s.render.ambient, 0.0, 1.0);
  s.render.shadows = render.boolean("shadows", s.render.shadows);
  s.render.threads = render.integer("threads", s.render.threads, 1, 256);
  render.finish();

  Section texture(top.raw("texture"), "texture");
  s.texture.mean = texture.num("mean", s.texture.mean, 0.0, 1.0);
  s.texture.contrast = texture.num("contrast", s.texture.contrast, 0.0, 1.0);
  s.texture.octaves = texture.integer("octaves", s.texture.octaves, 1, 10);
  s.texture.finestPx = texture.num("finest_px", s.texture.finestPx, 2.5, 1e4);
  s.texture.source = texture.str("source", s.texture.source);
  if (s.texture.source != "noise" && s.texture.source != "photo")
    throw SpecError("texture.source: '" + s.texture.source + "' unknown (expected noise or photo)");
  s.texture.photo = texture.str("photo", "");
  s.texture.photoDir = texture.str("photo_dir", s.texture.photoDir);
  s.texture.photoScalePx = texture.num("photo_scale_px", s.texture.photoScalePx, 0.25, 1e4);
  if (texture.has("textureless_px")) {
    const YAML::Node list = texture.raw("textureless_px");
    if (!list.IsSequence()) throw SpecError("texture.textureless_px: expected a list of [x0, y0, x1, y1] rectangles");
    for (size_t i = 0; i < list.size(); ++i) {
      YAML::Node wrap;
      wrap["r"] = list[i];
      Section one(wrap, "texture.textureless_px[" + std::to_string(i) + "]");
      const auto r = one.numbers("r", 4, 4);
      if (!(r[2] > r[0] && r[3] > r[1]))
        throw SpecError("texture.textureless_px[" + std::to_string(i) +
                        "]: expected [x0, y0, x1, y1] with x1 > x0, y1 > y0");
      const double q = s.optics.pixelPitchMm;
      s.texture.textureless.push_back({r[0] * q, r[1] * q, r[2] * q, r[3] * q});
    }
  }
  texture.finish();

  // The feature region: columns W/3..2W/3; over Y, the points that are at row H/3 at some frame and at
  // row 2H/3 at another, for the nominal transport centred on Y = 0.
  const double p = s.optics.pixelPitchMm;
  const double spanMm = (s.transport.frames - 1) * s.transport.stepMm();
  const double halfX = s.sensor.width / 6.0 * p;
  const double halfY = std::max(spanMm / 2.0 - s.sensor.height / 6.0 * p, s.sensor.height / 12.0 * p);
  s.featureRegion = {-halfX, -halfY, halfX, halfY};

  Section scene(top.raw("scene"), "scene");
  SceneSpec &sc = s.scene;
  sc.type = scene.str("type", sc.type);
  static const std::set<std::string> kTypes{"flat", "pyramid", "steps", "sphere", "relief", "heightmap"};
  if (!kTypes.count(sc.type))
    throw SpecError("scene.type: '" + sc.type + "' unknown (expected flat, pyramid, steps, sphere, relief, heightmap)");
  // The photo is drawn from the seed and the scene type, so the presets of one seed show different photos.
  bool photoDrawn = false;
  if (s.texture.source == "photo" && s.texture.photo.empty()) {
    uint64_t typeHash = 1469598103934665603ull; // FNV-1a of the type name
    for (const char c : sc.type) typeHash = (typeHash ^ static_cast<unsigned char>(c)) * 1099511628211ull;
    const auto &set = photoSet();
    s.texture.photo = set[hashOf(s.seed, 0x9407011, typeHash) % set.size()];
    photoDrawn = true;
  }
  sc.plateHeightMm = scene.num("plate_height_mm", 0.0, -1e3, 1e3);
  if (scene.has("plate_tilt")) {
    const auto t = scene.numbers("plate_tilt", 2, 2);
    sc.plateTiltX = t[0];
    sc.plateTiltY = t[1];
  }
  if (scene.has("center_mm")) {
    const auto c = scene.numbers("center_mm", 2, 2);
    sc.centerMm = {c[0], c[1]};
  }
  // Placement drawn from the seed: the same shift for the centre and every feature.
  sc.placementJitterPx = scene.num("placement_jitter_px", 0.0, 0.0, 1e4);
  double shiftX = 0.0, shiftY = 0.0;
  if (sc.placementJitterPx > 0.0) {
    shiftX = (2.0 * uniformOf(hashOf(s.seed, 0x97ACE, 1)) - 1.0) * sc.placementJitterPx * p;
    shiftY = (2.0 * uniformOf(hashOf(s.seed, 0x97ACE, 2)) - 1.0) * sc.placementJitterPx * p;
    sc.centerMm = {sc.centerMm.x + shiftX, sc.centerMm.y + shiftY};
  }
  sc.heightMm = scene.num("height_mm", sc.heightMm, -1e3, 1e3);
  sc.sizeMm = scene.num("size_mm", sc.sizeMm, 1e-9, 1e6);
  sc.wavelengthPx = scene.num("wavelength_px", sc.wavelengthPx, 3.0, 1e6);
  sc.heightmapFile = scene.str("file", "");
  sc.heightmapOffsetMm = scene.num("offset_mm", 0.0, -1e3, 1e3);
  sc.heightmapPitchMm = scene.num("pitch_mm", 0.0, 0.0, 1e3);
  sc.heightmapSmooth = scene.boolean("smooth", true);
  if (sc.type == "heightmap" && sc.heightmapFile.empty()) throw SpecError("scene.file: required for type heightmap");
  if (scene.has("steps")) {
    // Generated side-by-side bands: each band width_px wide (along X), length_px long (along Y),
    // separated by gap_px of plate, centred on center_mm, in the order given.
    Section gen(scene.raw("steps"), "scene.steps");
    const auto heights = gen.numbers("heights_mm", 1, 16);
    const double widthMm = gen.num("width_px", 22.0, 1.0, 1e6) * p;
    const double lengthMm = gen.num("length_px", 180.0, 1.0, 1e6) * p;
    const double gapMm = gen.num("gap_px", 12.0, 0.0, 1e6) * p;
    gen.finish();
    const double total = heights.size() * widthMm + (heights.size() - 1) * gapMm;
    for (size_t i = 0; i < heights.size(); ++i) {
      const double x0 = sc.centerMm.x - total / 2.0 + i * (widthMm + gapMm);
      sc.steps.push_back({stepName(heights[i]),
                          heights[i],
                          {x0, sc.centerMm.y - lengthMm / 2.0, x0 + widthMm, sc.centerMm.y + lengthMm / 2.0}});
    }
  }
  if (scene.has("features")) {
    const YAML::Node list = scene.raw("features");
    if (!list.IsSequence()) throw SpecError("scene.features: expected a list of {name, height_mm, rect_mm}");
    for (size_t i = 0; i < list.size(); ++i) {
      Section f(list[i], "scene.features[" + std::to_string(i) + "]");
      StepFeature step;
      step.heightMm = f.num("height_mm", 0.0, -1e3, 1e3);
      step.name = f.str("name", stepName(step.heightMm));
      const auto r = f.numbers("rect_mm", 4, 4);
      if (r.empty() || !(r[2] > r[0] && r[3] > r[1]))
        throw SpecError("scene.features[" + std::to_string(i) +
                        "].rect_mm: expected [x0, y0, x1, y1] with x1 > x0, y1 > y0");
      step.rect = {r[0] + shiftX, r[1] + shiftY, r[2] + shiftX, r[3] + shiftY};
      f.finish();
      sc.steps.push_back(step);
    }
  }
  if (sc.type == "steps" && sc.steps.empty())
    throw SpecError("scene.steps: type steps needs scene.steps {heights_mm, ...} or scene.features");
  scene.finish();
  top.finish();

  YAML::Emitter e;
  if (photoDrawn) {
    // Name the image the seed chose, so the scan's parameters say which photo it shows.
    YAML::Node out = YAML::Clone(root);
    out["texture"]["photo"] = s.texture.photo;
    e << out;
  } else {
    e << root;
  }
  s.resolvedYaml = e.c_str();
  return s;
}

} // namespace

ScanInfo SimSpec::scanInfo() const {
  ScanInfo info;
  info.sensor = {sensor.width, sensor.height, sensor.bitDepth};
  info.optics = optics;
  info.lights = lights;
  return info;
}

std::vector<std::pair<std::string, std::string>> presetList() {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto &p : kPresets) out.emplace_back(p.name, std::string(p.description) + " (320x240)");
  for (const auto &p : kPresets)
    out.emplace_back(std::string(p.name) + "-full", std::string(p.description) + " (2320x1728)");
  return out;
}

const std::vector<std::string> &photoSet() {
  // Photographs with large smooth, dark and uniform areas (fruit skin, sky, walls, shadow) beside
  // fine texture (fur, foliage, brick): what a real part's surface looks like to the camera.
  static const std::vector<std::string> kSet{"baboon.jpg",       "fruits.jpg", "building.jpg",     "home.jpg",
                                             "aero1.jpg",        "messi5.jpg", "orange.jpg",       "butterfly.jpg",
                                             "squirrel_cls.jpg", "apple.jpg",  "starry_night.jpg", "stuff.jpg"};
  return kSet;
}

std::string presetYaml(const std::string &name) {
  bool full = false;
  const PresetDef *def = findPreset(name, full);
  if (!def) throw SpecError("unknown preset '" + name + "' (ici-sim --list prints them)");
  const double k = full ? 1728.0 / 240.0 : 1.0;
  const YAML::Node geometry = loadYaml(geometryYaml(name, *def->geometry, full), "preset " + name);
  const YAML::Node scene = loadYaml(def->scene(k), "preset " + name);
  YAML::Emitter e;
  e << mergeNodes(geometry, scene);
  return std::string(e.c_str()) + "\n";
}

SimSpec specFromYaml(const std::string &yamlText, const std::vector<std::string> &overrides) {
  YAML::Node root = loadYaml(yamlText, "spec");
  for (const auto &o : overrides) applyOverride(root, o);
  return parseSpec(root);
}

SimSpec buildSpec(const std::string &preset, const std::vector<std::string> &yamlFiles,
                  const std::vector<std::string> &overrides) {
  YAML::Node root(YAML::NodeType::Map);
  if (!preset.empty() && preset != "custom") root = loadYaml(presetYaml(preset), "preset " + preset);
  for (const auto &file : yamlFiles) {
    std::ifstream in(file);
    if (!in) throw SpecError(file + ": cannot open");
    std::stringstream ss;
    ss << in.rdbuf();
    root = mergeNodes(root, loadYaml(ss.str(), file));
  }
  for (const auto &o : overrides) applyOverride(root, o);
  return parseSpec(root);
}

} // namespace ici::sim
