// The end-to-end study runner. Every number in report.md is taken from the data this run wrote.
#include "study.hpp"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <algorithm>
#include <atomic>
#include <exception>
#include <map>
#include <mutex>
#include <thread>
#include <sstream>

#include "builtin_data.hpp"
#include "commands.hpp"
#include "photocharge/apps/absorption_io.hpp"
#include "photocharge/apps/absorption_map.hpp"
#include "photocharge/apps/emission_io.hpp"
#include "photocharge/apps/files.hpp"
#include "photocharge/apps/scenario_io.hpp"
#include "photocharge/apps/sensor_io.hpp"
#include "photocharge/apps/toml_edit.hpp"
#include "photocharge/apps/toml_reader.hpp"
#include "photocharge/apps/version.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::cli {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct ScenarioSource {
  std::string name, text;  // text may hold @absorption, @emission, @plant
  std::string path;        // the user's file ("" = built in): its relative paths are against its folder
};

struct Sweep {
  std::string parameter;
  std::vector<std::unique_ptr<toml::node>> values;
  long long photons = 200000;
  std::string scenario;  // photoemission scenario to run per point ("" = none)
  double duration_s = 0; // > 0: override
};

struct StudyConfig {
  std::string path;
  std::string grs_text;       // GRS.toml text (built-in default when neither config nor sensor)
  std::string sensor_path;    // an existing sensor instead of the generator
  long long photons = 1000000;
  unsigned long long seed = 1;
  int threads = 0;
  std::string emission_text;
  std::string emission_path;  // the user's EMISSION.toml ("" = built in)
  std::vector<double> biases{-4, -3, -2, -1, 0, 1, 2, 3, 4};
  double vmin = -5, vstep = 0.01, vmax = 5, v0 = 0;
  std::vector<ScenarioSource> linear, photo;
  double duration_override_s = 0, hold_override_s = 0;
  std::vector<Sweep> sweeps;
};

std::string replace_all(std::string s, const std::string& a, const std::string& b) {
  for (auto p = s.find(a); p != std::string::npos; p = s.find(a, p + b.size())) s.replace(p, a.size(), b);
  return s;
}

std::string builtin_photo(const char* text) {
  std::string s = replace_all(text, "../default-sensor/absorption.json", "@absorption");
  s = replace_all(s, "../default-sensor/plant.json", "@plant");
  return replace_all(s, "../emission-paper.toml", "@emission");
}

StudyConfig default_study() {
  StudyConfig c;
  c.grs_text = io::grs_toml(default_grs_config());
  c.emission_text = io::builtin::emission_paper_toml;
  c.linear = {{"normal", io::builtin::paper_normal_toml, ""},
              {"variation", io::builtin::paper_variation_toml, ""},
              {"disturbance", io::builtin::paper_disturbance_toml, ""},
              {"normal-noisy", io::builtin::paper_normal_noisy_toml, ""},
              {"variation-noisy", io::builtin::paper_variation_noisy_toml, ""},
              {"disturbance-noisy", io::builtin::paper_disturbance_noisy_toml, ""},
              {"mrac", io::builtin::paper_mrac_toml, ""},
              {"mrac-noisy", io::builtin::paper_mrac_noisy_toml, ""}};
  c.photo = {{"photoemission-variation", builtin_photo(io::builtin::photoemission_variation_toml), ""},
             {"photoemission-variation-saturated", builtin_photo(io::builtin::photoemission_variation_saturated_toml), ""}};
  return c;
}

void validate_sweep_points(const StudyConfig& c, const std::vector<const io::TomlReader*>& tables);

