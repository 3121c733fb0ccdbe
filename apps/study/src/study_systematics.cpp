// [systematics] carried to the plants: each perturbed trace's planar plant and, through the
// study's field, its field plant from its own photoelectrons (study_internal.hpp).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <map>
#include <sstream>
#include <tuple>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/toml_edit.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/electrostatics/capacitance.hpp"
#include "photocharge/operations/electrons.hpp"
#include "photocharge/products/markup.hpp"
#include "study_internal.hpp"

namespace photocharge::study {

namespace {

/// A plant's verdict quantities: the chosen modes, rho+- and (field plant) their Monte Carlo errors.
struct PlantPoint {
  io::Plant plant;
  bool field = false;
  double rho_pos_stderr = 0, rho_neg_stderr = 0;
};

/// "<source> at <bias> V" of a chosen mode, "none" where the plant has none.
std::string mode_name(const io::Plant& p, int i) {
  if (i < 0) return "none";
  const auto& m = p.modes[static_cast<std::size_t>(i)];
  return m.source + " at " + g3(m.bias_V) + " V";
}

json mode_json(const io::Plant& p, int i) {
  if (i < 0) return nullptr;
  const auto& m = p.modes[static_cast<std::size_t>(i)];
  return {{"source", m.source},
          {"bias_V", m.bias_V},
          {"rate_e_per_s", m.lin.rate_e_per_s},
          {"equilibrium_V", m.equilibrium_V ? json(*m.equilibrium_V) : json(nullptr)}};
}

/// The quantities the summary and the CSV compare, by name (NaN: the plant has no such number).
const char* const kQuantities[4] = {"rho_pos_mV_per_s", "rho_neg_mV_per_s", "charging_equilibrium_V", "discharging_equilibrium_V"};

double quantity(const PlantPoint& p, int q) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto eq = [&](int i) {
    if (i < 0) return nan;
    const auto& e = p.plant.modes[static_cast<std::size_t>(i)].equilibrium_V;
    return e ? *e : nan;
  };
  switch (q) {
    case 0: return p.plant.positive_mode < 0 ? nan : p.plant.rho_pos_mV_per_s;
    case 1: return p.plant.negative_mode < 0 ? nan : p.plant.rho_neg_mV_per_s;
    case 2: return eq(p.plant.positive_mode);
    default: return eq(p.plant.negative_mode);
  }
}

/// The Monte Carlo error of a quantity (the field plant's rho+-; 0 where none is carried).
double quantity_stderr(const PlantPoint& p, int q) { return q == 0 ? p.rho_pos_stderr : q == 1 ? p.rho_neg_stderr : 0.0; }

json point_json(const PlantPoint& p) {
  json j = {{"charging", mode_json(p.plant, p.plant.positive_mode)}, {"discharging", mode_json(p.plant, p.plant.negative_mode)}};
  for (int q = 0; q < 4; ++q) {
    const double v = quantity(p, q);
    j[kQuantities[q]] = std::isfinite(v) ? json(v) : json(nullptr);
  }
  if (p.field) {
    j["rho_pos_stderr_mV_per_s"] = p.rho_pos_stderr;
    j["rho_neg_stderr_mV_per_s"] = p.rho_neg_stderr;
  }
  return j;
}

/// The planar gap model of a table: the study's emission config with the sensor's capacitances.
PlantPoint planar_point(const AbsorptionTable& t, const fs::path& emission, const io::SensorCapacitance& cap, double v0) {
  emission::EmissionConfig ec = io::read_emission_config(emission.string(), t);
  (void)io::apply_capacitance(ec, cap, emission.string());
  const emission::PhotoemissionModel model(t, ec);
  return {emission::summarize_actuator(model, ec, v0), false, 0, 0};
}

/// The field plant of a table from its photoelectrons' traced rates (in memory, with the checks of
/// rates = "..."), rho+- with their batch-means errors.
PlantPoint field_point(const AbsorptionTable& t, const fs::path& emission, const io::SensorCapacitance& cap, double v0,
                       const operations::ElectronsResult& er, const fs::path& electrons_dir) {
  emission::EmissionConfig ec = io::read_emission_config(emission.string(), t);
  ec.traced = io::traced_rates_of((electrons_dir / "rates.csv").string(), er.rates_csv, (electrons_dir / "electrons.json").string(), er.summary, &t);
  (void)io::apply_capacitance(ec, cap, emission.string());
  const emission::PhotoemissionModel model(t, ec);
  PlantPoint p{emission::summarize_actuator(model, ec, v0), true, 0, 0};
  auto rho_err = [&](int i) {
    if (i < 0) return 0.0;
    const auto& m = p.plant.modes[static_cast<std::size_t>(i)];
    return units::elementary_charge_C * model.rate_stderr_e_per_s(model.source_index(m.source), m.power_nW * units::nW, m.bias_V, v0) /
           model.capacitance_F() / units::mV;
  };
  p.rho_pos_stderr = rho_err(p.plant.positive_mode);
  p.rho_neg_stderr = rho_err(p.plant.negative_mode);
  return p;
}

/// What a perturbation changes in a plant's choice of modes, one phrase each ("" for nothing).
std::string choice_change(const PlantPoint& nominal, const PlantPoint& p) {
  std::string out;
  for (const auto& [what, a, b] : {std::tuple<const char*, int, int>{"charging", nominal.plant.positive_mode, p.plant.positive_mode},
                                   {"discharging", nominal.plant.negative_mode, p.plant.negative_mode}}) {
    const std::string na = mode_name(nominal.plant, a), nb = mode_name(p.plant, b);
    if (na != nb) out += (out.empty() ? "" : "; ") + std::string(what) + " mode " + na + " -> " + nb;
  }
  return out;
}

}  // namespace

