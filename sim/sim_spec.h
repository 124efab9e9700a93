#pragma once
// The simulator's parameters (one YAML document; the presets are such documents, embedded) and their
// parsing. A SimSpec is a plain value: copy it freely, read it from any thread.
//
// Layout of the YAML (every key optional; defaults below, the presets override them):
//   name: ei-pyramid
//   seed: 1
//   sensor:    {width, height, bits: 8|16, full_well_e, read_noise_e, exposure, noise: bool}
//   optics:    {pixel_pitch_mm, projection_center_mm: Zc | null (telecentric)}
//   lights:    {count, elevation_deg, azimuth0_deg} or {directions: [[x, y, z], ...]}
//   transport: {frames, fps, speed_mm_s, jitter, drop, drop_list: [indices]}
//   render:    {supersample, fine_pitch_px, ambient, shadows, threads}
//   texture:   {mean, contrast, octaves, finest_px, source: noise|photo, photo, photo_dir, photo_scale_px,
//               textureless_px: [[x0, y0, x1, y1], ...]}
//   scene:     {type: flat|pyramid|steps|sphere|relief|heightmap, plate_height_mm, plate_tilt: [dH/dX, dH/dY],
//               center_mm: [X, Y], placement_jitter_px, ... per-type keys, see docs/simulator.md}

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/geometry.h"
#include "core/scan.h"

namespace ici::sim {

// Bad simulator parameters. what() names the key and what was expected.
class SpecError : public std::runtime_error {
public:
  using std::runtime_error::runtime_error;
};

// Axis-aligned rectangle on the object, mm.
struct RectMm {
  double x0 = 0.0;
  double y0 = 0.0;
  double x1 = 0.0;
  double y1 = 0.0;
  [[nodiscard]] bool contains(double x, double y) const { return x >= x0 && x <= x1 && y >= y0 && y <= y1; }
  [[nodiscard]] RectMm shrunk(double mx, double my) const { return {x0 + mx, y0 + my, x1 - mx, y1 - my}; }
};

struct SensorModel {
  int width = 320;
  int height = 240;
  int bitDepth = 8;           // 8 or 16; the full well maps onto the full DN range
  double fullWellE = 10000.0; // electrons at radiance 1 and exposure 1
  double readNoiseE = 8.0;    // electrons rms
  double exposure = 1.0;      // signal e- = radiance · fullWellE · exposure
  bool noise = true;
};

struct TransportSpec {
  int frames = 160;
  double fps = 200.0;
  double speedMmS = 10.139; // nominal stage speed
  double jitter = 0.0;      // relative amplitude of the smooth speed profile, in [0, 0.9]
  double drop = 0.0;        // fraction of frame indices dropped, seeded
  std::vector<int64_t> dropList;
  [[nodiscard]] double stepMm() const { return speedMmS / fps; }
};

struct RenderSpec {
  int supersample = 2;            // s×s samples per pixel
  double finePitchPx = 1.0 / 3.0; // object raster pitch in camera pixels
  double ambient = 0.15;          // radiance fraction that does not depend on the light direction
  bool shadows = true;
  int threads = 2;
};

// Default folder of the photographic textures: the sample images of Debian's opencv-doc package.
inline constexpr const char *kDefaultPhotoDir = "/usr/share/doc/opencv-doc/examples/data";

struct TextureSpec {
  double mean = 0.6;     // mean albedo
  double contrast = 0.5; // relative albedo modulation (0.05..0.1 = weakly textured; photo: 1 = the photo as is)
  int octaves = 5;
  double finestPx = 3.0;        // finest wavelength in camera pixels (≥ 2.5: not aliased)
  std::string source = "noise"; // noise | photo
  // photo: the image (a path, or a name in photoDir). parseSpec fills it from the seed when it is empty,
  // so the scan's parameters name the image used.
  std::string photo;
  std::string photoDir = kDefaultPhotoDir;
  double photoScalePx = 1.0;       // camera pixels per image pixel, nominal (the seed scales it by 0.8..1.25)
  std::vector<RectMm> textureless; // object rectangles of uniform albedo (mean·gain), any source
};

// A rectangular step (height > 0) or trench (height < 0) relative to the plate.
struct StepFeature {
  std::string name;
  double heightMm = 0.0; // signed, relative to the plate
  RectMm rect;
};

struct SceneSpec {
  std::string type = "flat"; // flat | pyramid | steps | sphere | relief | heightmap
  double plateHeightMm = 0.0;
  double plateTiltX = 0.0;    // dH/dX
  double plateTiltY = 0.0;    // dH/dY
  Point2 centerMm;            // centre of the feature (pyramid, sphere, heightmap)
  double heightMm = 0.4;      // pyramid / sphere cap height, relief amplitude, heightmap: height at gray 1
  double placementJitterPx = 0.0; // the seed moves center_mm and every feature by up to ± this, in X and Y
  double sizeMm = 2.0;        // pyramid base side, sphere cap base diameter
  double wavelengthPx = 24.0; // relief feature wavelength
  std::vector<StepFeature> steps;
  std::string heightmapFile;
  double heightmapOffsetMm = 0.0;
  double heightmapPitchMm = 0.0; // object pitch per image pixel; 0 = fit into the feature region
  bool heightmapSmooth = true;   // bilinear between image pixels
};

struct SimSpec {
  std::string name = "custom";
  uint64_t seed = 1;
  // Seed of the sensor noise alone (0 = derive from `seed`): the same scene scanned twice with
  // different noise, for temporal-noise measurements.
  uint64_t noiseSeed = 0;
  SensorModel sensor;
  Optics optics; // u0, v0 are set to the image centre
  std::vector<Light> lights;
  TransportSpec transport;
  RenderSpec render;
  TextureSpec texture;
  SceneSpec scene;
  // Object region that passes the middle third of the field of view (columns W/3..2W/3, rows H/3..2H/3
  // at some frame each) at the nominal scan: all features lie inside it.
  RectMm featureRegion;
  std::string resolvedYaml; // the merged parameter document, for the scan's `simulation:` block

  [[nodiscard]] ScanInfo scanInfo() const;
};

// Names of the embedded presets, in display order, with a one-line description each.
std::vector<std::pair<std::string, std::string>> presetList();
// The photographic textures a scene with texture.source photo and no texture.photo draws from (by its
// seed): file names in TextureSpec::photoDir.
const std::vector<std::string> &photoSet();
// The YAML text of a preset; throws SpecError for an unknown name.
std::string presetYaml(const std::string &name);

// Builds a spec: the preset (or empty for "custom"), then each YAML file merged over it (mappings merge
// key by key, everything else replaces), then each `key.path=value` override (value parsed as YAML).
// Unknown keys, wrong types and out-of-range values throw SpecError naming the key.
SimSpec buildSpec(const std::string &preset, const std::vector<std::string> &yamlFiles,
                  const std::vector<std::string> &overrides);
// Same from a YAML text (tests, daemon).
SimSpec specFromYaml(const std::string &yamlText, const std::vector<std::string> &overrides = {});

} // namespace ici::sim
