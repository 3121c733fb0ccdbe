// Study sweeps: every point through the pipeline (its own trace only when a geometry or sensor
// key changes), one row of sweep/sweep.csv each with one column per quantity.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <sstream>

#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/common/units.hpp"
#include "study_internal.hpp"

namespace photocharge::study {

namespace {

std::string num(double v) {
  if (!std::isfinite(v)) return "";
  char b[40];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}
std::string num(const json& v) { return v.is_number() ? num(v.get<double>()) : ""; }

/// Names in a CSV cell: quoted when they hold a comma or a quote.
std::string cell(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char ch : s) q += ch == '"' ? std::string("\"\"") : std::string(1, ch);
  return q + "\"";
}

std::string mode_name(const io::Plant& p, int i) { return i >= 0 ? p.modes[static_cast<std::size_t>(i)].source : std::string(); }
std::string mode_bias(const io::Plant& p, int i) { return i >= 0 ? num(p.modes[static_cast<std::size_t>(i)].bias_V) : std::string(); }

/// The chosen modes as (source, sign of the bias): what a sweep of the bias's size keeps.
std::string modes_kind(const io::Plant& p) {
  auto k = [&](int i) {
    if (i < 0) return std::string("none");
    const auto& m = p.modes[static_cast<std::size_t>(i)];
    return m.source + (m.bias_V > 0 ? "+" : m.bias_V < 0 ? "-" : "0");
  };
  return k(p.positive_mode) + "/" + k(p.negative_mode);
}
std::string modes_text(const io::Plant& p) {
  auto one = [&](int i) { return i < 0 ? std::string("none") : mode_name(p, i) + " at " + mode_bias(p, i) + " V"; };
  return "charging " + one(p.positive_mode) + ", discharging " + one(p.negative_mode);
}

/// A plant's columns, each name after `prefix` ("" for the planar plant, "field." for the field's):
/// the switching principle's modes, rho+-, k_p and every mode's equilibrium; with `errors`, each
/// rho and equilibrium's Monte Carlo error beside it.
void plant_columns(Row& r, const std::string& prefix, const io::Plant& p, const PipelineOut::FieldTransport* errors) {
  r.push_back({prefix + "charging_mode_source", mode_name(p, p.positive_mode)});
  r.push_back({prefix + "charging_mode_bias_V", mode_bias(p, p.positive_mode)});
  r.push_back({prefix + "discharging_mode_source", mode_name(p, p.negative_mode)});
  r.push_back({prefix + "discharging_mode_bias_V", mode_bias(p, p.negative_mode)});
  r.push_back({prefix + "rho_pos_mV_per_s", num(p.rho_pos_mV_per_s)});
  const bool disc = errors && errors->discretised;
  if (errors) r.push_back({prefix + "rho_pos_stderr_mV_per_s", p.positive_mode >= 0 ? num(errors->rho_pos_stderr_mV_per_s) : ""});
  if (disc) r.push_back({prefix + "rho_pos_discretisation_mV_per_s", p.positive_mode >= 0 ? num(errors->rho_pos_discretisation_mV_per_s) : ""});
  r.push_back({prefix + "rho_neg_mV_per_s", num(p.rho_neg_mV_per_s)});
  if (errors) r.push_back({prefix + "rho_neg_stderr_mV_per_s", p.negative_mode >= 0 ? num(errors->rho_neg_stderr_mV_per_s) : ""});
  if (disc) r.push_back({prefix + "rho_neg_discretisation_mV_per_s", p.negative_mode >= 0 ? num(errors->rho_neg_discretisation_mV_per_s) : ""});
  r.push_back({prefix + "k_p_per_s", num(p.k_p_per_s)});
  for (std::size_t i = 0; i < p.modes.size(); ++i) {
    const auto& m = p.modes[i];
    const std::string col = prefix + m.source + (m.bias_V > 0 ? ".eq_pos_bias" : m.bias_V < 0 ? ".eq_neg_bias" : ".eq_zero_bias");
    r.push_back({col + "_V", m.equilibrium_V ? num(*m.equilibrium_V) : ""});
    if (errors && i < errors->equilibrium_stderr_V.size()) r.push_back({col + "_stderr_V", m.equilibrium_V ? num(errors->equilibrium_stderr_V[i]) : ""});
    if (disc && i < errors->equilibrium_discretisation_V.size())
      r.push_back({col + "_discretisation_V", m.equilibrium_V ? num(errors->equilibrium_discretisation_V[i]) : ""});
  }
}

/// A closed loop's columns per controller, each name after `prefix`: its metrics, an ensemble's
/// statistics and whether it meets the requirement.
void closed_loop_columns(Row& r, const std::string& prefix, const std::map<std::string, json>& metrics, double requirement_mV) {
  for (const auto& [name, mj] : metrics)
    for (const auto& cm : mj["controllers"]) {
      const std::string n = prefix + cm["name"].get<std::string>() + ".";
      for (const char* key : {"steady_error_max_mV", "steady_error_rms_mV", "settling_time_s", "overshoot_percent", "saturated_fraction",
                              "diverged_at_s"})
        r.push_back({n + key, num(cm.value(key, json()))});
      // An ensemble (noisy scenario, [ensemble] seeds): its statistics beside the first realisation.
      if (mj.contains("ensemble"))
        for (const auto& ec : mj["ensemble"]["controllers"]) {
          if (ec["name"] != cm["name"]) continue;
          for (const char* key : {"steady_error_max_mV", "steady_error_rms_mV"})
            for (const char* stat : {"mean", "std", "q05", "q50", "q95"})
              r.push_back({n + key + "." + stat, num(ec["metrics"][key].value(stat, json()))});
        }
      r.push_back({n + "meets_requirement", meets_requirement(mj, cm, requirement_mV) ? "yes" : "no"});
    }
}

std::string closed_loop_state(const std::string& error, const std::map<std::string, json>& metrics) {
  return error.empty() ? (metrics.empty() ? "none" : "ok") : "failed: " + error;
}

}  // namespace

