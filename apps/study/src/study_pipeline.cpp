// The study pipeline: geometry -> trace -> emission -> linearisation -> scenarios into a folder.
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

#include "photocharge/io/builtin_data.hpp"
#include "photocharge/operations/electrons.hpp"
#include "photocharge/products/markup.hpp"
#include "photocharge/products/view.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/products/absorption_map.hpp"
#include "photocharge/products/absorption_tables.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/field_io.hpp"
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

std::vector<SensorModel> moved_port_sensors(const GrsConfig& g0, double port_position_mm, const std::string& study_path) {
  std::vector<SensorModel> out;
  for (int k = 0; k < 4; ++k) {
    GrsConfig g = g0;
    const double d = (k % 2 ? -1 : 1) * port_position_mm * units::mm;
    for (auto& p : g.ports) (k < 2 ? p.rect.center_u_m : p.rect.center_v_m) += d;
    try {
      out.push_back(build_grs(g));
    } catch (const InputError& e) {
      throw InputError(study_path.empty() ? "the study" : study_path, 0, 0,
                       std::string("systematics port_position_mm ") + kPortDirections[k] + ": " + e.what());
    }
  }
  return out;
}

namespace {

/// The step counter and the quiet flag of the progress lines, shared by the stages.
struct Progress {
  int& step;
  int& nsteps;
  bool quiet;
  /// The next step's progress line; the stages that run side by side (the field and the planar
  /// scenarios) share the count.
  void line(const std::string& what, double s) const {
    if (quiet) return;
    static std::mutex mu;
    const std::lock_guard<std::mutex> lock(mu);
    progress(++step, nsteps, what, s);
  }
};

/// Generates (or reads) the sensor, applies a sweep point's sensor.* edits, checks the mesh and
/// pairs it.
void geometry_stage(PipelineOut& o, const StudyConfig& c, const std::string& grs_text, const SensorEdits& edits, const fs::path& dir,
                    const fs::path& display_dir, Progress pr) {
  Timer tg;
  if (c.sensor_path.empty()) {
    io::make_directory((dir / "sensor").string());
    io::write_atomic((dir / "sensor" / "grs.toml").string(), grs_text);
    const GrsConfig g = io::read_grs_config((dir / "sensor" / "grs.toml").string());
    const SensorModel m = build_grs(g);
    io::write_atomic((dir / "sensor" / "sensor.obj").string(), export_mesh_bytes(m, "obj", units::mm));
    std::string text = io::sensor_toml(m, "sensor.obj", "mm");
    if (!edits.empty()) text = edited_toml(text, edits);
    io::write_atomic((dir / "sensor" / "sensor.toml").string(), text);
    o.sensor = io::read_sensor((dir / "sensor" / "sensor.toml").string());
    o.sensor.path = (display_dir / "sensor" / "sensor.toml").string();  // where it will be once the study is in place
  } else if (!edits.empty()) {
    // The user's sensor with this point's edits, its files named by absolute paths.
    io::make_directory((dir / "sensor").string());
    io::write_atomic((dir / "sensor" / "sensor.toml").string(), edited_toml(io::relocatable_sensor_text(c.sensor_path), edits));
    o.sensor = io::read_sensor((dir / "sensor" / "sensor.toml").string());
    o.sensor.path = (display_dir / "sensor" / "sensor.toml").string();
  } else {
    o.sensor = io::read_sensor(c.sensor_path);
  }
  for (const auto& w : o.sensor.warnings) warn(w);
  o.pairing = checked_geometry(o.sensor).pairing;
  o.stages.push_back({"geometry", tg.s()});
  pr.line("geometry (" + std::to_string(o.sensor.model.triangles.size()) + " triangles, " +
                                           std::to_string(o.pairing.pairs.size()) + " pairs)", tg.s());

}

/// [electrons] site_photons of an emission config's text (its default where it has none; the
/// reader checks the value later).
long long site_photons_of(const std::string& emission_text) {
  try {
    const toml::table t = toml::parse(emission_text);
    if (const auto v = t["electrons"]["site_photons"].value<double>(); v && *v >= 0 && *v <= 1e12) return static_cast<long long>(*v);
  } catch (const toml::parse_error&) {
  }
  return emission::ElectronSettings{}.site_photons;
}

/// The study's [systematics]: the perturbed traces (the nominal's seed and options; a nominal at
/// [systematics] photons when those differ from the study's), and with port_position_mm the
/// generator's ports moved +-d along u and v in their walls (each a regenerated, re-paired sensor).
json systematics_of(PipelineOut& o, const StudyConfig& c, raytrace::TraceOptions to, const AbsorptionTable& table, const fs::path& dir) {
  const io::SystematicsSpec& spec = *c.systematics;
  to.hit_cells = nullptr;
  to.progress = nullptr;
  to.triangle_tallies = false;
  // Each perturbed trace is kept for the plants' systematics; with the field transport it records
  // the emission sites its photoelectrons are launched from, as the study's own trace does.
  const bool retrace = spec.photons > 0 && spec.photons != to.photons_per_source;
  if (retrace) to.photons_per_source = spec.photons;
  if (c.field.transport) {
    to.record_absorptions = true;
    const long long k = site_photons_of(c.emission_text);
    to.record_absorptions_photons = k > 0 && k < to.photons_per_source ? k : 0;
  }
  auto keep = [&](const std::string& name, const std::string& variant, double value, bool mesh_changed, const SensorModel& m, raytrace::TraceResult&& r) {
    o.perturbed.push_back({name, variant, value, mesh_changed, std::make_shared<raytrace::TraceResult>(std::move(r)), std::make_shared<const SensorModel>(m), std::string()});
  };
  AbsorptionTable nominal = table;
  if (retrace) {
    raytrace::TraceResult r = raytrace::trace(o.sensor.model, o.pairing, to);
    nominal = r.table;
    keep("nominal", "", 0, false, o.sensor.model, std::move(r));
  }
  std::vector<study::Perturbation> extra;
  std::map<std::string, std::string> moved_files;  // variant -> its sensor.toml
  if (spec.port_position_mm >= 0) {
    const GrsConfig g0 = io::read_grs_config((dir / "sensor" / "grs.toml").string());
    std::vector<SensorModel> moved = moved_port_sensors(g0, spec.port_position_mm, c.path);
    for (int k = 0; k < 4; ++k) {
      const double d = (k % 2 ? -1 : 1) * spec.port_position_mm * units::mm;
      study::Perturbation pt{"port_position_mm", kPortDirections[k], d / units::mm, {}, std::nullopt};
      // As the study's own sensor: written (systematics/<run>/sensor/) and read back, so that the
      // trace runs on the model its field and photoelectrons are built from.
      const fs::path sd = dir / "systematics" / systematics_run_folder(pt.name, pt.variant) / "sensor";
      io::make_directory(sd.string());
      const SensorModel& m = moved[static_cast<std::size_t>(k)];
      io::write_atomic((sd / "sensor.obj").string(), export_mesh_bytes(m, "obj", units::mm));
      io::write_atomic((sd / "sensor.toml").string(), io::sensor_toml(m, "sensor.obj", "mm"));
      pt.model = io::read_sensor((sd / "sensor.toml").string()).model;
      pt.pairing = compute_pairs(pt.model);
      moved_files[pt.variant] = (sd / "sensor.toml").string();
      extra.push_back(std::move(pt));
    }
  }
  return study::run_systematics(o.sensor.model, o.pairing, to, nominal, spec, std::move(extra),
                                [&](const study::Perturbation& p, raytrace::TraceResult&& r) {
                                  keep(p.name, p.variant, p.value, p.pairing.has_value(), p.model, std::move(r));
                                  if (p.pairing) o.perturbed.back().sensor_file = moved_files[p.variant];
                                });
}

/// The Monte Carlo trace: absorption.json (and with `full` the absorption map).
void trace_stage(PipelineOut& o, const StudyConfig& c, const fs::path& dir, long long photons, bool full, Progress pr) {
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
  const bool bar = !pr.quiet && ::isatty(2);
  if (bar)
    to.progress = [](double f) {
      const int k = static_cast<int>(f * 40);
      std::fprintf(stderr, "\r      trace [%-40s] %3d%%", std::string(static_cast<std::size_t>(k), '#').c_str(), static_cast<int>(f * 100));
      std::fflush(stderr);
    };
  // The study's own trace also tallies the illumination map (0.5 mm cells in the walls' planes).
  std::unique_ptr<study::MapLayout> layout;
  if (full) {
    layout = std::make_unique<study::MapLayout>(o.sensor.model, 0.5 * units::mm);
    if (layout->cell_count() <= 50000000) to.hit_cells = layout.get();
    else warn("no illumination map: the sensor would need " + std::to_string(layout->cell_count()) + " cells of 0.5 mm");
  }
  // Under mpirun the study's own trace (and its map) is shared by the ranks: the same table.
  raytrace::ChunkSplit split;
  if (full && mpi::size() > 1) {
    split = chunk_split_over_ranks(c.threads);
    to.split = &split;
  }
  // The field transport's emission sites: the absorptions of each source's first photons
  // ([electrons] site_photons of the study's emission config), kept for the electrons stage (one
  // process only: a trace split over ranks is rerun there).
  if (c.field.transport && (!full || mpi::size() == 1)) {
    to.record_absorptions = true;
    const long long k = site_photons_of(c.emission_text);
    to.record_absorptions_photons = k > 0 && k < photons ? k : 0;  // as the electrons stage asks for them
  }
  auto trp = std::make_shared<raytrace::TraceResult>(raytrace::trace(o.sensor.model, o.pairing, to));
  raytrace::TraceResult& tr = *trp;
  to.split = nullptr;  // the systematics' perturbed traces run on every rank as one process
  to.record_absorptions = false;
  if (bar) std::fprintf(stderr, "\r%60s\r", "");
  tr.table.version = photocharge::version;
  tr.table.sensor = o.sensor.path;
  tr.table.mesh_sha256 = o.sensor.mesh_sha256;
  tr.table.wall_time_s = tt.s();
  long long total = 0;
  for (const auto& s : tr.table.sources) total += s.photons;
  o.trace_photons_per_s = total / std::max(1e-9, tr.trace_time_s);
  json aj = io::absorption_json(tr.table, {{"rays", tr.rays}, {"photons_per_s", o.trace_photons_per_s}, {"photons_requested", photons}});
  o.stages.push_back({"trace", tt.s()});
  for (const auto& w : io::absorption_warnings(tr.table)) warn(w);
  pr.line("trace (" + std::to_string(photons) + " photons per source)", o.stages.back().seconds);
  if (full && c.systematics) {
    Timer ts;
    aj["systematics"] = o.systematics = systematics_of(o, c, to, tr.table, dir);
    o.stages.push_back({"systematics", ts.s()});
    pr.line("systematics (" + std::to_string(o.systematics["runs"].size()) + " perturbed traces)", ts.s());
  }
  io::require_finite(aj, o.sensor.path);
  io::write_atomic((dir / "absorption.json").string(), aj.dump(1) + "\n");
  if (full) {
    const AbsorptionTable written = io::read_absorption_json(aj, (dir / "absorption.json").string());
    io::write_atomic((dir / "absorption.csv").string(), study::absorption_csv(written));
    io::write_atomic((dir / "absorption.md").string(),
                     study::absorption_markdown(written) + (aj.contains("systematics") ? study::systematics_markdown(aj["systematics"]) : std::string()));
    if (aj.contains("systematics")) io::write_atomic((dir / "absorption.systematics.csv").string(), study::systematics_csv(aj["systematics"]));
  }
  if (full) io::write_atomic((dir / "absorption-map.ply").string(), study::absorption_map_ply(o.sensor.model, tr));
  if (full) o.view = study::view_data(o.sensor.model, tr);
  if (to.hit_cells) {
    study::MapData md = study::illumination_map(o.sensor.model, *layout, tr);
    md.meta["provenance"] = {{"version", photocharge::version}, {"absorption", "absorption.json"}, {"sensor", o.sensor.path},
                             {"mesh_sha256", o.sensor.mesh_sha256}, {"seed", c.seed}, {"photons_per_source", tr.table.photons_per_source}};
    io::require_finite(md.meta, o.sensor.path);
    write_map_files((dir / "map").string(), md);
  }
  o.table = tr.table;
  if (!tr.absorptions.empty()) o.recorded_trace = std::move(trp);
}

/// Whether two runs' sensors have one field: the same mesh (SHA-256), triangles and
/// triangle-to-surface map (the field does not depend on the sources or materials).
bool same_mesh(const io::LoadedSensor& a, const io::LoadedSensor& b) {
  return !a.mesh_sha256.empty() && a.mesh_sha256 == b.mesh_sha256 && a.model.triangles == b.model.triangles &&
         a.model.triangle_surface == b.model.triangle_surface && a.model.surfaces.size() == b.model.surfaces.size();
}

/// The TM's capacitances (capacitance.json): C_T and the couplings the emission model takes.
void capacitance_stage(PipelineOut& o, const StudyConfig& c, const fs::path& dir, bool full, const PipelineOut* field_from, Progress pr) {
  Timer tc;
  electrostatics::CapacitanceOptions opt;
  opt.seed = c.seed;
  opt.threads = c.threads;
  opt.target_rel_stderr = full ? c.capacitance_stderr : std::max(c.capacitance_stderr, 1e-2);
  opt.stop = &stop_flag();
  opt.gauss_mid_gap = true;  // docs/physics.md "The mid-gap surface"
  // The field depends on the mesh and on which surface each triangle belongs to, not on the
  // sources or materials: a point on the study's mesh (the same hash) keeps the study's solution.
  const bool same_field = field_from && same_mesh(field_from->sensor, o.sensor);
  if (same_field) {
    o.capacitance_result = field_from->capacitance_result;
    opt.target_rel_stderr = c.capacitance_stderr;
    o.field_reused = true;
  } else {
    try {
      o.capacitance_result = electrostatics::tm_capacitance(o.sensor.model, opt);
    } catch (const InputError& e) {
      throw InputError(o.sensor.path, 0, 0, e.what());
    }
  }
  const auto& r = o.capacitance_result;
  check_capacitance_result(r, o.sensor.path);
  // A reused solution was judged (and warned about) where it was computed.
  if (const std::string w = capacitance_target_warning(r, opt.target_rel_stderr); !w.empty() && !same_field) warn("capacitance: " + w);
  json prov = {{"version", photocharge::version},      {"sensor", o.sensor.path}, {"mesh_sha256", o.sensor.mesh_sha256},
               {"seed", opt.seed},                      {"target_rel_stderr", opt.target_rel_stderr},
               {"walks", r.walks},                      {"threads", r.threads},    {"wall_s", r.wall_s}};
  if (same_field) prov["field"] = "the study's solution (the same mesh, sha256)";
  const json j = io::capacitance_json(o.sensor.model, o.pairing, r, prov);
  io::require_finite(j, o.sensor.path);
  io::write_atomic((dir / "capacitance.json").string(), j.dump(1) + "\n");
  o.capacitance = io::sensor_capacitance(o.sensor.model, o.pairing, r);
  o.capacitance.path = "capacitance.json";
  o.capacitance.mesh_sha256 = o.sensor.mesh_sha256;
  if (r.outside_F > 3 * r.outside_stderr_F && r.outside_F > 1e-3 * r.C_T_F)
    warn("the TM couples " + std::to_string(100 * r.outside_F / r.C_T_F) + " % of C_T through openings to the outside: the housing does not enclose it");
  o.stages.push_back({"capacitance", tc.s()});
  if (!pr.quiet) {
    char what[96];
    std::snprintf(what, sizeof what, "capacitance (C_T %.4g +- %.2g pF)", r.C_T_F / units::pF, r.C_T_stderr_F / units::pF);
    pr.line(what, tc.s());
  }
}

/// Discharge curves, equilibria, switching curves and the linearisation (PLANT.json).
void emission_stage(PipelineOut& o, const StudyConfig& c, const std::string& emission_text, const fs::path& dir, Progress pr) {
  Timer te;
  std::string text = emission_text;
  if (c.emission_path.empty()) {
    // The built-in config powers the paper's two LEDs: here only those this sensor has.
    toml::table t = toml::parse(text, std::string_view("emission.toml"));
    if (auto* srcs = t["sources"].as_table()) {
      std::vector<std::string> gone;
      for (const auto& [name, v] : *srcs)
        if (!o.table.find_source(std::string(name.str()))) gone.emplace_back(name.str());
      for (const auto& n : gone) srcs->erase(n);
      if (!gone.empty()) text = "# The built-in emission config on this sensor's sources.\n" + io::toml_text(t);
    }
  }
  io::write_atomic((dir / "emission.toml").string(), text);
  emission::EmissionConfig ec;
  try {
    ec = io::read_emission_config((dir / "emission.toml").string(), o.table);
  } catch (const InputError& e) {
    // The run's copy is not where the user looks (nor, after a failure, anywhere): name theirs.
    if (e.file() != (dir / "emission.toml").string()) throw;
    const bool verbatim = !c.emission_path.empty() && io::read_file(c.emission_path) == text;
    throw InputError(c.emission_path.empty() ? (c.path.empty() ? "the built-in study" : c.path) : c.emission_path, verbatim ? e.line() : 0,
                     verbatim ? e.column() : 0, e.what());
  }
  if (auto w = io::apply_capacitance(ec, o.capacitance, c.emission_path.empty() ? "the built-in emission config" : c.emission_path)) warn(*w);
  const emission::PhotoemissionModel model(o.table, ec);
  std::vector<int> all_sources;
  for (int s = 0; s < model.source_count(); ++s) {
    const std::string& name = model.source_name(s);
    if (!ec.source_power_W.count(name)) {
      if (!c.emission_path.empty())
        throw InputError(c.emission_path, 0, 0, "source '" + name + "' of the sensor has no [sources." + name + "] power_nW");
      // The built-in config knows the paper's two LEDs only: the study must say how bright the others are.
      std::string known;
      for (const auto& [n, p] : ec.source_power_W) known += (known.empty() ? "" : ", ") + n;
      throw InputError(c.path.empty() ? "the built-in study" : c.path, 0, 0,
                       "the sensor's source '" + name + "' has no power: the built-in emission config gives power_nW to " + known +
                           " only; give [emission] config = \"EMISSION.toml\" with [sources." + name + "] power_nW");
    }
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
  o.plant = emission::summarize_actuator(model, ec, c.v0);
  const json pj = io::plant_json(o.plant, {{"version", photocharge::version}, {"absorption", "absorption.json"}, {"emission", "emission.toml"}});
  io::require_finite(pj, em_cause);
  io::write_atomic((dir / "plant.json").string(), pj.dump(1) + "\n");
  // The same actuator with the TM decoupled (seed eq. 12, the configured C_T) and with the TM
  // following the electrodes through the field solution's capacitances (and its C_T), beside
  // the configured one (which it is when the configuration says the same: not summarised twice).
  auto variant = [&](emission::TmCoupling mode, bool field_C_T, const char* file, const char* note) {
    emission::EmissionConfig v = ec;
    v.tm_coupling = mode;
    if (field_C_T) v.tm_capacitance_F.reset();
    const bool same = v.tm_coupling == ec.tm_coupling && v.tm_capacitance_F == ec.tm_capacitance_F;
    io::Plant p = same ? o.plant : emission::summarize_actuator(emission::PhotoemissionModel(o.table, v), v, c.v0);
    const json j = io::plant_json(p, {{"version", photocharge::version}, {"absorption", "absorption.json"},
                                      {"emission", "emission.toml"}, {"capacitance", "capacitance.json"}, {"note", note}});
    io::require_finite(j, em_cause);
    io::write_atomic((dir / file).string(), j.dump(1) + "\n");
    return p;
  };
  o.plant_decoupled = variant(emission::TmCoupling::none, false, "plant-decoupled.json",
                              "tm_coupling = none (seed eq. 12) with emission.toml's C_T, whatever emission.toml says of the coupling");
  o.plant_coupled = variant(emission::TmCoupling::capacitive, true, "plant-coupled.json",
                            "tm_coupling = capacitive and C_T from capacitance.json, whatever emission.toml says");
  o.stages.push_back({"emission", te.s()});
  pr.line("emission, equilibria, switching, linearisation", te.s());

}

/// The scenarios: their files written as the run's record, then simulated on the worker threads.
/// Where a scenario pass puts its files and which plant files its scenarios name: the study's
/// (scenarios/, sim/, emission.toml, plant.json) or the field transport's.
struct ScenarioFolders {
  std::string scenarios = "scenarios", sim = "sim", emission = "../emission.toml", plant = "../plant.json", label;
  /// Told each scenario's name once its files are written (from the worker that ran it).
  std::function<void(const std::string&)> written;
};

void scenario_stage(std::map<std::string, json>& out_metrics, std::vector<Stage>& stages, const StudyConfig& c, const fs::path& dir,
                    const std::vector<const ScenarioSource*>& scenarios, double duration_override, Progress pr, bool over_ranks, const fs::path& shown,
                    const ScenarioFolders& f = {}) {
  // Scenario files are written, then read and simulated on the study's worker threads, longest
  // (photoemission) first; each simulation is serial, so its numbers do not depend on the thread
  // count.
  io::make_directory((dir / f.scenarios).string());
  for (const ScenarioSource* s : scenarios)
    io::write_atomic((dir / f.scenarios / (s->name + ".toml")).string(), scenario_text(*s, c, "../absorption.json", f.emission, f.plant, duration_override));
  // Read on the worker threads (a photoemission plant builds its model and tabulates its modes:
  // 0.2-0.4 s; the scenarios that name the same plant files share them through the cache); the
  // failure of the first bad file in the list is the one reported, whatever the threads.
  const std::size_t threads = c.threads > 0 ? static_cast<std::size_t>(c.threads) : std::max(1u, std::thread::hardware_concurrency());
  std::vector<io::Scenario> parsed(scenarios.size());
  io::PlantCache plants;
  parallel_indices(scenarios.size(), static_cast<int>(threads), [&](std::size_t i) {
    parsed[i] = io::read_scenario((dir / f.scenarios / (scenarios[i]->name + ".toml")).string(), true, &plants);
  });
  std::vector<std::size_t> order(scenarios.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return (parsed[a].plant_model == "photoemission") > (parsed[b].plant_model == "photoemission"); });
  // Under mpirun (the study's own pass), the k-th longest scenario runs on rank k % ranks; the
  // others send their time series and metrics to rank 0, which writes them.
  const std::size_t ranks = over_ranks ? static_cast<std::size_t>(mpi::size()) : 1, me = over_ranks ? static_cast<std::size_t>(mpi::rank()) : 0;
  if (ranks > 1) {
    std::vector<std::size_t> mine;
    for (std::size_t k = me; k < order.size(); k += ranks) mine.push_back(order[k]);
    order = mine;
  }
  std::vector<json> metrics(scenarios.size());
  std::vector<std::string> series(scenarios.size());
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
        // One worker per scenario: its realisations (an [ensemble]) run one after the other here.
        const ScenarioRun run = run_scenario(sc, 1, &stop_flag());
        series[i] = io::timeseries_csv(run.first, sc.controllers);
        metrics[i] = run.metrics;
        // The scenario file as it will be once the study is in place (not the staging folder, nor
        // another rank's work folder).
        metrics[i]["provenance"]["scenario"] = (shown / f.scenarios / (s->name + ".toml")).string();
        if (me == 0) {
          const fs::path od = dir / f.sim / s->name;
          io::make_directory(od.string());
          io::write_atomic((od / "timeseries.csv").string(), series[i]);
          io::write_atomic((od / "metrics.json").string(), metrics[i].dump(1) + "\n");
          if (f.written) f.written(s->name);
        }
        seconds[i] = ts.s();
        pr.line("simulate " + s->name + " (" + (f.label.empty() ? sc.plant_model : f.label) + ")", seconds[i]);
      } catch (...) {
        const std::lock_guard<std::mutex> lock(mu);
        if (!failed.exchange(true)) error = std::current_exception();
      }
    }
  };
  const std::size_t nworkers = std::min(order.size(), threads);
  std::vector<std::thread> pool;
  for (std::size_t w = 1; w < nworkers; ++w) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  if (ranks > 1) {
    json part = json::array();
    for (std::size_t i : order) part.push_back({{"i", i}, {"metrics", metrics[i]}, {"series", series[i]}, {"s", seconds[i]}});
    const std::vector<std::string> parts = mpi::gather(part.dump());
    if (me != 0) return;  // rank 0 writes and reports
    for (std::size_t r = 1; r < parts.size(); ++r)
      for (const auto& e : json::parse(parts[r])) {
        const std::size_t i = e["i"].get<std::size_t>();
        metrics[i] = e["metrics"];
        seconds[i] = e["s"].get<double>();
        const fs::path od = dir / f.sim / scenarios[i]->name;
        io::make_directory(od.string());
        io::write_atomic((od / "timeseries.csv").string(), e["series"].get<std::string>());
        io::write_atomic((od / "metrics.json").string(), metrics[i].dump(1) + "\n");
        pr.line("simulate " + scenarios[i]->name + " (rank " + std::to_string(r) + ")", seconds[i]);
      }
  }
  for (std::size_t i = 0; i < scenarios.size(); ++i) {
    out_metrics[scenarios[i]->name] = metrics[i];
    stages.push_back({"simulate " + scenarios[i]->name + (f.label.empty() ? "" : " (" + f.label + ")"), seconds[i]});
  }
}