StudyConfig read_study(const std::string& path) {
  StudyConfig c = default_study();
  c.path = path;
  const std::string base = fs::path(path).parent_path().string();
  auto rel = [&](const std::string& p) { return fs::path(p).is_relative() ? (fs::path(base) / p).string() : p; };
  const toml::table doc = io::parse_toml_file(path);
  const io::TomlReader root(doc, path);
  if (auto g = root.table("geometry")) {
    if (g->has("config") && g->has("sensor")) throw g->error("sensor", "give either geometry.config or geometry.sensor, not both");
    if (g->has("config")) {
      const std::string p = rel(g->string("config"));
      (void)io::read_grs_config(p);  // validate now, with file positions
      c.grs_text = io::read_file(p);
    }
    if (g->has("sensor")) c.sensor_path = rel(g->string("sensor"));
    g->finish();
  }
  if (auto t = root.table("trace")) {
    c.photons = t->integer_or("photons", c.photons);
    if (c.photons <= 0 || c.photons > 1000000000000LL) throw t->error("photons", "must be in 1..1e12");
    const long long seed = t->integer_or("seed", 1);
    if (seed < 0) throw t->error("seed", "must be >= 0");
    c.seed = static_cast<unsigned long long>(seed);
    const long long threads = t->integer_or("threads", 0);
    if (threads < 0 || threads > 4096) throw t->error("threads", "must be in 0..4096 (0 = all cores)");
    c.threads = static_cast<int>(threads);
    t->finish();
  }
  if (auto e = root.table("emission")) {
    if (e->has("config")) {
      const std::string p = rel(e->string("config"));
      io::validate_emission_config_file(p);  // now, with the user's file positions
      c.emission_text = io::read_file(p);
      c.emission_path = p;
    }
    if (e->has("bias_V")) {
      c.biases = e->numbers("bias_V");
      if (c.biases.empty()) throw e->error("bias_V", "must not be empty");
    }
    c.vmin = e->number_or("vtm_min_V", c.vmin);
    c.vstep = e->number_or("vtm_step_V", c.vstep);
    c.vmax = e->number_or("vtm_max_V", c.vmax);
    if (!(c.vstep > 0) || c.vmax < c.vmin) throw e->error_here("emission: need vtm_step_V > 0 and vtm_max_V >= vtm_min_V");
    c.v0 = e->number_or("operating_point_V", 0.0);
    e->finish();
  }
  if (auto s = root.table("scenarios")) {
    auto list = [&](const char* key, std::vector<ScenarioSource>& out) {
      if (!s->has(key)) return;
      out.clear();
      for (const std::string& f : s->strings(key)) {
        const std::string p = rel(f);
        (void)io::read_scenario(p, false);  // every scenario is checked before the first stage runs
        out.push_back({fs::path(p).stem().string(), io::read_file(p), p});
      }
    };
    list("linear", c.linear);
    list("photoemission", c.photo);
    // Scenario names (file stems) name output folders and report rows: they must be distinct.
    std::map<std::string, std::string> seen;
    for (const auto* l : {&c.linear, &c.photo})
      for (const auto& sc : *l) {
        auto [it, fresh] = seen.emplace(sc.name, sc.path);
        if (!fresh)
          throw s->error(s->has("photoemission") ? "photoemission" : "linear",
                         "two scenarios are named '" + sc.name + "' (" + it->second + " and " + sc.path + "); rename one file");
      }
    c.duration_override_s = s->number_or("duration_s", 0.0);
    c.hold_override_s = s->number_or("hold_s", 0.0);
    if (c.duration_override_s < 0 || c.hold_override_s < 0) throw s->error_here("scenarios: duration_s and hold_s must be >= 0");
    s->finish();
  }
  const auto sweep_tables = root.tables("sweep");
  for (const auto& t : sweep_tables) {
    Sweep sw;
    sw.parameter = t.string("parameter");
    const std::string head = sw.parameter.substr(0, sw.parameter.find('.'));
    if (head != "geometry" && head != "emission" && head != "scenario")
      throw t.error("parameter", "must start with geometry., emission. or scenario.");
    if (head == "geometry" && !c.sensor_path.empty()) throw t.error("parameter", "a geometry sweep needs the generator (geometry.config), not geometry.sensor");
    const toml::node* v = t.raw("values");
    if (!v || !v->as_array() || v->as_array()->empty()) throw t.error_here("sweep: 'values' must be a non-empty array");
    if (v->as_array()->size() > 1000) throw t.error("values", "at most 1000 values a sweep");
    for (const auto& e : *v->as_array()) {
      if (!(e.is_number() || e.is_string() || e.is_boolean())) throw t.error("values", "values must be numbers, strings or booleans");
      if (e.is_floating_point()) sw.values.push_back(std::make_unique<toml::value<double>>(e.as_floating_point()->get()));
      else if (e.is_integer()) sw.values.push_back(std::make_unique<toml::value<double>>(static_cast<double>(e.as_integer()->get())));
      else if (e.is_string()) sw.values.push_back(std::make_unique<toml::value<std::string>>(e.as_string()->get()));
      else sw.values.push_back(std::make_unique<toml::value<bool>>(e.as_boolean()->get()));
    }
    sw.photons = t.integer_or("photons", std::min<long long>(c.photons, 200000));
    if (sw.photons <= 0 || sw.photons > 1000000000000LL) throw t.error("photons", "must be in 1..1e12");
    sw.scenario = t.string_or("scenario", c.photo.empty() ? "" : c.photo.front().name);
    if (!sw.scenario.empty()) {
      bool found = false;
      for (const auto& p : c.photo) found |= p.name == sw.scenario;
      if (!found) throw t.error("scenario", "names no photoemission scenario of the study");
    }
    sw.duration_s = t.number_or("duration_s", 0.0);
    c.sweeps.push_back(std::move(sw));
    if (c.sweeps.size() > 100) throw t.error_here("at most 100 [[sweep]] blocks");
    t.finish();
  }
  root.finish();
  std::vector<const io::TomlReader*> tables;
  for (const auto& t : sweep_tables) tables.push_back(&t);
  validate_sweep_points(c, tables);
  return c;
}

/// One sweep point: the study's GRS, emission and scenario texts with the value set.
void apply_sweep_value(const StudyConfig& c, const Sweep& sw, const toml::node& v, std::string& grs, std::string& em,
                       std::vector<ScenarioSource>& scen) {
  for (const auto& p : c.photo)
    if (p.name == sw.scenario) scen.push_back(p);
  const std::string head = sw.parameter.substr(0, sw.parameter.find('.')), rest = sw.parameter.substr(sw.parameter.find('.') + 1);
  auto edit = [&](std::string& text) {
    toml::table t = toml::parse(text);
    io::set_toml_value(t, rest, v);
    text = io::toml_text(t);
  };
  if (head == "geometry") edit(grs);
  else if (head == "emission") edit(em);
  else if (!scen.empty()) edit(scen[0].text);
}