Row point_row(const StudyConfig& c, std::size_t k, const SweepPoint& pt, const PipelineOut& po) {
  Row r;
  r.push_back({"point", std::to_string(k)});
  for (const auto& sw : c.sweeps) {
    std::string v;
    for (const auto& [s, val] : pt.set)
      if (s == &sw) v = value_text(*val);
    r.push_back({sw.parameter, v});
  }
  r.push_back({"trace", po.traced ? "point" : "study"});
  r.push_back({"field", po.traced && !po.field_reused ? "point" : "study"});
  r.push_back({"photons_per_source", std::to_string(po.table.photons_per_source)});
  for (const auto& src : po.table.sources) {
    r.push_back({src.name + ".tm_absorbed", num(src.test_mass_absorbed)});
    r.push_back({src.name + ".tm_stderr", num(src.test_mass_stderr)});
    r.push_back({src.name + ".housing_absorbed", num(src.housing_absorbed)});
    r.push_back({src.name + ".housing_stderr", num(src.housing_stderr)});
    const GroupAbsorption* u = src.find_group("housing_unpaired");
    r.push_back({src.name + ".housing_unpaired", u ? num(u->absorbed) : ""});
  }
  r.push_back({"C_T_pF", num(po.capacitance_result.C_T_F / units::pF)});
  plant_columns(r, "", po.plant, nullptr);
  // The closed loop the point ran: its scenario, duration and the requirement it is read against.
  std::string duration;
  for (const auto& [name, mj] : po.metrics) duration = num(mj.value("duration_s", json()));
  r.push_back({"scenario", pt.scenario});
  r.push_back({"duration_s", duration});
  r.push_back({"requirement_mV", num(c.sweep_requirement_mV)});
  r.push_back({"closed_loop", closed_loop_state(po.scenario_error, po.metrics)});
  closed_loop_columns(r, "", po.metrics, c.sweep_requirement_mV);
  // The same point on the field plant (the photoelectrons of its own table through its field).
  if (!c.field.transport) return r;
  const auto& ft = po.field;
  r.push_back({"field_plant", ft.ran ? "ok" : "not run: " + (ft.not_run.empty() ? std::string("the study's field did not run") : ft.not_run)});
  if (!ft.ran) return r;
  r.push_back({"field.field", ft.field_reused ? "study" : "point"});
  r.push_back({"field.electrons", ft.electrons_reused ? "study" : "point"});
  plant_columns(r, "field.", ft.plant, &ft);
  r.push_back({"field.charging_tied_with", ft.charging_tied_modes});
  r.push_back({"field.discharging_tied_with", ft.discharging_tied_modes});
  r.push_back({"field.closed_loop", closed_loop_state(ft.scenario_error, ft.metrics)});
  closed_loop_columns(r, "field.", ft.metrics, c.sweep_requirement_mV);
  std::string differ;
  for (const auto& d : plant_verdicts_differ(po, c.sweep_requirement_mV, false)) differ += (differ.empty() ? "" : "; ") + d;
  r.push_back({"verdicts", differ.empty() ? "agree" : "differ: " + differ});
  return r;
}

