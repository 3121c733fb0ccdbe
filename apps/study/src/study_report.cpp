// The study report (report.md) and its record (study.json): every number is taken from the data
// the study wrote.
#include "study_internal.hpp"

#include <algorithm>
#include <set>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "photocharge/io/version.hpp"
#include "photocharge/products/markup.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::study {

namespace {
/// An ensemble metric as "mean ± std [q05, q95]" when the scenario ran an ensemble, else `single`.
std::string ensemble_or(const json& mj, const std::string& controller, const char* key, const std::string& single) {
  if (!mj.contains("ensemble")) return single;
  for (const auto& c : mj["ensemble"]["controllers"]) {
    if (c["name"] != controller || !c["metrics"].contains(key)) continue;
    const json& st = c["metrics"][key];
    if (!st["mean"].is_number()) return single;
    return g3(st["mean"].get<double>()) + " ± " + (st["std"].is_number() ? g3(st["std"].get<double>()) : std::string("-")) + " [" +
           g3(st["q05"].get<double>()) + ", " + g3(st["q95"].get<double>()) + "]";
  }
  return single;
}
std::string pct(double f) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", 100 * f);
  return b;
}
}  // namespace

std::string g3(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}
/// A metrics.json number, or "-" where it is null.
std::string g3j(const json& v) { return v.is_number() ? g3(v.get<double>()) : std::string("-"); }
bool diverged(const json& cm) { return cm.contains("diverged_at_s") && cm["diverged_at_s"].is_number(); }
namespace {
/// The steady maximum error, or where the loop diverged.
std::string steady_max(const json& cm) {
  return diverged(cm) ? "diverged at " + g3(cm["diverged_at_s"].get<double>()) + " s" : g3j(cm["steady_error_max_mV"]);
}

/// A group's "12.34 ± 0.0056" in percent (the tracer's own error of the sum), or the plain sum.
std::string group_pct(const SourceAbsorption& s, const char* name, double fallback) {
  const GroupAbsorption* g = s.find_group(name);
  return g ? pct(g->absorbed) + " ± " + g3(100 * g->stderr_) : pct(fallback);
}
double paired_housing(const SourceAbsorption& s) {
  double h = 0;
  for (const auto& p : s.pairs) h += p.housing_absorbed;
  return h;
}
}  // namespace


namespace {
/// Splits one CSV line (quoted cells allowed).
std::vector<std::string> csv_cells(const std::string& line) {
  std::vector<std::string> out(1);
  bool q = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char ch = line[i];
    if (q && ch == '"' && i + 1 < line.size() && line[i + 1] == '"') out.back() += '"', ++i;
    else if (ch == '"') q = !q;
    else if (ch == ',' && !q) out.emplace_back();
    else out.back() += ch;
  }
  return out;
}

/// A controller's column prefix in sweep.csv as a reader names it: "pid", "pid on the field plant".
std::string controller_label(const std::string& prefix) {
  return prefix.rfind("field.", 0) == 0 ? prefix.substr(6) + " on the field plant" : prefix;
}

/// Two sweep.csv cells, a value and its standard error, as "v ± e" (pm).
std::string pm_text(const std::string& v, const std::string& e) { return pm(std::strtod(v.c_str(), nullptr), std::strtod(e.c_str(), nullptr)); }

/// The sweep as a Markdown table of what a reviewer reads first: the swept values, the TM's share
/// per source, the modes and rates of the actuator and each controller's steady error.
std::string sweep_table(const ReportInputs& in) {
  std::istringstream ss(in.sweep_csv);
  std::string line;
  std::getline(ss, line);
  const std::vector<std::string> head = csv_cells(line);
  std::vector<std::size_t> pick;
  std::vector<std::string> label;
  auto add = [&](const std::string& col, const std::string& lab) {
    for (std::size_t i = 0; i < head.size(); ++i)
      if (head[i] == col) {
        pick.push_back(i);
        label.push_back(lab);
      }
  };
  for (const auto& sw : in.config.sweeps) add(sw.parameter, "`" + sw.parameter + "`");
  for (const auto& src : in.main.table.sources) add(src.name + ".tm_absorbed", src.name + " on TM");
  add("charging_mode_source", "charging mode");
  add("charging_mode_bias_V", "bias (V)");
  add("discharging_mode_source", "discharging mode");
  add("discharging_mode_bias_V", "bias (V)");
  add("rho_pos_mV_per_s", "ρ+ (mV/s)");
  add("rho_neg_mV_per_s", "ρ− (mV/s)");
  add("field.discharging_mode_source", "field: discharging mode");
  add("field.rho_pos_mV_per_s", "field ρ+ (mV/s)");
  add("field.rho_neg_mV_per_s", "field ρ− (mV/s)");
  // Each controller's steady max error: the planar plant's, then the field plant's.
  for (const bool field : {false, true})
    for (const auto& h : head)
      if (h.size() > 20 && h.compare(h.size() - 20, 20, ".steady_error_max_mV") == 0 && (h.rfind("field.", 0) == 0) == field)
        add(h, controller_label(h.substr(0, h.size() - 20)) + " steady max (mV)");
  add("verdicts", "planar and field");
  std::ostringstream r;
  r << "|";
  for (const auto& l : label) r << " " << l << " |";
  r << "\n|";
  for (std::size_t i = 0; i < label.size(); ++i) r << "---|";
  r << "\n";
  auto column = [&](const std::string& name) {
    const auto it = std::find(head.begin(), head.end(), name);
    return it == head.end() ? head.size() : static_cast<std::size_t>(it - head.begin());
  };
  std::size_t rows = 0;
  while (std::getline(ss, line) && rows < 200) {
    const auto cells = csv_cells(line);
    auto at = [&](std::size_t i) { return i < cells.size() ? cells[i] : std::string(); };
    auto shown = [&](const std::string& v) {
      char* end = nullptr;
      const double d = std::strtod(v.c_str(), &end);
      return !v.empty() && end && *end == 0 ? g3(d) : v.empty() ? std::string("-") : v;
    };
    r << "|";
    for (std::size_t i : pick) {
      std::string text = shown(at(i));
      const std::string& h = head[i];
      if (h.size() > 10 && h.compare(h.size() - 9, 9, "_mV_per_s") == 0 && h.rfind("field.rho_", 0) == 0 && !text.empty() && text != "-") {
        // The field plant's rho with its Monte Carlo error.
        if (const std::string e = at(column(h.substr(0, h.size() - 9) + "_stderr_mV_per_s")); !e.empty()) text = pm_text(at(i), e);
      }
      if (h == "verdicts" && text.rfind("differ", 0) == 0) text = "differ";
      if (h.size() > 20 && h.compare(h.size() - 20, 20, ".steady_error_max_mV") == 0) {
        // An ensemble's mean ± std; a check mark where the controller meets the requirement.
        const std::string ctrl = h.substr(0, h.size() - 20);
        if (const std::string m = at(column(h + ".mean")); !m.empty()) text = shown(m) + " ± " + shown(at(column(h + ".std")));
        if (at(column(ctrl + ".meets_requirement")) == "yes") text += " ✓";
      }
      r << " " << text << " |";
    }
    r << "\n";
    ++rows;
  }
  r << "\nAll columns (stderrs, equilibria, settling, overshoot, saturated fraction per controller) are in `sweep/sweep.csv`";
  if (rows == 200) r << " (the table shows its first 200 points)";
  r << ".\n";
  return r.str();
}
}  // namespace

