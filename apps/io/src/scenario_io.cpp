#include "photocharge/io/scenario_io.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>

#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/names.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::io {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr double kMaxRecords = 1e7;  // time-series rows and reference holds a run may produce

std::string resolve(const std::string& base, const std::string& p) {
  fs::path q(p);
  return q.is_relative() ? (fs::path(base) / q).string() : p;
}

double nonneg(const TomlReader& t, std::string_view key, double fallback) {
  const double v = t.number_or(key, fallback);
  if (v < 0) throw t.error(key, "must be >= 0");
  return v;
}

control::Schedule read_schedule(const TomlReader& parent, std::string_view key, const std::string& base) {
  control::Schedule s;
  auto t = parent.table(key);
  if (!t) return s;
  const std::string model = t->string_or("model", "constant");
  if (model == "constant") {
    s.kind = control::Schedule::Kind::constant;
  } else if (model == "exponential") {
    s.kind = control::Schedule::Kind::exponential;
    s.final_fraction = nonneg(*t, "final_fraction", 1.0);
    s.tau_s = t->number("tau_s");
    if (!(s.tau_s > 0)) throw t->error("tau_s", "must be positive");
  } else if (model == "table") {
    s.kind = control::Schedule::Kind::table;
    const std::string file = resolve(base, t->string("file"));
    std::istringstream in(read_file(file));
    std::string line;
    int n = 0;
    bool header = false;
    while (std::getline(in, line)) {
      ++n;
      if (line.empty() || line[0] == '#') continue;
      if (!header) {
        if (line.rfind("t_s,value", 0) != 0) throw InputError(file, n, 1, "expected the header 't_s,value'");
        header = true;
        continue;
      }
      double a, b;
      char comma;
      std::istringstream ls(line);
      if (!(ls >> a >> comma >> b) || comma != ',' || !std::isfinite(a) || !std::isfinite(b))
        throw InputError(file, n, 1, "expected two finite numbers t_s,value");
      if (std::abs(a) > 1e12 || std::abs(b) > 1e6) throw InputError(file, n, 1, "out of range: |t_s| <= 1e12, |value| <= 1e6");
      if (!s.t_s.empty() && a <= s.t_s.back()) throw InputError(file, n, 1, "t_s must be strictly increasing");
      s.t_s.push_back(a);
      s.value.push_back(b);
    }
    if (s.t_s.empty()) throw InputError(file, 0, 0, "the schedule table has no rows");
  } else {
    throw t->error("model", "unknown schedule '" + model + "' (constant | exponential | table)");
  }
  t->finish();
  return s;
}

control::Switching read_switching(const TomlReader& t) {
  const std::string s = t.string_or("switching", "sign");
  if (s == "sign") return control::Switching::sign;
  if (s == "saturation") return control::Switching::saturation;
  if (s == "tanh") return control::Switching::tanh;
  throw t.error("switching", "unknown switching function '" + s + "' (sign | saturation | tanh)");
}

}  // namespace

