// photocharge emission ABSORPTION.json --config EMISSION.toml --out DIR [--bias LIST] [--vtm MIN:STEP:MAX] [--source NAME]
//                      [--phase-scan DUTY [--phase-step-deg STEP]]
// photocharge linearize ABSORPTION.json --config EMISSION.toml --out PLANT.json [--vtm V0]
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>
#include <atomic>
#include <exception>
#include <thread>

#include "cli.hpp"
#include "number_lists.hpp"
#include "photocharge/emission/switching.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::cli {

namespace {

using io::kMaxCurveRows;

struct EmissionCli {
  double max_power_nW = 0;
  double phase_scan_duty = 0, phase_step_deg = 10;
  std::string absorption, config, capacitance, out, bias = "-4,-3,-2,-1,0,1,2,3,4", vtm = "-5:0.01:5", source, vtm0 = "0";
};

using Loaded = EmissionSetup;

Loaded load(const EmissionCli& c) {
  AbsorptionTable table = io::read_absorption(c.absorption);
  emission::EmissionConfig config = io::read_emission_config(c.config, table);
  std::optional<io::SensorCapacitance> cap;
  if (!c.capacitance.empty()) cap = io::read_capacitance(c.capacitance);
  Loaded l = emission_setup(std::move(table), std::move(config), c.absorption, c.config, c.capacitance, cap ? &*cap : nullptr);
  for (const auto& w : l.warnings) warn(w);
  for (int s = 0; s < l.model->source_count(); ++s) {
    const std::string& name = l.model->source_name(s);
    if (!c.source.empty() && name != c.source) continue;
    l.sources.push_back(s);
  }
  if (!c.source.empty() && l.sources.empty()) throw InputError("--source: '" + c.source + "' is not a source of " + c.absorption);
  return l;
}

nlohmann::json provenance(const EmissionCli&, const Loaded& l) { return l.provenance(); }

void common(CLI::App* cmd, EmissionCli& c) {
  cmd->add_option("ABSORPTION", c.absorption, "ABSORPTION.json")->required();
  cmd->add_option("--config", c.config, "EMISSION.toml")->required();
  cmd->add_option("--capacitance", c.capacitance, "CAP.json of the sensor (photocharge capacitance): C_T and the TM's couplings");
}

/// The stable equilibrium nearest 0 V of one curve in the range, if any.
std::optional<double> nearest_stable(const emission::PhotoemissionModel& m, int s, double P, double bias, const Range& r) {
  const double k = units::elementary_charge_C / m.capacitance_F();
  const auto roots = emission::find_roots([&](double v) { return m.rate_e_per_s(s, P, bias, v); },
                                          [&](double v) { return m.rate_slope_vtm(s, P, bias, v) * k; }, r.min, r.step, r.max);
  std::optional<double> best;
  for (const auto& e : roots)
    if (e.stable && (!best || std::abs(e.v_V) < std::abs(*best))) best = e.v_V;
  return best;
}

/// phase_scan.csv: each source pulsed with the duty at drive phases 0:step:360 (all scanned
/// sources at once: a source's rate depends on its own pulse only), the rate at V_TM = 0 and the
/// stable equilibrium nearest 0 V for each bias.
std::string phase_scan(const EmissionCli& c, const Loaded& l, const std::vector<double>& biases, const Range& r) {
  std::string csv = "source,bias_V,duty,phase_deg,rate_at_0V_e_per_s,dvdt_at_0V_V_per_s,equilibrium_V,continuous_equilibrium_V\n";
  const long n = static_cast<long>(std::ceil(360.0 / c.phase_step_deg - 1e-9));
  std::vector<std::optional<double>> cont;
  for (int s : l.sources)
    for (double b : biases) cont.push_back(nearest_stable(*l.model, s, l.config.source_power_W.at(l.model->source_name(s)), b, r));
  std::vector<std::string> rows(static_cast<std::size_t>(n) * l.sources.size() * biases.size());
  // Each phase builds its own model (its window's tables, ~0.2 s): the phases on all cores, each
  // row into its place, so the file does not depend on the threads; the first failing phase (in
  // phase order) is the error reported.
  auto one_phase = [&](long i) {
    throw_if_stopped();
    const double phase = c.phase_step_deg * static_cast<double>(i);
    emission::EmissionConfig cfg = l.config;
    for (int s : l.sources) cfg.source_pulse[l.model->source_name(s)] = emission::PhaseWindow{phase, c.phase_scan_duty};
    const emission::PhotoemissionModel m(l.table, cfg);
    const double k = units::elementary_charge_C / m.capacitance_F();
    std::size_t j = 0;
    for (int s : l.sources) {
      const std::string& name = m.source_name(s);
      const double P = cfg.source_power_W.at(name);
      for (double b : biases) {
        const double rate = m.rate_e_per_s(s, P, b, 0.0);
        if (!std::isfinite(rate)) throw InputError("the pulsed rate of source '" + name + "' is not finite: an input value is out of range");
        const auto eq = nearest_stable(m, s, P, b, r);
        char line[320];
        auto opt = [](const std::optional<double>& v) {
          char t[40];
          if (!v) return std::string();
          std::snprintf(t, sizeof t, "%.9g", *v);
          return std::string(t);
        };
        const std::size_t ci = j;
        std::snprintf(line, sizeof line, "%s,%.9g,%.9g,%.9g,%.10g,%.10g,%s,%s\n", name.c_str(), b, c.phase_scan_duty, phase, rate, rate * k,
                      opt(eq).c_str(), opt(cont[ci]).c_str());
        rows[static_cast<std::size_t>(i) + static_cast<std::size_t>(n) * j] = line;
        ++j;
      }
    }
  };
  parallel_indices(static_cast<std::size_t>(n), static_cast<int>(std::max(1u, std::thread::hardware_concurrency())),
                   [&](std::size_t i) { one_phase(static_cast<long>(i)); });
  for (const auto& row : rows) csv += row;
  return csv;
}

}  // namespace