std::string systematics_run_folder(const std::string& name, const std::string& variant) {
  std::string v;
  for (char ch : variant) {
    if (ch == '+') v += "plus_";
    else if (ch == '-') v += "minus_";
    else v += ch;
  }
  while (!v.empty() && v.back() == '_') v.pop_back();
  return name + (v.empty() ? "" : "_" + v);
}

namespace {

/// A perturbation that moves or tilts the sources only: its sensor is the study's sensor file with
/// each source's position and direction set (systematics/<run>/sensor.toml), so that
/// `photocharge electrons` reruns its trace. Other perturbations change materials in ways a
/// sensor file does not state (scaled optical constants): "" then.
std::string perturbed_sensor_text(const std::string& sensor_file, bool generated, const SensorModel& nominal, const SensorModel& perturbed) {
  if (perturbed.sources.size() != nominal.sources.size() || perturbed.materials.size() != nominal.materials.size()) return "";
  for (std::size_t i = 0; i < nominal.materials.size(); ++i) {
    const auto &a = nominal.materials[i], &b = perturbed.materials[i];
    if (a.reflection != b.reflection || a.scattering != b.scattering || a.reflectance != b.reflectance || a.roughness != b.roughness ||
        a.specular_fraction != b.specular_fraction || a.optical_constants.n != b.optical_constants.n || a.optical_constants.k != b.optical_constants.k)
      return "";
  }
  toml::table doc = generated ? io::parse_toml_file(sensor_file) : toml::parse(io::relocatable_sensor_text(sensor_file));
  if (generated)  // the generated sensor's mesh beside its sensor.toml, two folders up from the run's
    if (auto* f = doc["mesh"]["file"].as_string(); f && !fs::path(f->get()).is_absolute()) *f = (fs::path("..") / ".." / "sensor" / f->get()).string();
  for (const auto& src : perturbed.sources) {
    toml::array pos, dir;
    for (int k = 0; k < 3; ++k) {
      pos.push_back(src.position_m[k] / units::mm);
      dir.push_back(src.direction[k]);
    }
    io::set_toml_value(doc, "sources[" + src.name + "].position_mm", pos);
    io::set_toml_value(doc, "sources[" + src.name + "].direction", dir);
  }
  return "# The study's sensor with a [systematics] perturbation's sources.\n" + io::toml_text(doc);
}

}  // namespace