namespace {

void read_simulation(const TomlReader& root, control::SimulationConfig& sim) {
  auto ts = root.table("simulation");
  if (!ts) throw root.error_here("missing required table [simulation]");
  sim.duration_s = ts->number("duration_s");
  if (!(sim.duration_s > 0)) throw ts->error("duration_s", "must be positive");
  sim.step_s = ts->number("step_s");
  if (!(sim.step_s > 0)) throw ts->error("step_s", "must be positive");
  sim.control_period_s = ts->number_or("control_period_s", sim.step_s);
  if (!(sim.control_period_s > 0)) throw ts->error("control_period_s", "must be positive");
  if (sim.control_period_s < sim.step_s * (1 - 1e-9)) throw ts->error("control_period_s", "must not be smaller than step_s");
  const double ratio = sim.control_period_s / sim.step_s;
  if (std::abs(ratio - std::round(ratio)) > 1e-6 * ratio) throw ts->error("control_period_s", "must be a whole number of steps");
  sim.record_period_s = ts->number_or("record_period_s", 1.0);
  if (!(sim.record_period_s > 0)) throw ts->error("record_period_s", "must be positive");
  if (sim.record_period_s < sim.step_s * (1 - 1e-9)) throw ts->error("record_period_s", "must not be smaller than step_s");
  if (sim.duration_s / sim.record_period_s > kMaxRecords)
    throw ts->error("record_period_s", "the run would record more than 1e7 rows (duration_s / record_period_s); record less often");
  const long long seed = ts->integer_or("seed", 1);
  if (seed < 0) throw ts->error("seed", "must be >= 0");
  sim.seed = static_cast<uint64_t>(seed);
  sim.settle_band_mV = ts->number_or("settle_band_mV", 0.1);
  if (!(sim.settle_band_mV > 0)) throw ts->error("settle_band_mV", "must be positive");
  sim.divergence_limit_mV = ts->number_or("divergence_limit_mV", 1e6);
  if (!(sim.divergence_limit_mV > 0)) throw ts->error("divergence_limit_mV", "must be positive");
  if (sim.duration_s / sim.step_s > 2e9) throw ts->error("step_s", "more than 2e9 steps");
  ts->finish();

}

void read_reference(const TomlReader& root, control::SimulationConfig& sim) {
  auto tr = root.table("reference");
  if (!tr) throw root.error_here("missing required table [reference]");
  sim.reference.levels_mV = tr->numbers("levels_mV");
  if (sim.reference.levels_mV.empty()) throw tr->error("levels_mV", "must not be empty");
  sim.reference.hold_s = tr->number("hold_s");
  if (!(sim.reference.hold_s > 0)) throw tr->error("hold_s", "must be positive");
  const long long repeat = tr->integer_or("repeat", 1);
  if (repeat < 1 || repeat > 1000000) throw tr->error("repeat", "must be in 1..1000000");
  sim.reference.repeat = static_cast<int>(repeat);
  if (static_cast<double>(sim.reference.levels_mV.size()) * static_cast<double>(repeat) > 1e6)
    throw tr->error("repeat", "more than 1e6 reference steps (levels x repeat)");
  if (sim.duration_s / sim.reference.hold_s > kMaxRecords)
    throw tr->error("hold_s", "more than 1e7 reference holds in the run (duration_s / hold_s)");
  sim.reference.initial_mV = tr->number_or("initial_mV", 0.0);
  tr->finish();

}

/// [environment], [disturbance], [actuator] and [measurement]; returns the bias sensitivity.
double read_environment(const TomlReader& root, const std::string& base, control::SimulationConfig& sim, control::Environment& env) {
  if (auto te = root.table("environment")) {
    env.charging_e_per_s.values = te->has("charging_e_per_s") ? te->numbers("charging_e_per_s") : std::vector<double>{0.0};
    env.charging_e_per_s.stair_s = te->number_or("stair_s", 1e300);
    if (!(env.charging_e_per_s.stair_s > 0)) throw te->error("stair_s", "must be positive");
    env.charging_slope_e_per_s_per_V = te->number_or("charging_slope_e_per_s_per_V", 0.0);
    sim.shot_noise_e_per_s_rtHz = nonneg(*te, "shot_noise_e_per_s_rtHz", 0.0);
    te->finish();
  }
  if (auto td = root.table("disturbance")) {
    env.disturbance_mV_per_s.bias = td->number_or("bias_mV_per_s", 0.0);
    env.disturbance_mV_per_s.amplitude = td->number_or("amplitude_mV_per_s", 0.0);
    env.disturbance_mV_per_s.period_s = td->number_or("period_s", 100.0);
    if (!(env.disturbance_mV_per_s.period_s > 0)) throw td->error("period_s", "must be positive");
    td->finish();
  }
  if (auto ta = root.table("actuator")) {
    env.uv_power = read_schedule(*ta, "uv_power", base);
    env.quantum_yield = read_schedule(*ta, "quantum_yield", base);
    env.u_max_mV_per_s = nonneg(*ta, "u_max_mV_per_s", 0.0);
    ta->finish();
  }
  double bias_sensitivity = 1.0;
  if (auto tm = root.table("measurement")) {
    sim.charge_noise_fC_rtHz = nonneg(*tm, "charge_noise_fC_rtHz", 0.0);
    sim.voltage_noise_uV_rtHz = nonneg(*tm, "voltage_noise_uV_rtHz", 0.0);
    bias_sensitivity = tm->number_or("bias_sensitivity_mV_per_s_per_V", 1.0);
    tm->finish();
  }

  return bias_sensitivity;
}

/// [plant]: builds the plant (unless only validating); the model a controller assumes by default.
void read_plant_table(const TomlReader& root, const std::string& base, bool open_references, const control::Environment& env,
                      double bias_sensitivity, Scenario& sc, double& nominal_A, double& nominal_B, PlantCache* cache) {
  auto tp = root.table("plant");
  if (!tp) throw root.error_here("missing required table [plant]");
  sc.plant_model = tp->string_or("model", "linear");
  if (sc.plant_model == "linear") {
    nominal_A = tp->number("A_per_s");
    nominal_B = tp->number("B");
    const double C = tp->number_or("capacitance_pF", 34.2);
    if (!(C > 0)) throw tp->error("capacitance_pF", "must be positive");
    sc.plant = std::make_unique<control::LinearPlant>(nominal_A, nominal_B, C * units::pF, bias_sensitivity, env);
  } else if (sc.plant_model == "photoemission" && !open_references) {
    // Validation before a study runs: the files may be the study's own, written later.
    (void)tp->string("absorption");
    (void)tp->string("emission");
    if (tp->has("capacitance")) (void)tp->string("capacitance");
    (void)tp->number_or("bias_V", 0.0);
    if (!(tp->number("max_power_nW") > 0)) throw tp->error("max_power_nW", "must be positive");
  } else if (sc.plant_model == "photoemission") {
    const std::string abs = resolve(base, tp->string("absorption"));
    const std::string em = resolve(base, tp->string("emission"));
    const std::string cap = tp->has("capacitance") ? resolve(base, tp->string("capacitance")) : std::string();
    const std::optional<double> bias_given = tp->has("bias_V") ? std::optional<double>(tp->number("bias_V")) : std::nullopt;
    const double pmax = tp->number("max_power_nW");
    if (!(pmax > 0)) throw tp->error("max_power_nW", "must be positive");
    // The model and its plant (the environment this scenario's), with the warnings they gave.
    auto build = [&]() -> std::shared_ptr<const PlantCache::Entry> {
      auto entry = std::make_shared<PlantCache::Entry>();
      const AbsorptionTable table = read_absorption(abs);
      emission::EmissionConfig ec = read_emission_config(em, table);
      if (!cap.empty()) {
        const SensorCapacitance c = read_capacitance(cap);
        check_capacitance_surfaces(c, table, abs);
        if (auto w = apply_capacitance(ec, c, em)) entry->warnings.push_back(*w);
      }
      try {
        auto model = std::make_shared<const emission::PhotoemissionModel>(table, ec);
        entry->plant = std::make_shared<const control::PhotoemissionPlant>(model, bias_given.value_or(ec.bias_V), pmax * units::nW, env);
      } catch (const InputError& e) {
        throw tp->error("absorption", e.what());
      }
      return entry;
    };
    std::shared_ptr<const PlantCache::Entry> entry;
    if (cache) {
      // The files as the file system names them, and the settings exactly.
      auto canonical = [](const std::string& f) {
        std::error_code err;
        const fs::path c = fs::weakly_canonical(f, err);
        return err ? f : c.string();
      };
      char num[64];
      std::snprintf(num, sizeof num, "%a %a", bias_given.value_or(std::nan("")), pmax);
      entry = cache->get(canonical(abs) + '\n' + canonical(em) + '\n' + (cap.empty() ? cap : canonical(cap)) + '\n' + num, build);
    } else {
      entry = build();
    }
    sc.plant = std::make_unique<control::PhotoemissionPlant>(*entry->plant, env);
    sc.warnings.insert(sc.warnings.end(), entry->warnings.begin(), entry->warnings.end());
    nominal_A = 0;
    nominal_B = 1;
  } else {
    throw tp->error("model", "unknown plant model '" + sc.plant_model + "' (linear | photoemission)");
  }
  tp->finish();

}

void read_controllers(const TomlReader& root, const std::string& base, bool open_references, const control::SimulationConfig& sim,
                      double nominal_A, double nominal_B, Scenario& sc) {
  const auto list = root.tables("controllers");
  if (list.empty()) throw root.error_here("a scenario needs at least one [[controllers]] entry");
  if (list.size() > 64) throw root.error("controllers", "at most 64 [[controllers]] entries");
  if (sim.duration_s / sim.record_period_s * static_cast<double>(list.size()) > kMaxRecords)
    throw root.error("controllers", "the time series would hold more than 1e7 rows x controllers; record less often or run fewer");
  for (const auto& t : list) {
    control::ControllerConfig c;
    c.name = t.string("name");
    if (!is_plain_name(c.name))
      throw t.error("name", "a controller name is 1-64 letters, digits, '_', '-' or '+' (it names CSV columns and figures)");
    for (const auto& o : sc.controllers)
      if (o.name == c.name) throw t.error("name", "duplicate controller name '" + c.name + "'");
    const std::string ty = t.string("type");
    // The controller's model: the scenario's nominal plant, or a PLANT.json's actuator.
    control::AssumedModel model{nominal_A, nominal_B};
    control::SlidingLaw plant_law;  // kp, rho+- from a PLANT.json
    bool from_plant = false;
    if (t.has("model") && !open_references) {
      (void)t.string("model");
      from_plant = true;
    } else if (t.has("model")) {
      const Plant p = read_plant(resolve(base, t.string("model")));
      model = {-p.k_p_per_s, 1.0};
      plant_law.kp_per_s = p.k_p_per_s;
      plant_law.rho_pos_mV_per_s = p.rho_pos_mV_per_s;
      plant_law.rho_neg_mV_per_s = p.rho_neg_mV_per_s;
      from_plant = true;
    }
    auto read_model = [&] {
      model.A_per_s = t.number_or("model_A_per_s", model.A_per_s);
      model.B = t.number_or("model_B", model.B);
      return model;
    };
    auto read_sliding = [&] {
      control::SlidingLaw law = plant_law;
      law.kp_per_s = t.number_or("kp_per_s", law.kp_per_s);
      const double rho = t.number_or("rho_mV_per_s", -1.0);
      if (t.has("rho_mV_per_s") && rho < 0) throw t.error("rho_mV_per_s", "must be >= 0");
      if (rho >= 0) law.rho_pos_mV_per_s = law.rho_neg_mV_per_s = rho;
      else if (!from_plant && !t.has("rho_pos_mV_per_s")) throw t.error_here("controller '" + c.name + "': missing rho_mV_per_s");
      law.rho_pos_mV_per_s = t.number_or("rho_pos_mV_per_s", law.rho_pos_mV_per_s);
      law.rho_neg_mV_per_s = t.number_or("rho_neg_mV_per_s", law.rho_neg_mV_per_s);
      law.switching = read_switching(t);
      law.boundary_mV = t.number_or("boundary_mV", 0.0);
      if (law.switching != control::Switching::sign && !(law.boundary_mV > 0))
        throw t.error("boundary_mV", "saturation and tanh switching need a positive boundary_mV");
      return law;
    };
    if (ty == "pid") {
      control::PidParams p;
      p.kp_per_s = t.number_or("kp_per_s", 0.0);
      p.ki_per_s2 = t.number_or("ki_per_s2", 0.0);
      p.kd = t.number_or("kd", 0.0);
      p.derivative_filter_s = t.number_or("derivative_filter_s", 0.0);
      c.law = p;
    } else if (ty == "smc") {
      c.law = control::SmcParams{read_sliding()};
    } else if (ty == "dosmc") {
      control::DosmcParams p;
      p.law = read_sliding();
      p.K1_per_s2 = t.number_or("K1_per_s2", p.K1_per_s2);
      p.K2_per_s = t.number_or("K2_per_s", p.K2_per_s);
      p.model = read_model();
      c.law = p;
    } else if (ty == "super_twisting") {
      control::SuperTwistingParams p;
      p.kp_per_s = t.number_or("kp_per_s", 0.0);
      p.k1_sqrt_mV_per_s = t.number("k1_sqrt_mV_per_s");
      p.k2_mV_per_s2 = t.number("k2_mV_per_s2");
      c.law = p;
    } else if (ty == "mrac") {
      control::MracParams p;
      p.am_per_s = t.number_or("am_per_s", p.am_per_s);
      p.gamma_v_per_mV2_s2 = t.number_or("gamma_v_per_mV2_s2", 0.0);
      p.gamma_r_per_mV2_s2 = t.number_or("gamma_r_per_mV2_s2", 0.0);
      p.gamma_f_per_s2 = t.number_or("gamma_f_per_s2", 0.0);
      p.leakage_per_s = t.number_or("leakage_per_s", 0.0);
      p.model = read_model();
      c.law = p;
    } else if (ty == "constant") {
      c.law = control::ConstantParams{t.number("u_mV_per_s")};
    } else {
      throw t.error("type", "unknown controller type '" + ty + "' (pid | smc | dosmc | super_twisting | mrac | constant)");
    }
    if (ty != "constant") {
      c.u_max_mV_per_s = t.number_or("u_max_mV_per_s", std::numeric_limits<double>::infinity());
      if (!(c.u_max_mV_per_s > 0)) throw t.error("u_max_mV_per_s", "must be positive");
    }
    t.finish();
    try {
      (void)control::Controller(c, sim.control_period_s);
    } catch (const InputError& e) {
      // The library names the parameter; point at the key in the file where there is one.
      const std::string msg = e.what();
      for (const char* key : {"K1_per_s2", "K2_per_s", "model_B", "am_per_s", "kp_per_s", "ki_per_s2", "kd", "derivative_filter_s",
                              "k1_sqrt_mV_per_s", "k2_mV_per_s2", "gamma_v_per_mV2_s2", "gamma_r_per_mV2_s2", "gamma_f_per_s2",
                              "leakage_per_s", "rho_pos_mV_per_s", "rho_neg_mV_per_s", "boundary_mV"})
        if (msg.find(std::string(": ") + key) != std::string::npos && t.has(key)) throw t.error(key, msg);
      if (msg.find("observer gains") != std::string::npos)
        throw t.error(t.has("K2_per_s") ? "K2_per_s" : t.has("K1_per_s2") ? "K1_per_s2" : "type",
                      msg + " (control_period_s x max(K2, sqrt(K1)) must be <= 2e4)");
      throw t.error_here(msg);
    }
    sc.controllers.push_back(c);
  }
}

}  // namespace