/// Where a pass's sensor.toml is: its own folder's when it generated or edited the sensor, the
/// base run's when it reused that one's, the user's file otherwise.
fs::path sensor_file_of(const StudyConfig& c, const PipelineRequest& rq) {
  const bool own = !rq.reuse && (c.sensor_path.empty() || !rq.sensor_edits.empty());
  if (own) return rq.dir / "sensor" / "sensor.toml";
  if (c.sensor_path.empty()) return rq.reuse_dir / "sensor" / "sensor.toml";
  return c.sensor_path;
}

/// The field of the pass's sensor (field/field.json, or its base run's where the mesh is the
/// same); returns the FIELD.json the electrons fly through. Throws what compute_field throws.
fs::path field_of(PipelineOut& o, const StudyConfig& c, const PipelineRequest& rq, const PipelineOut* base, Progress pr) {
  auto& ft = o.field;
  if (base && base->field.ran && same_mesh(base->sensor, o.sensor)) {
    ft.field = base->field.field;
    ft.field_shown = base->field.field_shown;
    ft.field_reused = true;
    return rq.reuse_dir / "field" / "field.json";
  }
  Timer tf;
  FieldRequest frq;
  frq.order = c.field.order;
  frq.max_edge_m = c.field.max_edge_mm * units::mm;
  frq.threads = c.threads;
  io::LoadedSensor ls = o.sensor;
  const FieldRun run = compute_field(ls, frq);
  io::make_directory((rq.dir / "field").string());
  // The record names the sensor's files as they will be once the study is in place.
  io::LoadedSensor shown_sensor = o.sensor;
  if (const std::string staged = rq.dir.string(); shown_sensor.mesh_path.rfind(staged, 0) == 0)
    shown_sensor.mesh_path = (rq.display_dir / fs::path(shown_sensor.mesh_path.substr(staged.size())).relative_path()).string();
  ft.field = write_field((rq.dir / "field" / "field").string(), shown_sensor, run);
  ft.field_shown = (rq.display_dir / "field" / "field.json").string();
  ft.field_s = tf.s();
  o.stages.push_back({"field", ft.field_s});
  if (!pr.quiet) {
    char what[96];
    std::snprintf(what, sizeof what, "field (P%d, %lld tetrahedra)", c.field.order, ft.field.value("mesh", json::object()).value("tetrahedra", 0LL));
    pr.line(what, ft.field_s);
  }
  return rq.dir / "field" / "field.json";
}

