// photocharge electrons ABSORPTION.json --field FIELD.json --config EMISSION.toml --out DIR [--electrons N] [--vtm LIST]
//                       [--seed S] [--site-photons N] [--threads T] [--sensor SENSOR.toml] [--trajectories K]
// Photoelectrons from where the light is absorbed through the sensor's own field: fates, the TM's
// net charging rate against V_TM per mode, the planar model's beside it.
#include <cmath>
#include <cstdio>
#include <iostream>
#include <thread>

#include "cli.hpp"
#include "number_lists.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/operations/electrons.hpp"

namespace photocharge::cli {

namespace {
/// "MIN:STEP:MAX" (inclusive, to rounding) or a comma list.
std::vector<double> vtm_grid(const std::string& text) {
  if (text.find(':') == std::string::npos) return parse_list(text, "--vtm");
  const Range r = parse_range(text, "--vtm");
  std::vector<double> v;
  const long n = std::lround(std::floor((r.max - r.min) / r.step + 1e-9));
  for (long i = 0; i <= n; ++i) v.push_back(r.min + static_cast<double>(i) * r.step);
  return v;
}
/// The inputs both `electrons` and `bench electrons` read: the table, the field, the config, the sensor.
struct Inputs {
  std::string abs, field, config, sensor;
  std::vector<std::string> modes;
  void add(CLI::App* cmd) {
    cmd->add_option("ABSORPTION", abs, "ABSORPTION.json written by photocharge trace")->required();
    cmd->add_option("--field", field, "FIELD.json written by photocharge field for the same sensor")->required();
    cmd->add_option("--config", config, "EMISSION.toml (yields, energy and angular laws, electrodes, source powers)")->required();
    cmd->add_option("--sensor", sensor, "SENSOR.toml (default: the one FIELD.json names)");
    cmd->add_option("--mode", modes, "only this mode, \"SOURCE +\" or \"SOURCE -\" (repeatable; default: every source at both bias signs)");
  }
  ElectronsRequest request() const {
    ElectronsRequest rq;
    rq.absorption = abs;
    rq.field = field;
    rq.config = config;
    rq.sensor = sensor;
    rq.modes = modes;
    return rq;
  }
};
}  // namespace

void add_electrons(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("electrons",
                                 "Photoelectrons through the sensor's field: where every electron lands and the TM's charging rate against V_TM, "
                                 "per source and bias sign, the planar model beside it (fates.csv, rates.csv, trajectories.vtp, rates.png)");
  struct Opts : Inputs {
    std::string out, vtm = "-2:0.1:2";
    long long electrons = 0;
    long long seed = -1, site_photons = -1;
    int threads = 0, trajectories = 200;
  };
  auto o = std::make_shared<Opts>();
  o->add(cmd);
  cmd->add_option("--out", o->out, "output folder")->required();
  cmd->add_option("--electrons", o->electrons, "electrons per source (default: [electrons] electrons, 200000)")->check(whole_number(100, 1000000000));
  cmd->add_option("--vtm", o->vtm, "V_TM grid, MIN:STEP:MAX or a list, V (default -2:0.1:2)");
  cmd->add_option("--seed", o->seed, "the electrons' seed (default: [electrons] seed, 1)")->check(seed_validator());
  cmd->add_option("--site-photons", o->site_photons,
                  "emission sites from each source's first N photons, each surface scaled to the table's absorbed power (default: [electrons] "
                  "site_photons; 0: every photon)")
      ->check(whole_number(0, 1000000000000LL));
  cmd->add_option("--threads", o->threads, "worker threads (default: all cores; the numbers do not depend on it)");
  cmd->add_option("--trajectories", o->trajectories, "trajectories drawn into trajectories.vtp (default 200)")->check(whole_number(0, 100000));
  cmd->callback([o, &run] {
    run = [o]() -> int {
      ElectronsRequest rq = o->request();
      // The defaults are values the validators refuse: an option given is always the user's.
      if (o->electrons != 0) rq.electrons = o->electrons;
      if (o->seed >= 0) rq.seed = static_cast<unsigned long long>(o->seed);
      if (o->site_photons >= 0) rq.site_photons = o->site_photons;
      rq.vtm_V = vtm_grid(o->vtm);
      rq.threads = cap_threads(o->threads, "--threads");
      rq.trajectories = o->trajectories;
      io::check_output_folder(o->out);
      for (const char* f : {"electrons.json", "rates.csv", "fates.csv", "fates.md", "trajectories.vtp", "rates.png"})
        io::check_output_target(o->out + "/" + f);
      const ElectronsResult r = trace_electrons(rq);
      write_electrons(o->out, r);
      const auto& s = r.summary;
      std::fprintf(stderr, "photocharge: %lld electrons per source, %zu modes x %zu potentials (%.3g flights/s, longest flight %.3g ns) -> %s\n",
                   s["electrons_per_source"].get<long long>(), r.modes.size(), r.vtm_V.size(), s["electrons_per_s"].get<double>(),
                   s["transit"]["longest_flight_s"].get<double>() * 1e9, o->out.c_str());
      return 0;
    };
  });
}

void add_bench_electrons(CLI::App& bench, Action& run) {
  auto* cmd = bench.add_subcommand("electrons",
                                   "Photoelectron flights per second in a sensor's field, and each mode's relative standard error at the V_TM "
                                   "nearest 0 (default: every mode at V_TM = 0 and 0.1 V; JSON)");
  struct Opts : Inputs {
    long long electrons = 200000;
    int threads = 0;
    std::string vtm = "0,0.1";
  };
  auto o = std::make_shared<Opts>();
  o->add(cmd);
  cmd->add_option("--electrons", o->electrons, "electrons per source (default 200000)")->check(whole_number(100, 1000000000));
  cmd->add_option("--threads", o->threads, "worker threads (default: all cores)");
  cmd->add_option("--vtm", o->vtm, "V_TM grid, MIN:STEP:MAX or a list, V (default 0,0.1)");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      ElectronsRequest rq = o->request();
      rq.electrons = o->electrons;
      rq.vtm_V = vtm_grid(o->vtm);
      rq.threads = cap_threads(o->threads, "--threads");
      rq.trajectories = 0;
      const ElectronsResult r = trace_electrons(rq);
      const auto& s = r.summary;
      nlohmann::json modes = nlohmann::json::array();
      for (const auto& m : s["modes"]) {
        const double rate = m["rate_e_per_s"].get<double>(), err = m["stderr_e_per_s"].get<double>();
        modes.push_back({{"mode", m["mode"]},
                         {"vtm_V", m["vtm_V"]},
                         {"rate_e_per_s", rate},
                         {"stderr_e_per_s", err},
                         {"relative_stderr", rate != 0 ? err / std::abs(rate) : 0.0},
                         {"counts_stderr_e_per_s", m["counts_stderr_e_per_s"]},
                         {"variance_reduction", m["variance_reduction"]}});
      }
      nlohmann::json j = {{"electrons_per_s", s["electrons_per_s"]},
                          {"potentials", r.vtm_V.size()},
                          {"control", s["control"]},
                          {"modes", modes},
                          {"flights", s["flights"]},
                          {"flight_time_s", s["timings_s"]["flights"]},
                          {"mean_tetrahedra_per_flight", s["mean_tetrahedra_per_flight"]},
                          {"threads", rq.threads > 0 ? rq.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()))},
                          {"electrons_per_source", o->electrons},
                          {"timings_s", s["timings_s"]}};
      std::cout << j.dump() << "\n";
      return 0;
    };
  });
}

}  // namespace photocharge::cli
