// `photocharge sensitivity`: first-order and total Sobol indices of the plants' verdict numbers
// over a study's [uncertainty] inputs. The study's trace, capacitance, field transport and plants
// are computed once; the Saltelli design runs through the plants (study_uncertainty.cpp), with
// the [uncertainty] scenario's closed loop at every point when one is named.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <sstream>

#include "photocharge/common/error.hpp"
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

std::string csv_number(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

/// sensitivity.csv: one row per plant, output and input (an undefined output: one row, its reason).
std::string indices_csv(const json& un) {
  std::ostringstream s;
  s << "plant,output,input,first,first_lo,first_hi,total,total_lo,total_hi,undefined\n";
  const json& sj = un["sensitivity"];
  for (const char* plant : {"planar", "field"}) {
    if (!sj.contains(plant)) continue;
    for (const auto& [name, ix] : sj[plant].items()) {
      if (ix.contains("undefined")) {
        s << plant << "," << name << ",,,,,,,,\"" << ix["undefined"].get<std::string>() << "\"\n";
        continue;
      }
      for (std::size_t i = 0; i < un["inputs"].size(); ++i) {
        s << plant << "," << name << "," << un["inputs"][i]["parameter"].get<std::string>();
        for (const char* k : {"first", "first_lo", "first_hi", "total", "total_lo", "total_hi"}) s << "," << csv_number(ix[k][i].get<double>());
        s << ",\n";
      }
    }
  }
  return s.str();
}

}  // namespace