/// What a pass's traced rates depend on besides the absorption table and the field: the emission
/// settings (emission_fingerprint), the bias, the electrons' count, seed and estimator, the grid.
std::string rates_key(const emission::EmissionConfig& ec, const StudyConfig& c) {
  char b[160];
  std::snprintf(b, sizeof b, "|%.17g|%lld|%llu|%lld|%d|%lld|%.17g|%.17g|%.17g", ec.bias_V, c.field.electrons, c.seed, ec.electrons.site_photons,
                ec.electrons.planar_control ? 1 : 0, ec.electrons.electrons, c.field.vmin, c.field.vstep, c.field.vmax);
  return io::emission_fingerprint(ec) + b;
}

/// The photoelectrons of the pass's own table flown through `field_json` (electrons/), or its
/// base run's where table, field and rates_key are the same (copied). Throws InputError.
void electrons_of(PipelineOut& o, const StudyConfig& c, const PipelineRequest& rq, const PipelineOut* base, const fs::path& field_json, Progress pr) {
  auto& ft = o.field;
  const emission::EmissionConfig ec = io::read_emission_config((rq.dir / "emission.toml").string(), o.table);
  ft.rates_key = io::absorption_fingerprint(o.table) + "|" + io::field_fingerprint(field_json.string()) + "|" + rates_key(ec, c);
  if (base && base->field.ran && ft.field_reused && base->field.rates_key == ft.rates_key) {
    std::error_code ec;
    fs::copy(rq.reuse_dir / "electrons", rq.dir / "electrons", fs::copy_options::recursive | fs::copy_options::overwrite_existing, ec);
    if (ec) throw io::IoError((rq.dir / "electrons").string() + ": cannot copy the study's electrons/: " + ec.message());
    ft.electrons = base->field.electrons;
    ft.vtm_V = base->field.vtm_V;
    ft.mode_source = base->field.mode_source;
    ft.mode_bias_V = base->field.mode_bias_V;
    ft.rate_e_per_s = base->field.rate_e_per_s;
    ft.stderr_e_per_s = base->field.stderr_e_per_s;
    ft.discretisation_e_per_s = base->field.discretisation_e_per_s;
    ft.electrons_reused = true;
    return;
  }
  Timer te;
  ElectronsRequest erq;
  erq.absorption = (rq.dir / "absorption.json").string();
  erq.field = field_json.string();
  erq.config = (rq.dir / "emission.toml").string();
  erq.sensor = sensor_file_of(c, rq).string();
  erq.electrons = c.field.electrons;
  erq.seed = c.seed;  // every pass the same seed: the points share the electrons' random numbers
  erq.vtm_V = field_grid(c.field);
  erq.threads = c.threads;
  erq.trace = o.recorded_trace.get();
  ElectronsResult er = trace_electrons(erq);
  // The record names the pass's files as they will be once in place.
  auto& pv = er.summary["provenance"];
  pv["absorption"] = (rq.display_dir / "absorption.json").string();
  pv["field"] = ft.field_shown;
  pv["emission"] = (rq.display_dir / "emission.toml").string();
  pv["sensor"] = o.sensor.path;
  write_electrons((rq.dir / "electrons").string(), er, false);
  ft.electrons = er.summary;
  ft.vtm_V = er.vtm_V;
  for (const auto& m : er.modes) {
    ft.mode_source.push_back(m.name.substr(0, m.name.size() - 2));  // "<source> +"
    ft.mode_bias_V.push_back(m.bias_V);
  }
  ft.rate_e_per_s = er.rate_e_per_s;
  ft.stderr_e_per_s = er.stderr_e_per_s;
  if (er.summary["discretisation"].contains("coarse_mesh_file")) ft.discretisation_e_per_s = er.discretisation_e_per_s;
  ft.electrons_s = te.s();
  o.stages.push_back({"electrons", ft.electrons_s});
  if (!pr.quiet) {
    char what[96];
    std::snprintf(what, sizeof what, "electrons (%lld per source, %zu modes x %zu V_TM)", c.field.electrons, er.modes.size(), er.vtm_V.size());
    pr.line(what, ft.electrons_s);
  }
}