std::shared_ptr<const PlantCache::Entry> PlantCache::get(const std::string& key, const std::function<std::shared_ptr<const Entry>()>& build) {
  std::shared_future<std::shared_ptr<const Entry>> pending;
  std::promise<std::shared_ptr<const Entry>> mine;
  {
    const std::lock_guard<std::mutex> lock(mu_);
    const auto it = entries_.find(key);
    if (it != entries_.end()) pending = it->second;
    else entries_.emplace(key, mine.get_future().share());
  }
  if (pending.valid()) {
    std::shared_ptr<const Entry> e = pending.get();  // null: that build failed
    return e ? e : build();
  }
  try {
    std::shared_ptr<const Entry> e = build();
    mine.set_value(e);
    return e;
  } catch (...) {
    {
      const std::lock_guard<std::mutex> lock(mu_);
      entries_.erase(key);
    }
    mine.set_value(nullptr);
    throw;
  }
}

Scenario read_scenario(const std::string& path, bool open_references, PlantCache* cache) {
  return read_scenario(parse_toml_file(path), path, fs::path(path).parent_path().string(), open_references, cache);
}

Scenario read_scenario(const toml::table& doc, const std::string& path, const std::string& base, bool open_references, PlantCache* cache) {
  TomlReader root(doc, path);
  root.limit_magnitude(1e12);  // gains, rates, noise: beyond this a finite input overflows the loop
  Scenario sc;
  sc.path = path;
  auto& sim = sc.simulation;

  read_simulation(root, sim);
  read_reference(root, sim);
  control::Environment env;
  const double bias_sensitivity = read_environment(root, base, sim, env);
  double nominal_A = 0, nominal_B = 1;
  read_plant_table(root, base, open_references, env, bias_sensitivity, sc, nominal_A, nominal_B, cache);
  read_controllers(root, base, open_references, sim, nominal_A, nominal_B, sc);
  if (auto te = root.table("ensemble")) {
    const long long n = te->integer("seeds");
    if (n < 1 || n > 100000) throw te->error("seeds", "must be in 1..100000");
    if (static_cast<double>(sim.seed) + static_cast<double>(n) > 9.2e18) throw te->error("seeds", "seed + seeds - 1 must stay below 2^63");
    sc.ensemble_seeds = static_cast<int>(n);
    te->finish();
  }
  root.finish();
  sc.resolved = {{"plant", sc.plant_model}, {"duration_s", sim.duration_s}, {"step_s", sim.step_s},
                 {"control_period_s", sim.control_period_s}, {"record_period_s", sim.record_period_s}, {"seed", sim.seed},
                 {"ensemble_seeds", sc.ensemble_seeds}};
  return sc;
}