int run_sensitivity(const std::string& study_path, const std::string& out_arg, int threads_override, Figures which) {
  Timer total;
  const std::size_t warnings_mark = warning_count();
  if (mpi::size() > 1) throw InputError("sensitivity: run it as one process (the design's points share the threads)");
  if (study_path.empty()) throw InputError("sensitivity: name a STUDY.toml with an [uncertainty] table");
  if (out_arg.empty()) throw InputError("--out: the results folder is empty; name a folder");
  const fs::path out_shown(out_arg);
  remove_stale_beside(out_shown);
  StudyConfig c = read_study(study_path);
  if (!c.uncertainty)
    throw InputError(study_path, 0, 0, "has no [uncertainty] table: name the inputs ([[uncertainty.input]] parameter and distribution) whose indices to compute");
  if (!c.uncertainty->indices) {  // the command's point: the design is checked as `run` checks it with indices = true
    c.uncertainty->indices = true;
    check_uncertainty_points(*c.uncertainty, c);
  }
  if (threads_override != 0) c.threads = cap_threads(threads_override, "--threads");
  else c.threads = cap_threads(c.threads, "trace.threads");
  if (!c.sensor_path.empty()) io::check_input_file(c.sensor_path);
  std::vector<std::string> notes;
  if (!c.sweeps.empty()) notes.push_back("the study's [[sweep]] blocks are `photocharge run`'s: not run here");
  if (c.systematics) notes.push_back("the study's [systematics] is `photocharge run`'s: not run here");
  if (c.optimize) notes.push_back("the study's [optimize] is `photocharge optimize`'s: not run here");
  c.sweeps.clear();
  c.systematics.reset();
  const fs::path final_out = prepare_results_folder(out_shown);
  const fs::path out = staging_beside(final_out);
  const Uncertainty& u = *c.uncertainty;
  // The study's own pass with the [uncertainty] scenario alone (its nominal run on each plant).
  std::vector<const ScenarioSource*> scenarios;
  for (const auto& p : c.photo)
    if (p.name == u.scenario) scenarios.push_back(&p);
  PipelineRequest rq;
  rq.grs_text = c.grs_text;
  rq.emission_text = c.emission_text;
  rq.dir = out;
  rq.display_dir = out_shown;
  rq.photons = c.photons;
  rq.scenarios = scenarios;
  rq.full = true;
  int step = 0;
  int nsteps = 4 + 1 + static_cast<int>(scenarios.size()) * (c.field.transport ? 2 : 1) + (c.field.transport ? 2 : 0) + 2;
  PipelineOut o = staged_pipeline(c, rq, step, nsteps, false);
  for (const auto& n : notes) warn(n);
  const json& un = o.uncertainty;
  if (!un.contains("sensitivity")) throw std::runtime_error("sensitivity: the study's pass computed no indices (an internal error)");
  io::write_atomic((out / "sensitivity.csv").string(), indices_csv(un));
  bool drawn = false;
  std::string figure_note = "figures not drawn: --figures none";
  if (which != Figures::none) {
    Timer tf;
    switch (run_plots(out.string(), {"--sensitivity", out.string(), (out / "figures").string()})) {
      case PlotOutcome::drawn: drawn = true; figure_note = "sensitivity figure written to figures/"; break;
      case PlotOutcome::no_matplotlib: figure_note = "figures skipped: python3 with matplotlib is not available"; break;
      case PlotOutcome::failed: figure_note = "figures failed: see plots.log"; break;
    }
    progress(++step, nsteps, figure_note.substr(0, 44), tf.s());
  }
  std::ostringstream r;
  r << "# photocharge sensitivity\n\n";
  r << "Study " << products::md_code(study_path) << ", photocharge " << photocharge::version << ", trace seed " << c.seed << ", " << c.photons
    << " photons per source; the design's Sobol sequence seed " << u.seed + 1 << ". The study's sensor, trace, capacitance"
    << (o.field.ran ? ", field and photoelectrons" : "") << " are computed once; each point of the design is the study's emission config with the "
    << "point's values, through " << (un.contains("field") ? "both plants" : "the planar plant")
    << (u.scenario.empty() ? "" : ", and the scenario " + products::md_code(u.scenario) + " on each") << ".\n\n";
  r << "Nominal plants: planar ρ+ " << g3(o.plant.rho_pos_mV_per_s) << " / ρ− " << g3(o.plant.rho_neg_mV_per_s) << " mV/s";
  if (o.field.ran)
    r << "; field ρ+ " << products::pm(o.field.plant.rho_pos_mV_per_s, o.field.rho_pos_stderr_mV_per_s) << " / ρ− "
      << products::pm(o.field.plant.rho_neg_mV_per_s, o.field.rho_neg_stderr_mV_per_s) << " mV/s";
  r << ".\n\n";
  r << plant_uncertainty_markdown(un, drawn);
  if (!drawn) r << products::md_text(figure_note) << ".\n\n";
  r << "The indices per plant, output and input: `sensitivity.csv`; every point of the design: `uncertainty-design.csv`.\n\n";
  std::vector<std::string> warnings;
  for (const auto& w : warnings_since(warnings_mark))
    if (std::find(warnings.begin(), warnings.end(), w) == warnings.end()) warnings.push_back(w);
  if (!warnings.empty()) {
    r << "## Warnings\n\n";
    for (const auto& w : warnings) r << "- " << products::md_text(w) << "\n";
    r << "\n";
  }
  r << "Wall time " << g3(total.s()) << " s.\n";
  json sj = {{"format", "photocharge.sensitivity/1"}, {"version", photocharge::version}, {"study", study_path}, {"seed", c.seed},
             {"photons_per_source", c.photons}, {"threads", c.threads}, {"uncertainty", "uncertainty.json"}, {"indices", "sensitivity.csv"},
             {"points", "uncertainty-design.csv"}, {"wall_time_s", total.s()}};
  io::require_finite(sj, study_path);
  io::write_atomic((out / "sensitivity.json").string(), sj.dump(1) + "\n");
  io::write_atomic((out / "report.md").string(), r.str());
  io::write_atomic((out / "report.html").string(), report_html(r.str(), report_figures(out / "figures"), nullptr, "photocharge sensitivity: " + study_path));
  throw_if_stopped();
  move_into_place(out, final_out);
  std::fprintf(stderr, "photocharge: sensitivity done in %.1f s; report: %s\n", total.s(), (out_shown / "report.md").string().c_str());
  return 0;
}

}  // namespace photocharge::study
