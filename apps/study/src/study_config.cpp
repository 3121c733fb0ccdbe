// Study configuration: STUDY.toml over the built-in default, validated before anything runs;
// sweep points and the scenario texts of a run.
#include "study_internal.hpp"
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include "photocharge/common/names.hpp"
#include "photocharge/io/builtin_data.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/products/absorption_map.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/scenario_io.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/toml_edit.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::study {

namespace {
void validate_sweep_points(const StudyConfig& c, const std::vector<const io::TomlReader*>& tables, const std::string& noun = "sweep point",
                           const char* key = "values");
std::string replace_all(std::string s, const std::string& a, const std::string& b) {
  for (auto p = s.find(a); p != std::string::npos; p = s.find(a, p + b.size())) s.replace(p, a.size(), b);
  return s;
}

std::string builtin_photo(const char* text) {
  std::string s = replace_all(text, "../default-sensor/absorption.json", "@absorption");
  s = replace_all(s, "../default-sensor/plant.json", "@plant");
  s = replace_all(s, "../default-sensor/capacitance.json", "@capacitance");
  return replace_all(s, "../emission-paper.toml", "@emission");
}

}  // namespace

std::vector<ScenarioSource> builtin_scenarios(bool photoemission) {
  if (!photoemission)
    return {{"normal", io::builtin::paper_normal_toml, ""},
            {"variation", io::builtin::paper_variation_toml, ""},
            {"disturbance", io::builtin::paper_disturbance_toml, ""},
            {"normal-noisy", io::builtin::paper_normal_noisy_toml, ""},
            {"variation-noisy", io::builtin::paper_variation_noisy_toml, ""},
            {"disturbance-noisy", io::builtin::paper_disturbance_noisy_toml, ""},
            {"mrac", io::builtin::paper_mrac_toml, ""},
            {"mrac-noisy", io::builtin::paper_mrac_noisy_toml, ""}};
  // The paper's conditions on the study's own sensor: the photoemission plant of its traced
  // absorption, emission config and capacitance (names say what each contains).
  return {{"sensor-normal", builtin_photo(io::builtin::photoemission_normal_toml), ""},
          {"sensor-variation", builtin_photo(io::builtin::photoemission_variation_toml), ""},
          {"sensor-disturbance", builtin_photo(io::builtin::photoemission_disturbance_toml), ""},
          {"sensor-normal-noisy", builtin_photo(io::builtin::photoemission_normal_noisy_toml), ""},
          {"sensor-variation-noisy", builtin_photo(io::builtin::photoemission_variation_noisy_toml), ""},
          {"sensor-disturbance-noisy", builtin_photo(io::builtin::photoemission_disturbance_noisy_toml), ""},
          {"sensor-disturbance-saturated", builtin_photo(io::builtin::photoemission_disturbance_saturated_toml), ""}};
}

std::string builtin_scenarios_text() {
  std::ostringstream r;
  r << "built-in scenarios (by name in STUDY.toml [scenarios] linear = [...] or photoemission = [...]):\n";
  for (bool photo : {false, true}) {
    r << (photo ? "\nphotoemission (the physical plant of the study's own sensor, emission config and capacitance):\n"
                : "\nlinear (the source paper's plant, seed eq. 31):\n");
    for (const ScenarioSource& s : builtin_scenarios(photo)) {
      const toml::table t = toml::parse(s.text, std::string_view(s.name));
      const double duration = t["simulation"]["duration_s"].value_or(0.0);
      std::string noise, controllers;
      for (const char* k : {"shot_noise_e_per_s_rtHz", "charge_noise_fC_rtHz", "voltage_noise_uV_rtHz"})
        if (t["environment"][k].value_or(0.0) > 0 || t["measurement"][k].value_or(0.0) > 0) noise = ", with noise";
      if (const auto* cs = t["controllers"].as_array())
        for (const auto& cn : *cs)
          if (const auto* ct = cn.as_table()) controllers += (controllers.empty() ? "" : " ") + std::string((*ct)["name"].value_or(""));
      char line[256];
      std::snprintf(line, sizeof line, "  %-30s %7.0f s%s; controllers %s\n", s.name.c_str(), duration, noise.c_str(), controllers.c_str());
      r << line;
    }
  }
  return r.str();
}

