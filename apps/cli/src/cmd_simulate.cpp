// photocharge simulate SCENARIO.toml --out DIR
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <thread>

#include "cli.hpp"
#include "photocharge/study/mpi.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/scenario_io.hpp"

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

}  // namespace photocharge::cli
