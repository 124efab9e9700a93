#include "tools/optics/optics_calc.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace ici {

OpticalSetup sensors2022Setup() { return OpticalSetup{}; }

// Blaschitz et al., EI 2021: 22 µm/px object pitch over 2320 × 1728 px, an ordinary (entocentric) lens.
// The paper's numbers fixed here are the pixel pitch and the field (1728 rows × 22 µm along v); the
// lens data (5.5 µm sensor pixel → M = 0.25, 8 mm entrance pupil 300 mm above the belt, NA not
// limiting) are plausible assumptions for such a line, not values from the paper.
OpticalSetup ei2021Setup() {
  OpticalSetup s;
  s.name = "ei2021";
  s.wavelengthUm = 0.54;
  s.objectiveNa = 1.0;
  s.apertureMm = 8.0;
  s.pixelUm = 5.5;
  s.magnification = 0.25;
  s.fieldMm = 1728 * 0.022;
  s.zcMm = 300.0;
  return s;
}

OpticalPerformance computeOptics(const OpticalSetup &s) {
  const auto require = [](bool ok, const char *what) {
    if (!ok)
      throw std::invalid_argument(std::string("ici-optics: ") + what);
  };
  require(s.wavelengthUm > 0.0 && std::isfinite(s.wavelengthUm), "wavelength must be > 0");
  require(s.objectiveNa > 0.0 && s.objectiveNa <= 1.0, "objective NA must be in (0, 1]");
  require(s.apertureMm > 0.0 && std::isfinite(s.apertureMm), "aperture must be > 0");
  require(s.pixelUm > 0.0 && std::isfinite(s.pixelUm), "pixel size must be > 0");
  require(s.magnification > 0.0 && std::isfinite(s.magnification), "magnification must be > 0");
  require(s.fieldMm > 0.0 && std::isfinite(s.fieldMm), "field must be > 0");
  require(!s.zcMm || (std::isfinite(*s.zcMm) && *s.zcMm != 0.0), "zc must be finite and non-zero");

  OpticalPerformance p;
  // Eq. 1: the cone from an object point at h = 0 to the entrance pupil (diameter D at distance |Zc|),
  // capped by the objective. A telecentric pupil lies at infinity: the objective NA alone applies.
  p.naEff = s.objectiveNa;
  if (s.zcMm)
    p.naEff = std::min(s.objectiveNa, std::sin(std::atan(s.apertureMm / (2.0 * std::fabs(*s.zcMm)))));
  // Eq. 2: object-space pixel pitch.
  p.objectPixelUm = s.pixelUm / s.magnification;
  // Eq. 3: Rayleigh resolution of incoherent imaging.
  p.resXyUm = 0.61 * s.wavelengthUm / p.naEff;
  // Eq. 4: full depth of field ±λ/NA²: there the paraxial axial intensity of the point-spread function,
  // [sin(x)/x]² with x = π·z·NA²/(2λ), has fallen to 4/π² ≈ 41 % of its peak (docs/optics.md).
  p.dofUm = 2.0 * s.wavelengthUm / (p.naEff * p.naEff);
  p.samplingFactor = p.resXyUm / p.objectPixelUm;
  if (s.zcMm) {
    // Eq. 5: viewing angle at the field edge along v, seen from the projection centre.
    p.tanAlphaT = 0.5 * s.fieldMm / std::fabs(*s.zcMm);
    p.alphaTDeg = std::atan(p.tanAlphaT) * 180.0 / M_PI;
    // Eq. 6: a point crossing the field is seen between −α_t and +α_t; a height h moves it by
    // 2·tan α_t·h relative to the reference plane, so one pixel of disparity is h = p / (2 tan α_t).
    p.resZUm = p.objectPixelUm / (2.0 * p.tanAlphaT);
    // Eq. 7: distinguishable height levels within the depth of field.
    p.depthLevels = p.dofUm / *p.resZUm;
  }
  return p;
}

namespace {

double parseNumber(const std::string &option, const std::string &value) {
  std::size_t used = 0;
  double v = 0.0;
  try {
    v = std::stod(value, &used);
  } catch (const std::exception &) {
    used = 0;
  }
  if (used != value.size() || value.empty())
    throw std::invalid_argument("ici-optics: " + option + " expects a number, got '" + value + "'");
  return v;
}

} // namespace

std::string opticsUsage() {
  return "usage: ici-optics [--preset sensors2022|ei2021] [--wavelength-um X] [--na X] [--aperture-mm X]\n"
         "                  [--pixel-um X] [--magnification X] [--field-mm X] [--zc-mm X | --telecentric]\n"
         "                  [--json]\n"
         "Prints effective NA, lateral resolution, depth of field, viewing angle and depth resolution\n"
         "(docs/optics.md). Without options: the Sensors 2022 microscope. Options after --preset override "
         "it.\n";
}

