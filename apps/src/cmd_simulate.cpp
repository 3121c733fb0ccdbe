// photocharge simulate SCENARIO.toml --out DIR
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <thread>

#include "commands.hpp"
#include "mpi_support.hpp"
#include "photocharge/apps/absorption_io.hpp"
#include "photocharge/apps/files.hpp"
#include "photocharge/apps/scenario_io.hpp"

namespace photocharge::cli {

ScenarioRun run_scenario(const io::Scenario& s, int threads, const std::atomic<bool>* stop, bool over_ranks) {
  const auto t0 = std::chrono::steady_clock::now();
  const int n = std::max(1, s.ensemble_seeds);
  std::vector<uint64_t> seeds(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) seeds[static_cast<std::size_t>(i)] = s.simulation.seed + static_cast<uint64_t>(i);
  std::vector<nlohmann::json> members(seeds.size());
  ScenarioRun out;
  // Realisation i has seed seed + i; each is a function of its seed only, so the statistics do
  // not depend on how the realisations are spread over threads.
  auto run_one = [&](std::size_t i) {
    control::SimulationConfig c = s.simulation;
    c.seed = seeds[i];
    control::SimulationResult r = control::simulate(*s.plant, c, s.controllers, stop);
    members[i] = io::controller_metrics_json(r.metrics, c.settle_band_mV);
    if (i == 0) out.first = std::move(r);
  };
  // Under MPI, realisation i runs on rank i % ranks (the first, the scenario's own seed, on rank
  // 0, which writes); each rank spreads its share over its threads.
  const std::size_t ranks = over_ranks ? static_cast<std::size_t>(mpi::size()) : 1, me = over_ranks ? static_cast<std::size_t>(mpi::rank()) : 0;
  std::vector<std::size_t> mine;
  for (std::size_t i = me; i < seeds.size(); i += ranks) mine.push_back(i);
  const int workers = threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  parallel_indices(mine.size(), workers, [&](std::size_t k) { run_one(mine[k]); });
  if (ranks > 1) {
    // Every rank's realisations to rank 0, as JSON text (exact: doubles print to round-trip).
    nlohmann::json part = nlohmann::json::array();
    for (std::size_t i : mine) part.push_back({{"i", i}, {"m", members[i]}});
    const std::vector<std::string> parts = mpi::gather(part.dump());
    for (const std::string& text : parts)
      for (const auto& e : nlohmann::json::parse(text)) members[e["i"].get<std::size_t>()] = e["m"];
    if (me != 0) {
      out.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      return out;  // only rank 0 assembles and writes
    }
  }
  out.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  out.metrics = io::metrics_json(out.first, s, out.wall_s);
  if (n > 1) out.metrics["ensemble"] = io::ensemble_json(members, seeds);
  io::require_finite(out.metrics, s.path);
  return out;
}

void write_simulation(const std::string& out, const control::SimulationResult& r, const std::vector<control::ControllerConfig>& controllers,
                      const nlohmann::json& metrics) {
  io::OutputSet outs;  // the series and the metrics together, or neither (nor a new empty folder)
  outs.folder(out);
  outs.stage((std::filesystem::path(out) / "timeseries.csv").string(), io::timeseries_csv(r, controllers));
  outs.stage((std::filesystem::path(out) / "metrics.json").string(), metrics.dump(1) + "\n");
  throw_if_stopped();
  outs.commit();
}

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
