// `photocharge optimize`: derivative-free optimisation of a study's design ([optimize] in
// STUDY.toml). Every evaluation is a sweep point of the study at the optimiser's values (its own
// trace, at the study's seed: common random numbers, so neighbouring evaluations differ by the
// design and not by noise; the start's field reused wherever the mesh is the same), its objective
// and constraints read from that point's sweep.csv row.
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "photocharge/common/error.hpp"
#include "photocharge/exploration/optimize.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/products/markup.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/study/study.hpp"
#include "study_internal.hpp"

namespace photocharge::study {

namespace {

bool quantity_name_ok(const std::string& s) {
  if (s.empty() || s.size() > 200) return false;
  for (char ch : s)
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '.' || ch == '+' || ch == '-' || ch == '[' || ch == ']')) return false;
  return true;
}

std::string trim(const std::string& s) {
  const auto a = s.find_first_not_of(" \t");
  if (a == std::string::npos) return "";
  return s.substr(a, s.find_last_not_of(" \t") - a + 1);
}

TomlPlace place_of(const io::TomlReader& t, const char* key) {
  const InputError e = t.error(key, "");
  return {e.file(), e.line(), e.column()};
}

InputError error_at(const TomlPlace& p, const std::string& what) { return InputError(p.file, p.line, p.column, what); }

/// The objective: a quantity, or min(a, b, ...) / max(a, b, ...) of two or more.
void parse_objective(Optimize& op, const io::TomlReader& t) {
  const std::string s = trim(op.objective);
  std::string inner = s;
  for (const char* f : {"min", "max"}) {
    const std::string head = std::string(f) + "(";
    if (s.rfind(head, 0) == 0) {
      if (s.back() != ')') throw t.error("objective", "'" + s + "': a " + f + "(...) closes with ')'");
      op.combine = f;
      inner = s.substr(head.size(), s.size() - head.size() - 1);
    }
  }
  std::stringstream in(inner);
  std::string term;
  while (std::getline(in, term, ',')) {
    term = trim(term);
    if (!quantity_name_ok(term))
      throw t.error("objective", "'" + term + "' is not a quantity name (a column of sweep.csv: letters, digits, '_', '.', '+', '-', '[', ']')");
    op.terms.push_back(term);
  }
  if (op.terms.empty()) throw t.error("objective", "names no quantity");
  if (op.combine.empty() && op.terms.size() > 1) throw t.error("objective", "several quantities need min(...) or max(...)");
  if (!op.combine.empty() && op.terms.size() < 2) throw t.error("objective", op.combine + "(...) needs two or more quantities");
  if (op.terms.size() > 16) throw t.error("objective", "at most 16 quantities");
}

}  // namespace