std::string timeseries_csv(const control::SimulationResult& r, const std::vector<control::ControllerConfig>& cs) {
  std::string out = "t_s,reference_mV";
  for (std::size_t k = 0; k < cs.size(); ++k) {
    const auto& c = cs[k];
    out += "," + c.name + ".vtm_mV," + c.name + ".u_mV_per_s," + c.name + ".error_mV";
    if (!r.series[k].fhat_mV_per_s.empty()) out += "," + c.name + ".fhat_mV_per_s";  // dosmc, mrac
  }
  out += ",charging_e_per_s,uv_power,quantum_yield\n";
  char buf[64];
  for (std::size_t i = 0; i < r.t_s.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%.9g,%.9g", r.t_s[i], r.reference_mV[i]);
    out += buf;
    for (std::size_t k = 0; k < cs.size(); ++k) {
      const auto& s = r.series[k];
      std::snprintf(buf, sizeof buf, ",%.10g,%.10g,%.10g", s.vtm_mV[i], s.u_mV_per_s[i], s.error_mV[i]);
      out += buf;
      if (!s.fhat_mV_per_s.empty()) {
        std::snprintf(buf, sizeof buf, ",%.10g", s.fhat_mV_per_s[i]);
        out += buf;
      }
    }
    std::snprintf(buf, sizeof buf, ",%.9g,%.9g,%.9g\n", r.charging_e_per_s[i], r.uv_power[i], r.quantum_yield[i]);
    out += buf;
  }
  return out;
}