/// The field plant from the pass's traced rates (emission-field.toml: its emission config with
/// transport = "field"; emission-field/, plant-field.json), with its Monte Carlo errors.
void field_plant_of(PipelineOut& o, const StudyConfig& c, const fs::path& dir) {
  auto& ft = o.field;
  Timer tp;
  toml::table t = toml::parse(io::read_file((dir / "emission.toml").string()), std::string_view("emission.toml"));
  io::set_toml_value(t, "photoemission.transport", toml::value<std::string>("field"));
  io::set_toml_value(t, "photoemission.rates", toml::value<std::string>("electrons/rates.csv"));
  io::write_atomic((dir / "emission-field.toml").string(),
                   "# The emission config with the rates traced through the field (electrons/rates.csv).\n" + io::toml_text(t));
  emission::EmissionConfig ec = io::read_emission_config((dir / "emission-field.toml").string(), o.table);
  (void)io::apply_capacitance(ec, o.capacitance, "emission-field.toml");
  const emission::PhotoemissionModel model(o.table, ec);
  std::vector<int> all_sources;
  for (int s = 0; s < model.source_count(); ++s) all_sources.push_back(s);
  const io::Curves curves = io::discharge_curves(model, ec, all_sources, {-ec.bias_V, ec.bias_V}, c.field.vmin, c.field.vstep, c.field.vmax);
  ft.equilibria = {{"equilibria", curves.equilibria}};
  io::require_finite(ft.equilibria, "emission-field.toml");
  ft.plant = emission::summarize_actuator(model, ec, c.v0);
  // Each rate's batch-means error: rho's is e sigma_rate / C_T; an equilibrium's, to first
  // order, sigma_rate / |d rate / d V_TM| at the root.
  // The same from the rates' discretisation errors (the field's two resolutions).
  auto rate_error = [&](const emission::ActuatorMode& m, double v) {
    return model.rate_stderr_e_per_s(model.source_index(m.source), m.power_nW * units::nW, m.bias_V, v);
  };
  auto rate_discretisation = [&](const emission::ActuatorMode& m, double v) {
    return model.rate_discretisation_e_per_s(model.source_index(m.source), m.power_nW * units::nW, m.bias_V, v);
  };
  auto propagate = [&](const auto& error, std::vector<double>& equilibria, double& rho_pos, double& rho_neg) {
    equilibria.clear();
    for (const auto& m : ft.plant.modes) {
      double e = std::numeric_limits<double>::quiet_NaN();
      if (m.equilibrium_V) {
        const double slope = model.rate_slope_vtm(model.source_index(m.source), m.power_nW * units::nW, m.bias_V, *m.equilibrium_V);
        if (slope != 0) e = error(m, *m.equilibrium_V) / std::abs(slope);
      }
      equilibria.push_back(e);
    }
    auto rho = [&](int i) {
      return i < 0 ? 0.0 : units::elementary_charge_C * error(ft.plant.modes[static_cast<std::size_t>(i)], c.v0) / model.capacitance_F() / units::mV;
    };
    rho_pos = rho(ft.plant.positive_mode);
    rho_neg = rho(ft.plant.negative_mode);
  };
  propagate(rate_error, ft.equilibrium_stderr_V, ft.rho_pos_stderr_mV_per_s, ft.rho_neg_stderr_mV_per_s);
  // k_p, the mean of -A_TM over the chosen modes: its error from each mode's slope error.
  double kp_var = 0, kp_grid = 0;
  int kp_modes = 0;
  for (int i : {ft.plant.positive_mode, ft.plant.negative_mode}) {
    if (i < 0) continue;
    const auto& m = ft.plant.modes[static_cast<std::size_t>(i)];
    const double se = units::elementary_charge_C *
                      model.rate_slope_vtm_stderr(model.source_index(m.source), m.power_nW * units::nW, m.bias_V, c.v0) / model.capacitance_F();
    kp_var += se * se;
    kp_grid += units::elementary_charge_C *
               model.rate_slope_vtm_grid_error(model.source_index(m.source), m.power_nW * units::nW, m.bias_V, c.v0) / model.capacitance_F();
    ++kp_modes;
  }
  ft.k_p_stderr_per_s = kp_modes ? std::sqrt(kp_var) / kp_modes : 0.0;
  ft.k_p_grid_per_s = kp_modes ? kp_grid / kp_modes : 0.0;  // the same grid for both: added, not in quadrature
  ft.discretised = !ft.discretisation_e_per_s.empty();
  propagate(rate_discretisation, ft.equilibrium_discretisation_V, ft.rho_pos_discretisation_mV_per_s, ft.rho_neg_discretisation_mV_per_s);
  // A choice within 3 combined standard errors of another mode pushing the same way is a tie: a
  // sentence for the report and the tied modes' names for sweep.csv.
  auto tie = [&](int chosen, std::string& tied) {
    tied.clear();
    if (chosen < 0) return std::string();
    const auto& a = ft.plant.modes[static_cast<std::size_t>(chosen)];
    const double ea = rate_error(a, c.v0);
    std::string t;
    for (std::size_t j = 0; j < ft.plant.modes.size(); ++j) {
      const auto& b = ft.plant.modes[j];
      if (static_cast<int>(j) == chosen || (b.lin.rate_e_per_s > 0) != (a.lin.rate_e_per_s > 0) || b.lin.rate_e_per_s == 0) continue;
      const double eb = rate_error(b, c.v0);
      if (std::abs(a.lin.rate_e_per_s - b.lin.rate_e_per_s) <= 3 * std::hypot(ea, eb)) {
        t += (t.empty() ? "" : ", ") + b.source + " at " + g3(b.bias_V) + " V (" + pm(b.lin.rate_e_per_s, eb) + " e/s)";
        tied += (tied.empty() ? "" : ";") + b.source + " " + g3(b.bias_V) + " V";
      }
    }
    return t.empty() ? t : a.source + " at " + g3(a.bias_V) + " V (" + pm(a.lin.rate_e_per_s, ea) + " e/s) and " + t;
  };
  ft.charging_tie = tie(ft.plant.positive_mode, ft.charging_tied_modes);
  ft.discharging_tie = tie(ft.plant.negative_mode, ft.discharging_tied_modes);
  const json pj = io::plant_json(ft.plant, {{"version", photocharge::version}, {"absorption", "absorption.json"}, {"emission", "emission-field.toml"},
                                            {"rates", "electrons/rates.csv"}, {"field", "field/field.json"}});
  io::require_finite(pj, "emission-field.toml");
  io::make_directory((dir / "emission-field").string());
  io::write_atomic((dir / "emission-field" / "curves.csv").string(), curves.csv);
  io::write_atomic((dir / "emission-field" / "equilibria.json").string(), ft.equilibria.dump(1) + "\n");
  io::write_atomic((dir / "plant-field.json").string(), pj.dump(1) + "\n");
  o.stages.push_back({"emission (field)", tp.s()});
}

