// photocharge capacitance SENSOR.toml [--target-stderr REL] [--seed S] [--threads T] [--json] --out CAP.json
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <iostream>

#include "cli.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/field_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/electrostatics/capacitance.hpp"
#include "photocharge/geometry/analysis.hpp"

namespace photocharge::cli {

void add_capacitance(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("capacitance", "The TM's capacitance to every housing surface from the mesh (walk on spheres; CAP.json)");
  struct Opts {
    std::string sensor, out, field;
    double target = 2e-3;
    unsigned long long seed = 1;
    int threads = 0;
    long long max_walks = 100000000;
    std::string gauss = "mid-gap";
    bool json = false, quiet = false;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("SENSOR", o->sensor, "SENSOR.toml")->required();
  cmd->add_option("--out", o->out, "CAP.json")->required();
  cmd->add_option("--target-stderr", o->target, "relative standard error of C_T to reach (default 2e-3)");
  cmd->add_option("--seed", o->seed, "random seed (default 1)")->check(seed_validator());
  cmd->add_option("--threads", o->threads, "worker threads (default: all cores)");
  cmd->add_option("--max-walks", o->max_walks, "walk cap (default 1e8)");
  cmd->add_option("--gauss-surface", o->gauss,
                  "mid-gap (default): each TM face's Gaussian surface at half its own gap, with the parallel plates' potential "
                  "followed along each walk as a control variate | uniform: the Gaussian surface at half the smallest gap, "
                  "without it (about 6 times the walks for the same error on the default sensor)")
      ->check(CLI::IsMember({"uniform", "mid-gap"}));
  cmd->add_flag("--json", o->json, "also print CAP.json on stdout");
  cmd->add_flag("--quiet", o->quiet, "no progress bar");
  cmd->add_option("--field", o->field, "FIELD.json of this sensor (photocharge field): both methods side by side, in CAP.json as field_comparison");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      if (!(o->target > 0 && o->target <= 0.5)) throw InputError("--target-stderr must be in (0, 0.5]");
      if (o->max_walks < 1000 || o->max_walks > 10000000000LL) throw InputError("--max-walks must be in 1000..1e10");
      io::check_output_file(o->out);
      io::LoadedSensor ls = io::read_sensor(o->sensor);
      for (const auto& w : ls.warnings) warn(w);
      io::check_output_target(o->out);  // again, now that the sensor's files are inputs
      const auto [checks, pairing] = checked_geometry(ls);
      electrostatics::CapacitanceOptions opt = capacitance_options(ls, checks, o->target, o->seed, o->threads, o->max_walks);
      opt.stop = &stop_flag();
      opt.gauss_mid_gap = o->gauss == "mid-gap";
      const bool bar = !o->quiet && ::isatty(2);
      if (bar)
        opt.progress = [](double f) {
          const int n = static_cast<int>(f * 40);
          std::fprintf(stderr, "\rcapacitance [%-40s] %3d%%", std::string(static_cast<std::size_t>(n), '#').c_str(), static_cast<int>(f * 100));
          std::fflush(stderr);
        };
      nlohmann::json field;
      if (!o->field.empty()) {
        const io::LoadedField lf = io::read_field(o->field);  // the VTU too: a field whose arrays do not read is refused before the walks
        field = lf.json;
        std::vector<std::string> none;
        methods_side_by_side({{"C_T_pF", 0}, {"C_T_stderr_pF", 0}, {"surfaces", nlohmann::json::array()}}, field, ls.mesh_sha256, o->field, none);
        io::check_field_conductors(lf, ls.model, o->sensor);
      }
      electrostatics::CapacitanceResult r;
      nlohmann::json j = capacitance_output_json(ls, pairing, opt, r);
      if (bar) std::fprintf(stderr, "\n");
      std::vector<std::string> disagreements;
      if (!field.is_null()) {
        j["field_comparison"] = methods_side_by_side(j, field, ls.mesh_sha256, o->field, disagreements);
        io::require_finite(j, ls.path);
      }
      io::write_atomic(o->out, j.dump(1) + "\n");
      if (const std::string w = capacitance_target_warning(r, opt.target_rel_stderr); !w.empty()) warn(w);
      if (o->json) std::cout << j.dump(1) << "\n";
      const double pF = units::pF;
      std::fprintf(stderr, "photocharge: C_T = %.4g +- %.2g pF (parallel plates %.4g pF; housing sum %.4g pF, outside %.3g pF), %lld walks in %.1f s -> %s\n",
                   r.C_T_F / pF, r.C_T_stderr_F / pF, pairing.capacitance_F / pF, r.housing_sum_F / pF, r.outside_F / pF, r.walks, r.wall_s,
                   o->out.c_str());
      if (r.outside_F > 3 * r.outside_stderr_F && r.outside_F > 1e-3 * r.C_T_F)
        warn("the TM couples " + std::to_string(100 * r.outside_F / r.C_T_F) +
             " % of C_T through openings to the outside (taken as 0 V): the housing does not enclose it");
      if (r.truncated_walks > 0) warn(std::to_string(r.truncated_walks) + " walks were stopped after 1e5 steps (counted as outside)");
      if (!field.is_null()) std::fprintf(stderr, "%s", methods_table(j["field_comparison"]).c_str());
      for (const auto& w : disagreements) warn(w);
      return 0;
    };
  });
}