json plant_systematics(PipelineOut& o, const StudyConfig& c, const fs::path& dir, const fs::path& display_dir, const std::string& sensor_file,
                       const fs::path& field_json, const std::function<void(const std::string&, double)>& line) {
  Timer t0;
  const fs::path emission = dir / "emission.toml";
  const bool field = o.field.ran;
  json j;
  j["method"] = std::string("each perturbed trace's planar plant") +
                (field ? " and field plant: its own photoelectrons flown through the study's field with the study's electrons and seed (common random "
                         "numbers); shift = perturbed - nominal, shift_stat_bound = the two field plants' Monte Carlo errors in quadrature (the "
                         "common random numbers make the shift's own error smaller)"
                       : "; shift = perturbed - nominal");
  if (field) j["electrons_per_source"] = c.field.electrons;
  if (!field) j["field_not_run"] = c.field.transport ? o.field.not_run : std::string("[field] transport = \"planar\"");
  // The nominal: the study's own plants, or those of the nominal retraced at [systematics] photons.
  PlantPoint nominal_planar, nominal_field;
  const bool generated = c.sensor_path.empty();
  // A run's own sensor, field and capacitance where its mesh is not the study's (moved ports).
  struct Own {
    std::string sensor, sensor_shown, mesh_sha256, field_shown;
    fs::path field_json;
    io::SensorCapacitance capacitance;
  };
  auto fly = [&](const PipelineOut::PerturbedTrace& r, const std::string& folder, long long photons, json& run, const Own* own) {
    const AbsorptionTable& table = r.trace->table;
    const raytrace::TraceResult& tr = *r.trace;
    const fs::path run_dir = dir / "systematics" / folder;
    io::make_directory(run_dir.string());
    // Its own sensor file where one states the perturbation: the electrons rerun nothing here (the
    // trace is given), but `photocharge electrons` on these files reproduces them.
    std::string sensor = own ? own->sensor : sensor_file;
    const std::string text = r.name == "nominal" || own ? std::string() : perturbed_sensor_text(sensor_file, generated, o.sensor.model, *r.model);
    if (!text.empty()) {
      io::write_atomic((run_dir / "sensor.toml").string(), text);
      sensor = (run_dir / "sensor.toml").string();
    }
    if (!text.empty() || own) run["sensor"] = "systematics/" + folder + (own ? "/sensor/sensor.toml" : "/sensor.toml");
    AbsorptionTable t = table;
    t.version = photocharge::version;
    t.sensor = own ? own->sensor_shown : o.sensor.path;
    t.mesh_sha256 = own ? own->mesh_sha256 : o.sensor.mesh_sha256;
    json aj = io::absorption_json(t, {{"rays", tr.rays}, {"photons_requested", photons}, {"note", "a [systematics] perturbation's trace: " + folder}});
    io::require_finite(aj, o.sensor.path);
    io::write_atomic((run_dir / "absorption.json").string(), aj.dump(1) + "\n");
    operations::ElectronsRequest erq;
    erq.absorption = (run_dir / "absorption.json").string();
    erq.field = (own ? own->field_json : field_json).string();
    erq.config = emission.string();
    erq.sensor = sensor;
    erq.electrons = c.field.electrons;
    erq.seed = c.seed;  // the nominal's electrons: common random numbers
    erq.vtm_V = field_grid(c.field);
    erq.threads = c.threads;
    erq.trajectories = 0;
    erq.trace = &tr;
    operations::ElectronsResult er = operations::trace_electrons(erq);
    auto& pv = er.summary["provenance"];
    pv["absorption"] = (display_dir / "systematics" / folder / "absorption.json").string();
    pv["field"] = own ? own->field_shown : o.field.field_shown;
    pv["emission"] = (display_dir / "emission.toml").string();
    pv["sensor"] = own ? own->sensor_shown : text.empty() ? o.sensor.path : (display_dir / "systematics" / folder / "sensor.toml").string();
    operations::write_electrons((run_dir / "electrons").string(), er, false);
    return field_point(t, emission, own ? own->capacitance : o.capacitance, c.v0, er, run_dir / "electrons");
  };
  // The study's capacitance options (capacitance_stage): the same seed and target.
  auto capacitance_options = [&] {
    electrostatics::CapacitanceOptions opt;
    opt.seed = c.seed;
    opt.threads = c.threads;
    opt.target_rel_stderr = c.capacitance_stderr;
    opt.stop = &stop_flag();
    opt.gauss_mid_gap = true;
    return opt;
  };
  // A perturbation that regenerates the mesh: its sensor written (systematics/<run>/sensor/), its
  // capacitance by walk on spheres as the study's (the same seed and target) and its field solved
  // with the study's [field] options (systematics/<run>/field/).
  auto own_of = [&](const PipelineOut::PerturbedTrace& r, const std::string& folder) {
    Own w;
    w.sensor = r.sensor_file;
    w.sensor_shown = (display_dir / "systematics" / folder / "sensor" / "sensor.toml").string();
    io::LoadedSensor ls = io::read_sensor(w.sensor);
    w.mesh_sha256 = ls.mesh_sha256;
    const Pairing pairing = checked_geometry(ls).pairing;
    const electrostatics::CapacitanceResult cr = electrostatics::tm_capacitance(ls.model, capacitance_options());
    w.capacitance = io::sensor_capacitance(ls.model, pairing, cr);
    w.capacitance.mesh_sha256 = ls.mesh_sha256;
    FieldRequest frq;
    frq.order = c.field.order;
    frq.max_edge_m = c.field.max_edge_mm * units::mm;
    frq.threads = c.threads;
    const FieldRun fr = compute_field(ls, frq);
    io::LoadedSensor shown = ls;
    shown.mesh_path = (display_dir / "systematics" / folder / "sensor" / "sensor.obj").string();
    io::make_directory((dir / "systematics" / folder / "field").string());
    (void)write_field((dir / "systematics" / folder / "field" / "field").string(), shown, fr);
    w.field_json = dir / "systematics" / folder / "field" / "field.json";
    w.field_shown = (display_dir / "systematics" / folder / "field" / "field.json").string();
    return w;
  };
  const long long photons = o.perturbed.empty() ? 0 : o.perturbed.front().trace->table.photons_per_source;
  j["photons_per_source"] = photons;
  bool own_nominal = false;
  for (const auto& r : o.perturbed)
    if (r.name == "nominal") {
      own_nominal = true;
      nominal_planar = planar_point(r.trace->table, emission, o.capacitance, c.v0);
      json unused;
      if (field) nominal_field = fly(r, "nominal", photons, unused, nullptr);
    }
  if (!own_nominal) {
    nominal_planar = {o.plant, false, 0, 0};
    if (field) nominal_field = {o.field.plant, true, o.field.rho_pos_stderr_mV_per_s, o.field.rho_neg_stderr_mV_per_s};
  }
  j["nominal"] = {{"planar", point_json(nominal_planar)}};
  if (field) j["nominal"]["field"] = point_json(nominal_field);
  j["runs"] = json::array();
  // per plant, quantity, perturbation: the largest |shift| over its variants
  std::map<std::string, std::map<std::string, std::map<std::string, double>>> worst;
  std::vector<std::string> order;  // the perturbations in their order
  std::ostringstream csv;
  csv.precision(12);
  csv << "plant,perturbation,variant,value,quantity,nominal,perturbed,shift,shift_stat_bound\n";
  auto compare = [&](const char* plant, const PlantPoint& a, const PlantPoint& b, const PipelineOut::PerturbedTrace& r, json& run) {
    for (int q = 0; q < 4; ++q) {
      const double va = quantity(a, q), vb = quantity(b, q);
      const bool both = std::isfinite(va) && std::isfinite(vb);
      const double bound = std::hypot(quantity_stderr(a, q), quantity_stderr(b, q));
      run[plant]["shift"][kQuantities[q]] = both ? json(vb - va) : json(nullptr);
      if (b.field) run[plant]["shift_stat_bound"][kQuantities[q]] = both && q < 2 ? json(bound) : json(nullptr);
      if (both) {
        double& w = worst[plant][kQuantities[q]][r.name];
        w = std::max(w, std::abs(vb - va));
      }
      csv << plant << "," << r.name << "," << r.variant << "," << r.value << "," << kQuantities[q] << ",";
      if (std::isfinite(va)) csv << va;
      csv << ",";
      if (std::isfinite(vb)) csv << vb;
      csv << ",";
      if (both) csv << vb - va;
      csv << ",";
      if (both && b.field && q < 2) csv << bound;
      csv << "\n";
    }
    const std::string change = choice_change(a, b);
    run[plant]["choice_change"] = change.empty() ? json(nullptr) : json(change);
  };
  int flown = 0, solved = 0;
  for (const auto& r : o.perturbed) {
    throw_if_stopped();
    if (r.name == "nominal") continue;
    if (std::find(order.begin(), order.end(), r.name) == order.end()) order.push_back(r.name);
    const std::string folder = systematics_run_folder(r.name, r.variant);
    json run = {{"perturbation", r.name}, {"variant", r.variant}, {"value", r.value}};
    // A regenerated mesh has its own capacitance (both plants) and, with the field transport, field.
    std::optional<Own> own;
    if (r.mesh_changed && field && !r.sensor_file.empty()) own = own_of(r, folder);
    PlantPoint pp;
    if (own) pp = planar_point(r.trace->table, emission, own->capacitance, c.v0);
    else if (r.mesh_changed) {
      // Without the field transport: the regenerated sensor's capacitance alone.
      const Pairing pairing = compute_pairs(*r.model);
      pp = planar_point(r.trace->table, emission, io::sensor_capacitance(*r.model, pairing, electrostatics::tm_capacitance(*r.model, capacitance_options())), c.v0);
    } else {
      pp = planar_point(r.trace->table, emission, o.capacitance, c.v0);
    }
    run["planar"] = point_json(pp);
    compare("planar", nominal_planar, pp, r, run);
    if (field) {
      const PlantPoint fp = fly(r, folder, photons, run, own ? &*own : nullptr);
      ++flown;
      run["field"] = point_json(fp);
      run["folder"] = "systematics/" + folder;
      if (own) {
        run["field_solved"] = true;
        ++solved;
      }
      compare("field", nominal_field, fp, r, run);
    }
    j["runs"].push_back(run);
  }
  j["summary"] = json::array();
  for (const char* plant : {"planar", "field"}) {
    if (std::string(plant) == "field" && !field) continue;
    const PlantPoint& n = std::string(plant) == "field" ? nominal_field : nominal_planar;
    for (int q = 0; q < 4; ++q) {
      const double v = quantity(n, q);
      json by = json::object();
      double sq = 0;
      for (const auto& pert : order)
        if (auto it = worst[plant][kQuantities[q]].find(pert); it != worst[plant][kQuantities[q]].end()) {
          by[pert] = it->second;
          sq += it->second * it->second;
        }
      json row = {{"plant", plant}, {"quantity", kQuantities[q]}, {"nominal", std::isfinite(v) ? json(v) : json(nullptr)}, {"max_shift", by},
                  {"systematic_quadrature", std::sqrt(sq)}};
      if (n.field && q < 2) row["stat_stderr"] = quantity_stderr(n, q);
      j["summary"].push_back(row);
    }
  }
  io::require_finite(j, o.sensor.path);
  io::write_atomic((dir / "plant-systematics.json").string(), j.dump(1) + "\n");
  io::write_atomic((dir / "plant-systematics.csv").string(), csv.str());
  line("plant systematics (" + std::to_string(j["runs"].size()) + " perturbations" +
           (field ? ", " + std::to_string(flown) + " flown through the field" + (solved ? ", " + std::to_string(solved) + " fields solved" : std::string())
                  : std::string()) + ")",
       t0.s());
  o.stages.push_back({"plant systematics", t0.s()});
  return j;
}