void add_emission(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("emission", "Discharge curves dV/dt(V_TM) per source and bias, and equilibria");
  auto c = std::make_shared<EmissionCli>();
  common(cmd, *c);
  cmd->add_option("--out", c->out, "output folder (curves.csv, equilibria.json)")->required();
  auto* bias_opt = cmd->add_option("--bias", c->bias, "comma-separated bias voltages in V (default -4..4 step 1; with transport = \"field\" the traced -b,b)");
  cmd->add_option("--vtm", c->vtm, "TM potential range MIN:STEP:MAX in V, inclusive (default -5:0.01:5)");
  cmd->add_option("--source", c->source, "only this source");
  auto* scan_opt = cmd->add_option("--phase-scan", c->phase_scan_duty,
                  "also pulse each source with this duty in (0, 1) at drive phases 0:STEP:360 (phase_scan.csv, phase_scan.png)");
  auto* step_opt = cmd->add_option("--phase-step-deg", c->phase_step_deg, "phase step of --phase-scan in degrees (default 10, 0.5 to 90)");
  cmd->callback([c, &run, scan_opt, step_opt, bias_opt] {
    const bool scan = scan_opt->count() > 0, stepped = step_opt->count() > 0, bias_given = bias_opt->count() > 0;
    run = [c, scan, stepped, bias_given]() -> int {
      if (stepped && !scan) throw InputError("--phase-step-deg is the step of --phase-scan: give --phase-scan DUTY too");
      if (scan && !(c->phase_scan_duty > 0 && c->phase_scan_duty < 1)) throw InputError("--phase-scan: the duty must be in (0, 1)");
      if (!(c->phase_step_deg >= 0.5 && c->phase_step_deg <= 90)) throw InputError("--phase-step-deg must be in [0.5, 90] degrees");
      auto biases = parse_list(c->bias, "--bias");
      for (double b : biases)
        if (std::abs(b) > 1e4) throw InputError("--bias: biases must be within +-1e4 V");
      if (biases.size() > 1000) throw InputError("--bias: more than 1000 biases");
      const Range r = parse_range(c->vtm);
      io::check_output_folder(c->out);
      io::check_output_target((std::filesystem::path(c->out) / "curves.csv").string());
      io::check_output_target((std::filesystem::path(c->out) / "equilibria.json").string());
      if (scan) io::check_output_target((std::filesystem::path(c->out) / "phase_scan.csv").string());
      const Loaded l = load(*c);
      if (l.config.traced && !bias_given) biases = {-l.config.traced->bias_V, l.config.traced->bias_V};
      const double rows = static_cast<double>(l.sources.size()) * static_cast<double>(biases.size()) *
                          (std::floor((r.max - r.min) / r.step + 1e-9) + 1);
      if (rows > kMaxCurveRows)
        throw InputError("--bias x --vtm: " + std::to_string(static_cast<long long>(rows)) +
                         " rows of curves.csv exceed the limit of 5e6 (fewer biases or a coarser STEP)");
      const io::Curves curves = io::discharge_curves(*l.model, l.config, l.sources, biases, r.min, r.step, r.max);
      if (const std::string m = missing_modes(emission::summarize_actuator(*l.model, l.config, 0.0)); !m.empty())
        warn("at the configured sources, powers and bias_V the actuator has " + m + ": a controller cannot drive the TM both ways");
      const long n = static_cast<long>(std::floor((r.max - r.min) / r.step + 1e-9));
      nlohmann::json ej = {{"equilibria", curves.equilibria}, {"provenance", provenance(*c, l)}};
      io::require_finite(ej, c->config);
      std::string scan_csv;
      if (scan) {
        if (biases.size() > 20) throw InputError("--phase-scan: at most 20 biases");
        try {
          scan_csv = phase_scan(*c, l, biases, r);
        } catch (const InputError& e) {
          if (!e.file().empty()) throw;
          throw InputError(c->config, 0, 0, e.what());
        }
      }
      // One set: curves, equilibria, the phase scan and its figure (drawn in a private scratch
      // folder) are put in place together, or none of them.
      const std::filesystem::path out(c->out);
      io::OutputSet outs;
      outs.folder(c->out);
      outs.stage((out / "curves.csv").string(), curves.csv);
      outs.stage((out / "equilibria.json").string(), ej.dump(1) + "\n");
      bool drawn = false;
      if (scan) {
        const std::string scratch = outs.scratch_folder(c->out);
        io::write_atomic((std::filesystem::path(scratch) / "phase_scan.csv").string(), scan_csv);
        switch (run_plots(scratch, {"--phase", scratch, scratch})) {
          case PlotOutcome::drawn: drawn = true; break;
          case PlotOutcome::no_matplotlib: warn("figure skipped: python3 with matplotlib is not available"); break;
          case PlotOutcome::failed:
            throw io::IoError("the phase-scan figure failed: " + last_log_line((std::filesystem::path(scratch) / "plots.log").string()));
        }
        outs.adopt_all(scratch, c->out);
      }
      throw_if_stopped();
      outs.commit();
      std::fprintf(stderr, "photocharge: wrote %s/curves.csv (%zu sources x %zu biases x %ld points) and equilibria.json\n", c->out.c_str(),
                   l.sources.size(), biases.size(), n + 1);
      if (scan)
        std::fprintf(stderr, "photocharge: wrote %s/phase_scan.csv%s (duty %g, phases every %g deg)\n", c->out.c_str(),
                     drawn ? " and phase_scan.png" : "", c->phase_scan_duty, c->phase_step_deg);
      return 0;
    };
  });
}

