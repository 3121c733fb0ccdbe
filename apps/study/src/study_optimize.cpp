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
#include "study_optimize.hpp"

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

std::string error_column(const Row& row, const std::string& col, const std::string& kind) {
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

namespace {

/// The search's evaluations: each a sweep point of the study at the optimiser's values.
class Evaluator {
 public:
  Evaluator(StudyConfig& c, const Optimize& op, fs::path start_dir) : c_(c), op_(op), start_dir_(std::move(start_dir)) {
    for (const auto& sw : c_.sweeps) retrace_ |= sw.head() == "geometry" || sw.head() == "sensor";
  }
  /// Each evaluation traces its own design (else the start's trace holds).
  bool retrace() const { return retrace_; }
  /// The point's pipeline into `dir` (`shown`: where it will be), its row, objective and
  /// constraints; `base` the start's run (null: the start itself, kept in `keep`).
  Evaluated evaluate(const std::vector<double>& x, const fs::path& dir, const fs::path& shown, const PipelineOut* base, PipelineOut* keep);

 private:
  /// A robust objective: the study's [uncertainty] samples through the evaluation's plants
  /// (uncertainty.json and uncertainty-samples.csv in its folder), the objective per sample (a ρ
  /// of a missing mode counts as 0), then the worst sample or the quantile. Its error: the
  /// quantile's bootstrap error and, to first order, the nominal's Monte Carlo error scaled with it.
  void robust_objective(Evaluated& e, PipelineOut& po, const fs::path& dir);
  StudyConfig& c_;
  const Optimize& op_;
  fs::path start_dir_;
  bool retrace_ = false;
};

void Evaluator::robust_objective(Evaluated& e, PipelineOut& po, const fs::path& dir) {
  e.nominal = e.objective;
  e.nominal_stderr = e.objective_stderr;
  e.nominal_discretisation = e.objective_discretisation;
  const json un = plant_uncertainty(po, c_, dir, [](const std::string&, double) {});
  bool field_terms = false;
  for (const auto& q : op_.terms) field_terms |= q.rfind("field.", 0) == 0;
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
  for (const auto& q : op_.terms) {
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
      v = t == 0 ? x : op_.combine == "min" ? std::min(v, x) : std::max(v, x);
    }
    values.push_back(v);
  }
  if (values.size() < 2) throw std::runtime_error("the robust objective needs at least two [uncertainty] samples");
  std::sort(values.begin(), values.end());
  double sampling = std::nan("");
  if (op_.robust == "worst") {
    e.objective = op_.maximise ? values.front() : values.back();
  } else {
    const exploration::Interval iv = exploration::central_interval(values, 1 - 2 * op_.robust_quantile, 500, c_.uncertainty->seed);
    e.objective = op_.maximise ? iv.lo : iv.hi;
    sampling = op_.maximise ? iv.lo_stderr : iv.hi_stderr;
  }
  const double scaled_mc = std::isnan(e.nominal_stderr) || e.nominal == 0 ? std::nan("") : e.nominal_stderr * std::abs(e.objective / e.nominal);
  e.objective_stderr = std::isnan(sampling) ? scaled_mc : std::isnan(scaled_mc) ? sampling : std::hypot(sampling, scaled_mc);
  e.objective_discretisation = std::isnan(e.nominal_discretisation) || e.nominal == 0 ? std::nan("") : e.nominal_discretisation * std::abs(e.objective / e.nominal);
}

Evaluated Evaluator::evaluate(const std::vector<double>& x, const fs::path& dir, const fs::path& shown, const PipelineOut* base, PipelineOut* keep) {
  Timer te;
  std::vector<std::unique_ptr<toml::node>> values;
  SweepPoint pt;
  pt.photons = op_.photons;
  pt.scenario = op_.scenario;
  pt.duration_s = op_.duration_s;
  for (std::size_t i = 0; i < x.size(); ++i) {
    values.push_back(std::make_unique<toml::value<double>>(x[i]));
    pt.set.push_back({&c_.sweeps[i], values.back().get()});
  }
  PipelineOut po = run_point(c_, pt, dir, shown, base, start_dir_);
  Evaluated e;
  e.x = x;
  e.row = point_row(c_, 0, pt, po);
  std::vector<double> terms;
  for (const auto& q : op_.terms) {
    const std::optional<double> v = row_value(e.row, q, op_.objective_place, "the objective's quantity");
    if (!v) {
      std::string why = po.scenario_error.empty() ? po.field.scenario_error : po.scenario_error;
      if (why.empty() && !po.field.ran && q.rfind("field.", 0) == 0) why = po.field.not_run.empty() ? "the field plant did not run" : po.field.not_run;
      throw std::runtime_error("the objective's quantity '" + q + "' is undefined at " + [&] {
        std::string d;
        for (std::size_t i = 0; i < x.size(); ++i) d += (i ? ", " : "") + op_.parameters[i].parameter + " = " + number_text(x[i]);
        return d;
      }() + (why.empty() ? std::string(" (an empty cell of its sweep.csv row)") : ": " + why) + "; narrow the bounds or choose another objective");
    }
    terms.push_back(*v);
  }
  e.objective = terms.front();
  for (double v : terms) e.objective = op_.combine == "min" ? std::min(e.objective, v) : op_.combine == "max" ? std::max(e.objective, v) : v;
  if (op_.terms.size() == 1) {
    const std::string se = error_column(e.row, op_.terms.front());
    if (!se.empty()) e.objective_stderr = *row_value(e.row, se, op_.objective_place, "the objective's error");
    const std::string de = error_column(e.row, op_.terms.front(), "discretisation");
    if (!de.empty()) e.objective_discretisation = *row_value(e.row, de, op_.objective_place, "the objective's discretisation error");
  }
  for (const auto& k : op_.constraints) {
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
  if (op_.robust != "none") robust_objective(e, po, dir);
  if (keep) *keep = std::move(po);
  e.seconds = te.s();
  return e;
}

/// What the search found: the optimum's evaluation, why it stopped, the start's run (the base of
/// every other evaluation).
struct Search {
  std::size_t best = 0;
  std::string stop;
  std::unique_ptr<PipelineOut> start = std::make_unique<PipelineOut>();
};

/// The start into out/start, then NLopt's search, each new point evaluated once into a scratch
/// folder (a repeated point is its recorded value); every evaluation appended to `evals`.
Search search(Evaluator& ev, const Optimize& op, const fs::path& out, const fs::path& out_shown, std::vector<Evaluated>& evals) {
  Search found;
  std::vector<double> x0;
  for (const auto& p : op.parameters) x0.push_back(p.start);
  auto line = [&](const Evaluated& e) {
    std::string d;
    for (std::size_t i = 0; i < e.x.size(); ++i) d += (i ? ", " : "") + number_text(e.x[i]);
    char what[200];
    std::snprintf(what, sizeof what, "evaluation %zu: (%s) -> %.6g%s", evals.size() - 1, d.c_str(), e.objective, e.feasible ? "" : " (infeasible)");
    progress(static_cast<int>(evals.size()), op.max_evaluations, what, e.seconds);
  };
  evals.push_back(ev.evaluate(x0, out / "start", out_shown / "start", nullptr, found.start.get()));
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
    evals.push_back(ev.evaluate(x, scratch, out_shown / ".evaluation", found.start.get(), nullptr));
    std::error_code ec;
    fs::remove_all(scratch, ec);
    line(evals.back());
    return evals.back();
  };
  problem.objective = [&](const std::vector<double>& x) { return at(x).objective; };
  for (std::size_t j = 0; j < op.constraints.size(); ++j) problem.constraints.push_back([&, j](const std::vector<double>& x) { return at(x).constraint[j]; });
  try {
    found.stop = exploration::optimize(problem, options).stop;
  } catch (const std::runtime_error& e) {
    if (dynamic_cast<const InputError*>(&e)) throw;
    throw std::runtime_error(std::string("optimize: ") + e.what());
  }
  // The best feasible evaluation, by the recorded values (the first of equal ones).
  std::size_t& best = found.best;
  best = evals.size();
  for (std::size_t k = 0; k < evals.size(); ++k) {
    const Evaluated& e = evals[k];
    if (!e.feasible) continue;
    if (best == evals.size() || (op.maximise ? e.objective > evals[best].objective : e.objective < evals[best].objective)) best = k;
  }
  if (best == evals.size()) throw std::runtime_error("optimize: no evaluated design meets the constraints; widen the bounds or relax a constraint");
  return found;
}

}  // namespace

