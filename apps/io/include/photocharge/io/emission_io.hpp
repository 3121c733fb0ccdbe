#pragma once
// EMISSION.toml reader and PLANT.json (photocharge.plant/1) writer/reader.
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <toml++/toml.h>

#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/emission/model.hpp"
#include "photocharge/emission/switching.hpp"
#include "photocharge/geometry/absorption_table.hpp"

namespace photocharge::io {

/// Reads EMISSION.toml; per-surface overrides are resolved against the table's surfaces (a name
/// the table does not know is an error). Throws InputError with file:line:col.
emission::EmissionConfig read_emission_config(const std::string& path, const AbsorptionTable& table);
/// The same from a parsed document (the Python module's dicts): `name` stands for the file in
/// messages, relative paths are against base_dir.
emission::EmissionConfig read_emission_config(const toml::table& doc, const std::string& name, const std::string& base_dir,
                                              const AbsorptionTable& table);
/// The same checks without a table (names of surfaces and sources are not checked): a study
/// validates its inputs before the first stage runs.
void validate_emission_config_file(const std::string& path);

/// The SHA-256 of the emission settings a traced rate depends on: each surface's yield, work
/// function, yield model and table, energy and angular laws; the peak fraction, the spectral
/// switch, the injection drive, the TM coupling, the sources' pulses and the drive phases of
/// [electrons]. Not the source powers (rates are per watt), the bias (checked on its own), the
/// capacitances (the field's), the electrons' count, seed or estimator (noise, not physics).
std::string emission_fingerprint(const emission::EmissionConfig& config);

/// Traced rates from the text of a rates.csv and the electrons.json beside it (the names for
/// messages), with the checks of `rates = "..."`: the table's fingerprint and mesh, every source
/// present, each rate within what its source emits. InputError otherwise.
emission::TracedRates traced_rates_of(const std::string& csv_name, const std::string& csv_text, const std::string& json_name,
                                      const nlohmann::json& electrons_json, const AbsorptionTable* table);

/// The SHA-256 of an absorption table's numbers (its JSON without the run's provenance, with the
/// mesh's SHA-256 and the seed): two tables of one sensor, source direction and seed share it.
std::string absorption_fingerprint(const AbsorptionTable& table);

/// Discharge curves (curves.csv text, DESIGN.md columns) and every equilibrium in the range
/// (equilibria.json's "equilibria" array, null entries where a curve has none) for the given
/// sources x biases over V_TM = vmin:step:vmax (inclusive).
struct Curves {
  std::string csv;
  nlohmann::json equilibria;
};
/// Limits of one set of curves (the command line, the study and Python alike): rows of
/// curves.csv and biases.
inline constexpr double kMaxCurveRows = 5e6;
inline constexpr std::size_t kMaxCurveBiases = 1000;
/// Throws InputError past those limits, before any work.
Curves discharge_curves(const emission::PhotoemissionModel& model, const emission::EmissionConfig& config,
                        const std::vector<int>& sources, const std::vector<double>& biases, double vmin_V, double step_V, double vmax_V);

inline constexpr const char* kPlantFormat = "photocharge.plant/1";

/// Gives an emission configuration the sensor's field capacitance (CAP.json): C_T unless the
/// configuration pins tm_capacitance_pF, and the couplings C_k. Returns a warning naming both
/// numbers when a pinned C_T differs from the sensor's by more than 5 %.
std::optional<std::string> apply_capacitance(emission::EmissionConfig& config, const SensorCapacitance& cap, const std::string& config_path);

/// JSON of the model's TM coupling (PLANT.json "tm_coupling", study.json).
nlohmann::json coupling_json(const emission::CouplingSummary& c);

/// PLANT.json's content: the actuator summary of emission/switching.hpp.
using PlantMode = emission::ActuatorMode;
using Plant = emission::ActuatorSummary;

nlohmann::json plant_json(const Plant& plant, const nlohmann::json& provenance);
Plant read_plant(const std::string& path);

}  // namespace photocharge::io
