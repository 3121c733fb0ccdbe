#pragma once
// `photocharge run`: the end-to-end study (geometry -> trace -> emission -> linearisation ->
// closed loop on the linear and the photoemission plants -> figures -> report), and sweeps.
#include <string>

namespace photocharge::study {

/// Which figures a study draws: every one, the summary (the actuator, absorption, parameter
/// variation, field transport and sweep figures; no per-scenario or map figures) or none.
enum class Figures { all, summary, none };

/// Runs the study in `study_path` (empty: the built-in default) into `out_dir`. Progress on
/// stderr; returns the exit status. The report shows the figures that were drawn.
int run_study(const std::string& study_path, const std::string& out_dir, int threads_override, Figures figures = Figures::all);

/// `photocharge optimize`: the study's [optimize] search (NLopt's BOBYQA or COBYLA), each
/// evaluation a point of the study run into a scratch folder; writes optimize.json, history.csv,
/// the start's and the optimum's point folders (start/, optimum/), figures/convergence.png and
/// report.md / report.html into `out_dir`. Progress on stderr; returns the exit status.
int run_optimize(const std::string& study_path, const std::string& out_dir, int threads_override, Figures figures = Figures::all);

/// `photocharge sensitivity`: the study's trace, field and plants once, then the Sobol indices of
/// the plants' numbers (and of the [uncertainty] scenario's steady errors) over its [uncertainty]
/// inputs; writes the study's files with uncertainty.json, uncertainty-design.csv,
/// sensitivity.csv, sensitivity.json, figures/sensitivity.png and report.md / report.html.
int run_sensitivity(const std::string& study_path, const std::string& out_dir, int threads_override, Figures figures = Figures::all);

/// The built-in scenarios a STUDY.toml may name in [scenarios] (`run --list-scenarios`): name,
/// duration, noise and controllers of each, as text.
std::string builtin_scenarios_text();

/// Reads and validates a STUDY.toml without running it (throws InputError).
void validate_study_file(const std::string& study_path);

}  // namespace photocharge::study