/// Every sweep point's configuration is checked before the study starts: a value that makes the
/// generator, the emission config or the scenario invalid is reported against the study file.
void validate_sweep_points(const StudyConfig& c, const std::vector<const io::TomlReader*>& tables) {
  const fs::path tmp = fs::temp_directory_path() / ("photocharge-sweep-check-" + std::to_string(::getpid()) + ".toml");
  io::register_temporary(tmp.string());
  for (std::size_t i = 0; i < c.sweeps.size(); ++i) {
    const Sweep& sw = c.sweeps[i];
    for (const auto& v : sw.values) {
      std::string grs = c.grs_text, em = c.emission_text;
      std::vector<ScenarioSource> scen;
      const std::string head = sw.parameter.substr(0, sw.parameter.find('.'));
      try {
        apply_sweep_value(c, sw, *v, grs, em, scen);
        if (head == "geometry") {
          io::write_atomic(tmp.string(), grs);
          (void)io::read_grs_config(tmp.string());
        } else if (head == "emission") {
          io::write_atomic(tmp.string(), em);
          io::validate_emission_config_file(tmp.string());
        } else if (!scen.empty()) {
          io::write_atomic(tmp.string(), scen[0].text);
          (void)io::read_scenario(tmp.string(), false);
        }
        io::forget_input(tmp.string());  // rewritten for the next point
      } catch (const InputError& e) {
        std::error_code ec;
        fs::remove(tmp, ec);
        io::unregister_temporary(tmp.string());
        std::ostringstream val;
        if (auto d = v->as_floating_point()) val << d->get();
        else if (auto st = v->as_string()) val << st->get();
        else if (auto b = v->as_boolean()) val << (b->get() ? "true" : "false");
        throw tables[i]->error("values", "the sweep point " + sw.parameter + " = " + val.str() + " is invalid: " + e.what());
      }
    }
  }
  std::error_code ec;
  fs::remove(tmp, ec);
  io::unregister_temporary(tmp.string());
}

struct Stage {
  std::string name;
  double seconds;
};

void progress(int i, int n, const std::string& what, double s) { std::fprintf(stderr, "[%d/%d] %-44s %7.2f s\n", i, n, what.c_str(), s); }

class Timer {
 public:
  Timer() : t0_(std::chrono::steady_clock::now()) {}
  double s() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }

 private:
  std::chrono::steady_clock::time_point t0_;
};

/// A user's scenario names files relative to its own folder; its copy in the results folder
/// names them by absolute path (placeholders, '@...', are the study's own files).
void absolutize_paths(toml::table& t, const fs::path& base) {
  auto fix = [&](toml::table* tab, const char* key) {
    if (!tab) return;
    auto* v = tab->get_as<std::string>(key);
    if (!v || v->get().empty() || v->get()[0] == '@' || fs::path(v->get()).is_absolute()) return;
    const std::string abs = fs::absolute(base / v->get()).lexically_normal().string();
    tab->insert_or_assign(key, abs);
  };
  fix(t["plant"].as_table(), "absorption");
  fix(t["plant"].as_table(), "emission");
  fix(t["actuator"]["uv_power"].as_table(), "file");
  fix(t["actuator"]["quantum_yield"].as_table(), "file");
  if (auto* arr = t["controllers"].as_array())
    for (auto& e : *arr) fix(e.as_table(), "model");
}

/// Applies the study's duration / hold overrides and the placeholders to a scenario text.
std::string scenario_text(const ScenarioSource& s, const StudyConfig& c, const std::string& abs, const std::string& em,
                          const std::string& plant, double duration_override) {
  std::string text = s.text;
  if (!s.path.empty()) {
    toml::table t = toml::parse(text);
    absolutize_paths(t, fs::path(s.path).parent_path());
    text = io::toml_text(t);
  }
  text = replace_all(replace_all(replace_all(text, "@absorption", abs), "@emission", em), "@plant", plant);
  const double d = duration_override > 0 ? duration_override : c.duration_override_s;
  if (d <= 0 && c.hold_override_s <= 0) return text;
  toml::table t = toml::parse(text);
  if (d > 0) io::set_toml_value(t, "simulation.duration_s", toml::value<double>(d));
  if (c.hold_override_s > 0) io::set_toml_value(t, "reference.hold_s", toml::value<double>(c.hold_override_s));
  if (d > 0 && t["environment"]["stair_s"].is_number()) {
    // Keep the stairs' share of the run: six stairs over the run as in the paper.
    const auto* st = t["environment"]["charging_e_per_s"].as_array();
    if (st && st->size() > 1) io::set_toml_value(t, "environment.stair_s", toml::value<double>(d / static_cast<double>(st->size())));
  }
  return io::toml_text(t);
}

struct PipelineOut {
  io::LoadedSensor sensor;
  Pairing pairing;
  AbsorptionTable table;
  io::Plant plant;
  json equilibria;
  std::map<std::string, json> metrics;  // per scenario
  std::vector<Stage> stages;
  double trace_photons_per_s = 0;
};

