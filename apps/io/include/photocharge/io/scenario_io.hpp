#pragma once
// SCENARIO.toml (DESIGN.md): reader into the control module's plain structs, and the outputs
// timeseries.csv / metrics.json.
#include <functional>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>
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
  int ensemble_seeds = 1;  ///< [ensemble] seeds: realisations with seeds seed, seed + 1, ...
};

/// The photoemission plants built while reading a set of scenarios whose plant files do not change
/// meanwhile (a study's scenario pass): a scenario that names the same absorption, emission and
/// capacitance files, bias and power cap as an earlier one gets that plant's model, modes and
/// mode tables under its own environment, and its warnings, without reading or tabulating them
/// again. Safe to share between threads.
class PlantCache {
 public:
  struct Entry {
    std::shared_ptr<const control::PhotoemissionPlant> plant;
    std::vector<std::string> warnings;
  };
  /// The entry for key: the first caller builds it, a caller that comes while it is being built
  /// waits for it. A build that throws leaves no entry (its error is the builder's own; a waiter
  /// builds for itself and meets its own).
  std::shared_ptr<const Entry> get(const std::string& key, const std::function<std::shared_ptr<const Entry>()>& build);

 private:
  std::mutex mu_;
  std::map<std::string, std::shared_future<std::shared_ptr<const Entry>>> entries_;
};

/// Reads and validates a scenario; relative paths are against its folder. Throws InputError.
/// With open_references false, the files it names (absorption, emission, plant.json) are not
/// read and no plant is built: a study checks its scenarios before the files exist. With a
/// cache, a photoemission plant comes from it when it holds one for the same files and settings.
Scenario read_scenario(const std::string& path, bool open_references = true, PlantCache* cache = nullptr);
/// The same from a parsed document (the Python module's dicts): `name` stands for the file in
/// messages, relative paths are against base_dir.
Scenario read_scenario(const toml::table& doc, const std::string& name, const std::string& base_dir, bool open_references = true,
                       PlantCache* cache = nullptr);

std::string timeseries_csv(const control::SimulationResult& r, const std::vector<control::ControllerConfig>& controllers);
nlohmann::json metrics_json(const control::SimulationResult& r, const Scenario& s, double wall_time_s);
/// The per-controller metrics of one realisation as metrics.json's "controllers" holds them.
nlohmann::json controller_metrics_json(const std::vector<control::ControllerMetrics>& metrics, double settle_band_mV);
/// metrics.json's "ensemble" block: for every controller and every numeric metric, the mean, the
/// sample standard deviation (n - 1), the 5/50/95 % quantiles (linear interpolation between order
/// statistics, NumPy's default), the count of finite values and the values per seed (null where a
/// realisation diverged). members[i] is the "controllers" array of seed seeds[i].
nlohmann::json ensemble_json(const std::vector<nlohmann::json>& members, const std::vector<uint64_t>& seeds);

}  // namespace photocharge::io