int run_optimize(const std::string& study_path, const std::string& out_arg, int threads_override, Figures which) {
  Timer total;
  const std::size_t warnings_mark = warning_count();
  if (mpi::size() > 1)
    throw InputError("optimize: BOBYQA and COBYLA evaluate one design after another; run it as one process (each evaluation's trace uses the threads)");
  if (study_path.empty()) throw InputError("optimize: name a STUDY.toml with an [optimize] table");
  if (out_arg.empty()) throw InputError("--out: the results folder is empty; name a folder");
  const fs::path out_shown(out_arg);
  remove_stale_beside(out_shown);
  StudyConfig c = read_study(study_path);
  if (!c.optimize) throw InputError(study_path, 0, 0, "has no [optimize] table: name the objective and the [[optimize.parameter]] to search");
  if (threads_override != 0) c.threads = cap_threads(threads_override, "--threads");
  else c.threads = cap_threads(c.threads, "trace.threads");
  if (!c.sensor_path.empty()) io::check_input_file(c.sensor_path);
  const Optimize op = *c.optimize;
  // What `run` runs and a search does not, said once.
  std::vector<std::string> notes;
  if (!c.sweeps.empty())
    notes.push_back("the study's " + std::to_string(c.sweeps.size()) + " [[sweep]] block" + (c.sweeps.size() == 1 ? " is" : "s are") + " `photocharge run`'s: not run here");
  if (c.systematics) notes.push_back("the study's [systematics] is `photocharge run`'s: not run here");
  if (c.uncertainty && op.robust == "none")
    notes.push_back("the study's [uncertainty] is `photocharge run`'s: the optimum is taken at nominal inputs (robust = \"worst\" or \"quantile\" takes it over the samples)");
  if (op.robust != "none") {  // the samples' plants only: their closed loops and indices are `run`'s
    c.uncertainty->scenario.clear();
    c.uncertainty->indices = false;
  }
  // The evaluations are sweep points of the optimised parameters.
  c.sweeps.clear();
  for (const auto& p : op.parameters) {
    Sweep sw;
    sw.parameter = p.parameter;
    sw.photons = op.photons;
    sw.scenario = op.scenario;
    sw.duration_s = op.duration_s;
    c.sweeps.push_back(std::move(sw));
  }
  const fs::path final_out = prepare_results_folder(out_shown);
  const fs::path out = staging_beside(final_out);
  std::error_code rm_ec;
  io::make_directory(out.string());
  std::fprintf(stderr, "photocharge: optimise %s %s over %zu parameter%s with %s (at most %d evaluations, %lld photons per source each)\n",
               op.maximise ? "max" : "min", op.objective.c_str(), op.parameters.size(), op.parameters.size() == 1 ? "" : "s",
               op.algorithm == "bobyqa" ? "BOBYQA" : "COBYLA", op.max_evaluations, op.photons);
  Evaluator ev(c, op, out / "start");

  std::vector<Evaluated> evals;
  const Search found = search(ev, op, out, out_shown, evals);
  const std::size_t best = found.best;
  const PipelineOut& start_out = *found.start;
  // The optimum's own folder: its evaluation again (the same numbers: the same seed and base),
  // checked to give the recorded row.
  const Evaluated again = ev.evaluate(evals[best].x, out / "optimum", out_shown / "optimum", &start_out, nullptr);
  // Whose trace and field a row used differs for the start (its own) and its rerun (the start's):
  // every other column must be the same.
  auto numbers_of = [](Row row) {
    std::erase_if(row, [](const auto& cv) { return cv.first == "trace" || cv.first == "field" || cv.first == "field.field" || cv.first == "field.electrons"; });
    return row;
  };
  if (numbers_of(again.row) != numbers_of(evals[best].row)) throw std::runtime_error("optimize: the optimum's evaluation did not reproduce its recorded row (an internal error)");
  progress(static_cast<int>(evals.size()) + 1, op.max_evaluations + 1, "optimum again into optimum/ (the same row)", again.seconds);
  write_history(out, op, evals);

  OptimizeOutcome outcome{study_path, c, op, evals, best, found.stop, ev.retrace(), false, "", {}, total.s()};
  const json oj = optimize_json(outcome);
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

  for (const auto& n : notes) warn(n);
  outcome.drawn = drawn;
  outcome.figure_note = figure_note;
  for (const auto& w : warnings_since(warnings_mark))  // each once, in the order first printed
    if (std::find(outcome.warnings.begin(), outcome.warnings.end(), w) == outcome.warnings.end()) outcome.warnings.push_back(w);
  outcome.wall_s = total.s();
  const std::string md = optimize_markdown(outcome);
  io::write_atomic((out / "report.md").string(), md);
  io::write_atomic((out / "report.html").string(), report_html(md, report_figures(out / "figures"), nullptr, "photocharge optimisation: " + study_path));
  throw_if_stopped();
  move_into_place(out, final_out);
  std::fprintf(stderr, "photocharge: optimum after %zu evaluations in %.1f s: %s = %.6g; report: %s\n", evals.size(), total.s(), op.objective.c_str(), evals[best].objective,
               (out_shown / "report.md").string().c_str());
  return 0;
}

}  // namespace photocharge::study
