#pragma once
// SENSOR.toml (DESIGN.md) and GRS.toml readers and writers, and optical-constant tables.
#include <string>
#include <toml++/toml.h>
#include <vector>

#include "photocharge/geometry/grs.hpp"
#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge::io {

struct LoadedSensor {
  SensorModel model;
  std::string path;        ///< the SENSOR.toml
  std::string mesh_path;   ///< resolved mesh file
  std::string mesh_sha256;
  std::string unit;
  // [trace] options of SENSOR.toml
  bool polarization = false;   ///< Stokes tracking along specular paths
  int max_bounces = 1000;
  double roulette_weight = 1e-4;
  std::vector<std::string> warnings;  ///< checks that may be meant (the commands print them)
};

/// Reads SENSOR.toml and its mesh. Throws InputError with file:line:col.
LoadedSensor read_sensor(const std::string& path);

/// The SENSOR.toml at `path` as text that works from any folder: its mesh and optical-constant
/// files named by absolute paths (built-in table names are kept).
std::string relocatable_sensor_text(const std::string& path);

/// SENSOR.toml text for a model whose mesh is written to `mesh_file` (relative) in `unit`.
std::string sensor_toml(const SensorModel& model, const std::string& mesh_file, const std::string& unit);

/// Optical constants: the built-in "Au-JC1972" (Johnson & Christy 1972), or a CSV file with
/// header wavelength_nm,n,k (relative paths against base_dir). Throws InputError.
OpticalConstants load_optical_constants(const std::string& name_or_path, const std::string& base_dir);

/// A numeric CSV with exactly these header columns ('#' comments and blank lines skipped): per
/// data row its line number and its finite values. Throws InputError(file:line:col).
std::vector<std::pair<int, std::vector<double>>> parse_numeric_csv(const std::string& text, const std::string& file,
                                                                   const std::vector<std::string>& columns);

/// GRS.toml: every key optional, defaults from default_grs_config(); a [[electrodes]], [[ports]]
/// or [[sources]] list replaces the default list.
GrsConfig read_grs_config(const std::string& path);
/// The same from a parsed document (the Python module's Sensor.default(**overrides)).
GrsConfig read_grs_config(const toml::table& doc, const std::string& name);
std::string grs_toml(const GrsConfig& config);
/// The generated sensor in memory, ready to trace: build_grs() and its materials' optical
/// constants loaded (the built-in "Au-JC1972" or a CSV path against base_dir), as read_sensor
/// gives them for the sensor.toml that `photocharge geometry` writes.
SensorModel build_sensor(const GrsConfig& config, const std::string& base_dir = ".");

}  // namespace photocharge::io