/// geometry -> trace -> emission -> linearize -> scenarios, into dir. `linear` and `photo` select
/// the scenarios to run.
PipelineOut pipeline(const StudyConfig& c, const std::string& grs_text, const std::string& emission_text, const fs::path& dir,
                     const fs::path& display_dir, long long photons, const std::vector<const ScenarioSource*>& scenarios,
                     double duration_override, bool full, int& step, int nsteps, bool quiet) {
  PipelineOut o;
  io::make_directory(dir.string());
  Timer tg;
  if (c.sensor_path.empty()) {
    io::make_directory((dir / "sensor").string());
    io::write_atomic((dir / "sensor" / "grs.toml").string(), grs_text);
    const GrsConfig g = io::read_grs_config((dir / "sensor" / "grs.toml").string());
    const SensorModel m = build_grs(g);
    io::write_atomic((dir / "sensor" / "sensor.obj").string(), export_mesh_bytes(m, "obj", units::mm));
    io::write_atomic((dir / "sensor" / "sensor.toml").string(), io::sensor_toml(m, "sensor.obj", "mm"));
    o.sensor = io::read_sensor((dir / "sensor" / "sensor.toml").string());
    o.sensor.path = (display_dir / "sensor" / "sensor.toml").string();  // where it will be once the study is in place
  } else {
    o.sensor = io::read_sensor(c.sensor_path);
  }
  for (const auto& w : check_mesh(o.sensor.model, true).warnings) warn(w);
  o.pairing = compute_pairs(o.sensor.model);
  o.stages.push_back({"geometry", tg.s()});
  if (!quiet) progress(++step, nsteps, "geometry (" + std::to_string(o.sensor.model.triangles.size()) + " triangles, " +
                                           std::to_string(o.pairing.pairs.size()) + " pairs)", tg.s());

  throw_if_stopped();
  Timer tt;
  raytrace::TraceOptions to;
  to.photons_per_source = photons;
  to.seed = c.seed;
  to.threads = c.threads;
  to.polarization = o.sensor.polarization;
  to.max_bounces = o.sensor.max_bounces;
  to.roulette_weight = o.sensor.roulette_weight;
  to.stop = &stop_flag();
  const bool bar = !quiet && ::isatty(2);
  if (bar)
    to.progress = [](double f) {
      const int k = static_cast<int>(f * 40);
      std::fprintf(stderr, "\r      trace [%-40s] %3d%%", std::string(static_cast<std::size_t>(k), '#').c_str(), static_cast<int>(f * 100));
      std::fflush(stderr);
    };
  raytrace::TraceResult tr = raytrace::trace(o.sensor.model, o.pairing, to);
  if (bar) std::fprintf(stderr, "\r%60s\r", "");
  tr.table.version = photocharge::version;
  tr.table.sensor = o.sensor.path;
  tr.table.mesh_sha256 = o.sensor.mesh_sha256;
  tr.table.wall_time_s = tt.s();
  long long total = 0;
  for (const auto& s : tr.table.sources) total += s.photons;
  o.trace_photons_per_s = total / std::max(1e-9, tr.trace_time_s);
  const json aj = io::absorption_json(tr.table, {{"rays", tr.rays}, {"photons_per_s", o.trace_photons_per_s}});
  io::require_finite(aj, o.sensor.path);
  io::write_atomic((dir / "absorption.json").string(), aj.dump(1) + "\n");
  if (full) io::write_atomic((dir / "absorption-map.ply").string(), io::absorption_map_ply(o.sensor.model, tr));
  o.table = tr.table;
  o.stages.push_back({"trace", tt.s()});
  if (!quiet) progress(++step, nsteps, "trace (" + std::to_string(photons) + " photons per source)", tt.s());

  Timer te;
  io::write_atomic((dir / "emission.toml").string(), emission_text);
  const emission::EmissionConfig ec = io::read_emission_config((dir / "emission.toml").string(), o.table);
  const emission::PhotoemissionModel model(o.table, ec);
  std::vector<int> all_sources;
  for (int s = 0; s < model.source_count(); ++s) {
    const std::string& name = model.source_name(s);
    if (!ec.source_power_W.count(name)) throw InputError((dir / "emission.toml").string(), 0, 0, "source '" + name + "' has no [sources." + name + "] power_nW");
    all_sources.push_back(s);
  }
  const io::Curves curves = io::discharge_curves(model, ec, all_sources, c.biases, c.vmin, c.vstep, c.vmax);
  char line[256];
  // Switching principle (seed Figs. 3-4): V(t) from +2 V and -2 V in the four (LED, +-bias) modes.
  std::string sw = "source,bias_V,v0_V,t_s,vtm_V,rate_e_per_s\n";
  for (int s = 0; s < model.source_count(); ++s) {
    throw_if_stopped();
    const double P = ec.source_power_W.at(model.source_name(s));
    for (double b : {ec.bias_V, -ec.bias_V})
      for (double v0 : {2.0, -2.0}) {
        double v = v0;
        const double h = 2.0, T = 4000.0;
        for (double t = 0; t <= T + 1e-9; t += h) {
          const double rate = model.rate_e_per_s(s, P, b, v);
          std::snprintf(line, sizeof line, "%s,%.6g,%.6g,%.6g,%.10g,%.10g\n", model.source_name(s).c_str(), b, v0, t, v, rate);
          if (!std::isfinite(v) || !std::isfinite(rate))
            throw InputError(c.emission_path.empty() ? "built-in emission config" : c.emission_path, 0, 0,
                             "the switching curves are not finite (V_TM " + std::to_string(v) + " V, rate " + std::to_string(rate) +
                                 " e/s): check the powers, yields and biases");
          sw += line;
          auto f = [&](double x) { return model.dvdt_V_per_s(s, P, b, x); };
          const double k1 = f(v), k2 = f(v + 0.5 * h * k1), k3 = f(v + 0.5 * h * k2), k4 = f(v + h * k3);
          v += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
        }
      }
  }
  io::make_directory((dir / "emission").string());
  io::write_atomic((dir / "emission" / "curves.csv").string(), curves.csv);
  io::write_atomic((dir / "emission" / "switching.csv").string(), sw);
  o.equilibria = {{"equilibria", curves.equilibria}};
  const std::string em_cause = c.emission_path.empty() ? "the built-in emission config" : c.emission_path;
  io::require_finite(o.equilibria, em_cause);
  io::write_atomic((dir / "emission" / "equilibria.json").string(), o.equilibria.dump(1) + "\n");
  o.plant = io::build_plant(model, ec, c.v0);
  const json pj = io::plant_json(o.plant, {{"version", photocharge::version}, {"absorption", "absorption.json"}, {"emission", "emission.toml"}});
  io::require_finite(pj, em_cause);
  io::write_atomic((dir / "plant.json").string(), pj.dump(1) + "\n");
  o.stages.push_back({"emission", te.s()});
  if (!quiet) progress(++step, nsteps, "emission, equilibria, switching, linearisation", te.s());

  // Scenario files are written and read in order (the first bad one is the one reported), then
  // simulated on the study's worker threads, longest (photoemission) first; each simulation is
  // serial, so its numbers do not depend on the thread count.
  io::make_directory((dir / "scenarios").string());
  std::vector<io::Scenario> parsed;
  for (const ScenarioSource* s : scenarios) {
    const fs::path sp = dir / "scenarios" / (s->name + ".toml");
    io::write_atomic(sp.string(), scenario_text(*s, c, "../absorption.json", "../emission.toml", "../plant.json", duration_override));
    parsed.push_back(io::read_scenario(sp.string()));
  }
  std::vector<std::size_t> order(scenarios.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return (parsed[a].plant_model == "photoemission") > (parsed[b].plant_model == "photoemission"); });
  std::vector<json> metrics(scenarios.size());
  std::vector<double> seconds(scenarios.size());
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex mu;
  auto worker = [&] {
    for (std::size_t k; !failed && (k = next++) < order.size();) {
      const std::size_t i = order[k];
      try {
        Timer ts;
        const ScenarioSource* s = scenarios[i];
        const io::Scenario& sc = parsed[i];
        const control::SimulationResult r = control::simulate(*sc.plant, sc.simulation, sc.controllers, &stop_flag());
        const fs::path od = dir / "sim" / s->name;
        io::make_directory(od.string());
        io::write_atomic((od / "timeseries.csv").string(), io::timeseries_csv(r, sc.controllers));
        metrics[i] = io::metrics_json(r, sc, ts.s());
        io::write_atomic((od / "metrics.json").string(), metrics[i].dump(1) + "\n");
        seconds[i] = ts.s();
        const std::lock_guard<std::mutex> lock(mu);
        if (!quiet) progress(++step, nsteps, "simulate " + s->name + " (" + sc.plant_model + ")", seconds[i]);
      } catch (...) {
        const std::lock_guard<std::mutex> lock(mu);
        if (!failed.exchange(true)) error = std::current_exception();
      }
    }
  };
  const unsigned hw = std::max(1u, std::thread::hardware_concurrency());
  const std::size_t nworkers = std::min<std::size_t>(order.size(), c.threads > 0 ? static_cast<std::size_t>(c.threads) : hw);
  std::vector<std::thread> pool;
  for (std::size_t w = 1; w < nworkers; ++w) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  for (std::size_t i = 0; i < scenarios.size(); ++i) {
    o.metrics[scenarios[i]->name] = metrics[i];
    o.stages.push_back({"simulate " + scenarios[i]->name, seconds[i]});
  }
  return o;
}