/// Met when the steady maximum error (an ensemble's mean) is within the requirement and the loop
/// did not diverge.
bool meets_requirement(const json& mj, const json& cm, double requirement_mV) {
  json max_error = cm.value("steady_error_max_mV", json());
  if (mj.contains("ensemble"))
    for (const auto& ec : mj["ensemble"]["controllers"])
      if (ec["name"] == cm["name"]) max_error = ec["metrics"]["steady_error_max_mV"].value("mean", json());
  const bool diverged = cm.value("diverged_at_s", json()).is_number();
  return !diverged && max_error.is_number() && max_error.get<double>() <= requirement_mV;
}

std::vector<std::string> plant_verdicts_differ(const PipelineOut& po, double requirement_mV, bool scenario_names) {
  std::vector<std::string> why;
  if (!po.field.ran) return why;
  const io::Plant &p = po.plant, &f = po.field.plant;
  auto mode = [](const io::Plant& q, int i) { return q.modes[static_cast<std::size_t>(i)].source; };
  if ((p.negative_mode < 0) != (f.negative_mode < 0))
    why.push_back(std::string(p.negative_mode < 0 ? "the planar" : "the field") + " plant has no discharging mode");
  if ((p.positive_mode < 0) != (f.positive_mode < 0)) why.push_back(std::string(p.positive_mode < 0 ? "the planar" : "the field") + " plant has no charging mode");
  if (p.negative_mode >= 0 && f.negative_mode >= 0 && mode(p, p.negative_mode) != mode(f, f.negative_mode))
    why.push_back("discharging with " + mode(p, p.negative_mode) + " (planar) or " + mode(f, f.negative_mode) + " (field)");
  if (p.positive_mode >= 0 && f.positive_mode >= 0 && mode(p, p.positive_mode) != mode(f, f.positive_mode))
    why.push_back("charging with " + mode(p, p.positive_mode) + " (planar) or " + mode(f, f.positive_mode) + " (field)");
  for (const auto& [name, pm] : po.metrics) {
    if (!po.field.metrics.count(name)) continue;
    const json& fm = po.field.metrics.at(name);
    for (const auto& pc : pm["controllers"])
      for (const auto& fc : fm["controllers"]) {
        if (fc["name"] != pc["name"]) continue;
        const bool a = meets_requirement(pm, pc, requirement_mV), b = meets_requirement(fm, fc, requirement_mV);
        if (a != b)
          why.push_back((scenario_names ? name + " " : std::string()) + pc["name"].get<std::string>() + " meets the requirement on the " +
                        (a ? "planar" : "field") + " plant only");
      }
  }
  return why;
}

/// One point's result as the sweep assembles it (rank 0's own, or sent by another rank).
struct PointResult {
  Row row;
  bool traced = false;
  std::string scenario_error, modes_kind, modes_text;
};

namespace {
/// Every file under dir (relative path -> bytes), for a point computed on another rank.
json pack_folder(const fs::path& dir) {
  json files = json::object();
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    const std::string bytes = io::read_file(e.path().string(), io::kMaxMeshBytes);
    files[fs::relative(e.path(), dir).generic_string()] = json::binary(std::vector<std::uint8_t>(bytes.begin(), bytes.end()));
  }
  return files;
}
/// Rank 0: the points the other ranks ran (their rows into `results`, their files into
/// out/sweep/point_k), from the CBOR each rank sent.
void receive_points(const std::vector<std::string>& parts, const fs::path& out, std::vector<PointResult>& results) {
  for (std::size_t r = 1; r < parts.size(); ++r)
    for (const auto& p : json::from_cbor(parts[r])) {
      const std::size_t k = p["k"].get<std::size_t>();
      PointResult& pr = results[k];
      for (const auto& cv : p["row"]) pr.row.push_back({cv[0].get<std::string>(), cv[1].get<std::string>()});
      pr.traced = p["traced"];
      pr.scenario_error = p["error"];
      pr.modes_kind = p["modes_kind"];
      pr.modes_text = p["modes_text"];
      const fs::path dir = out / "sweep" / ("point_" + std::to_string(k));
      for (const auto& [rel, bytes] : p["files"].items()) {
        const fs::path f = dir / fs::path(rel);
        if (!io::path_within(f.string(), dir.string())) throw std::runtime_error("MPI: a sweep point sent a file outside its folder");
        io::make_directory(f.parent_path().string());
        const auto& b = bytes.get_binary();
        io::write_atomic(f.string(), std::string(b.begin(), b.end()));
      }
    }
}