json controller_metrics_json(const std::vector<control::ControllerMetrics>& metrics, double settle_band_mV) {
  auto num = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  json out = json::array();
  for (const auto& m : metrics)
    out.push_back({{"name", m.name},
                   {"type", m.type},
                   {"steady_error_max_mV", num(m.steady_error_max_mV)},
                   {"steady_error_rms_mV", num(m.steady_error_rms_mV)},
                   {"steady_error_mean_mV", num(m.steady_error_mean_mV)},
                   {"settling_time_s", num(m.settling_time_s)},
                   {"settling_band_mV", settle_band_mV},
                   {"steps", m.steps},
                   {"settled_steps", m.settled_steps},
                   {"rise_time_s", num(m.rise_time_s)},
                   {"overshoot_percent", num(m.overshoot_percent)},
                   {"overshoot_max_percent", num(m.overshoot_max_percent)},
                   {"iae_mV_s", num(m.iae_mV_s)},
                   {"ise_mV2_s", num(m.ise_mV2_s)},
                   {"control_effort_mV", num(m.control_effort_mV)},
                   {"switches_per_s", num(m.switches_per_s)},
                   {"saturated_fraction", num(m.saturated_fraction)},
                   {"observer_error_rms_mV_per_s", num(m.observer_error_rms_mV_per_s)},
                   {"diverged_at_s", num(m.diverged_at_s)}});
  return out;
}