OpticsCommand parseOpticsArgs(const std::vector<std::string> &args) {
  OpticsCommand cmd;
  // The preset first, wherever it stands, so that the other options always override it.
  for (std::size_t i = 0; i < args.size(); ++i)
    if (args[i] == "--preset") {
      if (i + 1 >= args.size())
        throw std::invalid_argument("ici-optics: --preset needs a name");
      const std::string &name = args[i + 1];
      if (name == "sensors2022")
        cmd.setup = sensors2022Setup();
      else if (name == "ei2021")
        cmd.setup = ei2021Setup();
      else
        throw std::invalid_argument("ici-optics: unknown preset '" + name + "' (sensors2022, ei2021)");
    }
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string &a = args[i];
    if (a == "--help" || a == "-h") {
      cmd.help = true;
      continue;
    }
    if (a == "--json") {
      cmd.json = true;
      continue;
    }
    if (a == "--telecentric") {
      cmd.setup.zcMm.reset();
      cmd.setup.name = "custom";
      continue;
    }
    double *target = nullptr;
    bool zc = false;
    if (a == "--wavelength-um")
      target = &cmd.setup.wavelengthUm;
    else if (a == "--na")
      target = &cmd.setup.objectiveNa;
    else if (a == "--aperture-mm")
      target = &cmd.setup.apertureMm;
    else if (a == "--pixel-um")
      target = &cmd.setup.pixelUm;
    else if (a == "--magnification")
      target = &cmd.setup.magnification;
    else if (a == "--field-mm")
      target = &cmd.setup.fieldMm;
    else if (a == "--zc-mm")
      zc = true;
    else if (a != "--preset")
      throw std::invalid_argument("ici-optics: unknown option '" + a + "'");
    if (i + 1 >= args.size())
      throw std::invalid_argument("ici-optics: " + a + " needs a value");
    const std::string &value = args[++i];
    if (a == "--preset")
      continue; // handled above
    const double v = parseNumber(a, value);
    if (zc) {
      cmd.setup.zcMm = v;
      cmd.setup.name = "custom";
    } else {
      *target = v;
      cmd.setup.name = "custom";
    }
  }
  return cmd;
}

std::string formatOptics(const OpticalSetup &s, const OpticalPerformance &p, bool json) {
  char buf[2048];
  char zcText[32] = "";
  if (s.zcMm)
    std::snprintf(zcText, sizeof zcText, "%g", *s.zcMm);
  const std::string zc = s.zcMm ? std::string(zcText) : std::string(json ? "null" : "telecentric");
  if (json) {
    char resZ[32] = "null", levels[32] = "null";
    if (p.resZUm)
      std::snprintf(resZ, sizeof resZ, "%.6g", *p.resZUm);
    if (p.depthLevels)
      std::snprintf(levels, sizeof levels, "%.6g", *p.depthLevels);
    std::snprintf(buf, sizeof buf,
                  "{\"setup\": \"%s\", \"wavelength_um\": %g, \"objective_na\": %g, \"aperture_mm\": %g, "
                  "\"pixel_um\": %g, \"magnification\": %g, \"field_mm\": %g, \"zc_mm\": %s, "
                  "\"na_eff\": %.6g, \"object_pixel_um\": %.6g, \"res_xy_um\": %.6g, \"dof_um\": %.6g, "
                  "\"tan_alpha_t\": %.6g, \"alpha_t_deg\": %.6g, \"res_z_um\": %s, \"depth_levels\": %s, "
                  "\"sampling_factor\": %.6g}\n",
                  s.name.c_str(), s.wavelengthUm, s.objectiveNa, s.apertureMm, s.pixelUm, s.magnification,
                  s.fieldMm, zc.c_str(), p.naEff, p.objectPixelUm, p.resXyUm, p.dofUm, p.tanAlphaT,
                  p.alphaTDeg, resZ, levels, p.samplingFactor);
    return buf;
  }
  std::string out;
  std::snprintf(buf, sizeof buf,
                "set-up %s: lambda %g um, objective NA %g, aperture %g mm, pixel %g um, M %g, field %g mm, "
                "Zc %s mm\n",
                s.name.c_str(), s.wavelengthUm, s.objectiveNa, s.apertureMm, s.pixelUm, s.magnification,
                s.fieldMm, zc.c_str());
  out += buf;
  std::snprintf(buf, sizeof buf,
                "Eq.1 NA_eff         %.4f\n"
                "Eq.2 object pixel   %.3f um\n"
                "Eq.3 res_xy         %.2f um   (%.1f px: %s)\n"
                "Eq.4 DOF            %.1f um\n",
                p.naEff, p.objectPixelUm, p.resXyUm, p.samplingFactor,
                p.samplingFactor >= 2.0 ? "pixel samples the optics" : "pixel-limited", p.dofUm);
  out += buf;
  if (p.resZUm) {
    std::snprintf(buf, sizeof buf,
                  "Eq.5 tan alpha_t    %.4f   (alpha_t %.2f deg)\n"
                  "Eq.6 res_z          %.2f um\n"
                  "Eq.7 depth levels   %.0f   (DOF / res_z)\n",
                  p.tanAlphaT, p.alphaTDeg, *p.resZUm, *p.depthLevels);
  } else {
    std::snprintf(buf, sizeof buf,
                  "Eq.5 tan alpha_t    0 (telecentric: no parallax, no depth from matching)\n");
  }
  out += buf;
  return out;
}

} // namespace ici