std::string pct(double f) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", 100 * f);
  return b;
}
std::string g3(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}
/// A metrics.json number, or "-" where it is null.
std::string g3j(const json& v) { return v.is_number() ? g3(v.get<double>()) : std::string("-"); }
bool diverged(const json& cm) { return cm.contains("diverged_at_s") && cm["diverged_at_s"].is_number(); }
/// The steady maximum error, or where the loop diverged.
std::string steady_max(const json& cm) {
  return diverged(cm) ? "diverged at " + g3(cm["diverged_at_s"].get<double>()) + " s" : g3j(cm["steady_error_max_mV"]);
}

double paired_housing(const SourceAbsorption& s) {
  double h = 0;
  for (const auto& p : s.pairs) h += p.housing_absorbed;
  return h;
}
double grooves(const SourceAbsorption& s) {
  double g = 0;
  for (const auto& a : s.surfaces)
    if (a.name.rfind("groove", 0) == 0) g += a.absorbed;
  return g;
}

}  // namespace

/// The results folder a run may replace, resolved (symlinks followed). Refuses a non-folder, a
/// non-empty folder that holds no photocharge study, and a folder that holds one of the inputs.
fs::path prepare_results_folder(const fs::path& shown) {
  std::error_code ec;
  const fs::path abs = fs::weakly_canonical(fs::absolute(shown), ec);
  if (ec) throw InputError(shown.string(), 0, 0, "cannot resolve the output folder: " + ec.message());
  fs::path target = abs;
  if (target.filename().empty()) target = target.parent_path();
  if (target == target.root_path()) throw InputError(shown.string(), 0, 0, "cannot use the root folder as a results folder");
  if (fs::exists(target, ec)) {
    if (!fs::is_directory(target, ec)) throw InputError(shown.string(), 0, 0, "exists and is not a folder");
    if (!fs::is_empty(target, ec) && !fs::exists(target / "study.json", ec))
      throw InputError(shown.string(), 0, 0,
                       "exists, is not empty and holds no photocharge study (no study.json); refusing to replace it: choose a new folder");
  }
  for (const auto& in : io::recorded_inputs())
    if (io::path_within(in, target.string()))
      throw InputError(shown.string(), 0, 0, "holds one of this study's inputs (" + in + "); a run replaces the whole folder: choose another");
  io::make_directory(target.parent_path().string());
  return target;
}

