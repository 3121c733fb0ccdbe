#pragma once
// SCENARIO.toml (DESIGN.md): reader into the control module's plain structs, and the outputs
// timeseries.csv / metrics.json.
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <toml++/toml.h>

#include "photocharge/control/simulator.hpp"

namespace photocharge::io {

struct Scenario {
  std::string path;
  control::SimulationConfig simulation;
  std::unique_ptr<control::Plant> plant;
  std::string plant_model;  ///< "linear" | "photoemission"
  std::vector<control::ControllerConfig> controllers;
  nlohmann::json resolved;  ///< the resolved configuration, for provenance
  std::vector<std::string> warnings;  ///< for the user (e.g. a pinned C_T far from the sensor's)
};

/// Reads and validates a scenario; relative paths are against its folder. Throws InputError.
/// With open_references false, the files it names (absorption, emission, plant.json) are not
/// read and no plant is built: a study checks its scenarios before the files exist.
Scenario read_scenario(const std::string& path, bool open_references = true);
/// The same from a parsed document (the Python module's dicts): `name` stands for the file in
/// messages, relative paths are against base_dir.
Scenario read_scenario(const toml::table& doc, const std::string& name, const std::string& base_dir, bool open_references = true);

std::string timeseries_csv(const control::SimulationResult& r, const std::vector<control::ControllerConfig>& controllers);
nlohmann::json metrics_json(const control::SimulationResult& r, const Scenario& s, double wall_time_s);

}  // namespace photocharge::io