std::vector<io::TomlReader> read_optimize_table(const io::TomlReader& root, StudyConfig& c) {
  std::vector<io::TomlReader> tables;
  const auto ot = root.table("optimize");
  if (!ot) return tables;
  const io::TomlReader& t = *ot;
  Optimize op;
  const std::string goal = t.string_or("goal", "maximise");
  if (goal == "maximise" || goal == "maximize") op.maximise = true;
  else if (goal == "minimise" || goal == "minimize") op.maximise = false;
  else throw t.error("goal", "must be \"maximise\" or \"minimise\"");
  op.objective = t.string("objective");
  op.objective_place = place_of(t, "objective");
  parse_objective(op, t);
  const long long me = t.integer_or("max_evaluations", op.max_evaluations);
  if (me < 1 || me > 10000) throw t.error("max_evaluations", "must be in [1, 10000]");
  op.max_evaluations = static_cast<int>(me);
  op.initial_step = t.number_or("initial_step", op.initial_step);
  if (!(op.initial_step > 0 && op.initial_step <= 1)) throw t.error("initial_step", "must be in (0, 1] (a fraction of each parameter's range)");
  op.objective_tolerance = t.number_or("objective_tolerance", 0.0);
  if (!(op.objective_tolerance >= 0)) throw t.error("objective_tolerance", "must be >= 0 (0: not used)");
  op.photons = t.integer_or("photons", std::min<long long>(c.photons, 200000));
  if (op.photons <= 0 || op.photons > 1000000000000LL) throw t.error("photons", "must be in 1..1e12");
  op.scenario = t.string_or("scenario", "");
  if (!op.scenario.empty()) {
    std::string names;
    bool known = false;
    for (const auto& p : c.photo) {
      known |= p.name == op.scenario;
      names += (names.empty() ? "" : ", ") + p.name;
    }
    if (!known) throw t.error("scenario", "is not one of the study's photoemission scenarios (" + (names.empty() ? std::string("it has none") : names) + ")");
  }
  op.duration_s = t.number_or("duration_s", 0.0);
  if (!(op.duration_s >= 0) || op.duration_s > 1e9) throw t.error("duration_s", "must be in [0, 1e9] s (0: the scenario's own)");
  if (op.duration_s > 0 && op.scenario.empty()) throw t.error("duration_s", "sets the scenario's duration: name a scenario too");
  for (const auto& pt : t.tables("parameter")) {
    OptimizeParameter p;
    p.parameter = pt.string("parameter");
    const std::string head = p.parameter.substr(0, p.parameter.find('.'));
    if (p.parameter.find('.') == std::string::npos || p.parameter.back() == '.' ||
        (head != "geometry" && head != "sensor" && head != "emission" && head != "scenario"))
      throw pt.error("parameter", "must start with geometry., sensor., emission. or scenario. (as a sweep names it)");
    if (head == "geometry" && !c.sensor_path.empty())
      throw pt.error("parameter", "a geometry parameter needs the generator (geometry.config); an imported sensor takes sensor.* keys");
    if (head == "scenario" && op.scenario.empty()) throw pt.error("parameter", "a scenario.* parameter needs [optimize] scenario");
    for (const auto& o : op.parameters)
      if (o.parameter == p.parameter) throw pt.error("parameter", "'" + p.parameter + "' is optimised twice");
    p.lower = pt.number("min");
    p.upper = pt.number("max");
    if (!(p.lower < p.upper)) throw pt.error("max", "must be above min");
    p.start = pt.number_or("start", 0.5 * (p.lower + p.upper));
    if (p.start < p.lower || p.start > p.upper) throw pt.error("start", "must lie in [min, max]");
    p.tolerance = pt.number_or("tolerance", 1e-3 * (p.upper - p.lower));
    if (!(p.tolerance > 0 && p.tolerance <= p.upper - p.lower)) throw pt.error("tolerance", "must be in (0, max - min] (the parameter's own units)");
    pt.finish();
    op.parameters.push_back(p);
    tables.push_back(pt);
    if (op.parameters.size() > 16) throw pt.error_here("at most 16 [[optimize.parameter]] tables");
  }
  if (op.parameters.empty()) throw t.error_here("[optimize] needs at least one [[optimize.parameter]] (parameter, min, max)");
  for (const auto& ct : t.tables("constraint")) {
    OptimizeConstraint k;
    k.quantity = trim(ct.string("quantity"));
    if (!quantity_name_ok(k.quantity)) throw ct.error("quantity", "is not a quantity name (a column of sweep.csv)");
    k.place = place_of(ct, "quantity");
    k.min = ct.opt_number("min");
    k.max = ct.opt_number("max");
    if (!k.min && !k.max) throw ct.error_here("a constraint needs min, max or both");
    if (k.min && k.max && !(*k.min < *k.max)) throw ct.error("max", "must be above min");
    ct.finish();
    op.constraints.push_back(k);
    if (op.constraints.size() > 16) throw ct.error_here("at most 16 [[optimize.constraint]] tables");
  }
  op.robust = t.string_or("robust", "none");
  if (op.robust != "none" && op.robust != "worst" && op.robust != "quantile") throw t.error("robust", "must be \"none\", \"worst\" or \"quantile\"");
  if (t.has("robust_quantile") && op.robust != "quantile") throw t.error("robust_quantile", "sets robust = \"quantile\"'s share: set robust = \"quantile\" too");
  op.robust_quantile = t.number_or("robust_quantile", op.robust_quantile);
  if (!(op.robust_quantile > 0 && op.robust_quantile < 0.5)) throw t.error("robust_quantile", "must be in (0, 0.5) (the share of samples allowed to do worse)");
  if (op.robust != "none") {
    if (!c.uncertainty) throw t.error("robust", "takes the objective over the study's [uncertainty] samples: the study has no [uncertainty] table");
    for (const auto& q : op.terms)
      if (q != "rho_pos_mV_per_s" && q != "rho_neg_mV_per_s" && q != "field.rho_pos_mV_per_s" && q != "field.rho_neg_mV_per_s")
        throw t.error("objective", "a robust objective combines rho_pos_mV_per_s, rho_neg_mV_per_s and their field. twins (what [uncertainty] propagates), not '" + q + "'");
  }
  const std::string fallback = op.constraints.empty() && op.parameters.size() >= 2 ? "bobyqa" : "cobyla";
  op.algorithm = t.string_or("algorithm", fallback);
  if (op.algorithm != "bobyqa" && op.algorithm != "cobyla") throw t.error("algorithm", "must be \"bobyqa\" or \"cobyla\"");
  if (op.algorithm == "bobyqa" && !op.constraints.empty()) throw t.error("algorithm", "BOBYQA takes bounds only: constraints need \"cobyla\"");
  if (op.algorithm == "bobyqa" && op.parameters.size() < 2) throw t.error("algorithm", "BOBYQA needs two or more parameters: one needs \"cobyla\"");
  t.finish();
  c.optimize = std::move(op);
  return tables;
}

