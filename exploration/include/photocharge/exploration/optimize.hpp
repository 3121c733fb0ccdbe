#pragma once
// Derivative-free optimisation over bounded design parameters (docs/physics.md "Design
// exploration"): NLopt's BOBYQA (bounds only; quadratic models from interpolation, Powell 2009)
// or COBYLA (bounds and inequality constraints; linear approximations, Powell 1994), every
// evaluation recorded.
#include <functional>
#include <string>
#include <vector>

namespace photocharge::exploration {

struct OptimizeProblem {
  std::vector<double> lower, upper, start;
  /// The objective, minimised (or maximised with `maximise`).
  std::function<double(const std::vector<double>& x)> objective;
  /// Inequality constraints, each g(x) <= 0 at a feasible point (COBYLA only).
  std::vector<std::function<double(const std::vector<double>& x)>> constraints;
  bool maximise = false;
};

struct OptimizeOptions {
  std::string algorithm = "bobyqa";   ///< "bobyqa" | "cobyla"
  double xtol_rel = 1e-8;             ///< stop when a step changes every parameter by less than this, relative
  std::vector<double> xtol_abs;       ///< or, per parameter, by less than this in its own units (empty: not used)
  double ftol_abs = 0;                ///< stop when a step changes the objective by less than this (0: not used)
  int max_evaluations = 1000;
  double initial_step = 0.1;          ///< the first steps, as a fraction of each parameter's range
};

struct Evaluation {
  std::vector<double> x;
  double objective = 0;
  std::vector<double> constraints;
};

struct OptimizeResult {
  std::vector<double> x;
  double objective = 0;
  int evaluations = 0;
  std::string stop;                    ///< why it stopped (NLopt's result, in words)
  std::vector<Evaluation> history;     ///< every evaluation in order
};

/// Throws InputError for empty or unequal bounds, lower > upper, a start outside the bounds, an
/// unknown algorithm, constraints given to BOBYQA, a non-positive evaluation budget or an
/// initial step outside (0, 1], xtol_abs of another length than the
/// parameters or with a negative entry; std::runtime_error when the objective returns a non-finite value
/// or NLopt fails.
OptimizeResult optimize(const OptimizeProblem& problem, const OptimizeOptions& options);

}  // namespace photocharge::exploration