std::string sensor_emission_text() {
  // The paper's photoemission values (yields, work function, energies, biases, LED powers) on
  // the study's own sensor: its C_T and couplings come from its capacitance.json (tm_capacitance_pF
  // not pinned) and the TM follows the electrodes through them.
  toml::table t = toml::parse(std::string_view(io::builtin::emission_paper_toml), std::string_view("emission-paper.toml"));
  toml::table* el = t["electrodes"].as_table();
  if (!el) throw std::logic_error("the built-in emission config has no [electrodes]");
  el->erase("tm_capacitance_pF");
  el->insert_or_assign("tm_coupling", "capacitive");
  return "# The source paper's photoemission values (examples/emission-paper.toml) on this study's sensor: C_T and the\n"
         "# TM's couplings from its capacitance.json, the TM following the electrodes (tm_coupling = \"capacitive\").\n" +
         io::toml_text(t);
}

bool on_default_sensor(const StudyConfig& c) { return c.sensor_path.empty() && c.grs_text == io::grs_toml(default_grs_config()); }

StudyConfig default_study() {
  StudyConfig c;
  c.grs_text = io::grs_toml(default_grs_config());
  c.emission_text = sensor_emission_text();
  c.linear = builtin_scenarios(false);
  c.photo = builtin_scenarios(true);
  return c;
}