namespace {
std::string coupling_name(const io::Plant& p) {
  return p.coupling.mode == emission::TmCoupling::none ? "none (the seed's eq. 12: the TM does not follow the electrodes)"
                                                       : "capacitive (the TM follows the electrodes through its capacitances)";
}

/// The title line: version, study, trace and sensor.
void report_header(std::ostringstream& r, const ReportInputs& in) {
  const PipelineOut& o = in.main;
  const StudyConfig& c = in.config;
  const std::string& study_path = in.study_path;
  const auto& T = o.table;
  r << "# photocharge study report\n\n"
    << "photocharge " << photocharge::version << "; study: " << (study_path.empty() ? "built-in default" : md_code(study_path))
    << "; trace seed " << c.seed << ", " << T.photons_per_source << " photons per source; sensor " << md_code(o.sensor.path) << " ("
    << o.sensor.model.triangles.size() << " triangles, " << o.pairing.pairs.size() << " TM-housing pairs, capacitance estimate "
    << g3(o.pairing.capacitance_F / units::pF) << " pF).\n\n"
    << "Photoemission: " << (c.emission_path.empty() ? "the source paper's yields, work function and LED powers (built in)" : md_code(c.emission_path))
    << "; the scenarios' plant (`plant.json`) has C_T = " << g3(o.plant.capacitance_pF) << " pF (" << md_text(o.plant.coupling.capacitance_source)
    << ") and TM coupling " << coupling_name(o.plant) << ".\n\n";
}

/// What the run knows of the cavity's openings: the generator's ports, or the mesh's escape.
std::string openings_sentence(const ReportInputs& in) {
  const StudyConfig& c = in.config;
  if (!c.sensor_path.empty() || c.grs_text.empty()) return "The sensor is an imported mesh; its openings show in the escaped column.\n";
  GrsConfig g;
  try {
    g = io::read_grs_config(toml::parse(std::string_view(c.grs_text), std::string_view("grs.toml")), "grs.toml");
  } catch (const std::exception&) {
    return "";
  }
  if (g.ports.empty()) return "The generated cavity has no ports.\n";
  // The ports as the mesh has them ([layout] follow = "walls" scales the configured places and sizes).
  try {
    g = resolved_layout(g);
  } catch (const std::exception&) {
    return "";
  }
  std::string s = "The generated cavity's openings: ";
  for (std::size_t i = 0; i < g.ports.size(); ++i)
    s += (i ? ", " : "") + g.ports[i].name + " " + g3(g.ports[i].rect.size_u_m / units::mm) + " x " + g3(g.ports[i].rect.size_v_m / units::mm) + " mm in the " +
         std::string(to_string(g.ports[i].rect.face)) + " wall";
  return s + ".\n";
}

/// Where the UV light goes: the trace's split per source, systematics, maps.
void report_absorption(std::ostringstream& r, const ReportInputs& in) {
  const PipelineOut& o = in.main;
  const auto& T = o.table;
  const bool lpf = on_default_sensor(in.config);
  r << "## Absorption of the UV light (ray trace)\n\n"
    << "Fractions of each LED's emitted power (`absorption.json`). *Paired housing* is the part absorbed on housing "
       "triangles that face the TM (the photoemission model's housing side); *unpaired* housing faces no TM (grooves, port walls, wall area beyond the TM's footprint). "
       "`absorption.md` and `absorption.csv` have every surface, electrode role and pair.\n\n"
    << "| source | TM % | housing % | paired housing % | unpaired housing % | escaped % |" << (lpf ? " paper TM % | paper housing % |" : "")
    << "\n|---|---|---|---|---|---|" << (lpf ? "---|---|" : "") << "\n";
  const std::map<std::string, std::pair<double, double>> paper_abs = {{"led_tm", {53.58, 25.15}}, {"led_eh", {17.25, 60.83}}};
  for (const auto& s : T.sources) {
    const auto pa = paper_abs.count(s.name) ? paper_abs.at(s.name) : std::pair<double, double>{NAN, NAN};
    r << "| " << s.name << " | " << pct(s.test_mass_absorbed) << " ± " << g3(100 * s.test_mass_stderr) << " | " << pct(s.housing_absorbed)
      << " ± " << g3(100 * s.housing_stderr) << " | " << group_pct(s, "housing_paired", paired_housing(s)) << " | "
      << group_pct(s, "housing_unpaired", s.housing_absorbed - paired_housing(s)) << " | " << pct(s.escaped) << " |";
    if (lpf) r << " " << (std::isnan(pa.first) ? "-" : g3(pa.first)) << " | " << (std::isnan(pa.second) ? "-" : g3(pa.second)) << " |";
    r << "\n";
  }
  r << "\n" << openings_sentence(in);
  for (const auto& s : T.sources) {
    const double absorbed = s.test_mass_absorbed + s.housing_absorbed;
    r << s.name << ": " << pct(s.escaped) << " % escapes, the TM takes " << (absorbed > 0 ? pct(s.test_mass_absorbed / absorbed) : std::string("-"))
      << " % of what is absorbed (TM / (TM + housing))";
    if (lpf && paper_abs.count(s.name)) {
      const auto pa = paper_abs.at(s.name);
      r << "; the paper's Geant4 table: " << g3(pa.first / (pa.first + pa.second) * 100) << " % of the absorbed, with "
        << g3(100 - pa.first - pa.second) << " % of the light in neither column";
    }
    if (s.escaped > 0.5) r << " — most of this source's light leaves the cavity: check its aim and its port";
    r << ".\n";
  }
  r << "\n";
  if (!o.systematics.is_null()) r << study::systematics_markdown(o.systematics) << "\n";
  if (!o.plant_systematics.is_null()) r << plant_systematics_markdown(o.plant_systematics) << "\n";
  if (in.has("absorption_bars.png")) r << "![absorption](figures/absorption_bars.png)\n\n";
  if (!T.sources.empty() && in.has("map_" + T.sources[0].name + ".png")) {
    r << "Where the light lands (walls and TM faces unfolded; power per area on 0.5 mm cells in the walls' planes, log scale; "
         "`map/` holds the data, `figures/map_*_linear.png` the linear scale):\n\n";
    for (const auto& s : T.sources)
      if (in.has("map_" + s.name + ".png")) r << "![" << s.name << " map](figures/map_" << s.name << ".png)\n\n";
  }
}

/// The TM's capacitance, and the actuator with and without the TM's coupling.
/// The TM's potential per volt of bias, (sum C_bias_pos - sum C_bias_neg) / C_T, with the walk on
/// spheres' error of that difference (the couplings' standard errors added: the walks that
/// estimate them are shared, so they are not independent); "0 within" it where it does not
/// resolve the difference.
std::string bias_offset_text(const PipelineOut& o, double offset) {
  const auto& cr = o.capacitance_result;
  double e = 0;
  for (const auto& h : cr.housing) {
    const Electrode role = o.sensor.model.surfaces[static_cast<std::size_t>(h.surface)].electrode;
    if (role == Electrode::bias_pos || role == Electrode::bias_neg) e += h.stderr_F;
  }
  e /= cr.C_T_F;
  if (!(e > 0) || !std::isfinite(e)) return g3(offset);
  if (std::abs(offset) <= 2 * e) return "0 within its walk-on-spheres error (" + pm(offset, e) + ")";
  return pm(offset, e);
}

void report_capacitance(std::ostringstream& r, const ReportInputs& in) {
  const PipelineOut& o = in.main;
  {
    const auto& cr = o.capacitance_result;
    const double pF = units::pF;
    r << "## Electrostatics: the TM's capacitance (walk on spheres)\n\n"
      << "From the mesh (`capacitance.json`, " << cr.walks << " walks, seed " << cr.seed << "): C_T = " << pm(cr.C_T_F / pF, cr.C_T_stderr_F / pF)
      << " pF, against the parallel-plate estimate " << g3(o.pairing.capacitance_F / pF)
      << " pF (fringe fields: " << g3(100 * (cr.C_T_F / o.pairing.capacitance_F - 1)) << " %)"
      << (on_default_sensor(in.config) ? " and LISA Pathfinder's published 34.2 pF" : "") << ". "
      << "The housing surfaces carry " << pm(cr.housing_sum_F / pF, cr.housing_sum_stderr_F / pF) << " pF of it, "
      << g3(cr.outside_F / pF) << " pF couples through openings in the housing to the outside (sum rule).\n\n";
    std::map<std::string, double> by_role;  // summed C_k per electrode role
    for (const auto& h : cr.housing) by_role[std::string(to_string(o.sensor.model.surfaces[static_cast<std::size_t>(h.surface)].electrode))] += h.C_F;
    r << "| electrodes | C pF | C / C_T |\n|---|---|---|\n";
    for (const auto& [role, C] : by_role) r << "| " << role << " | " << g3(C / pF) << " | " << g3(C / cr.C_T_F) << " |\n";
    const auto& k = o.plant_coupled.coupling;
    const io::Plant &d = o.plant_decoupled, &cp = o.plant_coupled;
    r << "\nThe scenarios' emission model uses C_T = " << g3(o.plant.capacitance_pF) << " pF (" << md_text(o.plant.coupling.capacitance_source) << ") with TM coupling "
      << coupling_name(o.plant) << ". Coupled through the field solution, the TM moves by " << bias_offset_text(o, k.offset_V_per_bias_V)
      << " V per volt of bias and carries "
      << g3(k.ac_amplitude_V) << " V of the injection drive, in phase; the actuator both ways (`plant-decoupled.json`, `plant-coupled.json`):\n\n"
      << "| | decoupled (eq. 12; C_T " << md_text(d.coupling.capacitance_source) << ") | coupled (field C_k; C_T " << md_text(cp.coupling.capacitance_source) << ") |\n|---|---|---|\n"
      << "| C_T pF | " << g3(d.capacitance_pF) << " | " << g3(cp.capacitance_pF) << " |\n"
      << "| rho+ mV/s | " << g3(d.rho_pos_mV_per_s) << " | " << g3(cp.rho_pos_mV_per_s) << " |\n"
      << "| rho- mV/s | " << g3(d.rho_neg_mV_per_s) << " | " << g3(cp.rho_neg_mV_per_s) << " |\n"
      << "| k_p 1/s | " << g3(d.k_p_per_s) << " | " << g3(cp.k_p_per_s) << " |\n";
    auto mode_name = [](const io::Plant& p, int i) { return i < 0 ? std::string("none") : p.modes[i].source + " at " + g3(p.modes[i].bias_V) + " V"; };
    r << "| charging mode | " << mode_name(d, d.positive_mode) << " | " << mode_name(cp, cp.positive_mode) << " |\n"
      << "| discharging mode | " << mode_name(d, d.negative_mode) << " | " << mode_name(cp, cp.negative_mode) << " |\n";
    for (std::size_t i = 0; i < d.modes.size() && i < cp.modes.size(); ++i) {
      const auto &a = d.modes[i], &b = cp.modes[i];
      r << "| equilibrium " << a.source << " at " << g3(a.bias_V) << " V, V | " << (a.equilibrium_V ? g3(*a.equilibrium_V) : "none") << " | "
        << (b.equilibrium_V ? g3(*b.equilibrium_V) : "none") << " |\n";
    }
    r << "\n";
  }
}

/// The modes, their equilibria and the switching principle.
void report_actuator(std::ostringstream& r, const ReportInputs& in) {
  const PipelineOut& o = in.main;
  r << "## Actuator: discharge curves, equilibria, switching principle\n\n"
    << "Per (LED, bias) mode at V_TM = " << g3(o.plant.operating_point_V) << " V (`plant.json`); positive rates charge the TM positive.\n\n"
    << "| source | bias V | power nW | rate e/s | dV/dt mV/s | A_TM 1/s | equilibrium V |\n|---|---|---|---|---|---|---|\n";
  for (const auto& m : o.plant.modes)
    r << "| " << m.source << " | " << g3(m.bias_V) << " | " << g3(m.power_nW) << " | " << g3(m.lin.rate_e_per_s) << " | "
      << g3(m.lin.dvdt_V_per_s * 1e3) << " | " << g3(m.lin.A_TM_per_s) << " | " << (m.equilibrium_V ? g3(*m.equilibrium_V) : "none") << " |\n";
  const bool paper_rates = on_default_sensor(in.config) && in.config.emission_path.empty();
  if (const std::string missing = missing_modes(o.plant); !missing.empty())
    r << "\nThis actuator has " << missing << ": the switching principle has no pair of modes, so no controller can hold the TM's "
      << "potential on this sensor's plant" << (o.skipped_scenarios.empty() ? "" : " (its photoemission scenarios were not run)") << ".\n\n";
  if (o.plant.positive_mode >= 0 && o.plant.negative_mode >= 0) {
    const auto& p = o.plant.modes[o.plant.positive_mode];
    const auto& n = o.plant.modes[o.plant.negative_mode];
    r << "\nSwitching principle: raise the potential with " << p.source << " at " << g3(p.bias_V) << " V bias ("
      << g3(p.lin.rate_e_per_s) << " e/s" << (paper_rates ? ", paper ≈ 5e5 e/s" : "") << "), lower it with " << n.source << " at " << g3(n.bias_V) << " V ("
      << g3(n.lin.rate_e_per_s) << " e/s" << (paper_rates ? ", paper ≈ 3e5 e/s" : "") << "): rho+ = " << g3(o.plant.rho_pos_mV_per_s) << " mV/s, rho- = "
      << g3(o.plant.rho_neg_mV_per_s) << " mV/s, k_p = " << g3(o.plant.k_p_per_s)
      << " 1/s, all at the configured LED powers of `emission.toml`, which set the scale (the closed loop's plant runs up to its power cap: "
         "the scenarios' reading below gives the rates there).\n\n";
  }
  if (in.has("fig2_discharge_curves.png")) r << "![discharge curves](figures/fig2_discharge_curves.png)\n\n";
  if (in.has("fig3_4_switching.png")) r << "![switching](figures/fig3_4_switching.png)\n\n";
}

/// The closed-loop tables and readings, per plant.
void report_closed_loop(std::ostringstream& r, const ReportInputs& in) {
  const PipelineOut& o = in.main;
  const StudyConfig& c = in.config;
  const std::vector<const ScenarioSource*>& all = in.scenarios;
  const std::map<std::string, std::map<std::string, std::string>> paper_err = {
      {"normal", {{"pid", "< 0.1"}, {"smc", "< 0.1"}, {"dosmc", "< 0.1"}}},
      {"variation", {{"pid", "≈ 3"}, {"smc", "≈ 0.5"}, {"dosmc", "< 0.1 (as normal)"}}},
      {"disturbance", {{"pid", "≈ 4"}, {"smc", "≈ 0.8"}, {"dosmc", "≈ 1e-4"}}}};
  std::vector<std::string> linear, physical;
  for (const auto* s : all) (o.metrics.at(s->name).value("plant", std::string()) == "photoemission" ? physical : linear).push_back(s->name);
  // One table and one reading per plant (the scenarios' metrics.json of sim/ or sim-field/); every
  // sentence about what ran.
  auto section = [&](const std::vector<std::string>& list, bool paper_column, const std::map<std::string, json>& metrics) {
    r << "| scenario | controller | max mV | rms mV | settling s | overshoot % | switches/s | saturated % |" << (paper_column ? " paper mV |" : "")
      << "\n|---|---|---|---|---|---|---|---|" << (paper_column ? "---|" : "") << "\n";
    for (const auto& name : list) {
      const json& mj = metrics.at(name);
      const std::string base = name.substr(0, name.find("-noisy"));
      for (const auto& cm : mj["controllers"]) {
        const std::string cname = cm["name"];
        r << "| " << name << " | " << cname << " | " << ensemble_or(mj, cname, "steady_error_max_mV", steady_max(cm)) << " | "
          << ensemble_or(mj, cname, "steady_error_rms_mV", g3j(cm["steady_error_rms_mV"])) << " | "
          << g3j(cm["settling_time_s"]) << " | " << g3j(cm["overshoot_percent"]) << " | " << g3j(cm["switches_per_s"]) << " | "
          << (cm.contains("saturated_fraction") && cm["saturated_fraction"].is_number() ? g3(100 * cm["saturated_fraction"].get<double>()) : "-") << " |";
        if (paper_column) {
          std::string paper = "-";
          if (paper_err.count(base) && name.find("noisy") == std::string::npos && paper_err.at(base).count(cname)) paper = paper_err.at(base).at(cname);
          r << " " << paper << " |";
        }
        r << "\n";
      }
    }
    for (const auto& name : list)
      if (metrics.at(name).contains("ensemble")) {
        r << "\nScenarios with noise ran as ensembles of " << metrics.at(name)["ensemble"]["realisations"]
          << " seeds ([ensemble] seeds): max and rms are the mean ± standard deviation over the realisations [5 %, 95 % quantiles]; "
             "the other columns and the reading below are the first realisation (the scenario's seed).\n";
        break;
      }
    r << "\nReading, from these numbers (the 0.1 mV requirement; steady maximum error):\n\n";
    for (const auto& name : list) {
      const json& mj = metrics.at(name);
      std::string within, outside;
      for (const auto& cm : mj["controllers"]) {
        const bool in = !diverged(cm) && cm["steady_error_max_mV"].is_number() && cm["steady_error_max_mV"].get<double>() < 0.1;
        (in ? within : outside) += (std::string((in ? within : outside).empty() ? "" : ", ")) + cm["name"].get<std::string>() + " " +
                                   steady_max(cm) + (diverged(cm) ? "" : " mV");
      }
      r << "- " << name << ": within 0.1 mV: " << (within.empty() ? "none" : within) << "; outside: " << (outside.empty() ? "none" : outside) << ".";
      if (mj.contains("actuator_authority")) {
        const json& a = mj["actuator_authority"];
        r << " The actuator at its " << g3j(a["power_cap_nW"]) << " nW cap discharges " << g3(-a["discharging_mode_start_e_per_s"].get<double>())
          << " e/s at the start and " << g3(-a["discharging_mode_end_e_per_s"].get<double>()) << " e/s at the end (ageing and QY x "
          << g3j(a["end_scale"]) << ") against up to " << g3j(a.value("demand_discharging_e_per_s", json(nullptr))) << " e/s to cancel (charging "
          << g3j(a["charging_asked_max_e_per_s"]) << " e/s plus the disturbance's " << g3j(a.value("disturbance_max_e_per_s", json(nullptr))) << " e/s): "
          << (a["cancels_at_end"].get<bool>() ? "it can cancel both throughout the run."
                                                : a["cancels_at_start"].get<bool>() ? "it cannot cancel them by the end of the run."
                                                                                    : "it cannot cancel them even at the start.");
        if (a.contains("references_within_reach_at_end")) {
          // The potentials the modes can hold against that demand, against the references.
          auto mv = [](const json& v) { return v.is_number() ? g3(v.get<double>()) + " mV" : v.get<std::string>() + " mV"; };
          // "above 500" for the discharging mode (or "below -500" for the charging one): it cannot
          // hold the TM even at the scan's end.
          auto down = [&](const json& v) { return v.is_string() && v.get<std::string>() == "above 500" ? std::string("not even at +500 mV") : "down to " + mv(v); };
          auto up = [&](const json& v) { return v.is_string() && v.get<std::string>() == "below -500" ? std::string("not even at -500 mV") : "up to " + mv(v); };
          r << " Against that demand at full power the discharging mode holds the TM " << down(a["holds_down_to_mV_start"]) << " ("
            << down(a["holds_down_to_mV_end"]) << " at the end) and the charging mode " << up(a["holds_up_to_mV_start"]) << " ("
            << up(a["holds_up_to_mV_end"]) << "); the references span " << g3j(a["reference_min_mV"]) << " to " << g3j(a["reference_max_mV"]) << " mV: "
            << (a["references_within_reach_at_end"].get<bool>()     ? "every reference is within reach throughout the run."
                : a["references_within_reach_at_start"].get<bool>() ? "some are out of reach by the end of the run."
                                                                    : "some are out of reach from the start: no controller can hold them.");
        }
      }
      r << "\n";
    }
    r << "\n";
  };
  auto ran = [&](const std::vector<std::string>& list, const std::string& part) {
    return std::any_of(list.begin(), list.end(), [&](const std::string& n) { return n.find(part) != std::string::npos; });
  };
  auto figures = [&](const std::vector<std::string>& list, const std::string& prefix, const std::string& label = "") {
    for (const auto& name : list)
      if (in.has(prefix + name + ".png")) r << "![" << name << label << "](figures/" << prefix << name << ".png)\n\n";
  };
  auto names = [](const std::vector<std::string>& list) {
    std::string t;
    for (std::size_t i = 0; i < list.size(); ++i) t += (i ? ", " : "") + list[i];
    return t;
  };
  const auto& ft = o.field;
  std::vector<std::string> field_list;
  for (const auto& n : ft.scenarios)
    if (ft.metrics.count(n)) field_list.push_back(n);
  const std::string coupling = std::string("C_T = ") + g3(o.plant.capacitance_pF) + " pF, " + md_text(o.plant.coupling.capacitance_source) + "; TM coupling " +
                               (o.plant.coupling.mode == emission::TmCoupling::none ? "none, the seed's eq. 12" : "capacitive");
  r << "## Closed-loop charge control\n\n"
    << "Steady tracking error on the true potential, second half of every reference hold ("
    << (all.empty() ? "" : "`sim/*/metrics.json`") << (all.empty() || field_list.empty() ? "" : ", ")
    << (field_list.empty() ? "" : "`sim-field/*/metrics.json`") << "); saturated: the share of control samples whose command the actuator could not deliver.\n\n";
  if (!linear.empty()) {
    r << "### The paper's plant (linear, seed eq. 31: fixed A and B; independent of this sensor)\n\n";
    section(linear, true, o.metrics);
    std::vector<std::string> notes;
    if (ran(linear, "noisy")) notes.push_back("the `-noisy` scenarios add the paper's stated noise");
    if (ran(linear, "mrac")) notes.push_back("the `mrac` scenarios run the authors' earlier adaptive controller (MRAC) under variation and disturbance");
    if (!notes.empty()) {
      r << "Beyond the paper's figures: ";
      for (std::size_t i = 0; i < notes.size(); ++i) r << (i ? "; " : "") << notes[i];
      r << ".\n\n";
    }
    figures(linear, "closed_loop_");
  }
  // The field plant is the design basis where it ran: its section first, the planar gap model's
  // (the seed's) after it.
  if (!field_list.empty()) {
    r << "### This sensor's plant through its field (the design basis)\n\n"
      << "The controllers command a rate; the plant turns it into LED power through the switching principle and the rates of this sensor's "
         "photoelectrons flown through its finite-element field (`plant-field.json`; the rates with their errors in the section "
         "\"Photoelectrons through the field\"; "
      << coupling << ")";
    if (ran(field_list, "variation") || ran(field_list, "disturbance")) r << "; ageing and QY drift scale the photocurrents";
    r << ". The runs are in `sim-field/`.\n\n";
    section(field_list, false, ft.metrics);
    figures(field_list, "closed_loop_field_", " (field plant)");
  } else if (!physical.empty() || !o.skipped_scenarios.empty()) {
    if (!c.field.transport)
      r << "The field plant did not run ([field] transport = \"planar\"): the sensor's scenarios ran on the planar gap model alone.\n\n";
    else if (!ft.ran)
      r << "The field plant was not built (" << md_text(ft.not_run) << "): the sensor's scenarios ran on the planar gap model alone.\n\n";
    else
      r << "No scenario ran on the field plant: " << md_text(ft.closed_loop_note) << ".\n\n";
  }
  const std::string planar_title = field_list.empty() ? "### This sensor's plant (photoemission model of " + md_code(o.sensor.path) + ")"
                                                      : "### This sensor's planar gap plant (the seed's model, beside the field plant)";
  if (physical.empty() && !o.skipped_scenarios.empty())
    r << planar_title << "\n\nNot run: " << names(o.skipped_scenarios) << ". The " << (field_list.empty() ? "actuator" : "planar plant's actuator")
      << " has " << missing_modes(o.plant) << " (see the actuator section): the loop cannot close on "
      << (field_list.empty() ? "this sensor's plant" : "the planar plant (the field plant's runs are above)") << ".\n\n";
  if (!physical.empty()) {
    r << planar_title << "\n\n"
      << "The controllers command a rate; the plant turns it into LED power through the switching principle and this sensor's "
         "traced absorption and the planar gap model's emission ("
      << coupling << ")";
    if (!o.skipped_scenarios.empty()) r << "; not run: " << names(o.skipped_scenarios);
    if (ran(physical, "variation") || ran(physical, "disturbance")) r << "; ageing and QY drift scale the photocurrents";
    r << ".\n\n";
    section(physical, false, o.metrics);
    if (field_list.empty()) figures(physical, "closed_loop_");
    else
      r << "Their figures are `figures/closed_loop_<scenario>.png` (the field plant's, above, `figures/closed_loop_field_<scenario>.png`).\n\n";
  }
  // plots.py draws the variation signals from the first of these that ran.
  bool variation_ran = false;
  for (const auto* sc : all) variation_ran |= sc->name == "variation" || sc->name == "sensor-variation";
  if (variation_ran && in.has("fig7_variation.png")) r << "![parameter variation](figures/fig7_variation.png)\n\n";
}

/// What the sweep's points ran and which design is best under which criterion, from sweep.csv.
std::string sweep_reading(const ReportInputs& in) {
  std::istringstream ss(in.sweep_csv);
  std::string line;
  std::getline(ss, line);
  const std::vector<std::string> head = csv_cells(line);
  std::vector<std::vector<std::string>> rows;
  while (std::getline(ss, line)) rows.push_back(csv_cells(line));
  auto col = [&](const std::string& name) {
    const auto it = std::find(head.begin(), head.end(), name);
    return it == head.end() ? head.size() : static_cast<std::size_t>(it - head.begin());
  };
  auto cell = [&](const std::vector<std::string>& row, std::size_t i) { return i < row.size() ? row[i] : std::string(); };
  const std::size_t sc = col("scenario"), du = col("duration_s"), best = col("best_for");
  std::set<std::string> scenarios, durations;
  for (const auto& row : rows)
    if (!cell(row, sc).empty()) {
      scenarios.insert(cell(row, sc));
      if (!cell(row, du).empty()) durations.insert(g3(std::strtod(cell(row, du).c_str(), nullptr)));
    }
  std::ostringstream r;
  if (scenarios.empty()) return "The sweep's points run no closed loop (no photoemission scenario).\n\n";
  auto joined = [](const std::set<std::string>& s) {
    std::string t;
    for (const auto& x : s) t += (t.empty() ? "" : ", ") + x;
    return t;
  };
  const bool both = col("field.closed_loop") < head.size();
  r << "Every point runs the closed loop of `" << joined(scenarios) << "` for " << (durations.empty() ? "-" : joined(durations)) << " s"
    << (both ? " on the planar plant and on the field plant (the photoelectrons of the point's own trace through its field)" : "")
    << "; the requirement is a steady maximum error of at most " << g3(in.config.sweep_requirement_mV)
    << " mV ([sweeps] requirement_mV), ✓ where a controller meets it";
  bool ensemble = false;
  for (const auto& h : head) ensemble |= h.size() > 25 && h.compare(h.size() - 25, 25, ".steady_error_max_mV.mean") == 0;
  if (ensemble) r << " (by the ensemble's mean; the table shows mean ± std over the realisations)";
  r << ".\n\n";
  // Per controller: the points that meet it.
  for (const auto& h : head) {
    if (h.size() <= 18 || h.compare(h.size() - 18, 18, ".meets_requirement") != 0) continue;
    const std::string ctrl = controller_label(h.substr(0, h.size() - 18));
    std::string pts;
    std::size_t n = 0;
    for (const auto& row : rows)
      if (cell(row, col(h)) == "yes") {
        ++n;
        if (n <= 20) pts += (pts.empty() ? "" : ", ") + cell(row, 0);
      }
    r << "- " << ctrl << " meets the requirement at "
      << (n ? std::to_string(n) + " of " + std::to_string(rows.size()) + " points (" + pts + (n > 20 ? ", …" : "") + ")" : "no point") << ".\n";
  }
  // The best point per criterion (all tied points), with the values that make it.
  std::vector<std::string> criteria;
  for (const auto& row : rows) {
    const std::string b = cell(row, best);
    for (std::size_t p = 0; !b.empty() && p <= b.size();) {
      const std::size_t q = std::min(b.find(';', p), b.size());
      const std::string crit = b.substr(p, q - p);
      if (std::find(criteria.begin(), criteria.end(), crit) == criteria.end()) criteria.push_back(crit);
      p = q + 1;
    }
  }
  std::string bests;
  for (const auto& crit : criteria) {
    std::string where, v;
    std::size_t n = 0;
    for (const auto& row : rows) {
      std::string b = ";";  // appended, not ";" + string&& (GCC 12's -Wrestrict false positive)
      b += cell(row, best);
      b += ";";
      if (b.find(";" + crit + ";") == std::string::npos) continue;
      if (++n > 5) continue;
      std::string values;
      for (const auto& sw : in.config.sweeps) values += (values.empty() ? "" : ", ") + ("`" + sw.parameter + "` = " + cell(row, col(sw.parameter)));
      where += (where.empty() ? "" : "; ") + ("point " + cell(row, 0) + " (" + values + ")");
      v = cell(row, col(crit + ".mean")).empty() ? cell(row, col(crit)) : cell(row, col(crit + ".mean"));
    }
    if (n > 5) where += "; and " + std::to_string(n - 5) + " more";
    const std::string unit = crit.size() > 3 && crit.compare(crit.size() - 3, 3, "_mV") == 0 ? " mV" : " s";
    const std::string what = crit.substr(crit.rfind('.') + 1);
    const std::string label = what == "steady_error_max_mV" ? "steady max error" : what == "steady_error_rms_mV" ? "steady rms error" : "settling time";
    bests += "- " + controller_label(crit.substr(0, crit.rfind('.'))) + ", " + label + ": " + where + (n > 1 ? " (tied)" : "") + ", " +
             g3(std::strtod(v.c_str(), nullptr)) + unit + ".\n";
  }
  if (!bests.empty()) r << "\nThe best design per criterion (the smallest value over the points whose loop ran and did not diverge):\n\n" << bests;
  r << "\n";
  return r.str();
}

/// The field transport beside the planar one: the plants, the closed loop on each, the sign rule.
void report_field(std::ostringstream& r, const ReportInputs& in) {
  const PipelineOut& o = in.main;
  const StudyConfig& c = in.config;
  const auto& ft = o.field;
  r << "## Photoelectrons through the field: planar and field transport side by side\n\n";
  if (!c.field.transport) {
    r << "Not computed ([field] transport = \"planar\"): every plant of this study is the planar gap model's.\n\n";
    return;
  }
  if (!ft.ran) {
    r << "Not computed: " << ft.not_run << ". The study's plants are the planar gap model's.\n\n";
    return;
  }
  const json& fj = ft.field;
  const json& ej = ft.electrons;
  const double pF = units::pF;
  const auto& cr = o.capacitance_result;
  r << "The sensor's finite-element field (`field/field.json`: P" << fj.value("order", 0) << " on " << fj["mesh"].value("tetrahedra", 0LL)
    << " tetrahedra; C_T = " << g3(fj["capacitance"].value("C_T_pF", 0.0)) << " pF, against the walk on spheres' " << pm(cr.C_T_F / pF, cr.C_T_stderr_F / pF)
    << " pF) carries " << ej.value("electrons_per_source", 0LL) << " photoelectrons per source (seed "
    << ej.value("seed", 0ULL) << ") from the absorptions of the study's own trace to where they land, at "
    << ej["vtm_V"].size() << " potentials of the TM from " << g3(c.field.vmin) << " to " << g3(c.field.vmax) << " V (`electrons/`: rates, fates, "
    << "trajectories). `plant-field.json` is the plant of these rates, `plant.json` the planar gap's; both use C_T = " << g3(o.plant.capacitance_pF)
    << " pF and the same sources, powers, yields and energy law, so the columns differ by the transport alone.\n\n";
  const io::Plant &p = o.plant, &f = ft.plant;
  auto mode_name = [](const io::Plant& q, int i) { return i < 0 ? std::string("none") : q.modes[i].source + " at " + g3(q.modes[i].bias_V) + " V"; };
  // The traced rate and its error at the operating point, per mode (source, bias sign).
  // A field value with its Monte Carlo error, and its discretisation error beside it when the
  // field's two resolutions gave one.
  auto field_value = [&](double v, double mc, double disc) {
    if (!ft.discretised || !std::isfinite(disc)) return pm(v, mc);
    char d[32];
    std::snprintf(d, sizeof d, "%.2g", disc);
    return pm(v, mc) + " (mesh ± " + d + ")";
  };
  auto traced = [&](const std::string& src, double bias) -> std::string {
    for (std::size_t k = 0; k < ft.mode_source.size(); ++k) {
      if (ft.mode_source[k] != src || ft.mode_bias_V[k] != bias) continue;
      for (std::size_t i = 0; i < ft.vtm_V.size(); ++i)
        if (std::abs(ft.vtm_V[i] - p.operating_point_V) < 1e-9)
          return field_value(ft.rate_e_per_s[k][i], ft.stderr_e_per_s[k][i],
                             k < ft.discretisation_e_per_s.size() ? ft.discretisation_e_per_s[k][i] : 0.0);
    }
    return "-";
  };
  r << "| at V_TM = " << g3(p.operating_point_V) << " V, configured LED powers | planar | field |\n|---|---|---|\n"
    << "| rho+ mV/s | " << g3(p.rho_pos_mV_per_s) << " | "
    << (f.positive_mode >= 0 ? field_value(f.rho_pos_mV_per_s, ft.rho_pos_stderr_mV_per_s, ft.rho_pos_discretisation_mV_per_s) : g3(0)) << " |\n"
    << "| rho- mV/s | " << g3(p.rho_neg_mV_per_s) << " | "
    << (f.negative_mode >= 0 ? field_value(f.rho_neg_mV_per_s, ft.rho_neg_stderr_mV_per_s, ft.rho_neg_discretisation_mV_per_s) : g3(0)) << " |\n"
    << "| k_p 1/s | " << g3(p.k_p_per_s) << " | " << pm(f.k_p_per_s, ft.k_p_stderr_per_s)
    << (ft.k_p_grid_per_s > 0 ? " (grid ± " + g3(ft.k_p_grid_per_s) + ")" : std::string()) << " |\n"
    << "| switching: charging mode | " << mode_name(p, p.positive_mode) << " | " << mode_name(f, f.positive_mode) << " |\n"
    << "| switching: discharging mode | " << mode_name(p, p.negative_mode) << " | " << mode_name(f, f.negative_mode) << " |\n";
  for (const auto& m : f.modes) {
    const auto pmode = std::find_if(p.modes.begin(), p.modes.end(), [&](const io::PlantMode& q) { return q.source == m.source && q.bias_V == m.bias_V; });
    r << "| rate " << m.source << " at " << g3(m.bias_V) << " V, e/s | " << (pmode != p.modes.end() ? g3(pmode->lin.rate_e_per_s) : "-") << " | "
      << traced(m.source, m.bias_V) << " |\n";
  }
  const std::string outside = "none in [" + g3(c.field.vmin) + ", " + g3(c.field.vmax) + "] V";
  for (std::size_t i = 0; i < f.modes.size(); ++i) {
    const auto& m = f.modes[i];
    const auto pmode = std::find_if(p.modes.begin(), p.modes.end(), [&](const io::PlantMode& q) { return q.source == m.source && q.bias_V == m.bias_V; });
    std::string pe = "-";
    if (pmode != p.modes.end()) pe = pmode->equilibrium_V ? g3(*pmode->equilibrium_V) : "none";
    const double err = i < ft.equilibrium_stderr_V.size() ? ft.equilibrium_stderr_V[i] : 0.0;
    const double disc = i < ft.equilibrium_discretisation_V.size() ? ft.equilibrium_discretisation_V[i] : 0.0;
    r << "| equilibrium " << m.source << " at " << g3(m.bias_V) << " V, V | " << pe << " | " << (m.equilibrium_V ? field_value(*m.equilibrium_V, err, disc) : outside)
      << " |\n";
  }
  for (const auto& [what, t] : {std::pair<const char*, const std::string*>{"charging", &ft.charging_tie}, {"discharging", &ft.discharging_tie}})
    if (!t->empty())
      r << "\nThe field plant's " << what << " choice is a tie: " << md_text(*t)
        << " are within 3 combined standard errors of each other at the configured powers: the switching principle takes the larger rate, which the photoelectrons' errors do not resolve.\n";
  // How the rates were estimated: the counts alone, or corrected by the planar model's escape (a
  // control variate of known mean), with what that gained at the grid point nearest 0 V.
  std::string estimate = "the fractions of the photoelectrons that reach the TM (the counts alone, `[electrons] control = \"none\"`), with "
                         "their batch-means standard errors.";
  if (ej.value("control", std::string()) == "planar") {
    double lo = 0, hi = 0;
    bool any = false;
    for (const auto& m : ej["modes"]) {
      if (!m.contains("variance_reduction") || !m["variance_reduction"].is_number()) continue;
      const double v = m["variance_reduction"].get<double>();
      lo = any ? std::min(lo, v) : v;
      hi = any ? std::max(hi, v) : v;
      any = true;
    }
    estimate = "the photoelectrons' counts corrected by the planar model's escape of the same electrons, a control variate whose mean is "
               "known exactly (`electrons/electrons.json` `control`), with their batch-means standard errors.";
    if (any)
      estimate += " At V_TM = " + g3(ej["modes"][0].value("vtm_V", 0.0)) + " V the control makes their variance " + g3(lo) + " to " + g3(hi) +
                  " times smaller than the counts' alone (per mode: `variance_reduction`).";
  }
  r << "\nThe field column's rates are " << estimate;
  if (ft.discretised)
    r << " Its ± values (ρ±, rates, equilibria: σ_rate / |d rate / d V_TM| at the root; k_p: the traced points' errors through the interpolant's slope) are these Monte Carlo errors; \"mesh\" gives the "
         "field's discretisation error beside them: the same photoelectrons (the same random numbers) flown through the field's coarse "
         "resolution (twice the mesh size), |rate(h) − rate(2h)|, each mode's largest over the grid at every point, propagated as the Monte "
         "Carlo errors are (at most "
      << g3(100 * ej["discretisation"].value("max_relative", 0.0)) << " % of a mode's largest rate).";
  else
    r << " Its ± values (ρ±, rates, equilibria: σ_rate / |d rate / d V_TM| at the root; k_p: the traced points' errors through the interpolant's slope) are these Monte Carlo errors alone: the field names no "
         "coarse resolution, so the field's own discretisation (mesh size, element order), which moves the rates too, is not in them.";
  r
    << " The field plant's curve is a monotone cubic through the traced points "
       "(`emission-field/curves.csv`), its bias slope the secant between the two signs.";
  if (ft.k_p_grid_per_s > 0)
    r << " k_p is that curve's slope at the operating point, so the V_TM grid's step moves it too: \"grid\" is the slope's larger change when the "
         "cubic runs through either half of the traced points (twice the step), the two modes' mean.";
  // Where the photoelectrons of housing that faces no TM go (the planar model emits nothing there).
  std::string beyond;
  for (const auto& mj : ej["modes"])
    for (const auto& fr : mj.value("fates", json::array()))
      if (fr.value("emitted_from", std::string()) == "housing facing no TM" && fr.value("electrons", 0LL) > 0)
        beyond += (beyond.empty() ? "" : "; ") + md_text(mj.value("mode", std::string())) + ": " + pct(fr.value("to_test_mass", 0.0)) + " % of " +
                  std::to_string(fr.value("electrons", 0LL));
  if (!beyond.empty())
    r << " Housing triangles that face no TM (beyond its footprint, grooves, port walls: *unpaired* in the absorption tables) emit through "
         "the field too, where the planar model emits nothing; the share of their photoelectrons that reaches the TM at V_TM = "
      << g3(ej["modes"][0].value("vtm_V", 0.0)) << " V, per mode (`electrons/fates.csv`, `housing facing no TM`): " << beyond << ".";
  if (in.has("electrons_rates.png")) r << "\n\n![rates through the field and the planar model](figures/electrons_rates.png)";
  r << "\n\n";
  // The closed loop on both plants, and where their verdicts differ.
  if (!ft.scenarios.empty()) {
    r << "The photoemission scenarios on both plants (steady maximum error, mV; the field plant's runs in `sim-field/`):\n\n"
      << "| scenario | controller | planar | field |\n|---|---|---|---|\n";
    for (const auto& name : ft.scenarios) {
      if (!ft.metrics.count(name)) continue;
      const json& b = ft.metrics.at(name)["controllers"];
      const json* a = o.metrics.count(name) ? &o.metrics.at(name)["controllers"] : nullptr;
      for (std::size_t i = 0; i < b.size(); ++i)
        r << "| " << name << " | " << b[i].value("name", std::string()) << " | " << (a && i < a->size() ? steady_max((*a)[i]) : "not run") << " | "
          << steady_max(b[i]) << " |\n";
    }
    r << "\n";
  } else {
    r << "No scenario ran on the field plant: " << ft.closed_loop_note << ".\n\n";
  }
  const std::vector<std::string> differ = plant_verdicts_differ(o, 0.1);
  if (differ.empty())
    r << "The two plants' verdicts agree: the same charging and discharging modes, and every controller meets the 0.1 mV requirement on "
         "both or on neither.\n\n";
  else {
    r << "The two plants' verdicts differ (the field plant is the design basis):\n\n";
    for (const auto& d : differ) r << "- " << md_text(d) << "\n";
    r << "\n";
  }
  // The LPF ground tests' sign rule over the bias this plant uses.
  const json& rule = ej["sign_rule"]["sources"];
  if (rule.empty()) {
    r << "No source lights mostly the housing (every source's light is absorbed more on the TM): the LPF sign rule (lighting the housing "
         "charges the TM negative for any bias) has no test on this sensor.\n\n";
  }
  for (const auto& sr : rule) {
    const std::string src = sr.value("source", std::string());
    const double b = std::abs(sr["bias_V"][0].get<double>());
    std::string prate = "-", nrate = "-";
    for (const auto& m : p.modes)
      if (m.source == src) (m.bias_V > 0 ? prate : nrate) = g3(m.lin.rate_e_per_s);
    const bool fh = sr.value("field_holds", false), ph = sr.value("planar_holds", false);
    const json qy = sr.value("quantum_yield", json::object());
    r << "Sign rule (LPF ground tests: lighting the housing charges the TM negative for any bias): " << src << " lights mostly the housing ("
      << pct(sr.value("housing_absorbed", 0.0)) << " % of its light is absorbed there, " << pct(sr.value("tm_absorbed", 0.0))
      << " % on the TM; with quantum yields " << g3j(qy.value("test_mass", json())) << " on the TM and " << g3j(qy.value("housing", json()))
      << " on the housing, " << pct(1 - sr.value("tm_emission_fraction", 0.0)) << " % of its photoelectrons come from the housing). At V_TM = " << g3(sr.value("vtm_V", 0.0))
      << " V and bias ±" << g3(b) << " V the field transport gives " << traced(src, b) << " and " << traced(src, -b) << " e/s: the rule "
      << (fh ? "holds" : "does not hold") << " on this sensor through the field; the planar model gives " << prate << " and " << nrate
      << " e/s, where it " << (ph ? "holds" : "does not hold") << ".\n\n";
  }
  const json& tr = ej["transit"];
  r << "Checks: the longest flight lasts " << g3(tr.value("longest_flight_s", 0.0) * 1e9) << " ns, " << g3(100 * tr.value("ratio", 0.0))
    << " % of the injection drive's period: the static-field assumption " << tr.value("static_field_assumption", std::string())
    << (tr.value("static_field_assumption", std::string()).rfind("questionable", 0) == 0
            ? "; the emission config's `[electrons] field_in_time = \"changing\"` flies every electron through the drive's changing field and measures what it moves"
            : "")
    << ". Kinetic plus potential energy is "
    << "conserved to " << g3(ej["energy"].value("max_error_eV", 0.0)) << " eV over " << ej.value("flights", 0LL) << " flights; "
    << ej.value("stuck", 0LL) << " flights found no exit. ";
  const json& refl = ej.value("reflection", json::object());
  if (refl.value("model", std::string("none")) == "none") {
    r << "Neither transport includes electron reflection or secondary emission from gold, nor space charge (`[electrons.reflection]` "
         "sets a reflection law).\n\n";
  } else {
    r << "The field transport reflects landing electrons by each surface's law and lets absorbed ones above the work function release "
         "true secondaries (`electrons/electrons.json` `reflection`: "
      << refl.value("reflected_flights", 0LL) << " launches reflected, " << refl.value("secondaries", 0LL) << " secondaries, "
      << refl.value("capped", 0LL) << " cascades at the cap of " << refl.value("max_reflections", 0)
      << " events); the planar model does neither. Neither includes space charge. "
         "What reflection moves at V_TM = " << g3(ej["modes"][0].value("vtm_V", 0.0)) << " V (the same electrons where they first landed; "
         "the counts alone, the change with its paired error; the rate with reflection split into the launches absorbed where they first "
         "landed, the launches reflected before they were, and the true secondaries' net score):\n\n"
      << "| mode | without reflection e/s | with reflection e/s | change e/s | reflected | of it: absorbed at first landing e/s | reflected first e/s | secondaries e/s |\n"
         "|---|---|---|---|---|---|---|---|\n";
    for (const auto& m : ej["modes"]) {
      if (!m.contains("reflection")) continue;
      const json& x = m["reflection"];
      r << "| " << md_text(m.value("mode", std::string())) << " | "
        << pm(x.value("rate_without_reflection_e_per_s", 0.0), x.value("rate_without_reflection_stderr_e_per_s", 0.0)) << " | "
        << pm(m.value("counts_rate_e_per_s", 0.0), m.value("counts_stderr_e_per_s", 0.0)) << " | "
        << pm(x.value("change_e_per_s", 0.0), x.value("change_stderr_e_per_s", 0.0)) << " | " << pct(x.value("reflected_fraction", 0.0)) << " % | ";
      const json& gen = x.value("by_generation", json::object());
      r << pm(gen.value("primary_e_per_s", 0.0), gen.value("primary_stderr_e_per_s", 0.0)) << " | "
        << pm(gen.value("reflected_e_per_s", 0.0), gen.value("reflected_stderr_e_per_s", 0.0)) << " | "
        << pm(gen.value("secondaries_e_per_s", 0.0), gen.value("secondaries_stderr_e_per_s", 0.0)) << " |\n";
    }
    r << "\n";
  }
}

/// The sweep table and its notes.
void report_sweep(std::ostringstream& r, const ReportInputs& in) {
  const std::string& sweep_csv = in.sweep_csv;
  if (!sweep_csv.empty()) {
    r << "## Sweep\n\n" << sweep_reading(in) << sweep_table(in) << "\n";
    for (const auto& n : in.sweep_notes) r << "Note: " << n << ".\n\n";
    if (in.has("sweep.png")) r << "![sweep](figures/sweep.png)\n\n";
  }
}

}  // namespace

