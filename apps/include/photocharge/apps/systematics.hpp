#pragma once
// Systematic uncertainty of an absorption table: the trace rerun with stated perturbations of
// the model (gold's n and k, a diffuse share, roughness, a constant reflectance, the sources' aim
// and position), each fraction's shift beside its statistical error. [systematics] in a
// SYSTEMATICS.toml (trace --systematics) or a STUDY.toml.
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "photocharge/apps/toml_reader.hpp"
#include "photocharge/geometry/absorption_table.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/sensor_model.hpp"
#include "photocharge/raytrace/tracer.hpp"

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

/// One perturbed model: what it is and the model itself.
struct Perturbation {
  std::string name;     ///< optical_constants_scale, diffuse_fraction, ...
  std::string variant;  ///< "+", "-", "+u", ...
  double value = 0;
  SensorModel model;
  std::optional<Pairing> pairing;  ///< a changed mesh pairs anew; absent: the nominal's
};
std::vector<Perturbation> perturbations(const SensorModel& nominal, const SystematicsSpec& spec);

/// Traces every perturbation with the nominal's options (same seed: correlated sampling) and
/// returns ABSORPTION.json's "systematics": per perturbation and variant the shift of each
/// source's test_mass, housing, housing_paired, housing_unpaired and escaped fraction, and per
/// source and fraction the largest shift of each perturbation and their quadrature sum.
nlohmann::json run_systematics(const SensorModel& nominal_model, const Pairing& pairing, const raytrace::TraceOptions& options,
                               const AbsorptionTable& nominal, const SystematicsSpec& spec, std::vector<Perturbation> extra = {});

/// The Markdown section and CSV (source,fraction,nominal,stat_stderr,perturbation,variant,value,
/// shift) of a "systematics" JSON value.
std::string systematics_markdown(const nlohmann::json& systematics);
std::string systematics_csv(const nlohmann::json& systematics);

}  // namespace photocharge::io