namespace {
/// The q-quantile of sorted values, linear between order statistics (NumPy's default, type 7).
double quantile(const std::vector<double>& sorted, double q) {
  const double pos = q * static_cast<double>(sorted.size() - 1);
  const std::size_t i = static_cast<std::size_t>(std::floor(pos));
  if (i + 1 >= sorted.size()) return sorted.back();
  return sorted[i] + (pos - static_cast<double>(i)) * (sorted[i + 1] - sorted[i]);
}
}  // namespace

json ensemble_json(const std::vector<json>& members, const std::vector<uint64_t>& seeds) {
  json e;
  e["seeds"] = seeds;
  e["realisations"] = members.size();
  e["statistics"] = "mean, std (n - 1), q05/q50/q95 (linear between order statistics) over the finite values";
  e["controllers"] = json::array();
  if (members.empty()) return e;
  for (std::size_t c = 0; c < members.front().size(); ++c) {
    const json& first = members.front()[c];
    json stats = json::object();
    for (const auto& [key, value] : first.items()) {
      if (key == "settling_band_mV" || key == "name" || key == "type") continue;
      std::vector<double> finite;
      json values = json::array();
      bool numeric = false;
      for (const auto& m : members) {
        const json& v = m[c][key];
        numeric |= v.is_number();
        values.push_back(v);
        if (v.is_number()) finite.push_back(v.get<double>());
      }
      if (!numeric && !value.is_null()) continue;
      json st = {{"n", finite.size()}, {"values", values}};
      if (finite.empty()) {
        for (const char* k : {"mean", "std", "q05", "q50", "q95"}) st[k] = nullptr;
      } else {
        double mean = 0;
        for (double v : finite) mean += v;
        mean /= static_cast<double>(finite.size());
        double ss = 0;
        for (double v : finite) ss += (v - mean) * (v - mean);
        std::sort(finite.begin(), finite.end());
        st["mean"] = mean;
        st["std"] = finite.size() > 1 ? json(std::sqrt(ss / static_cast<double>(finite.size() - 1))) : json(nullptr);
        st["q05"] = quantile(finite, 0.05);
        st["q50"] = quantile(finite, 0.50);
        st["q95"] = quantile(finite, 0.95);
      }
      stats[key] = st;
    }
    e["controllers"].push_back({{"name", first["name"]}, {"type", first["type"]}, {"metrics", stats}});
  }
  return e;
}