void add_bench_capacitance(CLI::App& bench, Action& run) {
  auto* cmd = bench.add_subcommand("capacitance", "Walk-on-spheres throughput on a sensor: walks and closest-point queries per second (JSON)");
  struct Opts {
    std::string sensor;
    long long walks = 200000;
    int threads = 0;
    std::string gauss = "mid-gap";
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("SENSOR", o->sensor, "SENSOR.toml")->required();
  cmd->add_option("--walks", o->walks, "walks per run (default 2e5; best of three runs)");
  cmd->add_option("--gauss-surface", o->gauss, "mid-gap (default) | uniform, as for photocharge capacitance")->check(CLI::IsMember({"uniform", "mid-gap"}));
  cmd->add_option("--threads", o->threads, "worker threads (default: all cores)");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      if (o->walks < 1000 || o->walks > 1000000000LL) throw InputError("--walks must be in 1000..1e9");
      io::LoadedSensor ls = io::read_sensor(o->sensor);
      for (const auto& w : ls.warnings) warn(w);
      (void)checked_geometry(ls);
      electrostatics::CapacitanceOptions opt;
      opt.threads = cap_threads(o->threads, "--threads");
      opt.min_walks = opt.max_walks = o->walks;
      opt.stop = &stop_flag();
      opt.gauss_mid_gap = o->gauss == "mid-gap";
      electrostatics::CapacitanceResult best;
      for (int k = 0; k < 3; ++k) {
        electrostatics::CapacitanceResult r;
        try {
          r = electrostatics::tm_capacitance(ls.model, opt);
        } catch (const InputError& e) {
          throw InputError(o->sensor, 0, 0, e.what());
        }
        if (k == 0 || r.wall_s < best.wall_s) best = r;
      }
      const double rel = best.C_T_stderr_F / best.C_T_F;
      const nlohmann::json j = {{"walks", best.walks},
                                {"steps", best.steps},
                                {"steps_per_walk", static_cast<double>(best.steps) / static_cast<double>(best.walks)},
                                {"walks_per_s", best.walks / best.wall_s},
                                {"queries_per_s", best.steps / best.wall_s},
                                {"threads", best.threads},
                                {"triangles", ls.model.triangles.size()},
                                {"wall_s", best.wall_s},
                                {"C_T_pF", best.C_T_F / units::pF},
                                {"rel_stderr", rel},
                                {"gauss_surface", best.gauss_mid_gap ? "mid-gap" : "uniform"},
                                {"per_walk_rel_sigma", rel * std::sqrt(static_cast<double>(best.walks))},
                                {"walks_for_1e-3", static_cast<double>(best.walks) * std::pow(rel / 1e-3, 2)},
                                {"seconds_for_1e-3", best.wall_s * std::pow(rel / 1e-3, 2)},
                                // walks for a 0.2 % C_T at this variance, and the time they take here
                                {"walks_for_2e-3", static_cast<double>(best.walks) * std::pow(rel / 2e-3, 2)},
                                {"seconds_for_2e-3", best.wall_s * std::pow(rel / 2e-3, 2)}};
      std::cout << j.dump() << "\n";
      return 0;
    };
  });
}

}  // namespace photocharge::cli
