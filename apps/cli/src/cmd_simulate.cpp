// photocharge simulate SCENARIO.toml --out DIR
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <cstring>
#include <mutex>
#include <thread>

#include "cli.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/scenario_io.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/control/simulator.hpp"
#include <nlohmann/json.hpp>

namespace photocharge::cli {

void add_simulate(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("simulate", "Closed-loop charge control: timeseries.csv and metrics.json");
  struct Opts {
    std::string scenario, out;
    int threads = 0;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("SCENARIO", o->scenario, "SCENARIO.toml")->required();
  cmd->add_option("--out", o->out, "output folder")->required();
  cmd->add_option("--threads", o->threads, "worker threads for the realisations of an [ensemble] (default: all cores)");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      const io::Scenario s = io::read_scenario(o->scenario);
      for (const auto& w : s.warnings) warn(w);
      io::check_output_folder(o->out);
      for (const char* f : {"timeseries.csv", "metrics.json"}) io::check_output_target((std::filesystem::path(o->out) / f).string());
      const ScenarioRun run = run_scenario(s, cap_threads(o->threads, "--threads"), &stop_flag(), true);
      if (mpi::rank() != 0) return 0;  // rank 0 alone writes and reports
      const control::SimulationResult& r = run.first;
      const double wall = run.wall_s;
      write_simulation(o->out, r, s.controllers, run.metrics);
      for (const auto& m : r.metrics)
        if (m.diverged())
          std::fprintf(stderr, "photocharge: warning: %s diverged at t = %.6g s (|V_TM| above %.3g mV): its metrics are null\n",
                       m.name.c_str(), m.diverged_at_s, s.simulation.divergence_limit_mV);
        else
          std::fprintf(stderr, "photocharge: %-10s steady error max %.3g mV, rms %.3g mV\n", m.name.c_str(), m.steady_error_max_mV,
                       m.steady_error_rms_mV);
      if (run.metrics.contains("ensemble"))
        for (const auto& c : run.metrics["ensemble"]["controllers"]) {
          const auto& st = c["metrics"]["steady_error_rms_mV"];
          if (st["mean"].is_number())
            std::fprintf(stderr, "photocharge: %-10s ensemble of %d: steady error rms %.3g +- %.2g mV (q05 %.3g, q95 %.3g)\n",
                         c["name"].get<std::string>().c_str(), s.ensemble_seeds, st["mean"].get<double>(),
                         st["std"].is_number() ? st["std"].get<double>() : 0.0, st["q05"].get<double>(), st["q95"].get<double>());
        }
      std::fprintf(stderr, "photocharge: simulated %.0f s%s in %.2f s -> %s\n", s.simulation.duration_s,
                   s.ensemble_seeds > 1 ? (" x " + std::to_string(s.ensemble_seeds) + " seeds").c_str() : "", wall, o->out.c_str());
      return 0;
    };
  });
}

namespace {
/// Every metric and series value of two runs the same bit for bit.
bool same_run(const control::SimulationResult& a, const control::SimulationResult& b) {
  auto same = [](const std::vector<double>& x, const std::vector<double>& y) {
    return x.size() == y.size() && (x.empty() || std::memcmp(x.data(), y.data(), x.size() * sizeof(double)) == 0);
  };
  if (a.series.size() != b.series.size()) return false;
  for (std::size_t q = 0; q < a.series.size(); ++q) {
    const auto &x = a.series[q], &y = b.series[q];
    if (!same(x.vtm_mV, y.vtm_mV) || !same(x.u_mV_per_s, y.u_mV_per_s) || !same(x.error_mV, y.error_mV) || !same(x.fhat_mV_per_s, y.fhat_mV_per_s))
      return false;
    const auto &m = a.metrics[q], &n = b.metrics[q];
    const std::vector<double> mv{m.steady_error_max_mV, m.steady_error_rms_mV, m.iae_mV_s, m.ise_mV2_s, m.control_effort_mV, m.switches_per_s,
                                 m.saturated_fraction, m.observer_error_rms_mV_per_s};
    const std::vector<double> nv{n.steady_error_max_mV, n.steady_error_rms_mV, n.iae_mV_s, n.ise_mV2_s, n.control_effort_mV, n.switches_per_s,
                                 n.saturated_fraction, n.observer_error_rms_mV_per_s};
    if (!same(mv, nv)) return false;
  }
  return true;
}
}  // namespace

void add_bench_ensemble(CLI::App& bench, Action& run) {
  auto* cmd = bench.add_subcommand("ensemble",
                                   "A noise ensemble on one thread: one realisation against N seeds in SIMD lanes (JSON; lane 0 checked against the single run)");
  struct Opts {
    std::string scenario;
    int seeds = 0;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("SCENARIO", o->scenario, "SCENARIO.toml")->required();
  cmd->add_option("--seeds", o->seeds, "realisations, 1..100000 (default: the scenario's [ensemble] seeds, else 16)");
  cmd->callback([o, cmd, &run] {
    const bool given = cmd->count("--seeds") > 0;
    run = [o, given]() -> int {
      if (given && (o->seeds < 1 || o->seeds > 100000)) throw InputError("--seeds must be in 1..100000");
      const io::Scenario s = io::read_scenario(o->scenario);
      for (const auto& w : s.warnings) warn(w);
      const int n = o->seeds > 0 ? o->seeds : s.ensemble_seeds > 1 ? s.ensemble_seeds : 16;
      std::vector<uint64_t> seeds(static_cast<std::size_t>(n));
      for (int i = 0; i < n; ++i) seeds[static_cast<std::size_t>(i)] = s.simulation.seed + static_cast<uint64_t>(i);
      using clock = std::chrono::steady_clock;
      const auto t0 = clock::now();
      const control::SimulationResult one = control::simulate(*s.plant, s.simulation, s.controllers, &stop_flag());
      const auto t1 = clock::now();
      const std::vector<control::SimulationResult> all = control::simulate_lanes(*s.plant, s.simulation, s.controllers, seeds, &stop_flag());
      const auto t2 = clock::now();
      const double t_one = std::chrono::duration<double>(t1 - t0).count(), t_all = std::chrono::duration<double>(t2 - t1).count();
      const bool in_lanes = dynamic_cast<const control::LinearPlant*>(s.plant.get()) != nullptr ||
                            dynamic_cast<const control::PhotoemissionPlant*>(s.plant.get()) != nullptr;
      nlohmann::json j = {{"scenario", o->scenario},
                          {"seeds", n},
                          {"threads", 1},
                          {"lanes", in_lanes ? control::lanes_instruction_set() : "none (one seed at a time: a plant without lanes)"},
                          {"one_realisation_s", t_one},
                          {"ensemble_s", t_all},
                          {"ensemble_over_one_realisation", t_all / t_one},
                          {"seed_0_identical_to_the_single_run", same_run(all.front(), one)}};
      std::cout << j.dump() << "\n";
      return 0;
    };
  });
}

}  // namespace photocharge::cli