/// The criteria a design is ranked by: per controller its steady max and rms errors (an
/// ensemble's means) and its settling time, the smaller the better.
void mark_best_points(std::vector<Row>& rows) {
  std::vector<std::string> criteria;
  auto is_criterion = [](const std::string& col) {
    for (const char* k : {".steady_error_max_mV", ".steady_error_rms_mV", ".settling_time_s"}) {
      const std::string key = k;
      if (col.size() > key.size() && col.compare(col.size() - key.size(), key.size(), key) == 0) return true;
    }
    return false;
  };
  for (const auto& r : rows)
    for (const auto& [col, v] : r)
      if (is_criterion(col) && std::find(criteria.begin(), criteria.end(), col) == criteria.end()) criteria.push_back(col);
  std::vector<std::string> best(rows.size());
  auto value = [](const Row& r, const std::string& col) {
    std::string v, diverged;
    const std::string ctrl = col.substr(0, col.rfind('.'));  // "pid", "field.pid"
    for (const auto& [k, x] : r) {
      if (k == col + ".mean" || (k == col && v.empty())) v = x;
      if (k == ctrl + ".diverged_at_s") diverged = x;
    }
    char* end = nullptr;
    const double d = std::strtod(v.c_str(), &end);
    return !v.empty() && *end == 0 && std::isfinite(d) && diverged.empty() ? d : std::numeric_limits<double>::quiet_NaN();
  };
  // Every point at the smallest value (ties all marked).
  for (const auto& col : criteria) {
    double lo = std::numeric_limits<double>::infinity();
    for (const Row& r : rows) lo = std::min(lo, value(r, col));
    if (!std::isfinite(lo)) continue;
    for (std::size_t k = 0; k < rows.size(); ++k)
      if (value(rows[k], col) == lo) best[k] += (best[k].empty() ? "" : ";") + col;
  }
  for (std::size_t k = 0; k < rows.size(); ++k) rows[k].push_back({"best_for", best[k]});
}

}  // namespace

std::string rows_csv(const std::vector<Row>& rows) {
  std::vector<std::string> cols;
  for (const auto& r : rows)
    for (const auto& [col, v] : r)
      if (std::find(cols.begin(), cols.end(), col) == cols.end()) cols.push_back(col);
  std::ostringstream s;
  for (std::size_t i = 0; i < cols.size(); ++i) s << (i ? "," : "") << cell(cols[i]);
  s << "\n";
  for (const auto& r : rows) {
    for (std::size_t i = 0; i < cols.size(); ++i) {
      std::string v;
      for (const auto& [col, val] : r)
        if (col == cols[i]) v = val;
      s << (i ? "," : "") << cell(v);
    }
    s << "\n";
  }
  return s.str();
}

PipelineOut run_point(const StudyConfig& c, const SweepPoint& pt, const fs::path& dir, const fs::path& shown, const PipelineOut* base, const fs::path& base_dir) {
  PipelineRequest rq;
  rq.grs_text = c.grs_text;
  rq.emission_text = c.emission_text;
  std::vector<ScenarioSource> scen;
  apply_sweep_point(c, pt, rq.grs_text, rq.sensor_edits, rq.emission_text, scen);
  for (const auto& x : scen) rq.scenarios.push_back(&x);
  rq.dir = dir;
  rq.display_dir = shown;
  rq.photons = pt.photons;
  rq.duration_override = pt.duration_s;
  rq.scenario_errors_are_results = true;
  if (base) {
    rq.reuse_dir = base_dir;
    if (!pt.retrace()) rq.reuse = base;
    else rq.field_from = base;  // a point that moves only sources or materials keeps the base's field
  }
  int no_step = 0, no_steps = 0;
  throw_if_stopped();
  return pipeline(c, rq, no_step, no_steps, true);
}

