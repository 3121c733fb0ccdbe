#pragma once
// Subcommand registration: each adds itself to the CLI11 app and sets `run` when selected.
#include <CLI/CLI.hpp>
#include <atomic>
#include <functional>
#include <string>

namespace photocharge::cli {

using Action = std::function<int()>;

void add_geometry(CLI::App& app, Action& run);
void add_inspect(CLI::App& app, Action& run);
void add_trace(CLI::App& app, Action& run);
void add_bench(CLI::App& app, Action& run);
void add_emission(CLI::App& app, Action& run);
void add_linearize(CLI::App& app, Action& run);
void add_simulate(CLI::App& app, Action& run);
void add_run(CLI::App& app, Action& run);

/// Set by SIGINT / SIGTERM; long runs check it and stop without writing output.
const std::atomic<bool>& stop_flag();
extern "C" void on_stop_signal(int);

/// "photocharge: warning: ..." on stderr.
void warn(const std::string& what);

}  // namespace photocharge::cli
