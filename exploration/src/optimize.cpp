// Derivative-free optimisation through NLopt (optimize.hpp).
#include "photocharge/exploration/optimize.hpp"

#include <nlopt.hpp>

#include <cmath>
#include <stdexcept>

#include "photocharge/common/error.hpp"

namespace photocharge::exploration {

namespace {
struct Run {
  const OptimizeProblem* problem = nullptr;
  nlopt::opt* opt = nullptr;
  OptimizeResult* result = nullptr;
  std::string failure;
  std::size_t constraint = 0;
};

/// NLopt's objective: the user's, recorded (with every constraint's value at the same point).
double objective(unsigned n, const double* x, double* grad, void* data) {
  Run& r = *static_cast<Run*>(data);
  (void)grad;  // derivative-free algorithms ask for no gradient
  Evaluation e;
  e.x.assign(x, x + n);
  try {
    e.objective = r.problem->objective(e.x);
    for (const auto& g : r.problem->constraints) e.constraints.push_back(g(e.x));
  } catch (const std::exception& ex) {
    r.failure = ex.what();
    r.opt->force_stop();
    return std::nan("");
  }
  bool finite = std::isfinite(e.objective);
  for (double g : e.constraints) finite &= std::isfinite(g);
  if (!finite) {
    r.failure = "the objective or a constraint is not finite at an evaluated point";
    r.opt->force_stop();
    return std::nan("");
  }
  const double value = e.objective;
  r.result->history.push_back(std::move(e));
  return value;
}

/// A constraint's value at the point the objective was just evaluated at (COBYLA evaluates the
/// objective and the constraints at the same points, objective first); evaluated afresh otherwise.
struct ConstraintData {
  Run* run;
  std::size_t index;
};
double constraint(unsigned n, const double* x, double* grad, void* data) {
  const ConstraintData& c = *static_cast<ConstraintData*>(data);
  (void)grad;
  const auto& h = c.run->result->history;
  if (!h.empty() && h.back().x.size() == n && std::equal(h.back().x.begin(), h.back().x.end(), x)) return h.back().constraints[c.index];
  try {
    const double g = c.run->problem->constraints[c.index](std::vector<double>(x, x + n));
    if (!std::isfinite(g)) throw std::runtime_error("a constraint is not finite at an evaluated point");
    return g;
  } catch (const std::exception& ex) {
    c.run->failure = ex.what();
    c.run->opt->force_stop();
    return std::nan("");
  }
}

const char* result_words(nlopt::result r) {
  switch (r) {
    case nlopt::SUCCESS: return "success";
    case nlopt::STOPVAL_REACHED: return "the stop value was reached";
    case nlopt::FTOL_REACHED: return "the objective changed by less than ftol_abs";
    case nlopt::XTOL_REACHED: return "the parameters changed by less than their tolerance";
    case nlopt::MAXEVAL_REACHED: return "the evaluation budget was spent";
    case nlopt::MAXTIME_REACHED: return "the time budget was spent";
    default: return "stopped";
  }
}
}  // namespace

OptimizeResult optimize(const OptimizeProblem& p, const OptimizeOptions& o) {
  const std::size_t n = p.lower.size();
  if (n == 0 || p.upper.size() != n || p.start.size() != n) throw InputError("an optimisation needs as many lower and upper bounds and start values as parameters");
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(p.lower[i]) || !std::isfinite(p.upper[i]) || !std::isfinite(p.start[i])) throw InputError("an optimisation's bounds and start must be finite");
    if (!(p.lower[i] < p.upper[i])) throw InputError("an optimisation's lower bound must be below its upper bound");
    if (p.start[i] < p.lower[i] || p.start[i] > p.upper[i]) throw InputError("an optimisation's start must lie within its bounds");
  }
  if (!p.objective) throw InputError("an optimisation needs an objective");
  const bool cobyla = o.algorithm == "cobyla";
  if (!cobyla && o.algorithm != "bobyqa") throw InputError("the optimiser is \"bobyqa\" or \"cobyla\", not \"" + o.algorithm + "\"");
  if (!cobyla && !p.constraints.empty()) throw InputError("BOBYQA takes bounds only: constraints need \"cobyla\"");
  if (o.max_evaluations < 1) throw InputError("an optimisation needs an evaluation budget of at least 1");
  if (!(o.initial_step > 0 && o.initial_step <= 1)) throw InputError("an optimisation's initial step must be in (0, 1] of each range");
  if (!(o.xtol_rel >= 0) || !(o.ftol_abs >= 0)) throw InputError("an optimisation's tolerances must be non-negative");
  if (!o.xtol_abs.empty()) {
    if (o.xtol_abs.size() != n) throw InputError("an optimisation's absolute tolerances must be one per parameter");
    for (double t : o.xtol_abs)
      if (!(t >= 0) || !std::isfinite(t)) throw InputError("an optimisation's absolute tolerances must be finite and non-negative");
  }
  if (n < 2 && !cobyla) throw InputError("BOBYQA needs at least two parameters: one parameter needs \"cobyla\"");
  nlopt::opt opt(cobyla ? nlopt::LN_COBYLA : nlopt::LN_BOBYQA, static_cast<unsigned>(n));
  OptimizeResult result;
  Run run{&p, &opt, &result, {}, 0};
  opt.set_lower_bounds(p.lower);
  opt.set_upper_bounds(p.upper);
  if (p.maximise) opt.set_max_objective(objective, &run);
  else opt.set_min_objective(objective, &run);
  std::vector<ConstraintData> cd;
  cd.reserve(p.constraints.size());
  for (std::size_t k = 0; k < p.constraints.size(); ++k) cd.push_back({&run, k});
  for (auto& c : cd) opt.add_inequality_constraint(constraint, &c, 0.0);
  opt.set_xtol_rel(o.xtol_rel);
  if (!o.xtol_abs.empty()) opt.set_xtol_abs(o.xtol_abs);
  if (o.ftol_abs > 0) opt.set_ftol_abs(o.ftol_abs);
  opt.set_maxeval(o.max_evaluations);
  std::vector<double> step(n);
  for (std::size_t i = 0; i < n; ++i) step[i] = o.initial_step * (p.upper[i] - p.lower[i]);
  opt.set_initial_step(step);
  std::vector<double> x = p.start;
  double f = 0;
  nlopt::result why = nlopt::FAILURE;
  try {
    why = opt.optimize(x, f);
  } catch (const nlopt::roundoff_limited&) {
    why = nlopt::SUCCESS;  // the best point so far stands: rounding limits further progress
    result.stop = "rounding limited further progress";
  } catch (const nlopt::forced_stop&) {
    throw std::runtime_error("the optimisation stopped: " + run.failure);
  } catch (const std::exception& e) {
    if (!run.failure.empty()) throw std::runtime_error("the optimisation stopped: " + run.failure);
    throw std::runtime_error(std::string("NLopt failed: ") + e.what());
  }
  if (!run.failure.empty()) throw std::runtime_error("the optimisation stopped: " + run.failure);
  if (result.history.empty()) throw std::runtime_error("the optimisation evaluated nothing");
  // The best feasible evaluation (NLopt's answer; recomputed from the history so that x and its
  // value are the recorded ones).
  const Evaluation* best = nullptr;
  for (const auto& e : result.history) {
    bool feasible = true;
    for (double g : e.constraints) feasible &= g <= 0;
    if (!feasible) continue;
    if (!best || (p.maximise ? e.objective > best->objective : e.objective < best->objective)) best = &e;
  }
  if (!best) throw std::runtime_error("the optimisation found no feasible point");
  result.x = best->x;
  result.objective = best->objective;
  result.evaluations = static_cast<int>(result.history.size());
  if (result.stop.empty()) result.stop = result_words(why);
  (void)f;
  return result;
}

}  // namespace photocharge::exploration
