#pragma once
// The absorption table (ABSORPTION.json, photocharge.absorption/1) as plain data: what the ray
// tracer produces and the emission model consumes. Fractions are of each source's emitted power.
#include <optional>
#include <string>
#include <vector>

#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge {

struct AbsorptionSurface {
  std::string name;
  Body body = Body::housing;
  Electrode electrode = Electrode::ground;
  double area_m2 = 0.0;
};

/// A (test mass, housing surface) pair, geometric (see DESIGN.md "Pairs").
struct PairGeometry {
  std::string housing;
  double tm_area_m2 = 0.0;
  double housing_area_m2 = 0.0;
  double gap_m = 0.0;
};

struct SurfaceAbsorption {
  std::string name;
  double absorbed = 0.0;
  double stderr_ = 0.0;
};

struct PairAbsorption {
  std::string housing;
  double tm_absorbed = 0.0;
  double housing_absorbed = 0.0;
  double tm_stderr = 0.0;
  double housing_stderr = 0.0;
  std::vector<double> tm_spectrum;       ///< per wavelength bin, sums to tm_absorbed
  std::vector<double> housing_spectrum;  ///< per wavelength bin, sums to housing_absorbed
};

/// A sum over several surfaces or pairs with its own batch-means standard error (the surfaces'
/// errors do not add in quadrature: their tallies are correlated within a chunk).
struct GroupAbsorption {
  std::string name;  ///< `housing_paired` | `housing_unpaired` | electrode.\<role\> (housing surfaces of that role)
  double absorbed = 0.0;
  double stderr_ = 0.0;
};

struct SourceAbsorption {
  std::string name;
  double center_nm = 250.0;
  double fwhm_nm = 0.0;
  long long photons = 0;
  double escaped = 0.0;
  double escaped_stderr = 0.0;
  double terminated = 0.0;          ///< weight left at the bounce limit
  double test_mass_absorbed = 0.0, test_mass_stderr = 0.0;  ///< all TM surfaces
  double housing_absorbed = 0.0, housing_stderr = 0.0;      ///< all housing surfaces (grooves included)
  std::vector<SurfaceAbsorption> surfaces;
  std::vector<PairAbsorption> pairs;
  /// housing_paired (the pairs' housing side), housing_unpaired (housing facing no TM: grooves,
  /// port walls), electrode.\<role\> for every role present on the housing; empty in tables written
  /// before they existed.
  std::vector<GroupAbsorption> groups;
  const GroupAbsorption* find_group(const std::string& name) const;
};

struct AbsorptionTable {
  std::vector<double> wavelength_bins_nm;  ///< bin centres
  std::vector<AbsorptionSurface> surfaces;
  std::vector<PairGeometry> pairs;
  std::vector<SourceAbsorption> sources;
  // provenance
  std::string version;
  std::string sensor;
  std::string mesh_sha256;
  unsigned long long seed = 0;
  long long photons_per_source = 0;
  int threads = 0;
  double wall_time_s = 0.0;

  const SourceAbsorption* find_source(const std::string& name) const;
  const AbsorptionSurface* find_surface(const std::string& name) const;
};

}  // namespace photocharge
