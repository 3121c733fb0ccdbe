// photocharge simulate SCENARIO.toml --out DIR
#include <chrono>
#include <cstdio>
#include <filesystem>

#include "commands.hpp"
#include "photocharge/apps/files.hpp"
#include "photocharge/apps/scenario_io.hpp"

namespace photocharge::cli {

void add_simulate(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("simulate", "Closed-loop charge control: timeseries.csv and metrics.json");
  struct Opts {
    std::string scenario, out;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("SCENARIO", o->scenario, "SCENARIO.toml")->required();
  cmd->add_option("--out", o->out, "output folder")->required();
  cmd->callback([o, &run] {
    run = [o]() -> int {
      const io::Scenario s = io::read_scenario(o->scenario);
      for (const auto& w : s.warnings) warn(w);
      io::check_output_folder(o->out);
      for (const char* f : {"timeseries.csv", "metrics.json"}) io::check_output_target((std::filesystem::path(o->out) / f).string());
      const auto t0 = std::chrono::steady_clock::now();
      const control::SimulationResult r = control::simulate(*s.plant, s.simulation, s.controllers, &stop_flag());
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      io::make_directory(o->out);
      io::write_atomic((std::filesystem::path(o->out) / "timeseries.csv").string(), io::timeseries_csv(r, s.controllers));
      io::write_atomic((std::filesystem::path(o->out) / "metrics.json").string(), io::metrics_json(r, s, wall).dump(1) + "\n");
      for (const auto& m : r.metrics)
        if (m.diverged())
          std::fprintf(stderr, "photocharge: warning: %s diverged at t = %.6g s (|V_TM| above %.3g mV): its metrics are null\n",
                       m.name.c_str(), m.diverged_at_s, s.simulation.divergence_limit_mV);
        else
          std::fprintf(stderr, "photocharge: %-10s steady error max %.3g mV, rms %.3g mV\n", m.name.c_str(), m.steady_error_max_mV,
                       m.steady_error_rms_mV);
      std::fprintf(stderr, "photocharge: simulated %.0f s in %.2f s -> %s\n", s.simulation.duration_s, wall, o->out.c_str());
      return 0;
    };
  });
}

}  // namespace photocharge::cli