namespace {
/// [geometry]: the generator configuration or an imported sensor.
void read_geometry_table(const io::TomlReader& root, StudyConfig& c, const std::string& path) {
  const std::string base = fs::path(path).parent_path().string();
  auto rel = [&](const std::string& p) { return fs::path(p).is_relative() ? (fs::path(base) / p).string() : p; };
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
}

/// [trace]: photons, seed, threads.
void read_trace_table(const io::TomlReader& root, StudyConfig& c, const std::string& /*path*/) {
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
}

/// [capacitance]: the walk on spheres' target error.
void read_capacitance_table(const io::TomlReader& root, StudyConfig& c, const std::string& /*path*/) {
  if (auto cap = root.table("capacitance")) {
    c.capacitance_stderr = cap->number_or("target_stderr", c.capacitance_stderr);
    if (!(c.capacitance_stderr > 0 && c.capacitance_stderr <= 0.5)) throw cap->error("target_stderr", "must be in (0, 0.5]");
    cap->finish();
  }
}

/// [field]: the field transport beside the planar one.
void read_field_table(const io::TomlReader& root, StudyConfig& c, const std::string& /*path*/) {
  if (auto f = root.table("field")) {
    auto& fc = c.field;
    const std::string t = f->string_or("transport", "both");
    if (t != "both" && t != "planar") throw f->error("transport", "must be \"both\" (planar and field side by side) or \"planar\"");
    fc.transport = t == "both";
    const long long order = f->integer_or("order", fc.order);
    if (order != 1 && order != 2) throw f->error("order", "must be 1 or 2");
    fc.order = static_cast<int>(order);
    fc.max_edge_mm = f->number_or("max_edge_mm", 0.0);
    if (!(fc.max_edge_mm >= 0 && fc.max_edge_mm <= 1e6)) throw f->error("max_edge_mm", "must be in [0, 1e6] mm (0: half the smallest TM-housing gap)");
    fc.electrons = f->integer_or("electrons", fc.electrons);
    if (fc.electrons < 100 || fc.electrons > 1000000000LL) throw f->error("electrons", "must be in 100..1e9 per source");
    fc.vmin = f->number_or("vtm_min_V", fc.vmin);
    fc.vstep = f->number_or("vtm_step_V", fc.vstep);
    fc.vmax = f->number_or("vtm_max_V", fc.vmax);
    if (!(std::abs(fc.vmin) <= 100 && std::abs(fc.vmax) <= 100)) throw f->error_here("field: vtm_min_V and vtm_max_V must be within +-100 V");
    if (!(fc.vstep > 0) || !(fc.vmax > fc.vmin)) throw f->error_here("field: need vtm_step_V > 0 and vtm_max_V > vtm_min_V");
    const double n = std::floor((fc.vmax - fc.vmin) / fc.vstep + 1e-9) + 1;
    if (n < 2 || n > 1001) throw f->error_here("field: the V_TM grid must have 2..1001 points");
    f->finish();
  }
}

/// [systematics]: the perturbed traces (the moved ports built now).
void read_systematics_table(const io::TomlReader& root, StudyConfig& c, const std::string& path) {
  if (auto sy = root.table("systematics")) {
    c.systematics = io::read_systematics(*sy);
    if (c.systematics->port_position_mm >= 0 && !c.sensor_path.empty())
      throw sy->error("port_position_mm", "moving the ports needs the generator (geometry.config), not an imported geometry.sensor");
    if (c.systematics->port_position_mm >= 0) {  // the moved sensors are built now, before any stage runs
      try {
        (void)moved_port_sensors(io::read_grs_config(toml::parse(std::string_view(c.grs_text), std::string_view("grs.toml")), "grs.toml"), c.systematics->port_position_mm, path);
      } catch (const InputError& e) {
        throw sy->error("port_position_mm", e.what());
      } catch (const toml::parse_error& e) {
        throw sy->error("port_position_mm", std::string("the generator configuration does not parse: ") + std::string(e.description()));
      }
    }
  }
}

/// [emission]: the configuration, the biases and the V_TM grid.
void read_emission_table(const io::TomlReader& root, StudyConfig& c, const std::string& path) {
  const std::string base = fs::path(path).parent_path().string();
  auto rel = [&](const std::string& p) { return fs::path(p).is_relative() ? (fs::path(base) / p).string() : p; };
  if (auto e = root.table("emission")) {
    if (e->has("config")) {
      const std::string p = rel(e->string("config"));
      io::validate_emission_config_file(p);  // now, with the user's file positions
      c.emission_text = io::read_file(p);
      // Its yield tables are named against its folder; the study's copy names them absolutely.
      toml::table et = toml::parse(c.emission_text);
      auto fix = [&](toml::table* tab) {
        auto* v = tab ? tab->get_as<std::string>("yield_table") : nullptr;
        if (v && !fs::path(v->get()).is_absolute()) tab->insert_or_assign("yield_table", fs::absolute(fs::path(p).parent_path() / v->get()).lexically_normal().string());
      };
      if (auto* pe = et["photoemission"].as_table()) {
        // The study builds both plants itself: the planar one from this config, the field one
        // from the photoelectrons of its own trace ([field] transport = "both").
        if (const auto* t = pe->get_as<std::string>("transport"); t && t->get() == "field") {
          const auto& at = t->source().begin;
          throw InputError(p, static_cast<int>(at.line), static_cast<int>(at.column),
                           "photoemission.transport = \"field\": a study builds its field plant itself, from the photoelectrons of its own trace "
                           "and sweep points ([field] transport = \"both\", the default): remove transport, rates and field here");
        }
        fix(pe);
        if (auto* surf = (*pe)["surfaces"].as_table())
          for (auto& [name, t] : *surf) fix(t.as_table());
        c.emission_text = io::toml_text(et);
      }
      c.emission_path = p;
    }
    if (e->has("bias_V")) {
      c.biases = e->numbers("bias_V");
      if (c.biases.empty()) throw e->error("bias_V", "must not be empty");
      if (c.biases.size() > io::kMaxCurveBiases) throw e->error("bias_V", std::to_string(c.biases.size()) + " biases; at most 1000");
      for (double b : c.biases)
        if (!(std::abs(b) <= 1e4)) throw e->error("bias_V", "biases must be finite and within +-1e4 V");
    }
    c.vmin = e->number_or("vtm_min_V", c.vmin);
    c.vstep = e->number_or("vtm_step_V", c.vstep);
    c.vmax = e->number_or("vtm_max_V", c.vmax);
    if (!(c.vstep > 0) || c.vmax < c.vmin) throw e->error_here("emission: need vtm_step_V > 0 and vtm_max_V >= vtm_min_V");
    if (!(std::abs(c.vmin) <= 1e4 && std::abs(c.vmax) <= 1e4)) throw e->error_here("emission: vtm_min_V and vtm_max_V must be within +-1e4 V");
    if (static_cast<double>(c.biases.size()) * (std::floor((c.vmax - c.vmin) / c.vstep + 1e-9) + 1) > io::kMaxCurveRows)
      throw e->error_here("emission: bias_V x the V_TM grid is more than 5e6 curve points per source (fewer biases or a coarser vtm_step_V)");
    c.v0 = e->number_or("operating_point_V", 0.0);
    e->finish();
  }
}

/// [scenarios]: the scenario files and the duration / hold overrides.
void read_scenarios_table(const io::TomlReader& root, StudyConfig& c, const std::string& path) {
  const std::string base = fs::path(path).parent_path().string();
  auto rel = [&](const std::string& p) { return fs::path(p).is_relative() ? (fs::path(base) / p).string() : p; };
  if (auto s = root.table("scenarios")) {
    auto list = [&](const char* key, std::vector<ScenarioSource>& out) {
      if (!s->has(key)) return;
      out.clear();
      const std::vector<ScenarioSource> builtin = builtin_scenarios(std::string(key) == "photoemission");
      for (const std::string& f : s->strings(key)) {
        // A built-in scenario by its name (unless a file of that very name is there).
        const auto b = std::find_if(builtin.begin(), builtin.end(), [&](const ScenarioSource& x) { return x.name == f; });
        const std::string p = rel(f);
        if (b != builtin.end() && !fs::exists(p)) {
          out.push_back(*b);
          continue;
        }
        if (!fs::exists(p) && f.find('/') == std::string::npos && fs::path(f).extension() != ".toml")
          throw s->error(key, "'" + f + "' names neither a file nor a built-in " + key + " scenario (photocharge run --list-scenarios lists them)");
        const std::string stem = fs::path(p).stem().string();
        if (!is_plain_name(stem, "."))
          throw s->error(key, "scenario file '" + f + "': its name without .toml is 1-64 letters, digits, '_', '-', '+' or '.' (it names the scenario's folders, figures and report rows)");
        (void)io::read_scenario(p, false);  // every scenario is checked before the first stage runs
        out.push_back({stem, io::read_file(p), p});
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
}

/// [ensemble]: the noise realisations of the noisy scenarios.
void read_ensemble_table(const io::TomlReader& root, StudyConfig& c, const std::string& /*path*/) {
  if (auto e = root.table("ensemble")) {
    const long long n = e->integer("seeds");
    if (n < 1 || n > 100000) throw e->error("seeds", "must be in 1..100000");
    c.ensemble_seeds = static_cast<int>(n);
    e->finish();
  }
}

/// [sweeps] and its [[sweep]] blocks; returns the blocks (their positions name a bad point).
std::vector<io::TomlReader> read_sweep_tables(const io::TomlReader& root, StudyConfig& c, const std::string& path) {
  const std::string base = fs::path(path).parent_path().string();
  // [sweeps]: how the [[sweep]] blocks combine and what their points run (defaults of every block).
  long long sweep_photons = std::min<long long>(c.photons, 200000);
  std::string sweep_scenario = c.photo.empty() ? "" : c.photo.front().name;
  double sweep_duration = 0;
  std::optional<io::TomlReader> sweeps_table = root.table("sweeps");
  if (sweeps_table) {
    const auto& t = *sweeps_table;
    const std::string comb = t.string_or("combine", "grid");
    if (comb == "grid") c.sweep_combine = SweepCombine::grid;
    else if (comb == "zip") c.sweep_combine = SweepCombine::zip;
    else if (comb == "separate") c.sweep_combine = SweepCombine::separate;
    else throw t.error("combine", "must be grid, zip or separate");
    sweep_photons = t.integer_or("photons", sweep_photons);
    sweep_scenario = t.string_or("scenario", sweep_scenario);
    sweep_duration = t.number_or("duration_s", 0.0);
    c.sweep_requirement_mV = t.number_or("requirement_mV", c.sweep_requirement_mV);
    if (!(c.sweep_requirement_mV > 0 && c.sweep_requirement_mV <= 1e6)) throw t.error("requirement_mV", "must be in (0, 1e6] mV");
    t.finish();
  }
  const auto sweep_tables = root.tables("sweep");
  for (const auto& t : sweep_tables) {
    Sweep sw;
    sw.parameter = t.string("parameter");
    const std::string head = sw.head();
    if (sw.parameter.find('.') == std::string::npos || (head != "geometry" && head != "sensor" && head != "emission" && head != "scenario"))
      throw t.error("parameter", "must start with geometry., sensor., emission. or scenario.");
    if (head == "geometry" && !c.sensor_path.empty())
      throw t.error("parameter", "a geometry sweep needs the generator (geometry.config); an imported sensor is swept with sensor.* keys");
    for (const auto& o : c.sweeps)
      if (o.parameter == sw.parameter) throw t.error("parameter", "'" + sw.parameter + "' is swept twice");
    const toml::node* v = t.raw("values");
    if (!v || !v->as_array() || v->as_array()->empty()) throw t.error_here("sweep: 'values' must be a non-empty array");
    if (v->as_array()->size() > 1000) throw t.error("values", "at most 1000 values a sweep");
    for (const auto& e : *v->as_array()) {
      if (e.is_floating_point()) sw.values.push_back(std::make_unique<toml::value<double>>(e.as_floating_point()->get()));
      else if (e.is_integer()) sw.values.push_back(std::make_unique<toml::value<double>>(static_cast<double>(e.as_integer()->get())));
      else if (e.is_string()) {
        // A file named by a sensor.* value is relative to this STUDY.toml, as every path in it
        // (mesh.file always; optical_constants when it names a file rather than a built-in table).
        std::string text = e.as_string()->get();
        const std::string key = sw.parameter.substr(sw.parameter.rfind('.') + 1);
        if (head == "sensor" && !text.empty() && fs::path(text).is_relative() &&
            (key == "file" || (key == "optical_constants" && fs::exists(fs::path(base) / text))))
          text = fs::absolute(fs::path(base) / text).lexically_normal().string();
        sw.values.push_back(std::make_unique<toml::value<std::string>>(text));
      }
      else if (e.is_boolean()) sw.values.push_back(std::make_unique<toml::value<bool>>(e.as_boolean()->get()));
      else if (const toml::array* a = e.as_array()) {
        toml::array out;
        for (const auto& x : *a) {
          if (!x.is_number() || !std::isfinite(x.value<double>().value())) throw t.error("values", "a list value must hold finite numbers only");
          out.push_back(x.value<double>().value());
        }
        if (out.empty() || out.size() > 16) throw t.error("values", "a list value must hold 1..16 numbers");
        sw.values.push_back(std::make_unique<toml::array>(std::move(out)));
      } else {
        throw t.error("values", "values must be numbers, strings, booleans or lists of numbers");
      }
      if (e.is_floating_point() && !std::isfinite(e.as_floating_point()->get())) throw t.error("values", "values must be finite");
    }
    sw.photons = t.integer_or("photons", sweep_photons);
    if (sw.photons <= 0 || sw.photons > 1000000000000LL) throw t.error("photons", "must be in 1..1e12");
    sw.scenario = t.string_or("scenario", sweep_scenario);
    if (!sw.scenario.empty()) {
      bool found = false;
      for (const auto& p : c.photo) found |= p.name == sw.scenario;
      if (!found) throw t.error("scenario", "names no photoemission scenario of the study");
    }
    sw.duration_s = t.number_or("duration_s", sweep_duration);
    if (sw.duration_s < 0 || !std::isfinite(sw.duration_s)) throw t.error("duration_s", "must be >= 0");
    // Combined blocks run one pipeline per point: they must agree on what it runs.
    if (c.sweep_combine != SweepCombine::separate && !c.sweeps.empty()) {
      const Sweep& f = c.sweeps.front();
      if (sw.photons != f.photons) throw t.error("photons", "blocks combined as a grid or zip share photons: set it once in [sweeps]");
      if (sw.scenario != f.scenario) throw t.error("scenario", "blocks combined as a grid or zip share the scenario: set it once in [sweeps]");
      if (sw.duration_s != f.duration_s) throw t.error("duration_s", "blocks combined as a grid or zip share duration_s: set it once in [sweeps]");
      if (c.sweep_combine == SweepCombine::zip && sw.values.size() != f.values.size())
        throw t.error("values", "zip combines the blocks value by value: every block needs " + std::to_string(f.values.size()) + " values");
    }
    c.sweeps.push_back(std::move(sw));
    if (c.sweeps.size() > 100) throw t.error_here("at most 100 [[sweep]] blocks");
    t.finish();
  }
  if (sweeps_table && c.sweeps.empty()) throw sweeps_table->error_here("[sweeps] without any [[sweep]] block");
  if (c.sweep_combine == SweepCombine::grid) {
    double n = 1;
    for (const auto& sw : c.sweeps) n *= static_cast<double>(sw.values.size());
    if (n > 10000) throw InputError(path, 0, 0, "the sweep grid has " + std::to_string(static_cast<long long>(n)) + " points; at most 10000");
  }
  return sweep_tables;
}

}  // namespace

namespace {
/// Values that are not sweeps (an optimisation's bounds, [uncertainty] samples) checked as sweep
/// points would be, each block on its own: `blocks` stand in for the study's sweeps meanwhile.
void validate_values_as_sweeps(StudyConfig& c, std::vector<Sweep> blocks, const std::vector<const io::TomlReader*>& tables, const std::string& noun,
                               const char* key) {
  std::swap(blocks, c.sweeps);
  const SweepCombine combine = c.sweep_combine;
  c.sweep_combine = SweepCombine::separate;
  try {
    validate_sweep_points(c, tables, noun, key);
  } catch (...) {
    std::swap(blocks, c.sweeps);
    c.sweep_combine = combine;
    throw;
  }
  std::swap(blocks, c.sweeps);
  c.sweep_combine = combine;
}
}  // namespace

StudyConfig read_study(const std::string& path) {
  StudyConfig c = default_study();
  c.path = path;
  const toml::table doc = io::parse_toml_file(path);
  const io::TomlReader root(doc, path);
  read_geometry_table(root, c, path);
  read_trace_table(root, c, path);
  read_capacitance_table(root, c, path);
  read_systematics_table(root, c, path);
  read_emission_table(root, c, path);
  read_scenarios_table(root, c, path);
  read_ensemble_table(root, c, path);
  read_field_table(root, c, path);
  read_uncertainty_table(root, c);
  if (c.field.transport && (c.v0 < c.field.vmin || c.v0 > c.field.vmax))
    throw InputError(path, 0, 0, "[emission] operating_point_V " + g3(c.v0) + " V lies outside the field's V_TM grid [" + g3(c.field.vmin) + ", " +
                                     g3(c.field.vmax) + "] V (set [field] vtm_min_V / vtm_max_V, or transport = \"planar\")");
  const std::vector<io::TomlReader> sweep_tables = read_sweep_tables(root, c, path);
  const std::vector<io::TomlReader> optimize_tables = read_optimize_table(root, c);
  root.finish();
  std::vector<const io::TomlReader*> tables;
  for (const auto& t : sweep_tables) tables.push_back(&t);
  validate_sweep_points(c, tables);
  if (c.uncertainty && c.uncertainty->retrace()) {
    // Every sample's (and design point's) geometry and sensor values are checked as sweep points
    // would be, input by input, before anything runs.
    const Uncertainty& u = *c.uncertainty;
    std::vector<std::vector<double>> xs = uncertainty_samples(u);
    if (u.indices)
      for (auto& x : sensitivity_points(u)) xs.push_back(std::move(x));
    std::vector<Sweep> own;
    for (std::size_t i = 0; i < u.inputs.size(); ++i) {
      if (u.inputs[i].parameter.rfind("emission.", 0) == 0) continue;
      Sweep sw;
      sw.parameter = u.inputs[i].parameter;
      for (const auto& x : xs) sw.values.push_back(std::make_unique<toml::value<double>>(x[i]));
      own.push_back(std::move(sw));
    }
    const std::optional<io::TomlReader> ut = root.table("uncertainty");
    validate_values_as_sweeps(c, std::move(own), std::vector<const io::TomlReader*>(u.inputs.size(), &*ut), "[uncertainty] sample", "samples");
  }
  if (c.optimize) {
    // Each parameter's bounds and start, one at a time, are checked as sweep points would be:
    // the design they give must be valid (the values in between are checked as they are reached).
    std::vector<Sweep> own;
    for (const auto& p : c.optimize->parameters) {
      Sweep sw;
      sw.parameter = p.parameter;
      for (double v : {p.lower, p.upper, p.start}) sw.values.push_back(std::make_unique<toml::value<double>>(v));
      own.push_back(std::move(sw));
    }
    std::vector<const io::TomlReader*> ptables;
    for (const auto& t : optimize_tables) ptables.push_back(&t);
    validate_values_as_sweeps(c, std::move(own), ptables, "optimisation bound or start", "start");
  }
  return c;
}

/// The traced V_TM grid of [field]: vtm_min_V, vtm_min_V + vtm_step_V, ... up to vtm_max_V.
std::vector<double> field_grid(const StudyConfig::Field& f) {
  std::vector<double> v;
  const long long n = static_cast<long long>(std::floor((f.vmax - f.vmin) / f.vstep + 1e-9)) + 1;
  for (long long i = 0; i < n; ++i) v.push_back(std::round((f.vmin + static_cast<double>(i) * f.vstep) * 1e9) / 1e9);
  return v;
}

std::string value_text(const toml::node& v) {
  std::ostringstream o;
  if (auto d = v.as_floating_point()) o << d->get();
  else if (auto st = v.as_string()) o << st->get();
  else if (auto b = v.as_boolean()) o << (b->get() ? "true" : "false");
  else if (auto a = v.as_array()) {
    o << "[";
    for (std::size_t i = 0; i < a->size(); ++i) o << (i ? " " : "") << a->get(i)->value<double>().value();
    o << "]";
  }
  return o.str();
}

std::vector<SweepPoint> sweep_points(const StudyConfig& c) {
  std::vector<SweepPoint> pts;
  if (c.sweeps.empty()) return pts;
  auto point = [&](const Sweep& first) {
    SweepPoint p;
    p.photons = first.photons;
    p.scenario = first.scenario;
    p.duration_s = first.duration_s;
    return p;
  };
  if (c.sweep_combine == SweepCombine::separate) {
    for (const auto& sw : c.sweeps)
      for (const auto& v : sw.values) {
        SweepPoint p = point(sw);
        p.set.push_back({&sw, v.get()});
        pts.push_back(std::move(p));
      }
  } else if (c.sweep_combine == SweepCombine::zip) {
    for (std::size_t i = 0; i < c.sweeps.front().values.size(); ++i) {
      SweepPoint p = point(c.sweeps.front());
      for (const auto& sw : c.sweeps) p.set.push_back({&sw, sw.values[i].get()});
      pts.push_back(std::move(p));
    }
  } else {
    std::vector<std::size_t> idx(c.sweeps.size(), 0);
    while (true) {
      SweepPoint p = point(c.sweeps.front());
      for (std::size_t k = 0; k < c.sweeps.size(); ++k) p.set.push_back({&c.sweeps[k], c.sweeps[k].values[idx[k]].get()});
      pts.push_back(std::move(p));
      std::size_t k = c.sweeps.size();  // the last block fastest
      while (k > 0 && ++idx[k - 1] == c.sweeps[k - 1].values.size()) idx[--k] = 0;
      if (k == 0) break;
    }
  }
  return pts;
}

std::string edited_toml(const std::string& text, const SensorEdits& edits) {
  toml::table t = toml::parse(text);
  for (const auto& [path, v] : edits) io::set_toml_value(t, path, *v);
  return io::toml_text(t);
}

void apply_sweep_point(const StudyConfig& c, const SweepPoint& pt, std::string& grs, SensorEdits& sensor, std::string& em,
                       std::vector<ScenarioSource>& scen) {
  for (const auto& p : c.photo)
    if (p.name == pt.scenario) scen.push_back(p);
  SensorEdits g, e, s;
  for (const auto& [sw, v] : pt.set) {
    const std::string head = sw->head();
    if (head == "geometry") g.push_back({sw->rest(), v});
    else if (head == "sensor") sensor.push_back({sw->rest(), v});
    else if (head == "emission") e.push_back({sw->rest(), v});
    else s.push_back({sw->rest(), v});
  }
  if (!g.empty()) grs = edited_toml(grs, g);
  if (!e.empty()) em = edited_toml(em, e);
  if (!s.empty() && !scen.empty()) scen[0].text = edited_toml(scen[0].text, s);
}

namespace {
/// Every sweep point's configuration is checked before the study starts: a value that makes the
/// generator, the sensor, the emission config or the scenario invalid is reported against the
/// study file, at the block that sets it.
void validate_sweep_points(const StudyConfig& c, const std::vector<const io::TomlReader*>& tables, const std::string& noun, const char* key) {
  if (c.sweeps.empty()) return;
  const fs::path tmpdir = fs::temp_directory_path() / ("photocharge-sweep-check-" + std::to_string(::getpid()));
  io::register_temporary(tmpdir.string());
  std::error_code ec;
  fs::remove_all(tmpdir, ec);
  fs::create_directories(tmpdir, ec);
  const fs::path tmp = tmpdir / "check.toml";
  auto cleanup = [&] {
    std::error_code e2;
    fs::remove_all(tmpdir, e2);
    io::unregister_temporary(tmpdir.string());
  };
  auto block_of = [&](const SweepPoint& pt, const std::string& head) -> const io::TomlReader& {
    for (const auto& [sw, v] : pt.set)
      if (sw->head() == head) return *tables[static_cast<std::size_t>(sw - c.sweeps.data())];
    return *tables[static_cast<std::size_t>(pt.set.front().first - c.sweeps.data())];
  };
  auto describe = [](const SweepPoint& pt) {
    std::string d;
    for (const auto& [sw, v] : pt.set) d += (d.empty() ? "" : ", ") + sw->parameter + " = " + value_text(*v);
    return d;
  };
  try {
    // The sensor the sensor.* values edit: the user's file, or the generator's sensor.
    std::string sensor_text;
    bool any_sensor = false;
    for (const auto& sw : c.sweeps) any_sensor |= sw.head() == "sensor";
    if (any_sensor) {
      if (!c.sensor_path.empty()) {
        sensor_text = io::relocatable_sensor_text(c.sensor_path);
      } else {
        io::write_atomic(tmp.string(), c.grs_text);
        const SensorModel m = build_grs(io::read_grs_config(tmp.string()));
        io::write_atomic((tmpdir / "sensor.obj").string(), export_mesh_bytes(m, "obj", units::mm));
        sensor_text = io::sensor_toml(m, (tmpdir / "sensor.obj").string(), "mm");
      }
      for (std::size_t i = 0; i < c.sweeps.size(); ++i) {
        if (c.sweeps[i].head() != "sensor") continue;
        for (const auto& v : c.sweeps[i].values) {
          try {
            io::write_atomic(tmp.string(), edited_toml(sensor_text, {{c.sweeps[i].rest(), v.get()}}));
            const io::LoadedSensor ls = io::read_sensor(tmp.string());
            raytrace::TraceOptions o;
            raytrace::validate_for_trace(ls.model, o);
            io::forget_input(tmp.string());
          } catch (const InputError& e) {
            throw tables[i]->error(key, "the " + noun + " " + c.sweeps[i].parameter + " = " + value_text(*v) + " is invalid: " + e.what());
          }
        }
      }
    }
    // A point's scenario with the sweep's duration is checked as a scenario file would be (the
    // steps and rows it would need).
    for (std::size_t i = 0; i < c.sweeps.size(); ++i) {
      const Sweep& sw = c.sweeps[i];
      if (!(sw.duration_s > 0) || sw.scenario.empty()) continue;
      for (const auto& src : c.photo) {
        if (src.name != sw.scenario) continue;
        try {
          io::write_atomic(tmp.string(), scenario_text(src, c, "@absorption", "@emission", "@plant", sw.duration_s));
          (void)io::read_scenario(tmp.string(), false);
          io::forget_input(tmp.string());
        } catch (const InputError& e) {
          throw tables[i]->error("duration_s", "the sweep's scenario '" + sw.scenario + "' cannot run for " + value_text(toml::value<double>(sw.duration_s)) +
                                                   " s: " + e.what());
        }
      }
    }
    for (const SweepPoint& pt : sweep_points(c)) {
      std::string grs = c.grs_text, em = c.emission_text;
      SensorEdits sensor;
      std::vector<ScenarioSource> scen;
      std::string stage = "geometry";
      try {
        apply_sweep_point(c, pt, grs, sensor, em, scen);
        bool g = false, e = false, s = false;
        for (const auto& [sw, v] : pt.set) {
          g |= sw->head() == "geometry";
          e |= sw->head() == "emission";
          s |= sw->head() == "scenario";
        }
        if (g) {
          io::write_atomic(tmp.string(), grs);
          (void)io::read_grs_config(tmp.string());
          io::forget_input(tmp.string());
        }
        stage = "emission";
        if (e) {
          io::write_atomic(tmp.string(), em);
          io::validate_emission_config_file(tmp.string());
          io::forget_input(tmp.string());
        }
        stage = "scenario";
        if (s && !scen.empty()) {
          io::write_atomic(tmp.string(), scen[0].text);
          (void)io::read_scenario(tmp.string(), false);
          io::forget_input(tmp.string());
        }
      } catch (const InputError& e) {
        throw block_of(pt, stage).error(key, "the " + noun + " " + describe(pt) + " is invalid: " + e.what());
      }
    }
  } catch (...) {
    cleanup();
    throw;
  }
  cleanup();
}
}  // namespace

/// A user's scenario names files relative to its own folder; its copy in the results folder
/// names them by absolute path (placeholders, '@...', are the study's own files).
namespace {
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

}  // namespace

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
  text = replace_all(text, "@capacitance", "../capacitance.json");
  const double d = duration_override > 0 ? duration_override : c.duration_override_s;
  if (d <= 0 && c.hold_override_s <= 0 && c.ensemble_seeds <= 1) return text;
  toml::table t = toml::parse(text);
  // The study's [ensemble] goes to every scenario with noise that does not set its own.
  const bool noisy = t["environment"]["shot_noise_e_per_s_rtHz"].value_or(0.0) > 0 || t["measurement"]["charge_noise_fC_rtHz"].value_or(0.0) > 0 ||
                     t["measurement"]["voltage_noise_uV_rtHz"].value_or(0.0) > 0;
  if (c.ensemble_seeds > 1 && noisy && !t.contains("ensemble"))
    io::set_toml_value(t, "ensemble.seeds", toml::value<int64_t>(c.ensemble_seeds));
  if (d > 0) io::set_toml_value(t, "simulation.duration_s", toml::value<double>(d));
  if (c.hold_override_s > 0) io::set_toml_value(t, "reference.hold_s", toml::value<double>(c.hold_override_s));
  if (d > 0 && t["environment"]["stair_s"].is_number()) {
    // Keep the stairs' share of the run: six stairs over the run as in the paper.
    const auto* st = t["environment"]["charging_e_per_s"].as_array();
    if (st && st->size() > 1) io::set_toml_value(t, "environment.stair_s", toml::value<double>(d / static_cast<double>(st->size())));
  }
  return io::toml_text(t);
}


}  // namespace photocharge::study