namespace {
/// A shift with its sign; with a bound, to the decimals two digits of the bound warrant
/// ("+0.610 ± 0.033", "+0.000 ± 0.017").
std::string signed_shift(double v, double bound) {
  char b[96];
  if (!(bound > 0)) {
    std::snprintf(b, sizeof b, "%s%s", v >= 0 ? "+" : "", g3(v == 0 ? 0.0 : v).c_str());
    return b;
  }
  const int decimals = std::clamp(1 - static_cast<int>(std::floor(std::log10(bound))), 0, 12);
  if (std::abs(v) < 0.5 * std::pow(10.0, -decimals)) v = 0;  // no "-0.000"
  std::snprintf(b, sizeof b, "%+.*f ± %.*f", decimals, v, decimals, bound);
  return b;
}
}  // namespace

std::string plant_systematics_markdown(const json& ps) {
  if (!ps.is_object() || !ps.contains("runs")) return "";
  const bool field = ps["nominal"].contains("field");
  std::ostringstream r;
  r << "\n### The plants under the same perturbations\n\nEach perturbed trace above (" << ps.value("photons_per_source", 0LL)
    << " photons per source) carried to the plants at the configured powers: the planar gap model from its absorption table";
  bool moved = false;
  for (const auto& run : ps["runs"]) moved = moved || run.value("field_solved", false);
  if (field)
    r << " and the field plant from its own " << ps.value("electrons_per_source", 0LL)
      << " photoelectrons per source flown through the study's field with the study's seed (common random numbers)"
      << (moved ? "; a moved port's run has its regenerated sensor, its own capacitance (both plants) and its field solved again" : "")
      << ". The field plant's ρ± carry their Monte Carlo error; a shift's is at most the two errors in quadrature (the shared "
         "random numbers make it smaller)";
  else
    r << " (the field plant did not run: " << ps.value("field_not_run", std::string()) << ")";
  r << ". ρ± are the chosen modes' |dV_TM/dt| at the operating point (mV/s), the equilibria the chosen modes' (V); each perturbed "
       "value is followed by its shift, which includes the change of a chosen mode where the perturbation changes the choice. Every number is in `plant-systematics.json` and `plant-systematics.csv`.\n\n";
  auto val = [](const json& p, const char* q) { return p[q].is_null() ? std::string("-") : g3(p[q].get<double>()); };
  auto with_err = [&](const json& p, const char* q, const char* e) {
    return p[q].is_null() ? std::string("-") : pm(p[q].get<double>(), p.value(e, 0.0));
  };
  auto shifted = [&](const json& run, const char* plant, const char* q, const char* e) {
    const json& p = run[plant];
    if (p.is_null()) return std::string("not run");
    std::string s = e ? with_err(p, q, e) : val(p, q);
    const json& sh = run[plant]["shift"][q];
    if (!sh.is_null()) {
      const json& b = run[plant].value("shift_stat_bound", json::object()).value(q, json(nullptr));
      s += " (" + signed_shift(sh.get<double>(), b.is_null() ? 0.0 : b.get<double>()) + ")";
    }
    return s;
  };
  auto modes = [](const json& p) {
    auto one = [](const json& m) { return m.is_null() ? std::string("none") : m["source"].get<std::string>() + " at " + g3(m["bias_V"].get<double>()) + " V"; };
    return one(p["charging"]) + " / " + one(p["discharging"]);
  };
  r << "| perturbation | variant | planar ρ+ | planar ρ− |" << (field ? " field ρ+ | field ρ− | field plant's charging / discharging mode |" : "")
    << "\n|---|---|---:|---:|" << (field ? "---:|---:|---|" : "") << "\n";
  const json& n = ps["nominal"];
  r << "| nominal | | " << val(n["planar"], "rho_pos_mV_per_s") << " | " << val(n["planar"], "rho_neg_mV_per_s") << " |";
  if (field)
    r << " " << with_err(n["field"], "rho_pos_mV_per_s", "rho_pos_stderr_mV_per_s") << " | "
      << with_err(n["field"], "rho_neg_mV_per_s", "rho_neg_stderr_mV_per_s") << " | " << modes(n["field"]) << " |";
  r << "\n";
  std::vector<std::string> changes;
  for (const auto& run : ps["runs"]) {
    const std::string label = run["perturbation"].get<std::string>() + " " + run["variant"].get<std::string>();
    r << "| " << run["perturbation"].get<std::string>() << " | " << run["variant"].get<std::string>() << " | "
      << shifted(run, "planar", "rho_pos_mV_per_s", nullptr) << " | " << shifted(run, "planar", "rho_neg_mV_per_s", nullptr) << " |";
    if (field)
      r << " " << shifted(run, "field", "rho_pos_mV_per_s", "rho_pos_stderr_mV_per_s") << " | "
        << shifted(run, "field", "rho_neg_mV_per_s", "rho_neg_stderr_mV_per_s") << " | "
        << (run["field"].is_null() ? std::string("not run: ") + run.value("field_not_run", std::string()) : modes(run["field"])) << " |";
    r << "\n";
    for (const char* plant : {"planar", "field"})
      if (run.contains(plant) && !run[plant].is_null() && !run[plant]["choice_change"].is_null())
        changes.push_back("- " + label + ", the " + (std::string(plant) == "field" ? "field plant" : "planar plant") + ": " +
                          run[plant]["choice_change"].get<std::string>() + ".");
  }
  bool every_field = field;
  for (const auto& run : ps["runs"]) every_field = every_field && !run["field"].is_null();
  if (changes.empty())
    r << "\nNo perturbation changes " << (field ? "either plant's" : "the planar plant's") << " choice of charging and discharging modes"
      << (field && !every_field ? " (the field plant's where it ran)" : "") << ".\n";
  else {
    r << "\nWhere a perturbation changes a plant's choice of modes (the verdict's inputs change with it):\n\n";
    for (const auto& s : changes) r << s << "\n";
  }
  std::vector<std::string> perts;
  for (const auto& run : ps["runs"])
    if (std::find(perts.begin(), perts.end(), run["perturbation"].get<std::string>()) == perts.end()) perts.push_back(run["perturbation"]);
  r << "\nThe largest |shift| of each quantity over a perturbation's variants (where both the nominal and the perturbed plant have it):\n\n"
       "| plant | quantity | nominal | Monte Carlo |";
  for (const auto& p : perts) r << " " << p << " |";
  r << " systematic (quadrature) |\n|---|---|---:|---:|";
  for (std::size_t i = 0; i <= perts.size(); ++i) r << "---:|";
  r << "\n";
  for (const auto& row : ps["summary"]) {
    const std::string q = row["quantity"].get<std::string>();
    const std::string label = q == "rho_pos_mV_per_s" ? "ρ+ (mV/s)" : q == "rho_neg_mV_per_s" ? "ρ− (mV/s)"
                              : q == "charging_equilibrium_V" ? "charging mode's equilibrium (V)" : "discharging mode's equilibrium (V)";
    r << "| " << row["plant"].get<std::string>() << " | " << label << " | " << g3j(row["nominal"]) << " | "
      << (row.contains("stat_stderr") ? g3(row["stat_stderr"].get<double>()) : std::string("-")) << " |";
    for (const auto& p : perts) r << " " << (row["max_shift"].contains(p) ? g3(row["max_shift"][p].get<double>()) : std::string("-")) << " |";
    r << " " << g3(row["systematic_quadrature"].get<double>()) << " |\n";
  }
  return r.str();
}

}  // namespace photocharge::study