/// The field transport beside the planar one: the finite-element field of the pass's sensor
/// (field/; a sweep point on its base run's mesh reuses that one's), photoelectrons of its own
/// table flown through it (electrons/; reused where nothing they depend on changed), the plant
/// built from their rates (emission-field.toml, emission-field/, plant-field.json). A sensor whose
/// gap cannot be meshed or whose field plant cannot be built is a finding: the reason goes to the
/// report, the planar study goes on.
void field_stage(PipelineOut& o, const StudyConfig& c, const PipelineRequest& rq, const PipelineOut* base, Progress pr) {
  auto& ft = o.field;
  fs::path field_json;
  try {
    field_json = field_of(o, c, rq, base, pr);
  } catch (const Interrupted&) {
    throw;
  } catch (const std::exception& e) {
    ft.not_run = std::string("the finite-element field: ") + e.what();
    if (rq.full) warn("field transport not run: " + ft.not_run);
    return;
  }
  throw_if_stopped();
  try {
    electrons_of(o, c, rq, base, field_json, pr);
  } catch (const Interrupted&) {
    throw;
  } catch (const InputError& e) {
    ft.not_run = std::string("the photoelectrons: ") + e.what();
    if (rq.full) warn("field transport not run: " + ft.not_run);
    return;
  }
  try {
    field_plant_of(o, c, rq.dir);
  } catch (const InputError& e) {
    ft.not_run = std::string("the field plant: ") + e.what();
    if (rq.full) warn("field transport not run: " + ft.not_run);
    return;
  }
  ft.ran = true;
}

}  // namespace