/// Replaces `final_out` by the finished staging folder; the old results go only once the new
/// ones are in place.
void move_into_place(const fs::path& staging, const fs::path& final_out) {
  std::error_code ec;
  const fs::path old = final_out.parent_path() / ("." + final_out.filename().string() + ".pc" + std::to_string(::getpid()) + ".old");
  const bool had = fs::exists(final_out, ec);
  if (had) {
    fs::remove_all(old, ec);
    fs::rename(final_out, old, ec);
    if (ec) throw io::IoError(final_out.string() + ": cannot move the previous results aside: " + ec.message());
    io::register_temporary(old.string());
  }
  fs::rename(staging, final_out, ec);
  if (ec) {
    std::error_code ec2;
    if (had) fs::rename(old, final_out, ec2);
    throw io::IoError(final_out.string() + ": cannot move the results into place: " + ec.message());
  }
  io::unregister_temporary(staging.string());
  if (had) {
    fs::remove_all(old, ec);
    io::unregister_temporary(old.string());
  }
}

void validate_study_file(const std::string& study_path) { (void)read_study(study_path); }

int run_study(const std::string& study_path, const std::string& out_arg, int threads_override) {
  Timer total;
  StudyConfig c = study_path.empty() ? default_study() : read_study(study_path);
  if (threads_override != 0) c.threads = cap_threads(threads_override, "--threads");
  else c.threads = cap_threads(c.threads, "trace.threads");
  const fs::path out_shown = out_arg.empty() ? fs::path("photocharge-results") : fs::path(out_arg);
  if (!c.sensor_path.empty()) io::check_input_file(c.sensor_path);  // recorded: it may not lie in the results folder
  const fs::path final_out = prepare_results_folder(out_shown);
  // The study is built in a staging folder beside the results and moved into place only when
  // complete: an interrupted or failed run leaves the previous results as they were.
  const fs::path out = final_out.parent_path() / ("." + final_out.filename().string() + ".pc" + std::to_string(::getpid()) + ".staging");
  std::error_code rm_ec;
  fs::remove_all(out, rm_ec);
  io::register_temporary(out.string());
  std::vector<const ScenarioSource*> all;
  for (const auto& s : c.linear) all.push_back(&s);
  for (const auto& s : c.photo) all.push_back(&s);
  std::size_t sweep_points = 0;
  for (const auto& s : c.sweeps) sweep_points += s.values.size();
  const int nsteps = 3 + static_cast<int>(all.size()) + 2 + (sweep_points ? 1 : 0);
  int step = 0;
  PipelineOut o = pipeline(c, c.grs_text, c.emission_text, out, out_shown, c.photons, all, 0, true, step, nsteps, false);

  // Sweeps.
  std::vector<Stage> stages = o.stages;
  std::string sweep_csv;
  if (sweep_points) {
    Timer tw;
    std::ostringstream s;
    s << "parameter,value";
    for (const auto& src : o.table.sources) s << "," << src.name << ".tm_absorbed," << src.name << ".housing_absorbed";
    s << ",rho_pos_mV_per_s,rho_neg_mV_per_s,k_p_per_s";
    for (const auto& m : o.plant.modes) s << ",eq_" << m.source << "_" << g3(m.bias_V) << "V_V";
    s << ",steady_errors\n";
    int k = 0;
    for (const auto& sw : c.sweeps) {
      for (const auto& v : sw.values) {
        std::string grs = c.grs_text, em = c.emission_text;
        std::vector<ScenarioSource> scen;
        apply_sweep_value(c, sw, *v, grs, em, scen);
        std::vector<const ScenarioSource*> sel;
        for (const auto& x : scen) sel.push_back(&x);
        int dummy = 0;
        throw_if_stopped();
        const std::string point = "point_" + std::to_string(k++);
        PipelineOut po = pipeline(c, grs, em, out / "sweep" / point, out_shown / "sweep" / point, sw.photons, sel, sw.duration_s,
                                  false, dummy, 0, true);
        std::ostringstream val;
        if (auto d = v->as_floating_point()) val << d->get();
        else if (auto st = v->as_string()) val << st->get();
        else if (auto b = v->as_boolean()) val << (b->get() ? "true" : "false");
        s << sw.parameter << "," << val.str();
        for (const auto& src : po.table.sources) s << "," << src.test_mass_absorbed << "," << src.housing_absorbed;
        s << "," << po.plant.rho_pos_mV_per_s << "," << po.plant.rho_neg_mV_per_s << "," << po.plant.k_p_per_s;
        for (const auto& m : po.plant.modes) s << "," << (m.equilibrium_V ? std::to_string(*m.equilibrium_V) : "");
        std::string errs;
        for (const auto& [name, mj] : po.metrics)
          for (const auto& cm : mj["controllers"]) errs += (errs.empty() ? "" : " ") + cm["name"].get<std::string>() + "=" +
                                                       (diverged(cm) ? std::string("diverged") : g3j(cm["steady_error_max_mV"]));
        s << "," << errs << "\n";
      }
    }
    sweep_csv = s.str();
    io::make_directory((out / "sweep").string());
    io::write_atomic((out / "sweep" / "sweep.csv").string(), sweep_csv);
    stages.push_back({"sweep", tw.s()});
    progress(++step, nsteps, "sweep (" + std::to_string(sweep_points) + " points)", tw.s());
  }

  // Figures.
  Timer tf;
  io::write_atomic((out / "plots.py").string(), io::builtin::plots_py);
  bool figures = false;
  std::string figure_note;
  {
    // Debian's interpreter first: python3-matplotlib installs there (a PATH python3 may lack it).
    // No shell: the folder name goes to python as one argument, whatever characters it holds.
    const std::string py = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
    if (run_program({py, "-c", "import matplotlib, numpy"}, "") != 0) {
      figure_note = "figures skipped: python3 with matplotlib is not available";
    } else {
      figures = run_program({py, (out / "plots.py").string(), out.string()}, (out / "plots.log").string()) == 0;
      figure_note = figures ? "figures written to figures/" : "figures failed: see plots.log";
    }
  }
  stages.push_back({"figures", tf.s()});
  progress(++step, nsteps, figure_note.substr(0, 44), tf.s());

  // Report, from the data written above.
  Timer tr;
  std::ostringstream r;
  const auto& T = o.table;
  r << "# photocharge study report\n\n"
    << "photocharge " << photocharge::version << "; study: " << (study_path.empty() ? "built-in default" : study_path)
    << "; trace seed " << c.seed << ", " << T.photons_per_source << " photons per source; sensor `" << o.sensor.path << "` ("
    << o.sensor.model.triangles.size() << " triangles, " << o.pairing.pairs.size() << " TM-housing pairs, capacitance estimate "
    << g3(o.pairing.capacitance_F / units::pF) << " pF).\n\n";
  r << "## Absorption of the UV light (ray trace)\n\n"
    << "Fractions of each LED's emitted power (`absorption.json`). *Paired housing* is the part absorbed on housing "
       "triangles that face the TM (the photoemission model's housing side); grooves face no TM.\n\n"
    << "| source | TM % | housing % | paired housing % | grooves % | escaped % | paper TM % | paper housing % |\n|---|---|---|---|---|---|---|---|\n";
  const std::map<std::string, std::pair<double, double>> paper_abs = {{"led_tm", {53.58, 25.15}}, {"led_eh", {17.25, 60.83}}};
  for (const auto& s : T.sources) {
    const auto pa = paper_abs.count(s.name) ? paper_abs.at(s.name) : std::pair<double, double>{NAN, NAN};
    r << "| " << s.name << " | " << pct(s.test_mass_absorbed) << " ± " << g3(100 * s.test_mass_stderr) << " | " << pct(s.housing_absorbed)
      << " ± " << g3(100 * s.housing_stderr) << " | " << pct(paired_housing(s)) << " | " << pct(grooves(s)) << " | " << pct(s.escaped) << " | "
      << (std::isnan(pa.first) ? "-" : g3(pa.first)) << " | " << (std::isnan(pa.second) ? "-" : g3(pa.second)) << " |\n";
  }
  r << "\nThe cavity is closed but for two 1.6 mm ports, so almost no light escapes; the paper's missing ~21 % went to the "
       "electrode gaps and structures its Geant4 model ignored. Compare the TM share of the absorbed light, TM / (TM + housing).\n\n";
  if (figures) r << "![absorption](figures/absorption_bars.png)\n\n![absorption map](figures/absorption_map.png)\n\n";
  r << "## Actuator: discharge curves, equilibria, switching principle\n\n"
    << "Per (LED, bias) mode at V_TM = " << g3(o.plant.operating_point_V) << " V (`plant.json`); positive rates charge the TM positive.\n\n"
    << "| source | bias V | power nW | rate e/s | dV/dt mV/s | A_TM 1/s | equilibrium V |\n|---|---|---|---|---|---|---|\n";
  for (const auto& m : o.plant.modes)
    r << "| " << m.source << " | " << g3(m.bias_V) << " | " << g3(m.power_nW) << " | " << g3(m.lin.rate_e_per_s) << " | "
      << g3(m.lin.dvdt_V_per_s * 1e3) << " | " << g3(m.lin.A_TM_per_s) << " | " << (m.equilibrium_V ? g3(*m.equilibrium_V) : "none") << " |\n";
  if (o.plant.positive_mode >= 0 && o.plant.negative_mode >= 0) {
    const auto& p = o.plant.modes[o.plant.positive_mode];
    const auto& n = o.plant.modes[o.plant.negative_mode];
    r << "\nSwitching principle: raise the potential with " << p.source << " at " << g3(p.bias_V) << " V bias ("
      << g3(p.lin.rate_e_per_s) << " e/s, paper ≈ 5e5 e/s), lower it with " << n.source << " at " << g3(n.bias_V) << " V ("
      << g3(n.lin.rate_e_per_s) << " e/s, paper ≈ 3e5 e/s): rho+ = " << g3(o.plant.rho_pos_mV_per_s) << " mV/s, rho- = "
      << g3(o.plant.rho_neg_mV_per_s) << " mV/s, k_p = " << g3(o.plant.k_p_per_s) << " 1/s. The LED powers in `emission.toml` set the scale.\n\n";
  }
  if (figures) r << "![discharge curves](figures/fig2_discharge_curves.png)\n\n![switching](figures/fig3_4_switching.png)\n\n";
  const std::map<std::string, std::map<std::string, std::string>> paper_err = {
      {"normal", {{"pid", "< 0.1"}, {"smc", "< 0.1"}, {"dosmc", "< 0.1"}}},
      {"variation", {{"pid", "≈ 3"}, {"smc", "≈ 0.5"}, {"dosmc", "< 0.1 (as normal)"}}},
      {"disturbance", {{"pid", "≈ 4"}, {"smc", "≈ 0.8"}, {"dosmc", "≈ 1e-4"}}}};
  r << "## Closed-loop charge control\n\n"
    << "Steady tracking error on the true potential, second half of every 500 s reference hold (`sim/*/metrics.json`).\n\n"
    << "| scenario | controller | max mV | rms mV | settling s | overshoot % | switches/s | paper mV |\n|---|---|---|---|---|---|---|---|\n";
  for (const auto* s : all) {
    const json& mj = o.metrics.at(s->name);
    const std::string base = s->name.substr(0, s->name.find("-noisy"));
    for (const auto& cm : mj["controllers"]) {
      std::string paper = "-";
      const std::string cname = cm["name"];
      if (paper_err.count(base) && s->name.find("noisy") == std::string::npos && paper_err.at(base).count(cname)) paper = paper_err.at(base).at(cname);
      r << "| " << s->name << " | " << cname << " | " << steady_max(cm) << " | " << g3j(cm["steady_error_rms_mV"]) << " | "
        << g3j(cm["settling_time_s"]) << " | " << g3j(cm["overshoot_percent"]) << " | " << g3j(cm["switches_per_s"]) << " | " << paper << " |\n";
    }
  }
  r << "\nReading, from these numbers (the 0.1 mV requirement; steady maximum error):\n\n";
  for (const auto* s : all) {
    const json& mj = o.metrics.at(s->name);
    std::string within, outside;
    for (const auto& cm : mj["controllers"]) {
      const bool in = !diverged(cm) && cm["steady_error_max_mV"].is_number() && cm["steady_error_max_mV"].get<double>() < 0.1;
      (in ? within : outside) += (std::string((in ? within : outside).empty() ? "" : ", ")) + cm["name"].get<std::string>() + " " +
                                 steady_max(cm) + (diverged(cm) ? "" : " mV");
    }
    r << "- " << s->name << ": within 0.1 mV: " << (within.empty() ? "none" : within) << "; outside: " << (outside.empty() ? "none" : outside) << ".\n";
  }
  r << "\nWhat the paper does not have: the `-noisy` scenarios add its stated noise (measurement noise breaks the high-gain "
       "observer; the `dosmc_tuned` rows show lower observer gains), the `mrac*` scenarios run the authors' earlier adaptive "
       "controller (MRAC) next to the DOSMC under variation and disturbance, the `photoemission-*` scenarios run the same controllers "
       "on this sensor's physical plant (LED power from the commanded rate, ageing and QY drift applied to the photocurrents), "
       "and `-saturated` caps the LED power.\n\n";
  if (figures)
    for (const auto* s : all) r << "![" << s->name << "](figures/closed_loop_" << s->name << ".png)\n\n";
  if (figures) r << "![parameter variation](figures/fig7_variation.png)\n\n";
  if (!sweep_csv.empty()) {
    r << "## Sweep\n\n`sweep/sweep.csv`:\n\n```\n" << sweep_csv << "```\n\n";
    if (figures) r << "![sweep](figures/sweep.png)\n\n";
  }
  if (!figures) r << "(" << figure_note << ")\n\n";
  stages.push_back({"report", tr.s()});

  json sj;
  sj["format"] = "photocharge.study/1";
  sj["version"] = photocharge::version;
  sj["study"] = study_path.empty() ? "built-in default" : study_path;
  sj["trace"] = {{"photons_per_source", c.photons}, {"seed", c.seed}, {"threads", T.threads}, {"photons_per_s", o.trace_photons_per_s}};
  sj["emission"] = {{"bias_V", c.biases}, {"vtm_min_V", c.vmin}, {"vtm_step_V", c.vstep}, {"vtm_max_V", c.vmax}, {"operating_point_V", c.v0}};
  sj["scenarios"] = json::array();
  for (const auto* s : all) sj["scenarios"].push_back({{"name", s->name}, {"file", "scenarios/" + s->name + ".toml"}, {"seed", o.metrics.at(s->name)["seed"]}});
  sj["stages"] = json::array();
  for (const auto& st : stages) sj["stages"].push_back({{"name", st.name}, {"wall_time_s", st.seconds}});
  sj["figures"] = figure_note;
  sj["wall_time_s"] = total.s();
  io::write_atomic((out / "study.json").string(), sj.dump(1) + "\n");
  r << "Wall time " << g3(total.s()) << " s (stages in `study.json`).\n";
  io::write_atomic((out / "report.md").string(), r.str());
  throw_if_stopped();
  move_into_place(out, final_out);
  std::fprintf(stderr, "photocharge: study done in %.1f s; report: %s\n", total.s(), (out_shown / "report.md").string().c_str());
  return 0;
}

void add_run(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("run", "End-to-end study: geometry -> trace -> emission -> control -> figures and report");
  struct Opts {
    std::string study, out;
    int threads = 0;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("STUDY", o->study, "STUDY.toml (default: the built-in study on the default sensor)");
  cmd->add_option("--out", o->out, "output folder (default photocharge-results)");
  cmd->add_option("--threads", o->threads, "worker threads for the trace and the scenarios (default: the study's [trace] threads, else all cores)");
  cmd->callback([o, &run] { run = [o]() { return run_study(o->study, o->out, o->threads); }; });
}

}  // namespace photocharge::cli