namespace {

/// A row's value of a column: nullopt where the row has it empty (no such mode, no closed loop),
/// an InputError at `place` where no row can have it.
std::optional<double> row_value(const Row& row, const std::string& col, const TomlPlace& place, const char* role) {
  for (const auto& [k, v] : row) {
    if (k != col) continue;
    if (v.empty()) return std::nullopt;
    char* end = nullptr;
    const double d = std::strtod(v.c_str(), &end);
    if (*end != 0 || !std::isfinite(d)) throw error_at(place, std::string(role) + " '" + col + "' is not a number (it reads '" + v + "'): name a numeric column of sweep.csv");
    return d;
  }
  std::string cols;
  int n = 0;
  for (const auto& [k, v] : row) {
    char* end = nullptr;
    if (v.empty() || (std::strtod(v.c_str(), &end), *end != 0)) continue;
    if (n++ < 12) cols += (cols.empty() ? "" : ", ") + k;
  }
  throw error_at(place, std::string(role) + " '" + col + "' is no column of an evaluation's sweep.csv row (numeric columns: " + cols + (n > 12 ? ", ..." : "") + ")");
}

/// The column holding a quantity's Monte Carlo error (`kind` "stderr") or its discretisation
/// error through the field's two resolutions ("discretisation"), where the row has one.
std::string error_column(const Row& row, const std::string& col, const std::string& kind = "stderr") {
  std::vector<std::string> cand;
  auto replace_end = [&](const std::string& from, const std::string& to) {
    if (col.size() > from.size() && col.compare(col.size() - from.size(), from.size(), from) == 0) cand.push_back(col.substr(0, col.size() - from.size()) + to);
  };
  if (kind == "stderr") {
    replace_end(".tm_absorbed", ".tm_stderr");
    replace_end(".housing_absorbed", ".housing_stderr");
  }
  replace_end("_mV_per_s", "_" + kind + "_mV_per_s");
  replace_end("_bias_V", "_bias_" + kind + "_V");
  for (const auto& k : cand)
    for (const auto& [name, v] : row)
      if (name == k && !v.empty()) return k;
  return "";
}

struct Evaluated {
  std::vector<double> x;
  Row row;
  double objective = 0, objective_stderr = std::nan(""), objective_discretisation = std::nan("");
  /// A robust objective: the nominal design's value, its Monte Carlo and discretisation errors.
  double nominal = std::nan(""), nominal_stderr = std::nan(""), nominal_discretisation = std::nan("");
  std::vector<double> constraint;  ///< g <= 0 when met (scaled by the bound's magnitude)
  std::vector<std::optional<double>> constraint_value;
  bool feasible = true;
  double seconds = 0;
};

std::string number_text(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

/// The convergence figure: the objective of every evaluation with the best feasible so far, and
/// each parameter's value.
void write_history(const fs::path& out, const Optimize& op, const std::vector<Evaluated>& evals, std::vector<Row>& rows) {
  double best = std::nan("");
  for (std::size_t k = 0; k < evals.size(); ++k) {
    const Evaluated& e = evals[k];
    if (e.feasible && (std::isnan(best) || (op.maximise ? e.objective > best : e.objective < best))) best = e.objective;
    Row r;
    r.push_back({"evaluation", std::to_string(k)});
    for (std::size_t i = 0; i < op.parameters.size(); ++i) r.push_back({op.parameters[i].parameter, number_text(e.x[i])});
    r.push_back({"objective", number_text(e.objective)});
    r.push_back({"objective_stderr", std::isnan(e.objective_stderr) ? "" : number_text(e.objective_stderr)});
    r.push_back({"objective_discretisation", std::isnan(e.objective_discretisation) ? "" : number_text(e.objective_discretisation)});
    if (op.robust != "none") {
      r.push_back({"nominal_objective", number_text(e.nominal)});
      r.push_back({"nominal_objective_stderr", std::isnan(e.nominal_stderr) ? "" : number_text(e.nominal_stderr)});
    }
    for (std::size_t j = 0; j < op.constraints.size(); ++j)
      r.push_back({"constraint_" + std::to_string(j) + "_value", e.constraint_value[j] ? number_text(*e.constraint_value[j]) : ""});
    r.push_back({"feasible", e.feasible ? "yes" : "no"});
    r.push_back({"best_objective", std::isnan(best) ? "" : number_text(best)});
    r.push_back({"wall_s", number_text(e.seconds)});
    for (const auto& cv : e.row)
      if (cv.first != "point" && std::none_of(op.parameters.begin(), op.parameters.end(), [&](const OptimizeParameter& p) { return p.parameter == cv.first; }))
        r.push_back(cv);
    rows.push_back(std::move(r));
  }
  io::write_atomic((out / "history.csv").string(), rows_csv(rows));
}

std::string value_pm(double v, double e, double mesh = std::nan("")) {
  return (std::isnan(e) ? g3(v) : products::pm(v, e)) + (std::isnan(mesh) ? std::string() : " (mesh ± " + g3(mesh) + ")");
}
std::string value_pm(const Evaluated& e) { return value_pm(e.objective, e.objective_stderr, e.objective_discretisation); }

}  // namespace

int run_optimize(const std::string& study_path, const std::string& out_arg, int threads_override, Figures which) {
  Timer total;
  const std::size_t warnings_mark = warning_count();
  if (mpi::size() > 1)
    throw InputError("optimize: BOBYQA and COBYLA evaluate one design after another; run it as one process (each evaluation's trace uses the threads)");
  if (study_path.empty()) throw InputError("optimize: name a STUDY.toml with an [optimize] table");
  if (out_arg.empty()) throw InputError("--out: the results folder is empty; name a folder");
  const fs::path out_shown(out_arg);
  {
    std::error_code ec;
    const fs::path parent = fs::absolute(out_shown, ec).parent_path();
    if (!ec && fs::is_directory(parent, ec)) io::remove_stale_staging(parent.string());
  }
  StudyConfig c = read_study(study_path);
  if (!c.optimize) throw InputError(study_path, 0, 0, "has no [optimize] table: name the objective and the [[optimize.parameter]] to search");
  if (threads_override != 0) c.threads = cap_threads(threads_override, "--threads");
  else c.threads = cap_threads(c.threads, "trace.threads");
  if (!c.sensor_path.empty()) io::check_input_file(c.sensor_path);
  const Optimize op = *c.optimize;
  const std::size_t study_sweeps = c.sweeps.size();
  // The evaluations are sweep points of the optimised parameters (the study's own sweeps,
  // systematics and uncertainty are `run`'s).
  c.sweeps.clear();
  for (const auto& p : op.parameters) {
    Sweep sw;
    sw.parameter = p.parameter;
    sw.photons = op.photons;
    sw.scenario = op.scenario;
    sw.duration_s = op.duration_s;
    c.sweeps.push_back(std::move(sw));
  }
  bool retrace = false;  // every evaluation traces its own design (else the start's trace holds)
  for (const auto& sw : c.sweeps) retrace |= sw.head() == "geometry" || sw.head() == "sensor";
  const fs::path final_out = prepare_results_folder(out_shown);
  const fs::path out = final_out.parent_path() / ("." + final_out.filename().string() + ".pc" + std::to_string(::getpid()) + ".staging");
  std::error_code rm_ec;
  fs::remove_all(out, rm_ec);
  io::register_temporary(out.string());
  io::make_directory(out.string());
  std::vector<const ScenarioSource*> no_scenarios;
  std::fprintf(stderr, "photocharge: optimise %s %s over %zu parameter%s with %s (at most %d evaluations, %lld photons per source each)\n",
               op.maximise ? "max" : "min", op.objective.c_str(), op.parameters.size(), op.parameters.size() == 1 ? "" : "s",
               op.algorithm == "bobyqa" ? "BOBYQA" : "COBYLA", op.max_evaluations, op.photons);

  if (op.robust != "none") {  // the samples' plants only: their closed loops and indices are `run`'s
    c.uncertainty->scenario.clear();
    c.uncertainty->indices = false;
  }
  // A robust objective: the study's [uncertainty] samples through the evaluation's plants
  // (uncertainty.json and uncertainty-samples.csv in its folder), the objective per sample (a ρ
  // of a missing mode counts as 0), then the worst sample or the quantile. Its error: the
  // quantile's bootstrap error and, to first order, the nominal's Monte Carlo error scaled with it.
  auto robust_objective = [&](Evaluated& e, PipelineOut& po, const fs::path& dir) {
    e.nominal = e.objective;
    e.nominal_stderr = e.objective_stderr;
    e.nominal_discretisation = e.objective_discretisation;
    const json un = plant_uncertainty(po, c, dir, [](const std::string&, double) {});
    bool field_terms = false;
    for (const auto& q : op.terms) field_terms |= q.rfind("field.", 0) == 0;
    if (field_terms && !un.contains("field"))
      throw std::runtime_error("the robust objective needs the field plant over the [uncertainty] samples: " + un.value("field_not_propagated", std::string("not propagated")));
    const auto lines = [&] {
      std::vector<std::string> v;
      std::istringstream in(io::read_file((dir / "uncertainty-samples.csv").string()));
      for (std::string l; std::getline(in, l);) v.push_back(l);
      return v;
    }();
    auto split = [](const std::string& l) {
      std::vector<std::string> f;
      std::string cell;
      std::istringstream in(l);
      while (std::getline(in, cell, ',')) f.push_back(cell);
      if (!l.empty() && l.back() == ',') f.emplace_back();
      return f;
    };
    const std::vector<std::string> head = split(lines.at(0));
    std::vector<std::size_t> cols;
    for (const auto& q : op.terms) {
      const std::string name = q.rfind("field.", 0) == 0 ? "field_" + q.substr(6) : "planar_" + q;
      const auto it = std::find(head.begin(), head.end(), name);
      if (it == head.end()) throw std::runtime_error("uncertainty-samples.csv has no column " + name + " (an internal error)");
      cols.push_back(static_cast<std::size_t>(it - head.begin()));
    }
    std::vector<double> values;
    for (std::size_t k = 1; k < lines.size(); ++k) {
      const std::vector<std::string> f = split(lines[k]);
      double v = 0;
      for (std::size_t t = 0; t < cols.size(); ++t) {
        const double x = cols[t] < f.size() && !f[cols[t]].empty() ? std::strtod(f[cols[t]].c_str(), nullptr) : 0.0;
        v = t == 0 ? x : op.combine == "min" ? std::min(v, x) : std::max(v, x);
      }
      values.push_back(v);
    }
    if (values.size() < 2) throw std::runtime_error("the robust objective needs at least two [uncertainty] samples");
    std::sort(values.begin(), values.end());
    double sampling = std::nan("");
    if (op.robust == "worst") {
      e.objective = op.maximise ? values.front() : values.back();
    } else {
      const exploration::Interval iv = exploration::central_interval(values, 1 - 2 * op.robust_quantile, 500, c.uncertainty->seed);
      e.objective = op.maximise ? iv.lo : iv.hi;
      sampling = op.maximise ? iv.lo_stderr : iv.hi_stderr;
    }
    const double scaled_mc = std::isnan(e.nominal_stderr) || e.nominal == 0 ? std::nan("") : e.nominal_stderr * std::abs(e.objective / e.nominal);
    e.objective_stderr = std::isnan(sampling) ? scaled_mc : std::isnan(scaled_mc) ? sampling : std::hypot(sampling, scaled_mc);
    e.objective_discretisation = std::isnan(e.nominal_discretisation) || e.nominal == 0 ? std::nan("") : e.nominal_discretisation * std::abs(e.objective / e.nominal);
  };
  // One evaluation: the point's pipeline into `dir`, its row, objective and constraints.
  PipelineOut start_out;
  const fs::path start_dir = out / "start";
  auto evaluate = [&](const std::vector<double>& x, const fs::path& dir, const fs::path& shown, const PipelineOut* base, PipelineOut* keep) {
    Timer te;
    std::vector<std::unique_ptr<toml::node>> values;
    SweepPoint pt;
    pt.photons = op.photons;
    pt.scenario = op.scenario;
    pt.duration_s = op.duration_s;
    for (std::size_t i = 0; i < x.size(); ++i) {
      values.push_back(std::make_unique<toml::value<double>>(x[i]));
      pt.set.push_back({&c.sweeps[i], values.back().get()});
    }
    PipelineOut po = run_point(c, pt, dir, shown, base, start_dir);
    Evaluated e;
    e.x = x;
    e.row = point_row(c, 0, pt, po);
    std::vector<double> terms;
    for (const auto& q : op.terms) {
      const std::optional<double> v = row_value(e.row, q, op.objective_place, "the objective's quantity");
      if (!v) {
        std::string why = po.scenario_error.empty() ? po.field.scenario_error : po.scenario_error;
        if (why.empty() && !po.field.ran && q.rfind("field.", 0) == 0) why = po.field.not_run.empty() ? "the field plant did not run" : po.field.not_run;
        throw std::runtime_error("the objective's quantity '" + q + "' is undefined at " + [&] {
          std::string d;
          for (std::size_t i = 0; i < x.size(); ++i) d += (i ? ", " : "") + op.parameters[i].parameter + " = " + number_text(x[i]);
          return d;
        }() + (why.empty() ? std::string(" (an empty cell of its sweep.csv row)") : ": " + why) + "; narrow the bounds or choose another objective");
      }
      terms.push_back(*v);
    }
    e.objective = terms.front();
    for (double v : terms) e.objective = op.combine == "min" ? std::min(e.objective, v) : op.combine == "max" ? std::max(e.objective, v) : v;
    if (op.terms.size() == 1) {
      const std::string se = error_column(e.row, op.terms.front());
      if (!se.empty()) e.objective_stderr = *row_value(e.row, se, op.objective_place, "the objective's error");
      const std::string de = error_column(e.row, op.terms.front(), "discretisation");
      if (!de.empty()) e.objective_discretisation = *row_value(e.row, de, op.objective_place, "the objective's discretisation error");
    }
    for (const auto& k : op.constraints) {
      const std::optional<double> v = row_value(e.row, k.quantity, k.place, "the constraint's quantity");
      e.constraint_value.push_back(v);
      // g <= 0 where met, scaled by the bound's magnitude (an undefined quantity: violated by one scale).
      double g = -1e300;
      for (const auto& [bound, upper] : {std::pair<std::optional<double>, bool>{k.max, true}, {k.min, false}}) {
        if (!bound) continue;
        const double scale = *bound != 0 ? std::abs(*bound) : 1.0;
        g = std::max(g, v ? (upper ? *v - *bound : *bound - *v) / scale : 1.0);
      }
      e.constraint.push_back(g);
      e.feasible &= g <= 0;
    }
    if (op.robust != "none") robust_objective(e, po, dir);
    if (keep) *keep = std::move(po);
    e.seconds = te.s();
    return e;
  };

  std::vector<double> x0;
  for (const auto& p : op.parameters) x0.push_back(p.start);
  std::vector<Evaluated> evals;
  auto line = [&](const Evaluated& e) {
    std::string d;
    for (std::size_t i = 0; i < e.x.size(); ++i) d += (i ? ", " : "") + number_text(e.x[i]);
    char what[200];
    std::snprintf(what, sizeof what, "evaluation %zu: (%s) -> %.6g%s", evals.size() - 1, d.c_str(), e.objective, e.feasible ? "" : " (infeasible)");
    progress(static_cast<int>(evals.size()), op.max_evaluations, what, e.seconds);
  };
  evals.push_back(evaluate(x0, start_dir, out_shown / "start", nullptr, &start_out));
  line(evals.back());
  const fs::path scratch = out / ".evaluation";
  exploration::OptimizeProblem problem;
  exploration::OptimizeOptions options;
  for (const auto& p : op.parameters) {
    problem.lower.push_back(p.lower);
    problem.upper.push_back(p.upper);
    problem.start.push_back(p.start);
    options.xtol_abs.push_back(p.tolerance);
  }
  problem.maximise = op.maximise;
  options.algorithm = op.algorithm;
  options.xtol_rel = 0;
  options.ftol_abs = op.objective_tolerance;
  options.max_evaluations = op.max_evaluations;
  options.initial_step = op.initial_step;
  // Each point the optimiser asks for is evaluated once (a repeated point is its recorded value).
  auto at = [&](const std::vector<double>& x) -> const Evaluated& {
    for (const auto& e : evals)
      if (e.x == x) return e;
    if (static_cast<int>(evals.size()) >= op.max_evaluations) throw std::runtime_error("the evaluation budget is spent");
    evals.push_back(evaluate(x, scratch, out_shown / ".evaluation", &start_out, nullptr));
    fs::remove_all(scratch, rm_ec);
    line(evals.back());
    return evals.back();
  };
  problem.objective = [&](const std::vector<double>& x) { return at(x).objective; };
  for (std::size_t j = 0; j < op.constraints.size(); ++j) problem.constraints.push_back([&, j](const std::vector<double>& x) { return at(x).constraint[j]; });
  exploration::OptimizeResult result;
  try {
    result = exploration::optimize(problem, options);
  } catch (const std::runtime_error& e) {
    if (dynamic_cast<const InputError*>(&e)) throw;
    throw std::runtime_error(std::string("optimize: ") + e.what());
  }
  // The best feasible evaluation, by the recorded values (the first of equal ones).
  std::size_t best = evals.size();
  for (std::size_t k = 0; k < evals.size(); ++k) {
    const Evaluated& e = evals[k];
    if (!e.feasible) continue;
    if (best == evals.size() || (op.maximise ? e.objective > evals[best].objective : e.objective < evals[best].objective)) best = k;
  }
  if (best == evals.size()) throw std::runtime_error("optimize: no evaluated design meets the constraints; widen the bounds or relax a constraint");
  // The optimum's own folder: its evaluation again (the same numbers: the same seed and base),
  // checked to give the recorded row.
  const Evaluated again = evaluate(evals[best].x, out / "optimum", out_shown / "optimum", &start_out, nullptr);
  // Whose trace and field a row used differs for the start (its own) and its rerun (the start's):
  // every other column must be the same.
  auto numbers_of = [](Row row) {
    std::erase_if(row, [](const auto& cv) { return cv.first == "trace" || cv.first == "field" || cv.first == "field.field" || cv.first == "field.electrons"; });
    return row;
  };
  if (numbers_of(again.row) != numbers_of(evals[best].row)) throw std::runtime_error("optimize: the optimum's evaluation did not reproduce its recorded row (an internal error)");
  progress(static_cast<int>(evals.size()) + 1, op.max_evaluations + 1, "optimum again into optimum/ (the same row)", again.seconds);
  std::vector<Row> rows;
  write_history(out, op, evals, rows);

  // optimize.json
  const Evaluated& s0 = evals.front();
  const Evaluated& sb = evals[best];
  json oj;
  oj["format"] = "photocharge.optimize/1";
  oj["version"] = photocharge::version;
  oj["study"] = study_path;
  oj["seed"] = c.seed;
  oj["threads"] = c.threads;
  oj["algorithm"] = op.algorithm;
  oj["goal"] = op.maximise ? "maximise" : "minimise";
  oj["objective"] = op.objective;
  oj["photons_per_source"] = op.photons;
  oj["scenario"] = op.scenario.empty() ? json() : json(op.scenario);
  oj["field_transport"] = c.field.transport;
  oj["parameters"] = json::array();
  for (const auto& p : op.parameters)
    oj["parameters"].push_back({{"parameter", p.parameter}, {"min", p.lower}, {"max", p.upper}, {"start", p.start}, {"tolerance", p.tolerance}});
  oj["constraints"] = json::array();
  for (const auto& k : op.constraints) {
    json kj = {{"quantity", k.quantity}};
    if (k.min) kj["min"] = *k.min;
    if (k.max) kj["max"] = *k.max;
    oj["constraints"].push_back(kj);
  }
  oj["robust"] = op.robust;
  if (op.robust == "quantile") oj["robust_quantile"] = op.robust_quantile;
  if (op.robust != "none") oj["robust_samples"] = c.uncertainty->samples;
  oj["max_evaluations"] = op.max_evaluations;
  oj["initial_step"] = op.initial_step;
  oj["objective_tolerance"] = op.objective_tolerance;
  oj["evaluations"] = evals.size();
  oj["stop"] = result.stop;
  auto point_json = [&](const Evaluated& e, std::size_t k, const char* folder) {
    json j = {{"evaluation", k}, {"x", e.x}, {"objective", e.objective}, {"feasible", e.feasible}, {"folder", folder}};
    j["objective_stderr"] = std::isnan(e.objective_stderr) ? json() : json(e.objective_stderr);
    j["objective_discretisation"] = std::isnan(e.objective_discretisation) ? json() : json(e.objective_discretisation);
    if (op.robust != "none") {
      j["nominal_objective"] = e.nominal;
      j["nominal_objective_stderr"] = std::isnan(e.nominal_stderr) ? json() : json(e.nominal_stderr);
    }
    return j;
  };
  oj["start"] = point_json(s0, 0, "start");
  oj["optimum"] = point_json(sb, best, "optimum");
  oj["history"] = "history.csv";
  oj["wall_time_s"] = total.s();
  io::require_finite(oj, study_path);
  io::write_atomic((out / "optimize.json").string(), oj.dump(1) + "\n");

  // The figure.
  bool drawn = false;
  std::string figure_note = "figures not drawn: --figures none";
  if (which != Figures::none) {
    switch (run_plots(out.string(), {"--optimize", out.string(), (out / "figures").string()})) {
      case PlotOutcome::drawn: drawn = true; figure_note = "convergence figure written to figures/"; break;
      case PlotOutcome::no_matplotlib: figure_note = "figures skipped: python3 with matplotlib is not available"; break;
      case PlotOutcome::failed: figure_note = "figures failed: see plots.log"; break;
    }
  }

  // report.md
  std::ostringstream r;
  r << "# photocharge optimisation\n\n";
  r << "Study " << products::md_code(study_path) << ", photocharge " << photocharge::version << ", seed " << c.seed << ".\n\n";
  r << (op.maximise ? "Maximise " : "Minimise ") << products::md_code(op.objective) << " over ";
  for (std::size_t i = 0; i < op.parameters.size(); ++i) {
    const auto& p = op.parameters[i];
    r << (i ? (i + 1 == op.parameters.size() ? " and " : ", ") : "") << products::md_code(p.parameter) << " in [" << g3(p.lower) << ", " << g3(p.upper) << "]";
  }
  if (!op.constraints.empty()) {
    r << ", subject to ";
    for (std::size_t j = 0; j < op.constraints.size(); ++j) {
      const auto& k = op.constraints[j];
      r << (j ? ", " : "") << (k.min ? g3(*k.min) + " ≤ " : "") << products::md_code(k.quantity) << (k.max ? " ≤ " + g3(*k.max) : "");
    }
  }
  r << ", with " << (op.algorithm == "bobyqa" ? "BOBYQA (Powell 2009: bounds, quadratic models)" : "COBYLA (Powell 1994: bounds and constraints, linear models)")
    << " through NLopt. Every evaluation is a point of the study: its own trace of " << op.photons << " photons per source"
    << (retrace ? "" : " (the parameters change no geometry or sensor key: the start's trace is reused)") << " at the study's seed, so all evaluations draw the same random numbers"
    << (c.field.transport ? "; the field plant from its own photoelectrons (" + std::to_string(c.field.electrons) + " per source) through the start's field where the mesh is the same" : "; the planar plant only ([field] transport = \"planar\")")
    << (op.scenario.empty() ? "" : "; the scenario " + products::md_code(op.scenario) + " on each plant") << ".\n\n";
  if (op.robust != "none")
    r << "The objective is robust: at every evaluation the study's " << c.uncertainty->samples << " [uncertainty] samples of " << c.uncertainty->inputs.size()
      << " input" << (c.uncertainty->inputs.size() == 1 ? "" : "s") << " go through the evaluation's plants (a ρ of a missing mode counts as 0), and the objective is "
      << (op.robust == "worst" ? std::string("the worst sample's")
                               : "the " + g3(op.maximise ? op.robust_quantile : 1 - op.robust_quantile) + " quantile of the samples' (a share " +
                                     g3(op.robust_quantile) + " of them does worse)")
      << "; its error combines the quantile's bootstrap error with the nominal's Monte Carlo error scaled to it. The constraints are taken at the nominal inputs.\n\n";
  r << "It stopped after " << evals.size() << " evaluation" << (evals.size() == 1 ? "" : "s") << " (of at most " << op.max_evaluations << "): "
    << result.stop << ". The optimum is evaluation " << best << (best == 0 ? " (the start)" : "") << "; its folder is `optimum/` and the start's `start/` (each a sweep point's files: "
    << "sensor, absorption.json, plant.json" << (c.field.transport ? ", field plant" : "") << "); every evaluation is a row of `history.csv`.\n\n";
  r << "| | start | optimum |\n|---|---|---|\n";
  for (std::size_t i = 0; i < op.parameters.size(); ++i)
    r << "| " << products::md_code(op.parameters[i].parameter) << " | " << g3(s0.x[i]) << " | " << g3(sb.x[i]) << " |\n";
  r << "| " << (op.robust == "none" ? "" : "robust ") << "objective " << products::md_code(op.objective) << " | " << value_pm(s0) << " | " << value_pm(sb) << " |\n";
  if (op.robust != "none")
    r << "| nominal objective | " << value_pm(s0.nominal, s0.nominal_stderr, s0.nominal_discretisation) << " | " << value_pm(sb.nominal, sb.nominal_stderr, sb.nominal_discretisation) << " |\n";
  for (std::size_t j = 0; j < op.constraints.size(); ++j) {
    auto cell = [&](const Evaluated& e) { return e.constraint_value[j] ? g3(*e.constraint_value[j]) + (e.constraint[j] <= 0 ? " ✓" : " ✗") : std::string("- ✗"); };
    r << "| constraint " << products::md_code(op.constraints[j].quantity) << " | " << cell(s0) << " | " << cell(sb) << " |\n";
  }
  // The quantities a designer reads beside the objective: each source's TM share, both plants' rho.
  auto mesh_of = [](const Row& row, const std::string& col) {
    const std::string de = error_column(row, col, "discretisation");
    for (const auto& [k, x] : row)
      if (!de.empty() && k == de && !x.empty()) return " (mesh ± " + g3(std::strtod(x.c_str(), nullptr)) + ")";
    return std::string();
  };
  std::vector<std::pair<std::string, std::string>> shown;
  for (const auto& [col, v] : sb.row) {
    const bool tm = col.size() > 12 && col.compare(col.size() - 12, 12, ".tm_absorbed") == 0;
    if (tm || col == "rho_pos_mV_per_s" || col == "rho_neg_mV_per_s" || col == "field.rho_pos_mV_per_s" || col == "field.rho_neg_mV_per_s" ||
        col == "discharging_mode_source" || col == "field.discharging_mode_source" || col == "C_T_pF")
      shown.push_back({col, error_column(sb.row, col)});
  }
  auto text_of = [](const Row& row, const std::string& col, const std::string& se) {
    std::string v, e;
    for (const auto& [k, x] : row) {
      if (k == col) v = x;
      if (!se.empty() && k == se) e = x;
    }
    if (v.empty()) return std::string("-");
    char* end = nullptr;
    const double d = std::strtod(v.c_str(), &end);
    if (*end != 0) return products::md_text(v);
    return e.empty() ? g3(d) : products::pm(d, std::strtod(e.c_str(), nullptr));
  };
  for (const auto& [col, se] : shown)
    r << "| " << products::md_code(col) << " | " << text_of(s0.row, col, se) << mesh_of(s0.row, col) << " | " << text_of(sb.row, col, se) << mesh_of(sb.row, col) << " |\n";
  r << "\n";
  if (!std::isnan(sb.objective_stderr) && !std::isnan(s0.objective_stderr) && best != 0) {
    const double gain = sb.objective - s0.objective, bound = std::hypot(sb.objective_stderr, s0.objective_stderr);
    r << "The optimum moves the objective by " << products::pm(gain, bound) << " (the two Monte Carlo errors in quadrature: with common random numbers an upper bound on the error of the difference)";
    if (!std::isnan(sb.objective_discretisation) && !std::isnan(s0.objective_discretisation))
      r << "; the field's discretisation errors of the two (mesh ± " << g3(s0.objective_discretisation) << " and ± " << g3(sb.objective_discretisation)
        << ") are not in that figure";
    r << ".\n\n";
  }
  // Designs the errors do not tell from the optimum: within two combined standard errors (Monte
  // Carlo and, where the rows have it, discretisation) of its objective.
  if (!std::isnan(sb.objective_stderr)) {
    auto sq = [](double v) { return std::isnan(v) ? 0.0 : v * v; };
    std::string tied;
    int n = 0;
    for (std::size_t k = 0; k < evals.size(); ++k) {
      const Evaluated& e = evals[k];
      if (k == best || !e.feasible) continue;
      const double bound = 2 * std::sqrt(sq(e.objective_stderr) + sq(sb.objective_stderr) + sq(e.objective_discretisation) + sq(sb.objective_discretisation));
      if (std::abs(e.objective - sb.objective) > bound) continue;
      std::string d;
      for (std::size_t i = 0; i < e.x.size(); ++i) d += (i ? ", " : "") + g3(e.x[i]);
      if (n++ < 8) tied += (tied.empty() ? "" : "; ") + std::to_string(k) + " (" + d + ": " + g3(e.objective) + ")";
    }
    if (n)
      r << "Within two combined standard errors of the optimum (" << (std::isnan(sb.objective_discretisation) ? "Monte Carlo" : "Monte Carlo and discretisation")
        << "), and so not told apart from it by this run: evaluation" << (n == 1 ? " " : "s ") << tied << (n > 8 ? "; …" : "") << ".\n\n";
    else
      r << "No other evaluation lies within two combined standard errors of the optimum.\n\n";
  }
  if (drawn) r << "![The objective at every evaluation and the best feasible so far; each parameter's value](figures/convergence.png)\n\n";
  else r << products::md_text(figure_note) << ".\n\n";
  r << "| evaluation |";
  for (const auto& p : op.parameters) r << " " << products::md_code(p.parameter) << " |";
  r << " objective |" << (op.constraints.empty() ? "" : " feasible |") << " wall (s) |\n|---|";
  for (std::size_t i = 0; i < op.parameters.size(); ++i) r << "---|";
  r << "---|" << (op.constraints.empty() ? "" : "---|") << "---|\n";
  for (std::size_t k = 0; k < evals.size(); ++k) {
    r << "| " << k << (k == best ? " (optimum)" : "") << " |";
    for (double v : evals[k].x) r << " " << number_text(v) << " |";
    r << " " << value_pm(evals[k]) << " |" << (op.constraints.empty() ? "" : evals[k].feasible ? " yes |" : " no |") << " "
      << g3(evals[k].seconds) << " |\n";
  }
  r << "\n";
  std::vector<std::string> notes;
  if (study_sweeps) notes.push_back("the study's " + std::to_string(study_sweeps) + " [[sweep]] block" + (study_sweeps == 1 ? " is" : "s are") + " `photocharge run`'s: not run here");
  if (c.systematics) notes.push_back("the study's [systematics] is `photocharge run`'s: not run here");
  if (c.uncertainty && op.robust == "none")
    notes.push_back("the study's [uncertainty] is `photocharge run`'s: the optimum is taken at nominal inputs (robust = \"worst\" or \"quantile\" takes it over the samples)");
  for (const auto& n : notes) warn(n);
  std::vector<std::string> warnings;  // each once, in the order first printed
  for (const auto& w : warnings_since(warnings_mark))
    if (std::find(warnings.begin(), warnings.end(), w) == warnings.end()) warnings.push_back(w);
  if (!warnings.empty()) {
    r << "## Warnings\n\n";
    for (const auto& w : warnings) r << "- " << products::md_text(w) << "\n";
    r << "\n";
  }
  r << "Wall time " << g3(total.s()) << " s.\n";
  io::write_atomic((out / "report.md").string(), r.str());
  io::write_atomic((out / "report.html").string(), report_html(r.str(), report_figures(out / "figures"), nullptr, "photocharge optimisation: " + study_path));
  throw_if_stopped();
  move_into_place(out, final_out);
  std::fprintf(stderr, "photocharge: optimum after %zu evaluations in %.1f s: %s = %.6g; report: %s\n", evals.size(), total.s(), op.objective.c_str(), sb.objective,
               (out_shown / "report.md").string().c_str());
  return 0;
}

}  // namespace photocharge::study