PipelineOut pipeline(const StudyConfig& c, const PipelineRequest& rq, int& step, int& nsteps, bool quiet) {
  PipelineOut o;
  io::make_directory(rq.dir.string());
  const Progress pr{step, nsteps, quiet};
  if (rq.reuse) {
    // Only emission or scenario keys change: the study's sensor, trace and capacitance hold.
    o.sensor = rq.reuse->sensor;
    o.pairing = rq.reuse->pairing;
    o.table = rq.reuse->table;
    o.capacitance = rq.reuse->capacitance;
    o.capacitance_result = rq.reuse->capacitance_result;
    o.trace_photons_per_s = rq.reuse->trace_photons_per_s;
    for (const char* f : {"absorption.json", "capacitance.json"}) {
      std::error_code ec;
      fs::copy_file(rq.reuse_dir / f, rq.dir / f, fs::copy_options::overwrite_existing, ec);
      if (ec) throw io::IoError((rq.dir / f).string() + ": cannot copy the study's " + f + ": " + ec.message());
    }
  } else {
    geometry_stage(o, c, rq.grs_text, rq.sensor_edits, rq.dir, rq.display_dir, pr);
    trace_stage(o, c, rq.dir, rq.photons, rq.full, pr);
    o.traced = true;
    // A pass without a base run (the study, an optimisation's start) is the one whose capacitance
    // the others take: at the study's precision.
    capacitance_stage(o, c, rq.dir, rq.full || !rq.field_from, rq.field_from, pr);
  }
  emission_stage(o, c, rq.emission_text, rq.dir, pr);
  if (rq.after_emission) rq.after_emission();
  const bool field = rq.full && c.field.transport;
  if (!rq.scenario_errors_are_results) {
    // A sensor whose actuator lacks a charging or a discharging mode is a finding of the study,
    // not an error: its photoemission scenarios (which need both) are skipped and the report says why.
    std::vector<const ScenarioSource*> run;
    const std::string missing = missing_modes(o.plant);
    for (const ScenarioSource* s : rq.scenarios) {
      const bool photo = std::any_of(c.photo.begin(), c.photo.end(), [&](const ScenarioSource& p) { return &p == s || p.name == s->name; });
      if (photo && !missing.empty()) o.skipped_scenarios.push_back(s->name);
      else run.push_back(s);
    }
    if (!o.skipped_scenarios.empty()) {
      nsteps -= static_cast<int>(o.skipped_scenarios.size());  // the progress lines count the steps that run
      std::string names;
      for (const auto& n : o.skipped_scenarios) names += (names.empty() ? "" : ", ") + n;
      warn(std::string(field ? "this sensor's planar plant" : "this sensor's actuator") + " has " + missing + ": the closed loop cannot close on " +
           (field ? "it; skipped there (the field plant runs them where it has both modes): " : "its plant; skipped ") + names);
    }
    // The planar plant's scenarios need the emission stage only: they run beside the field stage,
    // on the core TetGen's meshing leaves free (under mpirun, where they are shared over the
    // ranks' collective calls, one after the other). Their stages are listed after the field's.
    std::vector<Stage> planar_stages;
    ScenarioFolders study_folders;
    study_folders.written = rq.after_scenario;  // the figures' python draws its closed loop meanwhile
    auto planar = [&] { scenario_stage(o.metrics, planar_stages, c, rq.dir, run, rq.duration_override, pr, rq.full, rq.display_dir, study_folders); };
    if (field && mpi::size() == 1) {
      std::exception_ptr planar_error;
      std::thread beside([&] {
        try {
          planar();
        } catch (...) {
          planar_error = std::current_exception();
        }
      });
      try {
        field_stage(o, c, rq, nullptr, pr);
      } catch (...) {
        const bool stopping = stop_flag().load();
        request_stop();  // the scenarios stop at their next step: the field's error is the run's
        beside.join();
        if (!stopping) clear_stop();
        throw;
      }
      beside.join();
      if (planar_error) std::rethrow_exception(planar_error);
    } else {
      if (field) field_stage(o, c, rq, nullptr, pr);
      planar();
    }
    o.recorded_trace.reset();
    o.stages.insert(o.stages.end(), planar_stages.begin(), planar_stages.end());
    if (rq.full && c.systematics) {
      o.plant_systematics = plant_systematics(o, c, rq.dir, rq.display_dir, sensor_file_of(c, rq).string(), rq.dir / "field" / "field.json",
                                              [&](const std::string& what, double s) { pr.line(what, s); });
      o.perturbed.clear();
    }
    // The photoemission scenarios on the field plant too, whenever it has both modes (whatever the
    // planar plant has): the field plant is the design basis, the planar one the seed's model.
    std::vector<const ScenarioSource*> field_run;
    const std::string field_missing = o.field.ran ? missing_modes(o.field.plant) : std::string();
    if (o.field.ran && field_missing.empty())
      for (const ScenarioSource* s : rq.scenarios)
        if (std::any_of(c.photo.begin(), c.photo.end(), [&](const ScenarioSource& p) { return p.name == s->name; })) field_run.push_back(s);
    if (!field_run.empty()) {
      ScenarioFolders field_folders{"scenarios-field", "sim-field", "../emission-field.toml", "../plant-field.json", "field plant", {}};
      if (rq.after_field_scenario) field_folders.written = rq.after_field_scenario;
      scenario_stage(o.field.metrics, o.stages, c, rq.dir, field_run, rq.duration_override, pr, rq.full, rq.display_dir, field_folders);
      for (const ScenarioSource* s : field_run) o.field.scenarios.push_back(s->name);
    } else if (o.field.ran) {
      o.field.closed_loop_note = !field_missing.empty() ? "the field plant's actuator has " + field_missing : "the study has no photoemission scenario";
    }
    if (field && field_run.empty()) nsteps -= static_cast<int>(c.photo.size());
    // After both plants' scenarios: a scenario run per sample stands beside their nominal runs.
    if (rq.full && c.uncertainty) o.uncertainty = plant_uncertainty(o, c, rq.dir, [&](const std::string& what, double s) { pr.line(what, s); });
    return o;
  }
  // A sweep point: the field transport too, on its base run's field and rates where they hold
  // (the same mesh; the same table, field and emission settings), and its closed loop on both plants.
  const PipelineOut* base = rq.reuse ? rq.reuse : rq.field_from;
  // Without a base run (an optimisation's start) the pass solves its own field.
  if (c.field.transport && (!base || base->field.ran || !same_mesh(base->sensor, o.sensor))) field_stage(o, c, rq, base, pr);
  o.recorded_trace.reset();
  try {
    scenario_stage(o.metrics, o.stages, c, rq.dir, rq.scenarios, rq.duration_override, pr, false, rq.display_dir);
  } catch (const InputError& e) {
    o.scenario_error = e.what();
    o.metrics.clear();
  }
  if (o.field.ran && !rq.scenarios.empty()) {
    try {
      scenario_stage(o.field.metrics, o.stages, c, rq.dir, rq.scenarios, rq.duration_override, pr, false, rq.display_dir,
                     {"scenarios-field", "sim-field", "../emission-field.toml", "../plant-field.json", "field plant", {}});
      for (const ScenarioSource* s : rq.scenarios) o.field.scenarios.push_back(s->name);
    } catch (const InputError& e) {
      o.field.scenario_error = e.what();
      o.field.metrics.clear();
    }
  }
  return o;
}


}  // namespace photocharge::study

