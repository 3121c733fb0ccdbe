// The emission model on an absorption table (a CAP.json applied) and PLANT.json; a scenario's
// closed-loop run (its ensemble over threads or MPI ranks) and its files.
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/scenario_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/operations/electrons.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::operations {

// Every operation runs under the process services.
using namespace photocharge::services;

namespace {
/// transport = "field" with field = "FIELD.json": the photoelectrons of the setup's own table
/// flown through that field (photocharge electrons with the config's [electrons] count and seed,
/// on V_TM = -2:0.1:2 V, the trace rerun from the table's file), their rates the plant's.
void fly_own_electrons(EmissionSetup& l) {
  if (!std::filesystem::is_regular_file(l.absorption_name))
    throw InputError(l.config_name, 0, 0, "transport = \"field\" with field = \"" + *l.config.traced_field + "\" flies the photoelectrons of the "
                     "absorption table's file, and '" + l.absorption_name + "' is none");
  ElectronsRequest rq;
  rq.absorption = l.absorption_name;
  rq.field = *l.config.traced_field;
  rq.config = l.config_name;
  for (int i = -20; i <= 20; ++i) rq.vtm_V.push_back(0.1 * i);
  rq.trajectories = 0;
  const ElectronsResult er = trace_electrons(rq);
  l.config.traced = io::traced_rates_of(rq.field + " (the photoelectrons of " + l.absorption_name + ")", er.rates_csv, "their electrons.json", er.summary,
                                        &l.table);
  l.electrons = er.summary;
}
}  // namespace

EmissionSetup emission_setup(AbsorptionTable table, emission::EmissionConfig config, const std::string& absorption_name,
                             const std::string& config_name, const std::string& capacitance_name, const io::SensorCapacitance* cap) {
  EmissionSetup l;
  l.table = std::move(table);
  l.config = std::move(config);
  l.absorption_name = absorption_name;
  l.config_name = config_name;
  l.capacitance_name = capacitance_name;
  if (cap) {
    if (!cap->mesh_sha256.empty() && !l.table.mesh_sha256.empty() && cap->mesh_sha256 != l.table.mesh_sha256)
      l.warnings.push_back(capacitance_name + " and " + absorption_name + " were computed for different meshes");
    io::check_capacitance_surfaces(*cap, l.table, absorption_name);
    if (auto w = io::apply_capacitance(l.config, *cap, config_name)) l.warnings.push_back(*w);
  } else if (!l.config.tm_capacitance_F) {
    l.warnings.push_back(
        "no --capacitance: C_T and the TM's couplings are the parallel-plate estimates (run photocharge capacitance for the field values)");
  }
  if (l.config.traced_field && !l.config.traced) fly_own_electrons(l);
  try {
    l.model = std::make_unique<emission::PhotoemissionModel>(l.table, l.config);
  } catch (const InputError& e) {
    throw InputError(config_name, 0, 0, e.what());
  }
  for (int s = 0; s < l.model->source_count(); ++s) {
    const std::string& name = l.model->source_name(s);
    if (!l.config.source_power_W.count(name))
      throw InputError(config_name, 0, 0, "source '" + name + "' of " + absorption_name + " has no [sources." + name + "] power_nW");
  }
  return l;
}

nlohmann::json EmissionSetup::provenance() const {
  nlohmann::json p = {{"version", photocharge::version}, {"absorption", absorption_name}, {"emission", config_name},
          {"spectral", config.spectral},     {"capacitance_pF", model->capacitance_F() / units::pF},
          {"transport", config.traced ? "field" : "planar"},
          {"traced_rates", config.traced ? nlohmann::json(config.traced->path) : nlohmann::json(nullptr)},
          {"electrons", electrons.is_null() ? nlohmann::json(nullptr) : electrons.value("provenance", nlohmann::json(nullptr))},
          {"capacitance_file", capacitance_name.empty() ? nlohmann::json(nullptr) : nlohmann::json(capacitance_name)},
          {"tm_coupling", io::coupling_json(model->coupling())}};
  // The photoelectrons this setup flew (transport = "field" with field = "FIELD.json").
  if (!electrons.is_null()) p["electrons"] = electrons.value("provenance", nlohmann::json(nullptr));
  return p;
}

nlohmann::json plant_output_json(const EmissionSetup& l, double v0, double max_power_nW) {
  if (!std::isfinite(v0) || std::abs(v0) > 1e4) throw InputError("--vtm: the operating point must be within +-1e4 V");
  if (max_power_nW != 0 && !(max_power_nW > 0 && max_power_nW <= 1e9)) throw InputError("--max-power-nW must be in (0, 1e9]");
  const io::Plant p = emission::summarize_actuator(*l.model, l.config, v0);
  nlohmann::json pj = io::plant_json(p, l.provenance());
  if (max_power_nW != 0) {
    const double P = max_power_nW * units::nW;
    auto at_cap = [&](int i) -> nlohmann::json {
      if (i < 0) return nullptr;
      const auto& m = p.modes[static_cast<std::size_t>(i)];
      return l.model->rate_e_per_s(l.model->source_index(m.source), P, m.bias_V, v0);
    };
    pj["authority_at_cap"] = {{"power_cap_nW", max_power_nW},
                              {"at_vtm_V", v0},
                              {"charging_e_per_s", at_cap(p.positive_mode)},
                              {"discharging_e_per_s", at_cap(p.negative_mode)},
                              {"note", "before ageing and QY drift: multiply by uv(t) qy(t) of the scenario"}};
  }
  io::require_finite(pj, l.config_name);
  return pj;
}

std::string missing_modes(const io::Plant& p) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", p.operating_point_V);
  const std::string at = buf;
  if (p.positive_mode < 0 && p.negative_mode < 0) return "no charging and no discharging mode at V_TM = " + at + " V";
  if (p.negative_mode < 0) return "no discharging mode at V_TM = " + at + " V (no LED and bias lowers the potential there)";
  if (p.positive_mode < 0) return "no charging mode at V_TM = " + at + " V (no LED and bias raises the potential there)";
  return "";
}

