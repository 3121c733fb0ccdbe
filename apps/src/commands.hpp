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
/// matplotlib is there; false (with a warning) otherwise.
bool draw_map_figures(const std::string& dir, const std::string& fig_dir);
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

/// --seed: a whole number in 0..2^63-1 (digits only, so that "-1" or "1e3" are refused).
CLI::Validator seed_validator();

/// Set by SIGINT / SIGTERM; long runs check it and stop without writing output.
const std::atomic<bool>& stop_flag();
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

/// "photocharge: warning: ..." on stderr.
void warn(const std::string& what);

}  // namespace photocharge::cli
