#pragma once
// Systematic uncertainty of an absorption table: the trace rerun with stated perturbations of
// the model (gold's n and k, a diffuse share, roughness, a constant reflectance, the sources' aim
// and position), each fraction's shift beside its statistical error. [systematics] in a
// SYSTEMATICS.toml (trace --systematics) or a STUDY.toml.
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "photocharge/io/systematics_io.hpp"
#include "photocharge/geometry/absorption_table.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/sensor_model.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::products {

using io::SystematicsSpec;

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
/// `each`, when given, is handed every perturbation's trace (with its recorded absorptions when
/// the options record them) as soon as it has run: the study flies its photoelectrons.
using PerturbedTrace = std::function<void(const Perturbation&, raytrace::TraceResult&&)>;
nlohmann::json run_systematics(const SensorModel& nominal_model, const Pairing& pairing, const raytrace::TraceOptions& options,
                               const AbsorptionTable& nominal, const SystematicsSpec& spec, std::vector<Perturbation> extra = {},
                               const PerturbedTrace& each = {});

/// The Markdown section and CSV (source,fraction,nominal,stat_stderr,perturbation,variant,value,
/// shift) of a "systematics" JSON value.
std::string systematics_markdown(const nlohmann::json& systematics);
std::string systematics_csv(const nlohmann::json& systematics);

}  // namespace photocharge::products
