#pragma once
// `photocharge optimize`'s parts shared by its run (study_optimize.cpp) and its outputs
// (study_optimize_report.cpp): one evaluation's numbers, history.csv, optimize.json, report.md.
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "study_internal.hpp"

namespace photocharge::study {

/// One evaluation of the search: its parameters, its sweep.csv row and the numbers read from it.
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


/// "%.10g".
std::string number_text(double v);
/// A row's value of a column: nullopt where the row has it empty (no such mode, no closed loop),
/// an InputError at `place` where no row can have it.
std::optional<double> row_value(const Row& row, const std::string& col, const TomlPlace& place, const char* role);
/// The column holding a quantity's Monte Carlo error (`kind` "stderr") or its discretisation
/// error through the field's two resolutions ("discretisation"), where the row has one.
std::string error_column(const Row& row, const std::string& col, const std::string& kind = "stderr");

/// What a finished search hands to its outputs.
struct OptimizeOutcome {
  const std::string& study_path;
  const StudyConfig& config;
  const Optimize& op;
  const std::vector<Evaluated>& evals;
  std::size_t best = 0;         ///< the optimum's evaluation
  std::string stop;             ///< why the search stopped
  bool retrace = false;         ///< each evaluation traced its own design
  bool drawn = false;           ///< figures/convergence.png
  std::string figure_note;
  std::vector<std::string> warnings;
  double wall_s = 0;
};
/// history.csv: one row per evaluation (its parameters, objective, feasibility, the best feasible
/// so far, its wall time, then its sweep.csv row).
void write_history(const fs::path& out, const Optimize& op, const std::vector<Evaluated>& evals);
/// optimize.json's content.
json optimize_json(const OptimizeOutcome& o);
/// report.md: the problem, why it stopped, start and optimum side by side, the designs the errors
/// do not tell from the optimum, the figure, every evaluation, the warnings.
std::string optimize_markdown(const OptimizeOutcome& o);

}  // namespace photocharge::study
