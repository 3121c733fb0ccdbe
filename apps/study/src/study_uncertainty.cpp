// [uncertainty]: distributions on the emission config's numbers propagated through the plants
// (study_internal.hpp; docs/physics.md "Design exploration").
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>
#include <tuple>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/exploration/sampling.hpp"
#include "photocharge/exploration/sensitivity.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/toml_edit.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/products/markup.hpp"
#include "study_internal.hpp"

namespace photocharge::study {

namespace {

/// The distribution of one [[uncertainty.input]] block, its parameters range-checked.
exploration::Distribution read_distribution(const io::TomlReader& t) {
  exploration::Distribution d;
  const std::string kind = t.string("distribution");
  if (!exploration::distribution_kind_from_string(kind, d.kind))
    throw t.error("distribution", "must be \"normal\", \"uniform\", \"log-normal\" or \"truncated-normal\", not \"" + kind + "\"");
  using K = exploration::Distribution::Kind;
  const std::vector<std::string> takes = d.kind == K::normal      ? std::vector<std::string>{"mean", "sd"}
                                         : d.kind == K::uniform   ? std::vector<std::string>{"min", "max"}
                                         : d.kind == K::log_normal ? std::vector<std::string>{"median", "sigma"}
                                                                   : std::vector<std::string>{"mean", "sd", "min", "max"};
  for (const char* key : {"mean", "sd", "min", "max", "median", "sigma"})
    if (t.has(key) && std::find(takes.begin(), takes.end(), key) == takes.end()) {
      std::string list;
      for (const auto& k : takes) list += (list.empty() ? "" : ", ") + k;
      throw t.error(key, "is not a parameter of a " + kind + " distribution (it takes " + list + ")");
    }
  switch (d.kind) {
    case K::normal:
      d.mean = t.number("mean");
      d.sd = t.number("sd");
      if (!(d.sd > 0)) throw t.error("sd", "must be positive");
      break;
    case K::uniform:
      d.lo = t.number("min");
      d.hi = t.number("max");
      if (!(d.hi > d.lo)) throw t.error("max", "must be above min");
      break;
    case K::log_normal: {
      const double median = t.number("median");
      if (!(median > 0)) throw t.error("median", "must be positive");
      d.mean = std::log(median);
      d.sd = t.number("sigma");
      if (!(d.sd > 0 && d.sd <= 5)) throw t.error("sigma", "must be in (0, 5] (the standard deviation of ln x)");
      break;
    }
    case K::truncated_normal:
      d.mean = t.number("mean");
      d.sd = t.number("sd");
      d.lo = t.number("min");
      d.hi = t.number("max");
      if (!(d.sd > 0)) throw t.error("sd", "must be positive");
      if (!(d.hi > d.lo)) throw t.error("max", "must be above min");
      break;
  }
  try {
    d.check();
  } catch (const InputError& e) {
    throw t.error_here(e.what());
  }
  return d;
}

/// A plant's verdict numbers at one sample.
struct Outcome {
  double rho_pos = std::numeric_limits<double>::quiet_NaN(), rho_neg = rho_pos, eq_charging = rho_pos, eq_discharging = rho_pos;
  std::string charging = "none", discharging = "none";
};

std::string mode_label(const io::Plant& p, int i) {
  if (i < 0) return "none";
  const auto& m = p.modes[static_cast<std::size_t>(i)];
  return m.source + " at " + g3(m.bias_V) + " V";
}

Outcome outcome_of(const io::Plant& p) {
  Outcome o;
  auto eq = [&](int i) {
    if (i < 0) return std::numeric_limits<double>::quiet_NaN();
    const auto& e = p.modes[static_cast<std::size_t>(i)].equilibrium_V;
    return e ? *e : std::numeric_limits<double>::quiet_NaN();
  };
  if (p.positive_mode >= 0) o.rho_pos = p.rho_pos_mV_per_s;
  if (p.negative_mode >= 0) o.rho_neg = p.rho_neg_mV_per_s;
  o.eq_charging = eq(p.positive_mode);
  o.eq_discharging = eq(p.negative_mode);
  o.charging = mode_label(p, p.positive_mode);
  o.discharging = mode_label(p, p.negative_mode);
  return o;
}

const char* const kOutputs[4] = {"rho_pos_mV_per_s", "rho_neg_mV_per_s", "charging_equilibrium_V", "discharging_equilibrium_V"};
double output(const Outcome& o, int q) { return q == 0 ? o.rho_pos : q == 1 ? o.rho_neg : q == 2 ? o.eq_charging : o.eq_discharging; }

/// The study's emission text with one sample's values set.
std::string sample_text(const std::string& text, const Uncertainty& u, const std::vector<double>& x) {
  toml::table t = toml::parse(text);
  for (std::size_t i = 0; i < u.inputs.size(); ++i)
    if (u.inputs[i].parameter.rfind("emission.", 0) == 0)
      io::set_toml_value(t, u.inputs[i].parameter.substr(std::string("emission.").size()), toml::value<double>(x[i]));
  return io::toml_text(t);
}

/// The median and central interval of `v` with their bootstrap errors into `row` ("median<unit>",
/// "median_stderr<unit>", "lo...", "hi..."); nothing for fewer than two values.
void add_interval(json& row, const std::vector<double>& v, const Uncertainty& u, const std::string& unit) {
  if (v.size() < 2) return;
  const exploration::Interval iv = exploration::central_interval(v, u.level, 500, u.seed);
  for (const auto& [key, value, err] : {std::tuple<const char*, double, double>{"median", iv.median, iv.median_stderr}, {"lo", iv.lo, iv.lo_stderr}, {"hi", iv.hi, iv.hi_stderr}}) {
    row[key + unit] = value;
    row[std::string(key) + "_stderr" + unit] = err;
  }
}

/// One plant's summary over the samples: per output its nominal, median and central interval
/// (bootstrap errors) over the samples that have it, the share that have it; the probability that
/// each chosen mode is the nominal's.
json summarize(const std::vector<Outcome>& s, const Outcome& nominal, const Uncertainty& u) {
  json j = json::object();
  for (int q = 0; q < 4; ++q) {
    std::vector<double> v;
    for (const auto& o : s)
      if (std::isfinite(output(o, q))) v.push_back(output(o, q));
    json row = {{"nominal", std::isfinite(output(nominal, q)) ? json(output(nominal, q)) : json(nullptr)},
                {"share_defined", static_cast<double>(v.size()) / static_cast<double>(s.size())}};
    add_interval(row, v, u, "");
    j[kOutputs[q]] = row;
  }
  double same_c = 0, same_d = 0, both = 0;
  for (const auto& o : s) {
    same_c += o.charging == nominal.charging;
    same_d += o.discharging == nominal.discharging;
    both += o.charging != "none" && o.discharging != "none";
  }
  const double n = static_cast<double>(s.size());
  j["probability"] = {{"charging_mode_is_nominal", same_c / n}, {"discharging_mode_is_nominal", same_d / n}, {"both_modes", both / n}};
  j["nominal_modes"] = {{"charging", nominal.charging}, {"discharging", nominal.discharging}};
  return j;
}

/// One closed loop of [uncertainty] scenario at inputs `x` on one plant (`field_plant`: the
/// traced rates), from the files it writes into `sd` (`name`-emission.toml, `name`-plant.json):
/// per controller its steady max error (NaN where the loop diverged); empty where the plant lacks
/// a mode (no loop). `controllers` gets their names.
std::vector<double> steady_errors_at(const PipelineOut& o, const StudyConfig& c, const Uncertainty& u, const ScenarioSource& src, const std::vector<double>& x,
                                     const std::string& em_text, const fs::path& sd, const std::string& name, bool field_plant,
                                     std::vector<std::string>& controllers, const std::string& rates = "../electrons/rates.csv") {
  toml::table t = toml::parse(sample_text(em_text, u, x));
  if (field_plant) {
    io::set_toml_value(t, "photoemission.transport", toml::value<std::string>("field"));
    io::set_toml_value(t, "photoemission.rates", toml::value<std::string>(rates));
  }
  const std::string em_name = name + "-emission.toml", plant_name = name + "-plant.json";
  io::write_atomic((sd / em_name).string(), io::toml_text(t));
  emission::EmissionConfig ec = io::read_emission_config((sd / em_name).string(), o.table);
  (void)io::apply_capacitance(ec, o.capacitance, em_name);
  const io::Plant plant = emission::summarize_actuator(emission::PhotoemissionModel(o.table, ec), ec, c.v0);
  const json pj = io::plant_json(plant, {{"version", photocharge::version}, {"absorption", "../absorption.json"}, {"emission", em_name}});
  io::require_finite(pj, em_name);
  io::write_atomic((sd / plant_name).string(), pj.dump(1) + "\n");
  if (!missing_modes(plant).empty()) return {};  // no loop: the plant lacks a mode
  const toml::table doc = toml::parse(scenario_text(src, c, "../absorption.json", em_name, plant_name, 0));
  const io::Scenario sc = io::read_scenario(doc, (sd / (name + ".toml")).string(), sd.string(), true, nullptr);
  const ScenarioRun run = run_scenario(sc, 1, &stop_flag());
  std::vector<double> v;
  controllers.clear();
  for (const auto& cm : run.metrics["controllers"]) {
    controllers.push_back(cm["name"].get<std::string>());
    v.push_back(diverged(cm) || !cm["steady_error_max_mV"].is_number() ? std::numeric_limits<double>::quiet_NaN() : cm["steady_error_max_mV"].get<double>());
  }
  return v;
}

const ScenarioSource& scenario_source(const StudyConfig& c, const Uncertainty& u) {
  for (const auto& p : c.photo)
    if (p.name == u.scenario) return p;
  throw std::logic_error("[uncertainty] scenario names no photoemission scenario");  // checked on reading
}

/// [uncertainty] scenario: the scenario run once per sample on each plant (the planar one, and the
/// field one where its rates hold), from files written into uncertainty-scenarios/ (the sample's
/// emission config and plant); per controller the steady max error's median and central interval
/// over the samples whose loop closed, and the share that meets the requirement (a sample whose
/// plant lacks a mode, or whose loop diverged, does not).
json scenario_per_sample(const PipelineOut& o, const StudyConfig& c, const Uncertainty& u, const std::vector<std::vector<double>>& xs,
                         const std::string& em_text, const fs::path& dir, bool with_field, int workers) {
  const ScenarioSource& src = scenario_source(c, u);
  const fs::path sd = dir / "uncertainty-scenarios";
  io::make_directory(sd.string());
  const std::size_t plants = with_field ? 2 : 1;
  // [plant][sample]: per controller its steady max error (NaN: the loop diverged); empty: no loop
  std::vector<std::vector<std::vector<double>>> steady(plants, std::vector<std::vector<double>>(xs.size()));
  std::vector<std::string> controllers;
  std::mutex mu;
  parallel_indices(xs.size() * plants, workers, [&](std::size_t task) {
    throw_if_stopped();
    const std::size_t k = task / plants, pl = task % plants;
    char name[32];
    std::snprintf(name, sizeof name, "s%05zu%s", k, pl ? "-field" : "");
    std::vector<std::string> names;
    std::vector<double> v = steady_errors_at(o, c, u, src, xs[k], em_text, sd, name, pl != 0, names);
    if (v.empty()) return;
    const std::lock_guard<std::mutex> lock(mu);
    if (controllers.empty()) controllers = names;
    steady[pl][k] = std::move(v);
  });
  json j = {{"name", u.scenario}, {"requirement_mV", u.requirement_mV}, {"files", "uncertainty-scenarios/"}};
  for (std::size_t pl = 0; pl < plants; ++pl) {
    const std::map<std::string, json>& nominal_metrics = pl ? o.field.metrics : o.metrics;
    json pjs = json::array();
    for (std::size_t ci = 0; ci < controllers.size(); ++ci) {
      std::vector<double> closed;
      double meets = 0, no_loop = 0, div = 0;
      for (const auto& sv : steady[pl]) {
        if (sv.empty()) {
          ++no_loop;
          continue;
        }
        const double e = sv[ci];
        if (!std::isfinite(e)) {
          ++div;
          continue;
        }
        closed.push_back(e);
        meets += e <= u.requirement_mV;
      }
      const double n = static_cast<double>(xs.size());
      json row = {{"controller", controllers[ci]}, {"meets_requirement", meets / n}, {"no_loop", no_loop / n}, {"diverged", div / n}};
      if (auto it = nominal_metrics.find(u.scenario); it != nominal_metrics.end())
        for (const auto& cm : it->second["controllers"])
          if (cm["name"] == controllers[ci]) row["nominal_mV"] = cm["steady_error_max_mV"];
      add_interval(row, closed, u, "_mV");
      pjs.push_back(row);
    }
    j[pl ? "field" : "planar"] = pjs;
  }
  return j;
}

}  // namespace

void read_uncertainty_table(const io::TomlReader& root, StudyConfig& c) {
  const auto ut = root.table("uncertainty");
  if (!ut) return;
  Uncertainty u;
  u.samples = ut->integer_or("samples", u.samples);
  if (u.samples < 8 || u.samples > 100000) throw ut->error("samples", "must be in [8, 100000]");
  const long long seed = ut->integer_or("seed", 1);
  if (seed < 0) throw ut->error("seed", "must be non-negative");
  u.seed = static_cast<std::uint64_t>(seed);
  u.level = ut->number_or("level", u.level);
  if (!(u.level >= 0.5 && u.level <= 0.99)) throw ut->error("level", "must be in [0.5, 0.99] (the central interval's probability)");
  u.indices = ut->boolean_or("indices", false);
  u.photons = ut->integer_or("photons", std::min<long long>(c.photons, 200000));
  if (u.photons < 1 || u.photons > 1000000000000LL) throw ut->error("photons", "must be in 1..1e12 (per source, a sample that retraces)");
  u.scenario = ut->string_or("scenario", "");
  if (!u.scenario.empty()) {
    std::string names;
    bool known = false;
    for (const auto& p : c.photo) {
      known |= p.name == u.scenario;
      names += (names.empty() ? "" : ", ") + p.name;
    }
    if (!known) throw ut->error("scenario", "is not one of the study's photoemission scenarios (" + (names.empty() ? std::string("it has none") : names) + ")");
  }
  u.requirement_mV = ut->number_or("requirement_mV", c.sweep_requirement_mV);
  if (!(u.requirement_mV > 0 && u.requirement_mV <= 1e6)) throw ut->error("requirement_mV", "must be in (0, 1e6] mV");
  for (const auto& t : ut->tables("input")) {
    UncertainInput in;
    in.parameter = t.string("parameter");
    const std::string head = in.parameter.substr(0, in.parameter.find('.'));
    if (in.parameter.find('.') == std::string::npos || in.parameter.back() == '.' || (head != "emission" && head != "geometry" && head != "sensor"))
      throw t.error("parameter", "must be an emission.*, geometry.* or sensor.* key holding a number, as a sweep names it (e.g. emission.sources.led_eh.power_nW, "
                                 "geometry.sources[led_eh].elevation_deg)");
    if (head == "geometry" && !c.sensor_path.empty())
      throw t.error("parameter", "a geometry input needs the generator (geometry.config); an imported sensor takes sensor.* keys");
    if (head != "emission" && !u.scenario.empty())
      throw t.error("parameter", "a geometry or sensor input retraces every sample: [uncertainty] scenario takes emission inputs only");
    for (const auto& o : u.inputs)
      if (o.parameter == in.parameter) throw t.error("parameter", "'" + in.parameter + "' has two distributions");
    in.dist = read_distribution(t);
    t.finish();
    u.inputs.push_back(std::move(in));
    if (u.inputs.size() > 64) throw t.error_here("at most 64 uncertain inputs");
  }
  if (u.inputs.empty()) throw ut->error_here("[uncertainty] without any [[uncertainty.input]] block");
  ut->finish();
  {
    const InputError at_table = ut->error_here(""), at_samples = ut->error("samples", "");
    u.table_place = {at_table.file(), at_table.line(), at_table.column()};
    u.samples_place = {at_samples.file(), at_samples.line(), at_samples.column()};
  }
  check_uncertainty_points(u, c);
  c.uncertainty = std::move(u);
}

void check_uncertainty_points(const Uncertainty& u, const StudyConfig& c) {
  auto error_at = [](const TomlPlace& p, const std::string& what) { return InputError(p.file, p.line, p.column, what); };
  // Every sample's emission config is checked before the study starts (a normal power that
  // reaches below zero is an error here, not in the middle of the run).
  auto xs = uncertainty_samples(u);
  if (u.indices) {
    const long long evaluations = u.samples * (static_cast<long long>(u.inputs.size()) + 2);
    if (evaluations > 100000)
      throw error_at(u.samples_place, "uncertainty.samples: with Sobol indices, samples x (inputs + 2) is at most 100000 (the design's plant evaluations): " +
                                          std::to_string(evaluations) + " asked");
    for (auto& x : sensitivity_points(u)) xs.push_back(std::move(x));
  }
  const fs::path tmpdir = fs::temp_directory_path() / ("photocharge-uncertainty-check-" + std::to_string(::getpid()));
  io::register_temporary(tmpdir.string());
  std::error_code ec;
  fs::create_directories(tmpdir, ec);
  const fs::path tmp = tmpdir / "emission.toml";
  try {
    for (std::size_t k = 0; k < xs.size(); ++k) {
      std::string text;
      try {
        text = sample_text(c.emission_text, u, xs[k]);
      } catch (const std::exception& e) {
        throw error_at(u.table_place, "sample " + std::to_string(k) + ": cannot set its values: " + e.what());
      }
      io::write_atomic(tmp.string(), text);
      try {
        io::validate_emission_config_file(tmp.string());
      } catch (const InputError& e) {
        std::string vals;
        for (std::size_t i = 0; i < u.inputs.size(); ++i) vals += (i ? ", " : "") + u.inputs[i].parameter + " = " + g3(xs[k][i]);
        throw error_at(u.table_place, std::string(k < static_cast<std::size_t>(u.samples) ? "sample " : "point of the Sobol design ") +
                                          std::to_string(k < static_cast<std::size_t>(u.samples) ? k : k - static_cast<std::size_t>(u.samples)) + " (" + vals +
                                          ") makes the emission config invalid: " + e.what() + " (narrow the distribution, or truncate it)");
      }
      io::forget_input(tmp.string());
    }
  } catch (...) {
    fs::remove_all(tmpdir, ec);
    io::unregister_temporary(tmpdir.string());
    throw;
  }
  fs::remove_all(tmpdir, ec);
  io::unregister_temporary(tmpdir.string());
}

std::vector<std::vector<double>> uncertainty_samples(const Uncertainty& u) {
  exploration::ShiftedSobol sobol(static_cast<int>(u.inputs.size()), u.seed);
  std::vector<std::vector<double>> out;
  for (long long k = 0; k < u.samples; ++k) {
    const std::vector<double> p = sobol.next();
    std::vector<double> x(u.inputs.size());
    for (std::size_t i = 0; i < x.size(); ++i) x[i] = u.inputs[i].dist.quantile(p[i]);
    out.push_back(std::move(x));
  }
  return out;
}

std::vector<std::vector<double>> sensitivity_points(const Uncertainty& u) {
  const exploration::SaltelliDesign d = exploration::saltelli_design(static_cast<int>(u.inputs.size()), u.samples, u.seed + 1);
  std::vector<std::vector<double>> out;
  for (const auto& p : d.points) {
    std::vector<double> x(u.inputs.size());
    for (std::size_t i = 0; i < x.size(); ++i) x[i] = u.inputs[i].dist.quantile(p[i]);
    out.push_back(std::move(x));
  }
  return out;
}

json plant_uncertainty(PipelineOut& o, const StudyConfig& c, const fs::path& dir, const std::function<void(const std::string&, double)>& line) {
  Timer t0;
  const Uncertainty& u = *c.uncertainty;
  const auto xs = uncertainty_samples(u);
  const std::string em_text = io::read_file((dir / "emission.toml").string());
  const toml::table nominal_doc = toml::parse(em_text);
  const emission::EmissionConfig nominal_ec = io::read_emission_config(nominal_doc, "emission.toml", dir.string(), o.table);
  const std::string nominal_fp = io::emission_fingerprint(nominal_ec);
  // The field plant holds where a sample leaves what its traced rates depend on unchanged (powers,
  // C_T); an input that changes yields, work functions, energy laws or the bias would need the
  // photoelectrons flown again for every sample.
  std::optional<emission::TracedRates> traced;
  std::string field_note;
  if (o.field.ran) {
    const emission::EmissionConfig fc = io::read_emission_config((dir / "emission-field.toml").string(), o.table);
    traced = fc.traced;
  } else {
    field_note = o.field.not_run.empty() ? "the study runs no field transport" : "the field transport did not run";
  }
  // With a geometry or sensor input every sample is a sweep point of the study (its own trace at
  // [uncertainty] photons and the study's seed, its photoelectrons through the study's field where
  // the mesh is the same), run one after another in a scratch folder.
  std::vector<Sweep> point_keys;
  for (const auto& in : u.inputs) {
    Sweep sw;
    sw.parameter = in.parameter;
    point_keys.push_back(std::move(sw));
  }
  const fs::path scratch = dir / ".uncertainty-points";
  std::string retrace_field_note;
  auto evaluate_point = [&](const std::vector<double>& x, Outcome& planar_out, Outcome& field_out) {
    std::vector<std::unique_ptr<toml::node>> values;
    SweepPoint pt;
    pt.photons = u.photons;
    for (std::size_t i = 0; i < x.size(); ++i) {
      values.push_back(std::make_unique<toml::value<double>>(x[i]));
      pt.set.push_back({&point_keys[i], values.back().get()});
    }
    io::register_temporary(scratch.string());
    const PipelineOut po = run_point(c, pt, scratch, scratch, &o, dir);
    std::error_code ec;
    fs::remove_all(scratch, ec);
    io::unregister_temporary(scratch.string());
    planar_out = outcome_of(po.plant);
    if (!po.field.ran) {
      if (retrace_field_note.empty()) retrace_field_note = po.field.not_run.empty() ? "the field transport did not run at a sample" : po.field.not_run;
      return false;
    }
    field_out = outcome_of(po.field.plant);
    return true;
  };
  // One point's plants: the planar one, and the field one where the traced rates hold (false).
  auto evaluate = [&](const std::vector<double>& x, const std::string& label, Outcome& planar_out, Outcome& field_out) {
    if (u.retrace()) return evaluate_point(x, planar_out, field_out);
    const toml::table doc = toml::parse(sample_text(em_text, u, x));
    emission::EmissionConfig ec = io::read_emission_config(doc, "emission.toml (" + label + ")", dir.string(), o.table);
    (void)io::apply_capacitance(ec, o.capacitance, "emission.toml");
    planar_out = outcome_of(emission::summarize_actuator(emission::PhotoemissionModel(o.table, ec), ec, c.v0));
    if (!traced) return true;
    if (io::emission_fingerprint(ec) != nominal_fp || ec.bias_V != nominal_ec.bias_V) return false;
    emission::EmissionConfig fc = ec;
    fc.traced = traced;
    field_out = outcome_of(emission::summarize_actuator(emission::PhotoemissionModel(o.table, fc), fc, c.v0));
    return true;
  };
  // A retracing sample runs on the study's threads itself: the samples one after another.
  const int workers = u.retrace() ? 1 : c.threads > 0 ? c.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<Outcome> planar(xs.size()), field(xs.size());
  std::ostringstream csv;
  csv.precision(12);
  csv << "sample";
  for (const auto& in : u.inputs) csv << "," << in.parameter;
  for (const char* plant : {"planar", "field"})
    for (const char* q : kOutputs) csv << "," << plant << "_" << q;
  csv << ",planar_charging,planar_discharging,field_charging,field_discharging\n";
  // The samples on the study's threads, each on its own (the numbers do not depend on the count).
  std::vector<char> rates_hold(xs.size(), 1);
  parallel_indices(xs.size(), workers, [&](std::size_t k) {
    throw_if_stopped();
    rates_hold[k] = evaluate(xs[k], "sample " + std::to_string(k), planar[k], field[k]) ? 1 : 0;
  });
  if (traced && std::find(rates_hold.begin(), rates_hold.end(), 0) != rates_hold.end())
    field_note = u.retrace() ? retrace_field_note
                             : "an input changes what the traced rates depend on (yields, work functions, energy or angular laws, the bias): the "
                               "photoelectrons would be flown again for every sample";
  const bool with_field = traced && field_note.empty();
  for (std::size_t k = 0; k < xs.size(); ++k) {
    csv << k;
    for (double x : xs[k]) {  // the inputs to the bit (a sample can be run again as a sweep point)
      char b[32];
      std::snprintf(b, sizeof b, "%.17g", x);
      csv << "," << b;
    }
    for (const auto* s : {&planar, &field})
      for (int q = 0; q < 4; ++q) {
        csv << ",";
        const double v = output((*s)[k], q);
        if ((s == &planar || with_field) && std::isfinite(v)) csv << v;
      }
    csv << "," << planar[k].charging << "," << planar[k].discharging << "," << (with_field ? field[k].charging : "") << ","
        << (with_field ? field[k].discharging : "") << "\n";
  }
  json j;
  j["method"] = "a digitally shifted Sobol sequence (Boost.Random) through each input's quantile; per sample the study's emission config "
                "with the sampled values, its plants at the configured operating point; medians and central intervals by linear "
                "interpolation between order statistics, their errors by bootstrap (500 resamples)";
  j["samples"] = u.samples;
  j["seed"] = u.seed;
  j["level"] = u.level;
  j["inputs"] = json::array();
  for (const auto& in : u.inputs) {
    using K = exploration::Distribution::Kind;
    const auto& d = in.dist;
    json ji = {{"parameter", in.parameter}};
    switch (d.kind) {
      case K::normal: ji.update({{"distribution", "normal"}, {"mean", d.mean}, {"sd", d.sd}}); break;
      case K::uniform: ji.update({{"distribution", "uniform"}, {"min", d.lo}, {"max", d.hi}}); break;
      case K::log_normal: ji.update({{"distribution", "log-normal"}, {"median", std::exp(d.mean)}, {"sigma", d.sd}}); break;
      case K::truncated_normal: ji.update({{"distribution", "truncated-normal"}, {"mean", d.mean}, {"sd", d.sd}, {"min", d.lo}, {"max", d.hi}}); break;
    }
    j["inputs"].push_back(ji);
  }
  j["planar"] = summarize(planar, outcome_of(o.plant), u);
  if (with_field) j["field"] = summarize(field, outcome_of(o.field.plant), u);
  else j["field_not_propagated"] = field_note;
  if (!u.scenario.empty()) j["scenario"] = scenario_per_sample(o, c, u, xs, em_text, dir, with_field, workers);
  if (u.indices) {
    // The Saltelli design through the same plants; an output is indexed where every point has it
    // (rho of a missing mode counts as 0: no authority; an equilibrium has no such value).
    const auto ps = sensitivity_points(u);
    const exploration::SaltelliDesign design = exploration::saltelli_design(static_cast<int>(u.inputs.size()), u.samples, u.seed + 1);
    std::vector<Outcome> sp(ps.size()), sf(ps.size());
    parallel_indices(ps.size(), workers, [&](std::size_t k) {
      throw_if_stopped();
      (void)evaluate(ps[k], "sensitivity point " + std::to_string(k), sp[k], sf[k]);
    });
    json sj = {{"method", "Saltelli design (A, B and A with each column from B) of a shifted Sobol sequence (seed + 1): first-order indices by "
                          "Saltelli's 2010 estimator, total by Jansen's; 95 % percentile-bootstrap intervals (1000 resamples of the rows)"},
               {"rows", u.samples},
               {"evaluations", design.evaluations()},
               {"confidence", 0.95}};
    auto indices_of = [&](const std::vector<Outcome>& outs, const Outcome& nominal) {
      json pj = json::object();
      const char* names[5] = {"rho_pos_mV_per_s", "rho_neg_mV_per_s", "charging_equilibrium_V", "discharging_equilibrium_V", "discharging_mode_is_nominal"};
      for (int q = 0; q < 5; ++q) {
        std::vector<double> v(outs.size());
        bool all = true;
        for (std::size_t k = 0; k < outs.size(); ++k) {
          if (q == 4) v[k] = outs[k].discharging == nominal.discharging ? 1.0 : 0.0;
          else if (q < 2) v[k] = std::isfinite(output(outs[k], q)) ? output(outs[k], q) : 0.0;
          else {
            v[k] = output(outs[k], q);
            all = all && std::isfinite(v[k]);
          }
        }
        if (!all) {
          pj[names[q]] = {{"undefined", "a point of the design has no such mode"}};
          continue;
        }
        try {
          const exploration::SobolIndices si = exploration::sobol_indices(design, v, 1000, 0.95, u.seed);
          pj[names[q]] = {{"first", si.first}, {"first_lo", si.first_lo}, {"first_hi", si.first_hi}, {"total", si.total},
                          {"total_lo", si.total_lo}, {"total_hi", si.total_hi}, {"variance", si.variance}, {"mean", si.mean}};
        } catch (const InputError&) {
          pj[names[q]] = {{"undefined", "the output does not vary over the design"}};
        }
      }
      return pj;
    };
    sj["planar"] = indices_of(sp, outcome_of(o.plant));
    if (with_field) sj["field"] = indices_of(sf, outcome_of(o.field.plant));
    // With a scenario: its closed loop at every point of the design on each plant, each
    // controller's steady max error an output too (from a scratch folder; the values in
    // uncertainty-design.csv).
    const std::size_t plants = with_field ? 2 : 1;
    std::vector<std::vector<std::vector<double>>> steady(plants, std::vector<std::vector<double>>(ps.size()));
    std::vector<std::string> controllers;
    if (!u.scenario.empty()) {
      const ScenarioSource& src = scenario_source(c, u);
      const fs::path scratch = dir / ".uncertainty-design";
      io::register_temporary(scratch.string());
      io::make_directory(scratch.string());
      std::mutex mu;
      parallel_indices(ps.size() * plants, workers, [&](std::size_t task) {
        throw_if_stopped();
        const std::size_t k = task / plants, pl = task % plants;
        char name[32];
        std::snprintf(name, sizeof name, "d%06zu%s", k, pl ? "-field" : "");
        std::vector<std::string> names;
        std::vector<double> v = steady_errors_at(o, c, u, src, ps[k], em_text, scratch, name, pl != 0, names);
        std::error_code ec;
        for (const char* suffix : {"-emission.toml", "-plant.json", ".toml"}) fs::remove(scratch / (std::string(name) + suffix), ec);
        const std::lock_guard<std::mutex> lock(mu);
        if (controllers.empty() && !names.empty()) controllers = names;
        steady[pl][k] = std::move(v);
      });
      std::error_code ec;
      fs::remove_all(scratch, ec);
      io::unregister_temporary(scratch.string());
      for (std::size_t pl = 0; pl < plants; ++pl)
        for (std::size_t ci = 0; ci < controllers.size(); ++ci) {
          const std::string key = controllers[ci] + ".steady_error_max_mV";
          std::vector<double> v(ps.size());
          std::string why;
          for (std::size_t k = 0; k < ps.size() && why.empty(); ++k) {
            if (steady[pl][k].size() != controllers.size()) why = "a point of the design has no closed loop (its plant lacks a mode)";
            else if (!std::isfinite(steady[pl][k][ci])) why = "the loop diverged at a point of the design";
            else v[k] = steady[pl][k][ci];
          }
          json& pj = sj[pl ? "field" : "planar"];
          if (!why.empty()) {
            pj[key] = {{"undefined", why}};
            continue;
          }
          try {
            const exploration::SobolIndices si = exploration::sobol_indices(design, v, 1000, 0.95, u.seed);
            pj[key] = {{"first", si.first}, {"first_lo", si.first_lo}, {"first_hi", si.first_hi}, {"total", si.total},
                       {"total_lo", si.total_lo}, {"total_hi", si.total_hi}, {"variance", si.variance}, {"mean", si.mean}};
          } catch (const InputError&) {
            pj[key] = {{"undefined", "the output does not vary over the design"}};
          }
        }
      sj["scenario"] = u.scenario;
    }
    // Every point of the design: its inputs and outputs.
    std::ostringstream dc;
    dc.precision(12);
    dc << "point";
    for (const auto& in : u.inputs) dc << "," << in.parameter;
    for (std::size_t pl = 0; pl < plants; ++pl) {
      const char* plant = pl ? "field" : "planar";
      for (const char* q : kOutputs) dc << "," << plant << "_" << q;
      dc << "," << plant << "_discharging";
      for (const auto& ctrl : controllers) dc << "," << plant << "_" << ctrl << ".steady_error_max_mV";
    }
    dc << "\n";
    for (std::size_t k = 0; k < ps.size(); ++k) {
      dc << k;
      for (double x : ps[k]) dc << "," << x;
      for (std::size_t pl = 0; pl < plants; ++pl) {
        const Outcome& oc = pl ? sf[k] : sp[k];
        for (int q = 0; q < 4; ++q) {
          dc << ",";
          if (std::isfinite(output(oc, q))) dc << output(oc, q);
        }
        dc << "," << oc.discharging;
        for (std::size_t ci = 0; ci < controllers.size(); ++ci) {
          dc << ",";
          if (steady[pl][k].size() == controllers.size() && std::isfinite(steady[pl][k][ci])) dc << steady[pl][k][ci];
        }
      }
      dc << "\n";
    }
    io::write_atomic((dir / "uncertainty-design.csv").string(), dc.str());
    sj["points"] = "uncertainty-design.csv";
    j["sensitivity"] = sj;
  }
  io::require_finite(j, c.path.empty() ? "the study" : c.path);
  io::write_atomic((dir / "uncertainty.json").string(), j.dump(1) + "\n");
  io::write_atomic((dir / "uncertainty-samples.csv").string(), csv.str());
  line("uncertainty (" + std::to_string(u.samples) + " samples of " + std::to_string(u.inputs.size()) + " input" + (u.inputs.size() > 1 ? "s" : "") +
           (with_field ? ", both plants" : ", the planar plant") + (u.indices ? ", Sobol indices" : "") + ")",
       t0.s());
  o.stages.push_back({"uncertainty", t0.s()});
  return j;
}

namespace {
/// A value and its error; an error below a millionth of the value is rounding (the root solver's,
/// a controller that never moves): the value alone then, to six digits.
std::string value_error(double v, double e) {
  if (e > 1e-6 * std::abs(v)) return pm(v, e);
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}
}  // namespace

std::string plant_uncertainty_markdown(const json& un, bool figure) {
  if (!un.is_object() || !un.contains("planar")) return "";
  std::ostringstream r;
  const double level = un.value("level", 0.9);
  const std::string pct = g3(100 * level) + " %";
  r << "## Uncertainty of the plants\n\n" << un.value("samples", 0LL) << " samples of the uncertain inputs (a shifted Sobol sequence, seed "
    << un.value("seed", 0ULL) << "), each through the study's emission config and its plants at the configured operating point:\n\n"
    << "| input | distribution |\n|---|---|\n";
  for (const auto& in : un["inputs"]) {
    const std::string d = in["distribution"];
    std::string p;
    if (d == "normal") p = "normal, mean " + g3(in["mean"].get<double>()) + ", sd " + g3(in["sd"].get<double>());
    else if (d == "uniform") p = "uniform on [" + g3(in["min"].get<double>()) + ", " + g3(in["max"].get<double>()) + "]";
    else if (d == "log-normal") p = "log-normal, median " + g3(in["median"].get<double>()) + ", sigma of ln " + g3(in["sigma"].get<double>());
    else p = "normal (mean " + g3(in["mean"].get<double>()) + ", sd " + g3(in["sd"].get<double>()) + ") truncated to [" + g3(in["min"].get<double>()) + ", " +
             g3(in["max"].get<double>()) + "]";
    r << "| " << products::md_code(in["parameter"].get<std::string>()) << " | " << p << " |\n";
  }
  r << "\nPer plant and quantity: the nominal value, the median and the central " << pct
    << " interval over the samples that have the quantity (± their bootstrap errors), and the share of samples that have it (a plant "
       "without a charging or discharging mode has no ρ or equilibrium for it).\n\n"
    << "| plant | quantity | nominal | median | central " << pct << " interval | share |\n|---|---|---:|---:|---|---:|\n";
  auto rows = [&](const char* plant, const json& s) {
    const std::map<std::string, std::string> names = {{"rho_pos_mV_per_s", "ρ+ (mV/s)"},
                                                      {"rho_neg_mV_per_s", "ρ− (mV/s)"},
                                                      {"charging_equilibrium_V", "charging mode's equilibrium (V)"},
                                                      {"discharging_equilibrium_V", "discharging mode's equilibrium (V)"}};
    for (const char* q : kOutputs) {
      const json& row = s[q];
      r << "| " << plant << " | " << names.at(q) << " | " << g3j(row["nominal"]) << " | ";
      const auto& ve = value_error;
      if (row.contains("median"))
        r << ve(row["median"].get<double>(), row["median_stderr"].get<double>()) << " | [" << ve(row["lo"].get<double>(), row["lo_stderr"].get<double>())
          << ", " << ve(row["hi"].get<double>(), row["hi_stderr"].get<double>()) << "] | ";
      else
        r << "- | - | ";
      r << g3(row["share_defined"].get<double>()) << " |\n";
    }
  };
  rows("planar", un["planar"]);
  if (un.contains("field")) rows("field", un["field"]);
  r << "\nHow often the verdict's inputs hold over the samples:\n\n";
  auto probs = [&](const char* plant, const json& s) {
    const json& p = s["probability"];
    r << "- the " << plant << " plant: both a charging and a discharging mode " << g3(p["both_modes"].get<double>()) << "; the charging mode "
      << s["nominal_modes"]["charging"].get<std::string>() << " " << g3(p["charging_mode_is_nominal"].get<double>()) << "; the discharging mode "
      << s["nominal_modes"]["discharging"].get<std::string>() << " " << g3(p["discharging_mode_is_nominal"].get<double>()) << ".\n";
  };
  probs("planar", un["planar"]);
  if (un.contains("field")) probs("field", un["field"]);
  else r << "\nThe field plant is not propagated: " << un.value("field_not_propagated", std::string()) << ".\n";
  if (un.contains("scenario")) {
    const json& sc = un["scenario"];
    r << "\n### The closed loop over the samples\n\n" << products::md_code(sc["name"].get<std::string>())
      << " run once per sample on each plant (the sample's emission config and plant in `uncertainty-scenarios/`): each controller's "
         "steady max error, its median and central " << pct << " interval over the samples whose loop closed and did not diverge, and the "
         "share of all samples within " << g3(sc["requirement_mV"].get<double>()) << " mV (a sample whose plant lacks a mode, or whose loop "
         "diverged, is not).\n\n| plant | controller | nominal (mV) | median (mV) | central " << pct
      << " interval (mV) | within " << g3(sc["requirement_mV"].get<double>()) << " mV | no loop | diverged |\n|---|---|---:|---:|---|---:|---:|---:|\n";
    for (const char* plant : {"planar", "field"}) {
      if (!sc.contains(plant)) continue;
      for (const auto& row : sc[plant]) {
        r << "| " << plant << " | " << row["controller"].get<std::string>() << " | " << g3j(row.value("nominal_mV", json(nullptr))) << " | ";
        if (row.contains("median_mV"))
          r << value_error(row["median_mV"].get<double>(), row["median_stderr_mV"].get<double>()) << " | ["
            << value_error(row["lo_mV"].get<double>(), row["lo_stderr_mV"].get<double>()) << ", "
            << value_error(row["hi_mV"].get<double>(), row["hi_stderr_mV"].get<double>()) << "] | ";
        else
          r << "- | - | ";
        r << g3(row["meets_requirement"].get<double>()) << " | " << g3(row["no_loop"].get<double>()) << " | " << g3(row["diverged"].get<double>()) << " |\n";
      }
    }
  }
  if (un.contains("sensitivity")) {
    const json& sj = un["sensitivity"];
    r << "\n### Which inputs matter: Sobol indices\n\nFirst-order (S) and total (S_T) indices of each output over the inputs' "
         "distributions, from a Saltelli design of " << sj.value("rows", 0LL) << " rows (" << sj.value("evaluations", 0LL)
      << " plant evaluations), with 95 % bootstrap intervals. S is the share of the output's variance an input explains alone, S_T "
         "with its interactions; a ρ of a missing mode counts as 0, and `discharging_mode_is_nominal` is 1 where the discharging "
         "choice is the nominal's" << (sj.contains("scenario") ? "; `<controller>.steady_error_max_mV` is the controller's steady max error in " +
                                          products::md_code(sj["scenario"].get<std::string>()) + " at each point of the design" : std::string())
      << ".\n\n";
    if (figure) r << "![First-order and total Sobol indices of each output, with their 95 % bootstrap intervals](figures/sensitivity.png)\n\n";
    r << "| plant | output | input | S [95 %] | S_T [95 %] |\n|---|---|---|---|---|\n";
    for (const char* plant : {"planar", "field"}) {
      if (!sj.contains(plant)) continue;
      for (const auto& [name, ix] : sj[plant].items()) {
        if (ix.contains("undefined")) {
          r << "| " << plant << " | " << products::md_code(name) << " | - | " << ix["undefined"].get<std::string>() << " | |\n";
          continue;
        }
        auto f3 = [](double v) {  // three decimals, no "-0.000"
          char b[32];
          std::snprintf(b, sizeof b, "%.3f", std::abs(v) < 5e-4 ? 0.0 : v);
          return std::string(b);
        };
        for (std::size_t i = 0; i < un["inputs"].size(); ++i) {
          const std::string b = f3(ix["first"][i].get<double>()) + " [" + f3(ix["first_lo"][i].get<double>()) + ", " + f3(ix["first_hi"][i].get<double>()) +
                                "] | " + f3(ix["total"][i].get<double>()) + " [" + f3(ix["total_lo"][i].get<double>()) + ", " +
                                f3(ix["total_hi"][i].get<double>()) + "]";
          r << "| " << plant << " | " << products::md_code(name) << " | " << products::md_code(un["inputs"][i]["parameter"].get<std::string>()) << " | " << b
            << " |\n";
        }
      }
    }
  }
  r << "\nEvery sample's inputs and outputs: `uncertainty-samples.csv`; the summary: `uncertainty.json`.\n\n";
  return r.str();
}

}  // namespace photocharge::study
