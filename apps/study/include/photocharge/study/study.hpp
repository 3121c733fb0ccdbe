#pragma once
// `photocharge run`: the end-to-end study (geometry -> trace -> emission -> linearisation ->
// closed loop on the linear and the photoemission plants -> figures -> report), and sweeps.
#include <string>

namespace photocharge::study {

/// Runs the study in `study_path` (empty: the built-in default) into `out_dir`. Progress on
/// stderr; returns the exit status.
int run_study(const std::string& study_path, const std::string& out_dir, int threads_override);

/// The built-in scenarios a STUDY.toml may name in [scenarios] (`run --list-scenarios`): name,
/// duration, noise and controllers of each, as text.
std::string builtin_scenarios_text();

/// Reads and validates a STUDY.toml without running it (throws InputError).
void validate_study_file(const std::string& study_path);

}  // namespace photocharge::study
