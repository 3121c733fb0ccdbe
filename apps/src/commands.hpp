#pragma once
// Subcommand registration: each adds itself to the CLI11 app and sets `run` when selected.
#include <CLI/CLI.hpp>
#include <atomic>
#include <functional>
#include <string>
#include <vector>

namespace photocharge::cli {

using Action = std::function<int()>;

void add_geometry(CLI::App& app, Action& run);
void add_inspect(CLI::App& app, Action& run);
void add_trace(CLI::App& app, Action& run);
void add_bench(CLI::App& app, Action& run);
void add_table(CLI::App& app, Action& run);
void add_map(CLI::App& app, Action& run);
/// Writes plots.py into dir and runs it with args (no shell), its output in dir/plots.log.
enum class PlotOutcome { drawn, no_matplotlib, failed };
PlotOutcome run_plots(const std::string& dir, const std::vector<std::string>& args);
/// Draws the map figures (plots.py --map DIR FIG_DIR, written into DIR) when python3 with
/// matplotlib is there; false (with a warning) when it is not; a failed drawing is an IoError
/// with the log's last line.
bool draw_map_figures(const std::string& dir, const std::string& fig_dir);
/// The last line of a plots.log (for an error message), at most 300 characters.
std::string last_log_line(const std::string& log);
}  // namespace photocharge::cli
namespace photocharge::io {
struct MapData;
}
namespace photocharge::cli {
/// map.json, density.npy and stderr.npy into dir.
void write_map_files(const std::string& dir, const io::MapData& data);
void add_emission(CLI::App& app, Action& run);
void add_linearize(CLI::App& app, Action& run);
void add_simulate(CLI::App& app, Action& run);
void add_run(CLI::App& app, Action& run);
void add_capacitance(CLI::App& app, Action& run);
/// `bench capacitance`, under the `bench` subcommand.
void add_bench_capacitance(CLI::App& bench, Action& run);

}  // namespace photocharge::cli
#include <nlohmann/json.hpp>
#include "photocharge/apps/sensor_io.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "photocharge/electrostatics/capacitance.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/apps/capacitance_io.hpp"
#include "photocharge/apps/emission_io.hpp"
#include <memory>
namespace photocharge::cli {
// What `photocharge trace` and the Python module's trace() share, so that both write the same
// ABSORPTION.json for the same inputs.
struct TraceRequest {
  long long photons = 1000000;
  unsigned long long seed = 1;
  long long threads = 0;
  double target_stderr = 0;
  long long max_photons = 100000000;
  bool triangle_tallies = false;
};
/// This process's share of a trace over the MPI ranks (mpi_support.hpp): chunk c of a wave on
/// rank c % ranks, the wave of one process at the largest rank's thread count.
raytrace::ChunkSplit chunk_split_over_ranks(int threads);
/// Range checks of --photons, --target-stderr, --max-photons (InputError).
void check_trace_request(long long photons, double target_stderr, long long max_photons);
/// The trace options of a request on a loaded sensor (its [trace] keys), validated for tracing.
raytrace::TraceOptions trace_options(const io::LoadedSensor& sensor, const TraceRequest& request);
/// Sets the table's provenance and returns ABSORPTION.json's content (without systematics).
nlohmann::json absorption_output_json(raytrace::TraceResult& result, const raytrace::TraceOptions& options, const std::string& sensor_path,
                                      const std::string& mesh_sha256, double wall_s, long long photons_requested, long long max_photons);

/// The sensor's description as `photocharge inspect --json` prints it (without a CAP.json).
nlohmann::json inspect_json(const io::LoadedSensor& sensor, const MeshChecks& checks, const Pairing& pairing);
/// The walk-on-spheres options of `photocharge capacitance` (range checks; the TM must be present
/// and closed) and CAP.json's content (the result in `result`).
electrostatics::CapacitanceOptions capacitance_options(const io::LoadedSensor& sensor, const MeshChecks& checks, double target_rel_stderr,
                                                       unsigned long long seed, long long threads, long long max_walks);
/// Refuses (exit 1, std::runtime_error) a walk-on-spheres C_T that its own error does not resolve
/// (C_T <= 3 standard errors, negative included).
void check_capacitance_result(const electrostatics::CapacitanceResult& r, const std::string& sensor);
/// A warning when the walk cap stopped the walks before the target error; empty otherwise.
std::string capacitance_target_warning(const electrostatics::CapacitanceResult& r, double target_rel_stderr);
nlohmann::json capacitance_output_json(const io::LoadedSensor& sensor, const Pairing& pairing, const electrostatics::CapacitanceOptions& options,
                                       electrostatics::CapacitanceResult& result);

/// An emission model on an absorption table, as `photocharge emission` and `linearize` build it
/// (a CAP.json's C_T and couplings applied; every source of the table must have a power).
struct EmissionSetup {
  AbsorptionTable table;
  emission::EmissionConfig config;
  std::unique_ptr<emission::PhotoemissionModel> model;
  std::vector<int> sources;  ///< the sources a command works on (all unless --source)
  std::string absorption_name, config_name, capacitance_name;
  std::vector<std::string> warnings;
  /// The provenance block of equilibria.json and PLANT.json.
  nlohmann::json provenance() const;
};
EmissionSetup emission_setup(AbsorptionTable table, emission::EmissionConfig config, const std::string& absorption_name,
                             const std::string& config_name, const std::string& capacitance_name, const io::SensorCapacitance* capacitance);
/// PLANT.json's content at the operating point v0 (V), with the authority at a power cap when
/// max_power_nW > 0 (0 = none).
nlohmann::json plant_output_json(const EmissionSetup& setup, double v0_V, double max_power_nW);

}  // namespace photocharge::cli
#include "photocharge/apps/scenario_io.hpp"
namespace photocharge::cli {
/// A scenario run as `photocharge simulate` runs it: the realisation of its seed (time series and
/// metrics.json's "controllers") and, with [ensemble] seeds = N > 1, the N realisations' statistics
/// (metrics.json's "ensemble"), the realisations on `threads` workers (0 = all cores).
struct ScenarioRun {
  control::SimulationResult first;
  nlohmann::json metrics;
  double wall_s = 0;
};
/// over_ranks: under mpirun, realisation i on rank i % ranks and rank 0 alone gets the result
/// (`photocharge simulate`); false: this process runs them all (a study's scenario, Python).
ScenarioRun run_scenario(const io::Scenario& scenario, int threads, const std::atomic<bool>* stop, bool over_ranks = false);
/// sensor.<format> (mm) and its sensor.toml into `dir` as one set (geometry --out, Sensor.save).
void write_sensor_files(const std::string& dir, const SensorModel& model, const std::string& format);
/// timeseries.csv and metrics.json into `out` as one set (the folder created if missing, and
/// removed again if the set is not written).
void write_simulation(const std::string& out, const control::SimulationResult& r, const std::vector<control::ControllerConfig>& controllers,
                      const nlohmann::json& metrics);

/// --seed: a whole number in 0..2^63-1 (digits only, so that "-1" or "1e3" are refused).
CLI::Validator seed_validator();

/// Set by SIGINT / SIGTERM; long runs check it and stop without writing output.
const std::atomic<bool>& stop_flag();
/// Sets / clears the stop flag from inside the process (the Python module's KeyboardInterrupt).
void request_stop();
void clear_stop();
/// Throws Interrupted when a stop was asked for.
void throw_if_stopped();
/// How long a command has to stop by itself after SIGINT / SIGTERM before the process removes
/// its temporary outputs and ends (exit 1).
inline constexpr int kStopGraceMs = 800;
/// Blocks SIGINT / SIGTERM in every thread and starts the watchdog that receives them. Call first
/// in main, before any thread exists.
void install_stop_signals();
/// Called when main returns: the watchdog no longer ends the process.
void finish_process();
/// Runs a program without a shell (argv[0] is a path or a name looked up in PATH), stdin from /dev/null, stdout
/// and stderr to log_path ("" = /dev/null); returns its exit status (-1 if it could not start
/// or was killed by a signal). A stop request kills it and throws Interrupted.
int run_program(const std::vector<std::string>& argv, const std::string& log_path);

/// A thread count as asked for (0 = all cores), capped at 4 x the cores with a warning; a
/// negative one is an InputError naming `what`.
int cap_threads(long long requested, const std::string& what);

/// Runs work(i) for i in [0, n) on `workers` threads (the caller's among them). After a failure
/// no further index starts; the failure of the lowest index is rethrown, so which error is
/// reported does not depend on the threads.
void parallel_indices(std::size_t n, int workers, const std::function<void(std::size_t)>& work);

/// "photocharge: warning: ..." on stderr.
void warn(const std::string& what);

}  // namespace photocharge::cli
