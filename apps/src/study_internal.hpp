#pragma once
// The study runner's internals, shared by its three parts: configuration (study_config.cpp:
// STUDY.toml, the built-in default, sweep points, scenario texts), pipeline (study_pipeline.cpp:
// geometry -> trace -> emission -> scenarios into a folder) and report (study_report.cpp).
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <toml++/toml.h>
#include <vector>

#include "photocharge/apps/capacitance_io.hpp"
#include "photocharge/apps/emission_io.hpp"
#include "photocharge/apps/sensor_io.hpp"
#include "photocharge/apps/toml_reader.hpp"
#include "photocharge/geometry/analysis.hpp"

namespace photocharge::cli::study {

namespace fs = std::filesystem;
using nlohmann::json;

struct ScenarioSource {
  std::string name, text;  // text may hold @absorption, @emission, @plant
  std::string path;        // the user's file ("" = built in): its relative paths are against its folder
};

struct Sweep {
  std::string parameter;
  std::vector<std::unique_ptr<toml::node>> values;
  long long photons = 200000;
  std::string scenario;  // photoemission scenario to run per point ("" = none)
  double duration_s = 0; // > 0: override
};

struct StudyConfig {
  std::string path;
  std::string grs_text;       // GRS.toml text (built-in default when neither config nor sensor)
  std::string sensor_path;    // an existing sensor instead of the generator
  long long photons = 1000000;
  unsigned long long seed = 1;
  int threads = 0;
  std::string emission_text;
  std::string emission_path;  // the user's EMISSION.toml ("" = built in)
  std::vector<double> biases{-4, -3, -2, -1, 0, 1, 2, 3, 4};
  double vmin = -5, vstep = 0.01, vmax = 5, v0 = 0;
  std::vector<ScenarioSource> linear, photo;
  double duration_override_s = 0, hold_override_s = 0;
  std::vector<Sweep> sweeps;
  double capacitance_stderr = 3e-3;  ///< [capacitance] target_stderr: relative error of C_T (sweep points: at least 1e-2)
};


/// The built-in default study (the default sensor, the paper's scenarios and the photoemission ones).
StudyConfig default_study();
/// Reads STUDY.toml over the default; validates every input (the geometry and emission files,
/// every scenario, every sweep point) before anything runs. Throws InputError.
StudyConfig read_study(const std::string& path);
/// One sweep point: the study's GRS, emission and scenario texts with the value set.
void apply_sweep_value(const StudyConfig& c, const Sweep& sw, const toml::node& v, std::string& grs, std::string& em,
                       std::vector<ScenarioSource>& scen);
/// A scenario's text for this run: its relative paths made absolute (a user's file), the
/// placeholders replaced, the study's duration / hold overrides applied.
std::string scenario_text(const ScenarioSource& s, const StudyConfig& c, const std::string& abs, const std::string& em,
                          const std::string& plant, double duration_override);

struct Stage {
  std::string name;
  double seconds;
};

inline void progress(int i, int n, const std::string& what, double s) { std::fprintf(stderr, "[%d/%d] %-44s %7.2f s\n", i, n, what.c_str(), s); }

class Timer {
 public:
  Timer() : t0_(std::chrono::steady_clock::now()) {}
  double s() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }

 private:
  std::chrono::steady_clock::time_point t0_;
};


struct PipelineOut {
  io::LoadedSensor sensor;
  Pairing pairing;
  AbsorptionTable table;
  io::Plant plant;          ///< with the emission config's coupling (the paper's: decoupled)
  io::Plant plant_coupled;  ///< the field solution's C_T and couplings, capacitive
  io::SensorCapacitance capacitance;
  electrostatics::CapacitanceResult capacitance_result;
  json equilibria;
  std::map<std::string, json> metrics;  // per scenario
  std::vector<Stage> stages;
  double trace_photons_per_s = 0;
};

/// geometry -> trace -> emission -> linearize -> scenarios, into dir (display_dir: where it will be
/// once in place). `scenarios` selects the scenarios to run.
PipelineOut pipeline(const StudyConfig& c, const std::string& grs_text, const std::string& emission_text, const fs::path& dir,
                     const fs::path& display_dir, long long photons, const std::vector<const ScenarioSource*>& scenarios,
                     double duration_override, bool full, int& step, int nsteps, bool quiet);

/// "%.3g" of a metrics.json number, "-" where it is null.
std::string g3(double v);
std::string g3j(const json& v);
bool diverged(const json& cm);

/// report.md and study.json of a finished study, from the data it wrote.
struct ReportInputs {
  const std::string& study_path;
  const StudyConfig& config;
  const PipelineOut& main;
  const std::vector<const ScenarioSource*>& scenarios;
  const std::vector<Stage>& stages;
  bool figures;
  const std::string& figure_note;
  const std::string& sweep_csv;
};
std::string report_markdown(const ReportInputs& in);
json study_json(const ReportInputs& in, double wall_time_s);

}  // namespace photocharge::cli::study
