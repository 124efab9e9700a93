#pragma once
// Resolution, depth of field and depth resolution of an inline computational-imaging set-up from its
// optics (docs/optics.md derives each equation; Eq. numbers refer to that document). Value types and
// pure functions; thread-safe.

#include <optional>
#include <string>
#include <vector>

namespace ici {

struct OpticalSetup {
  std::string name = "sensors2022";
  double wavelengthUm = 0.54;        // centre wavelength of the lights
  double objectiveNa = 0.1;          // the objective's own NA: caps the effective NA
  double apertureMm = 0.82;          // effective aperture: entrance-pupil diameter at the projection centre
  double pixelUm = 3.45;             // sensor pixel pitch
  double magnification = 4.93;       // sensor / object
  double fieldMm = 1.2;              // object field along the transport axis v
  std::optional<double> zcMm = -4.8; // signed projection-centre distance (DESIGN §1); nullopt = telecentric
};

struct OpticalPerformance {
  double naEff = 0.0;                // Eq. 1
  double objectPixelUm = 0.0;        // Eq. 2, object-space pixel pitch p
  double resXyUm = 0.0;              // Eq. 3, lateral (Rayleigh) resolution
  double dofUm = 0.0;                // Eq. 4, full depth of field
  double tanAlphaT = 0.0;            // Eq. 5, tangent of the largest viewing angle along v (0: telecentric)
  double alphaTDeg = 0.0;            // the same angle in degrees
  std::optional<double> resZUm;      // Eq. 6, depth resolution (one pixel of disparity); none if telecentric
  std::optional<double> depthLevels; // Eq. 7, DOF / res_z
  double samplingFactor = 0.0; // res_xy / p: > 2 means the pixel samples the optical resolution (Nyquist)
};

// The Sensors 2022 hypercentric microscope (the defaults above) and the EI 2021 entocentric line.
OpticalSetup sensors2022Setup();
OpticalSetup ei2021Setup();

// Throws std::invalid_argument naming the offending quantity when the set-up is not physical.
OpticalPerformance computeOptics(const OpticalSetup &setup);

// Command line of ici-optics (without argv[0]). --preset selects the starting set-up, later options
// override it, in any order. Throws std::invalid_argument with a message for the user. help is set
// when --help was given.
struct OpticsCommand {
  OpticalSetup setup;
  bool json = false;
  bool help = false;
};
OpticsCommand parseOpticsArgs(const std::vector<std::string> &args);
std::string opticsUsage();

// Human-readable report (or one JSON object) of the set-up and its performance.
std::string formatOptics(const OpticalSetup &setup, const OpticalPerformance &perf, bool json);

} // namespace ici
