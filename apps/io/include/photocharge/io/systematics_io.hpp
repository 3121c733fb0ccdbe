#pragma once
// [systematics] of a SYSTEMATICS.toml (trace --systematics) or a STUDY.toml: which perturbations
// of the model a trace is rerun with, and how far (photocharge/products/systematics.hpp runs them).
#include <string>

#include "photocharge/io/toml_reader.hpp"

namespace photocharge::io {

struct SystematicsSpec {
  double optical_constants_scale = -1;  ///< n, k of every Fresnel material x (1 +- this); < 0: not run
  double diffuse_fraction = -1;         ///< specular materials become mixed with this Lambertian share
  double roughness = -1;                ///< specular materials become GGX with this alpha
  double reflectance_delta = -1;        ///< constant-reflectance materials +- this (clamped to [0, 1])
  double source_aim_deg = -1;           ///< every source's axis tilted by +- this about two perpendicular axes
  double source_position_mm = -1;       ///< every source moved by +- this across its axis, two directions
  double port_position_mm = -1;         ///< studies with the generator: every port (and its source) moved +- this in its wall
  long long photons = 0;                ///< per trace (0: the nominal trace's)
  bool empty() const;
};

/// Reads the [systematics] table (every key range-checked; at least one perturbation).
SystematicsSpec read_systematics(const TomlReader& table);
/// Reads [systematics] from a SYSTEMATICS.toml.
SystematicsSpec read_systematics_file(const std::string& path);

}  // namespace photocharge::io