ScenarioRun run_scenario(const io::Scenario& s, int threads, const std::atomic<bool>* stop, bool over_ranks) {
  const auto t0 = std::chrono::steady_clock::now();
  const int n = std::max(1, s.ensemble_seeds);
  std::vector<uint64_t> seeds(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) seeds[static_cast<std::size_t>(i)] = s.simulation.seed + static_cast<uint64_t>(i);
  std::vector<nlohmann::json> members(seeds.size());
  ScenarioRun out;
  // Realisation i has seed seed + i; each is a function of its seed only, so the statistics do
  // not depend on how the realisations are spread over threads. An ensemble runs four seeds at a
  // time in SIMD lanes (control::simulate_lanes: each lane's numbers are its seed's scalar run's)
  // on the linear and the photoemission plant; any other plant runs seed by seed, one seed a
  // group (balanced threads).
  const bool lanes = dynamic_cast<const control::LinearPlant*>(s.plant.get()) != nullptr ||
                     dynamic_cast<const control::PhotoemissionPlant*>(s.plant.get()) != nullptr;
  const std::size_t kGroup = lanes ? static_cast<std::size_t>(control::lanes::kWidth) : 1;
  const std::size_t n_groups = n > 1 ? (seeds.size() + kGroup - 1) / kGroup : 1;
  auto run_group = [&](std::size_t g) {
    if (n == 1) {
      out.first = control::simulate(*s.plant, s.simulation, s.controllers, stop);
      members[0] = io::controller_metrics_json(out.first.metrics, s.simulation.settle_band_mV);
      return;
    }
    const std::size_t i0 = g * kGroup, i1 = std::min(seeds.size(), i0 + kGroup);
    const std::vector<uint64_t> group(seeds.begin() + static_cast<std::ptrdiff_t>(i0), seeds.begin() + static_cast<std::ptrdiff_t>(i1));
    std::vector<control::SimulationResult> r = control::simulate_lanes(*s.plant, s.simulation, s.controllers, group, stop);
    for (std::size_t i = i0; i < i1; ++i) {
      members[i] = io::controller_metrics_json(r[i - i0].metrics, s.simulation.settle_band_mV);
      if (i == 0) out.first = std::move(r[0]);
    }
  };
  // Under MPI, group g runs on rank g % ranks (the first, with the scenario's own seed, on rank
  // 0, which writes); each rank spreads its groups over its threads.
  const std::size_t ranks = over_ranks ? static_cast<std::size_t>(mpi::size()) : 1, me = over_ranks ? static_cast<std::size_t>(mpi::rank()) : 0;
  std::vector<std::size_t> my_groups, mine;
  for (std::size_t g = me; g < n_groups; g += ranks) {
    my_groups.push_back(g);
    for (std::size_t i = g * kGroup; i < std::min(seeds.size(), (g + 1) * kGroup); ++i) mine.push_back(i);
  }
  const int workers = threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  parallel_indices(my_groups.size(), workers, [&](std::size_t k) { run_group(my_groups[k]); });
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

}  // namespace photocharge::operations