SweepOutcome run_sweeps(const StudyConfig& c, const PipelineOut& o, const fs::path& out, const fs::path& out_shown) {
  SweepOutcome res;
  const std::vector<SweepPoint> points = sweep_points(c);
  std::vector<PointResult> results(points.size());
  // Under mpirun, point k runs on rank k % ranks (every rank ran the study's own pipeline, so
  // each can reuse its trace); the other ranks send their points' files and rows to rank 0,
  // which writes them. A point is a function of the study and its values only: the rows are
  // the same as one process's.
  const std::size_t ranks = static_cast<std::size_t>(mpi::size()), me = static_cast<std::size_t>(mpi::rank());
  json sent = json::array();
  // The longest points first (their own trace), then those that reuse the study's: the j-th in
  // that order goes to rank j % ranks.
  std::vector<std::size_t> order(points.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return points[a].retrace() > points[b].retrace(); });
  for (std::size_t j = 0; j < order.size(); ++j) {
    if (j % ranks != me) continue;
    const std::size_t k = order[j];
    const SweepPoint& pt = points[k];
    const std::string point = "point_" + std::to_string(k);
    const fs::path dir = out / "sweep" / point;
    const PipelineOut po = run_point(c, pt, dir, out_shown / "sweep" / point, &o, out);
    PointResult& r = results[k];
    r.row = point_row(c, k, pt, po);
    r.traced = po.traced;
    r.scenario_error = po.scenario_error;
    r.modes_kind = modes_kind(po.plant);
    r.modes_text = modes_text(po.plant);
    if (me != 0) {
      json row = json::array();
      for (const auto& [col, v] : r.row) row.push_back({col, v});
      sent.push_back({{"k", k}, {"row", row}, {"traced", r.traced}, {"error", r.scenario_error}, {"modes_kind", r.modes_kind},
                      {"modes_text", r.modes_text}, {"files", pack_folder(dir)}});
    }
  }
  if (ranks > 1) {
    const std::vector<std::uint8_t> cbor = json::to_cbor(sent);
    const std::vector<std::string> parts = mpi::gather(std::string(cbor.begin(), cbor.end()));
    if (me != 0) return res;  // rank 0 writes and assembles
    receive_points(parts, out, results);
  }
  std::vector<Row> rows;
  std::size_t k = 0, changed = 0, failed = 0;
  std::string example;
  for (const PointResult& r : results) {
    res.traces += r.traced;
    if (!r.scenario_error.empty()) {
      ++failed;
      warn("sweep point " + std::to_string(k) + ": its closed loop did not run: " + r.scenario_error);
    }
    rows.push_back(r.row);
    // The switching principle picks the modes anew at every point: say where it chose others.
    if (r.modes_kind != modes_kind(o.plant)) {
      if (!changed++) example = "point " + std::to_string(k) + ": " + r.modes_text;
    }
    ++k;
  }
  if (changed) {
    const std::string base = modes_text(o.plant);
    res.notes.push_back("at " + std::to_string(changed) + " of " + std::to_string(k) +
                        " sweep points the planar plant's switching principle chose other modes (LED or sign of the bias) than the study's (" + base + ")" + " (first: " +
                        example + "); see charging_mode_* and discharging_mode_* in sweep.csv");
    warn(res.notes.back());
  }
  if (failed)
    res.notes.push_back("at " + std::to_string(failed) + " of " + std::to_string(k) +
                        " sweep points the closed loop could not run (see the closed_loop column of sweep.csv)");
  // The planar and the field plant, point by point: where their verdicts differ.
  std::size_t differ = 0;
  std::string listed;
  for (std::size_t j = 0; j < results.size(); ++j)
    for (const auto& [col, v] : results[j].row)
      if (col == "verdicts" && v.rfind("differ: ", 0) == 0 && ++differ <= 10)
        listed += (listed.empty() ? "" : "; ") + ("point " + std::to_string(j) + ": " + v.substr(8));
  if (differ) {
    res.notes.push_back("at " + std::to_string(differ) + " of " + std::to_string(k) + " sweep points the planar and the field plant's verdicts differ (" +
                        listed + (differ > 10 ? "; …" : "") + "); see the verdicts column of sweep.csv");
    warn(res.notes.back());
  }
  mark_best_points(rows);
  res.csv = rows_csv(rows);
  res.points = k;
  io::make_directory((out / "sweep").string());
  io::write_atomic((out / "sweep" / "sweep.csv").string(), res.csv);
  return res;
}

}  // namespace photocharge::study
