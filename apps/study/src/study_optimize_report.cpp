// `photocharge optimize`'s outputs: history.csv, optimize.json and report.md (study_optimize.hpp).
#include <algorithm>
#include <cmath>
#include <sstream>

#include "photocharge/io/files.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/products/markup.hpp"
#include "study_optimize.hpp"

namespace photocharge::study {

std::string number_text(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

namespace {

std::string value_pm(double v, double e, double mesh = std::nan("")) {
  return (std::isnan(e) ? g3(v) : products::pm(v, e)) + (std::isnan(mesh) ? std::string() : " (mesh ± " + g3(mesh) + ")");
}
std::string value_pm(const Evaluated& e) { return value_pm(e.objective, e.objective_stderr, e.objective_discretisation); }


}  // namespace

void write_history(const fs::path& out, const Optimize& op, const std::vector<Evaluated>& evals) {
  std::vector<Row> rows;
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


json optimize_json(const OptimizeOutcome& o) {
  const StudyConfig& c = o.config;
  const Optimize& op = o.op;
  const std::string& study_path = o.study_path;
  const std::vector<Evaluated>& evals = o.evals;
  const std::size_t best = o.best;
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
  oj["stop"] = o.stop;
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
  oj["wall_time_s"] = o.wall_s;
  return oj;
}

namespace {
/// The start and the optimum side by side: parameters, objective, constraints, each source's TM
/// share and both plants' ρ± with their errors.
void start_optimum_table(std::ostringstream& r, const OptimizeOutcome& o) {
  const Optimize& op = o.op;
  const std::vector<Evaluated>& evals = o.evals;
  const std::size_t best = o.best;
  const Evaluated& s0 = evals.front();
  const Evaluated& sb = evals[best];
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
        col == "charging_mode_source" || col == "discharging_mode_source" || col == "field.charging_mode_source" ||
        col == "field.discharging_mode_source" || col == "C_T_pF")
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
}

/// The objective's change with its errors, and the designs the errors do not tell from the optimum.
void errors_of_the_optimum(std::ostringstream& r, const OptimizeOutcome& o) {
  const std::vector<Evaluated>& evals = o.evals;
  const std::size_t best = o.best;
  const Evaluated& s0 = evals.front();
  const Evaluated& sb = evals[best];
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
}
}  // namespace

std::string optimize_markdown(const OptimizeOutcome& o) {
  const StudyConfig& c = o.config;
  const Optimize& op = o.op;
  const std::string& study_path = o.study_path;
  const std::vector<Evaluated>& evals = o.evals;
  const std::size_t best = o.best;
  const bool retrace = o.retrace, drawn = o.drawn;
  const std::string& figure_note = o.figure_note;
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
    << o.stop << ". The optimum is evaluation " << best << (best == 0 ? " (the start)" : "") << "; its folder is `optimum/` and the start's `start/` (each a sweep point's files: "
    << "sensor, absorption.json, plant.json" << (c.field.transport ? ", field plant" : "") << "); every evaluation is a row of `history.csv`.\n\n";
  start_optimum_table(r, o);
  errors_of_the_optimum(r, o);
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
  const std::vector<std::string>& warnings = o.warnings;
  if (!warnings.empty()) {
    r << "## Warnings\n\n";
    for (const auto& w : warnings) r << "- " << products::md_text(w) << "\n";
    r << "\n";
  }
  r << "Wall time " << g3(o.wall_s) << " s.\n";
  return r.str();
}

}  // namespace photocharge::study