void add_linearize(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("linearize", "Linearised actuator modes and the switching-principle summary (PLANT.json)");
  auto c = std::make_shared<EmissionCli>();
  common(cmd, *c);
  cmd->add_option("--out", c->out, "PLANT.json")->required();
  cmd->add_option("--vtm", c->vtm0, "operating point V_TM in V (default 0)");
  cmd->add_option("--max-power-nW", c->max_power_nW, "also state the authority of the chosen modes at this LED power cap");
  cmd->callback([c, &run] {
    run = [c]() -> int {
      const auto v = parse_list(c->vtm0, "--vtm");
      if (v.size() != 1) throw InputError("--vtm: expected one operating point in V, not a list");
      if (std::abs(v[0]) > 1e4) throw InputError("--vtm: the operating point must be within +-1e4 V");
      const double v0 = v[0];
      if (c->max_power_nW != 0 && !(c->max_power_nW > 0 && c->max_power_nW <= 1e9)) throw InputError("--max-power-nW must be in (0, 1e9]");
      io::check_output_file(c->out);
      const Loaded l = load(*c);
      const nlohmann::json pj = plant_output_json(l, v0, c->max_power_nW);
      io::write_atomic(c->out, pj.dump(1) + "\n");
      if (const std::string m = missing_modes(emission::summarize_actuator(*l.model, l.config, v0)); !m.empty())
        warn("the actuator has " + m + ": a controller cannot drive the TM both ways on this plant");
      std::fprintf(stderr, "photocharge: wrote %s: rho+ %.4g mV/s, rho- %.4g mV/s, k_p %.4g 1/s\n", c->out.c_str(),
                   pj["actuator"]["rho_pos_mV_per_s"].get<double>(), pj["actuator"]["rho_neg_mV_per_s"].get<double>(),
                   pj["actuator"]["k_p_per_s"].get<double>());
      return 0;
    };
  });
}

}  // namespace photocharge::cli
