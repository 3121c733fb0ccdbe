#pragma once
// The command line: each subcommand adds itself to the CLI11 app and sets `run` when selected;
// what it runs is an operation of photocharge::study.
#include <CLI/CLI.hpp>
#include <functional>

namespace photocharge::cli {

using Action = std::function<int()>;

void add_geometry(CLI::App& app, Action& run);
void add_inspect(CLI::App& app, Action& run);
void add_trace(CLI::App& app, Action& run);
void add_table(CLI::App& app, Action& run);
void add_map(CLI::App& app, Action& run);
void add_view(CLI::App& app, Action& run);
void add_capacitance(CLI::App& app, Action& run);
void add_field(CLI::App& app, Action& run);
void add_electrons(CLI::App& app, Action& run);
void add_emission(CLI::App& app, Action& run);
void add_linearize(CLI::App& app, Action& run);
void add_simulate(CLI::App& app, Action& run);
void add_run(CLI::App& app, Action& run);
void add_optimize(CLI::App& app, Action& run);
void add_sensitivity(CLI::App& app, Action& run);
void add_bench(CLI::App& app, Action& run);
/// `bench capacitance`, under the `bench` subcommand.
void add_bench_capacitance(CLI::App& bench, Action& run);
void add_bench_electrons(CLI::App& bench, Action& run);
void add_bench_ensemble(CLI::App& bench, Action& run);

/// An integer option: a whole number in min..max, written as digits (an optional '-'), so that
/// "1e3", "+5", "2.0" or a number outside the range are refused with one line naming the range.
CLI::Validator whole_number(long long min, long long max);
/// --seed: a whole number in 0..2^63-1.
CLI::Validator seed_validator();

}  // namespace photocharge::cli