json metrics_json(const control::SimulationResult& r, const Scenario& s, double wall) {
  json j;
  j["controllers"] = controller_metrics_json(r.metrics, s.simulation.settle_band_mV);
  if (const auto* pp = dynamic_cast<const control::PhotoemissionPlant*>(s.plant.get())) {
    // What the actuator can do at its power cap at the start and at the end of the run (ageing
    // and QY drift), against the charging the scenario asks it to cancel (positive: the TM
    // charges positive, which the discharging mode cancels; negative: the charging mode).
    const auto& env = pp->environment();
    const double T = s.simulation.duration_s, eol = env.uv_power(T) * env.quantum_yield(T);
    const double up = pp->charging_mode_rate_at_cap_e_per_s(0.0), down = pp->discharging_mode_rate_at_cap_e_per_s(0.0);
    double cmax = 0, cmin = 0;
    for (double v : env.charging_e_per_s.values) {
      cmax = std::max(cmax, v);
      cmin = std::min(cmin, v);
    }
    // The disturbance's extremes (bias +- amplitude, mV/s) as a charging rate: f C / e.
    const double mV_to_e = 1e-3 * pp->capacitance_F() / units::elementary_charge_C;
    const auto& d = env.disturbance_mV_per_s;
    const double dmax = (d.bias + std::abs(d.amplitude)) * mV_to_e, dmin = (d.bias - std::abs(d.amplitude)) * mV_to_e;
    // What the actuator must cancel: the worst sum of charging and disturbance in each direction.
    const double need_down = std::max(0.0, cmax + std::max(0.0, dmax)), need_up = std::max(0.0, -(cmin + std::min(0.0, dmin)));
    j["actuator_authority"] = {{"power_cap_nW", pp->max_power_W() / units::nW},
                               {"at_vtm_V", 0.0},
                               {"charging_mode_start_e_per_s", up},
                               {"discharging_mode_start_e_per_s", down},
                               {"end_scale", eol},
                               {"charging_mode_end_e_per_s", up * eol},
                               {"discharging_mode_end_e_per_s", down * eol},
                               {"charging_asked_max_e_per_s", cmax},
                               {"charging_asked_min_e_per_s", cmin},
                               {"disturbance_max_e_per_s", dmax},
                               {"disturbance_min_e_per_s", dmin},
                               {"demand_discharging_e_per_s", need_down},
                               {"demand_charging_e_per_s", need_up},
                               {"cancels_at_start", -down >= need_down && up >= need_up},
                               {"cancels_at_end", -down * eol >= need_down && up * eol >= need_up}};
    // The potentials the actuator can hold against that demand: at full power the discharging mode
    // holds the TM no lower than where its rate cancels the charging (down(V) scale + need = 0),
    // the charging mode no higher than where up(V) scale = need_up (scanned from 0 V in 0.1 mV
    // steps out to +-0.5 V, then bisected); a reference outside [lowest, highest] cannot be held.
    const auto& ref = s.simulation.reference;
    double rmin = ref.initial_mV, rmax = ref.initial_mV;
    for (double l : ref.levels_mV) rmin = std::min(rmin, l), rmax = std::max(rmax, l);
    // The potential (mV) where the mode at full power just cancels the demand, or "below -500" /
    // "above 500" beyond the scan; and whether every reference lies on the held side of it.
    auto reach = [&](bool discharging, double scale) -> std::pair<json, bool> {
      auto f = [&](double v) {
        return discharging ? pp->discharging_mode_rate_at_cap_e_per_s(v) * scale + need_down : pp->charging_mode_rate_at_cap_e_per_s(v) * scale - need_up;
      };
      double a = 0, fa = f(0);
      // Outward from 0 V where the mode holds 0 V against the demand, inward (towards where it
      // does) where it does not.
      const bool holds_zero = discharging ? fa <= 0 : fa >= 0;
      const double dir = (discharging ? -1.0 : 1.0) * (holds_zero ? 1.0 : -1.0), step = 1e-4;
      for (int k = 1; k <= 5000; ++k) {
        double b = dir * step * k;
        const double fb = f(b);
        if ((fa <= 0) != (fb <= 0)) {
          for (int it = 0; it < 40; ++it) {
            const double m = 0.5 * (a + b), fm = f(m);
            if ((fa <= 0) == (fm <= 0)) a = m, fa = fm;
            else b = m;
          }
          const double mV = 1e3 * 0.5 * (a + b);
          return {mV, discharging ? mV <= rmin : mV >= rmax};
        }
        a = b;
        fa = fb;
      }
      return {dir < 0 ? "below -500" : "above 500", holds_zero};
    };
    auto& aa = j["actuator_authority"];
    aa["reference_min_mV"] = rmin;
    aa["reference_max_mV"] = rmax;
    for (const auto& [when, scale] : {std::pair<const char*, double>{"start", 1.0}, {"end", eol}}) {
      const auto [lo, lo_ok] = reach(true, scale);
      const auto [hi, hi_ok] = reach(false, scale);
      aa[std::string("holds_down_to_mV_") + when] = lo;
      aa[std::string("holds_up_to_mV_") + when] = hi;
      aa[std::string("references_within_reach_at_") + when] = lo_ok && hi_ok;
    }
  }
  j["seed"] = s.simulation.seed;
  j["duration_s"] = s.simulation.duration_s;
  j["plant"] = s.plant_model;
  j["provenance"] = {{"version", photocharge::version}, {"scenario", s.path}, {"wall_time_s", wall}, {"resolved", s.resolved},
                     {"steady_window", "second half of every reference hold"}};
  return j;
}

}  // namespace photocharge::io