std::string report_markdown(const ReportInputs& in) {
  std::ostringstream r;
  report_header(r, in);
  report_absorption(r, in);
  report_capacitance(r, in);
  report_actuator(r, in);
  report_closed_loop(r, in);
  report_field(r, in);
  if (!in.main.uncertainty.is_null())
    r << plant_uncertainty_markdown(in.main.uncertainty, in.has("sensitivity.png"));
  report_sweep(r, in);
  r << "## Warnings\n\n";
  if (in.warnings.empty()) r << "The run printed no warning.\n\n";
  for (const auto& w : in.warnings) r << "- " << md_text(w) << "\n";
  if (!in.warnings.empty()) r << "\n";
  if (in.figures && in.figure_note.rfind("summary", 0) == 0) r << "(Summary figures only, `--figures summary`: no per-scenario or map figures.)\n\n";
  else if (!in.figures) r << "(" << in.figure_note << ".)\n\n";
  return r.str();
}

json study_json(const ReportInputs& in, double wall_time_s) {
  const PipelineOut& o = in.main;
  const StudyConfig& c = in.config;
  const auto& T = o.table;
  const std::vector<const ScenarioSource*>& all = in.scenarios;
  const std::vector<Stage>& stages = in.stages;
  const std::string& figure_note = in.figure_note;
  const std::string& study_path = in.study_path;
  json sj;
  sj["format"] = "photocharge.study/1";
  sj["version"] = photocharge::version;
  sj["study"] = study_path.empty() ? "built-in default" : study_path;
  sj["trace"] = {{"photons_per_source", c.photons}, {"seed", c.seed}, {"threads", T.threads}, {"photons_per_s", o.trace_photons_per_s}};
  sj["emission"] = {{"bias_V", c.biases}, {"vtm_min_V", c.vmin}, {"vtm_step_V", c.vstep}, {"vtm_max_V", c.vmax}, {"operating_point_V", c.v0}};
  sj["capacitance"] = {{"C_T_pF", o.capacitance_result.C_T_F / units::pF},
                       {"C_T_stderr_pF", o.capacitance_result.C_T_stderr_F / units::pF},
                       {"parallel_plate_pF", o.pairing.capacitance_F / units::pF},
                       {"walks", o.capacitance_result.walks},
                       {"target_rel_stderr", c.capacitance_stderr},
                       {"file", "capacitance.json"}};
  {
    const auto& ft = o.field;
    json fj = {{"transport", c.field.transport ? "both" : "planar"}, {"ran", ft.ran}};
    if (c.field.transport) {
      fj["order"] = c.field.order;
      fj["electrons_per_source"] = c.field.electrons;
      fj["vtm_min_V"] = c.field.vmin;
      fj["vtm_step_V"] = c.field.vstep;
      fj["vtm_max_V"] = c.field.vmax;
    }
    if (!ft.not_run.empty()) fj["not_run"] = ft.not_run;
    if (ft.ran) {
      fj["files"] = {{"field", "field/field.json"}, {"electrons", "electrons/electrons.json"}, {"plant", "plant-field.json"}, {"emission", "emission-field.toml"}};
      fj["rho_pos_mV_per_s"] = {{"planar", o.plant.rho_pos_mV_per_s}, {"field", ft.plant.rho_pos_mV_per_s}, {"field_stderr", ft.rho_pos_stderr_mV_per_s}};
      if (ft.discretised) fj["rho_pos_mV_per_s"]["field_discretisation"] = ft.rho_pos_discretisation_mV_per_s;
      fj["rho_neg_mV_per_s"] = {{"planar", o.plant.rho_neg_mV_per_s}, {"field", ft.plant.rho_neg_mV_per_s}, {"field_stderr", ft.rho_neg_stderr_mV_per_s}};
      if (ft.discretised) fj["rho_neg_mV_per_s"]["field_discretisation"] = ft.rho_neg_discretisation_mV_per_s;
      fj["k_p_per_s"] = {{"planar", o.plant.k_p_per_s}, {"field", ft.plant.k_p_per_s}, {"field_stderr", ft.k_p_stderr_per_s}, {"field_grid", ft.k_p_grid_per_s}};
      fj["sign_rule"] = ft.electrons["sign_rule"];
      fj["scenarios"] = json::array();
      for (const auto& n : ft.scenarios) fj["scenarios"].push_back({{"name", n}, {"file", "scenarios-field/" + n + ".toml"}, {"metrics", "sim-field/" + n + "/metrics.json"}});
      if (!ft.closed_loop_note.empty()) fj["closed_loop_not_run"] = ft.closed_loop_note;
      fj["design_basis"] = ft.scenarios.empty() ? "planar" : "field";
      fj["verdicts_differ"] = plant_verdicts_differ(o, 0.1);
      fj["wall_time_s"] = {{"field", ft.field_s}, {"electrons", ft.electrons_s}};
    }
    sj["field"] = fj;
  }
  sj["scenarios"] = json::array();
  for (const auto* s : all) sj["scenarios"].push_back({{"name", s->name}, {"file", "scenarios/" + s->name + ".toml"}, {"seed", o.metrics.at(s->name)["seed"]}});
  sj["traces"] = in.traces;
  if (!c.sweeps.empty()) {
    json params = json::array();
    for (const auto& sw : c.sweeps) params.push_back(sw.parameter);
    const char* comb[] = {"grid", "zip", "separate"};
    sj["sweep"] = {{"parameters", params}, {"combine", comb[static_cast<int>(c.sweep_combine)]}, {"points", sweep_points(c).size()},
                   {"traces", in.traces - 1}, {"file", "sweep/sweep.csv"}};
  }
  sj["stages"] = json::array();
  for (const auto& st : stages) sj["stages"].push_back({{"name", st.name}, {"wall_time_s", st.seconds}});
  sj["figures"] = figure_note;
  sj["wall_time_s"] = wall_time_s;
  return sj;
}

}  // namespace photocharge::study
