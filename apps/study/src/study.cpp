// `photocharge run`: the end-to-end study. Configuration, pipeline and report are in
// study_config.cpp, study_pipeline.cpp and study_report.cpp; this file runs them into a staging
// folder and moves the finished study into place.
#include "photocharge/study/study.hpp"

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <sstream>

#include "photocharge/io/builtin_data.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/toml_edit.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/spawn.hpp"
#include "study_internal.hpp"

namespace photocharge::study {

void progress(int i, int n, const std::string& what, double s) {
  if (mpi::rank() != 0) return;
  std::fprintf(stderr, "[%d/%d] %-44s %7.2f s\n", i, n, what.c_str(), s);
}


fs::path prepare_results_folder(const fs::path& shown) {
  std::error_code ec;
  const fs::path abs = fs::weakly_canonical(fs::absolute(shown), ec);
  if (ec) throw InputError(shown.string(), 0, 0, "cannot resolve the output folder: " + ec.message());
  fs::path target = abs;
  if (target.filename().empty()) target = target.parent_path();
  if (target == target.root_path()) throw InputError(shown.string(), 0, 0, "cannot use the root folder as a results folder");
  if (fs::exists(target, ec)) {
    if (!fs::is_directory(target, ec)) throw InputError(shown.string(), 0, 0, "exists and is not a folder");
    if (!fs::is_empty(target, ec) && !fs::exists(target / "study.json", ec) && !fs::exists(target / "optimize.json", ec) &&
        !fs::exists(target / "sensitivity.json", ec))
      throw InputError(shown.string(), 0, 0,
                       "exists, is not empty and holds no photocharge study (no study.json); refusing to replace it: choose a new folder");
  }
  for (const auto& in : io::recorded_inputs())
    if (io::path_within(in, target.string()))
      throw InputError(shown.string(), 0, 0, "holds one of this study's inputs (" + in + "); a run replaces the whole folder: choose another");
  io::make_directory(target.parent_path().string());
  return target;
}

void remove_stale_beside(const fs::path& shown) {
  std::error_code ec;
  const fs::path parent = fs::absolute(shown, ec).parent_path();
  if (!ec && fs::is_directory(parent, ec)) io::remove_stale_staging(parent.string());
}

fs::path staging_beside(const fs::path& final_out) {
  std::string hidden = ".";  // appended, not "." + string&& (GCC 12's -Wrestrict false positive)
  hidden += final_out.filename().string();
  hidden += ".pc" + std::to_string(::getpid()) + ".staging";
  const fs::path out = final_out.parent_path() / hidden;
  std::error_code ec;
  fs::remove_all(out, ec);
  io::register_temporary(out.string());
  return out;
}

PipelineOut staged_pipeline(const StudyConfig& c, const PipelineRequest& rq, int& step, int& nsteps, bool quiet) {
  try {
    return pipeline(c, rq, step, nsteps, quiet);
  } catch (const InputError& e) {  // a file of the run named where it will be, not in the staging folder
    const std::string out = rq.dir.string(), shown = rq.display_dir.string();
    std::string file = e.file();
    if (file.rfind(out, 0) == 0) file = (rq.display_dir / fs::path(file).lexically_relative(rq.dir)).string();
    std::string what = e.what();
    for (auto p = what.find(out); p != std::string::npos; p = what.find(out, p + shown.size())) what.replace(p, out.size(), shown);
    throw InputError(file, e.line(), e.column(), what);
  }
}

void move_into_place(const fs::path& staging, const fs::path& final_out) {
  const io::CommitSection hold;  // a stop waits until both renames are done
  std::error_code ec;
  std::string hidden = ".";  // appended, not "." + string&& (GCC 12's -Wrestrict false positive)
  hidden += final_out.filename().string();
  hidden += ".pc" + std::to_string(::getpid()) + ".old";
  const fs::path old = final_out.parent_path() / hidden;
  const bool had = fs::exists(final_out, ec);
  if (had) {
    fs::remove_all(old, ec);
    fs::rename(final_out, old, ec);
    if (ec) throw io::IoError(final_out.string() + ": cannot move the previous results aside: " + ec.message());
    io::register_temporary(old.string());
  }
  fs::rename(staging, final_out, ec);
  if (ec) {
    std::error_code ec2;
    if (had) fs::rename(old, final_out, ec2);
    throw io::IoError(final_out.string() + ": cannot move the results into place: " + ec.message());
  }
  io::unregister_temporary(staging.string());
  if (had) {
    fs::remove_all(old, ec);
    io::unregister_temporary(old.string());
  }
}

/// The figures: plots.py run by Debian's python3 (matplotlib installs there; a PATH python3 may
/// lack it), without a shell: the folder name goes to python as one argument, whatever
/// characters it holds. Returns whether they were drawn and a note for the report.
static std::pair<bool, std::string> draw_figures(const fs::path& out, Figures which, std::unique_ptr<FigureSession>& session) {
  if (which == Figures::none) return {false, "figures not drawn: --figures none"};
  std::vector<std::string> args{out.string()};
  if (which == Figures::summary) args.emplace_back("--summary");
  switch (session ? session->finish() : run_plots(out.string(), args)) {
    case PlotOutcome::drawn: return {true, which == Figures::summary ? "summary figures written to figures/" : "figures written to figures/"};
    case PlotOutcome::no_matplotlib: return {false, "figures skipped: python3 with matplotlib is not available"};
    case PlotOutcome::failed: break;
  }
  return {false, "figures failed: see plots.log"};
}

void validate_study_file(const std::string& study_path) { (void)read_study(study_path); }

int run_study(const std::string& study_path, const std::string& out_arg, int threads_override, Figures which) {
  Timer total;
  const std::size_t warnings_mark = warning_count();
  if (out_arg.empty()) throw InputError("--out: the results folder is empty; name a folder");
  const fs::path out_shown(out_arg);
  if (mpi::rank() == 0) remove_stale_beside(out_shown);  // what a killed run left (before any check can stop this run)
  StudyConfig c = study_path.empty() ? default_study() : read_study(study_path);
  if (threads_override != 0) c.threads = cap_threads(threads_override, "--threads");
  else c.threads = cap_threads(c.threads, "trace.threads");
  if (!c.sensor_path.empty()) io::check_input_file(c.sensor_path);  // recorded: it may not lie in the results folder
  // Under mpirun every rank runs the study's own pipeline (each needs its trace for the sweep
  // points that reuse it) and its share of the sweep points; rank 0 alone writes the results,
  // the others work in a private temporary folder that is removed when they are done.
  const bool root = mpi::rank() == 0;
  const fs::path final_out = root ? prepare_results_folder(out_shown) : fs::path();
  // The study is built in a staging folder beside the results and moved into place only when
  // complete: an interrupted or failed run leaves the previous results as they were.
  fs::path out;
  if (root) {
    out = staging_beside(final_out);
  } else {
    out = fs::temp_directory_path() / ("photocharge-rank" + std::to_string(mpi::rank()) + "-" + std::to_string(::getpid()));
    std::error_code ec;
    fs::remove_all(out, ec);
    io::register_temporary(out.string());
  }
  std::error_code rm_ec;
  std::vector<const ScenarioSource*> all;
  for (const auto& s : c.linear) all.push_back(&s);
  for (const auto& s : c.photo) all.push_back(&s);
  const std::size_t sweep_points = study::sweep_points(c).size();
  const int field_steps = c.field.transport ? 2 + static_cast<int>(c.photo.size()) : 0;
  int nsteps = 4 + static_cast<int>(all.size()) + 1 + (sweep_points ? 1 : 0) + (c.systematics ? 2 : 0) + (c.uncertainty ? 1 : 0) + field_steps;
  int step = 0;
  PipelineRequest rq;
  rq.grs_text = c.grs_text;
  rq.emission_text = c.emission_text;
  rq.dir = out;
  rq.display_dir = out_shown;
  rq.photons = c.photons;
  rq.scenarios = all;
  rq.full = true;
  // The figures' python starts once the trace's and the emission's files are written and draws
  // their figures while the field and the scenarios run (TetGen's meshing leaves a core free).
  std::unique_ptr<FigureSession> figures_session;
  if (root && which != Figures::none)
    rq.after_emission = [&] { figures_session = std::make_unique<FigureSession>(out.string(), which == Figures::summary); };
  if (root && which == Figures::all)
    rq.after_scenario = [&](const std::string& name) {
      if (figures_session) figures_session->scenario_written(name);
    };
  if (root && which == Figures::all)
    rq.after_field_scenario = [&](const std::string& name) {
      if (figures_session) figures_session->scenario_written(name, true);
    };
  PipelineOut o = staged_pipeline(c, rq, step, nsteps, !root);
  nsteps = step + (sweep_points ? 1 : 0) + 1;  // what is left: the sweep, the figures
  // Scenarios the pipeline skipped (a design property, in the report) leave the list.
  std::erase_if(all, [&](const ScenarioSource* s) { return !o.metrics.count(s->name); });

  std::vector<Stage> stages = o.stages;
  SweepOutcome sweep;
  if (sweep_points) {
    Timer tw;
    sweep = run_sweeps(c, o, out, out_shown);
    if (!root) {
      fs::remove_all(out, rm_ec);
      io::unregister_temporary(out.string());
      return 0;
    }
    stages.push_back({"sweep", tw.s()});
    progress(++step, nsteps, "sweep (" + std::to_string(sweep_points) + " points, " + std::to_string(sweep.traces) + " traced)", tw.s());
  }
  if (!root) {  // no sweep: the other ranks have nothing to add
    fs::remove_all(out, rm_ec);
    io::unregister_temporary(out.string());
    return 0;
  }
  Timer tf;
  const auto [figures, figure_note] = draw_figures(out, which, figures_session);
  stages.push_back({"figures", tf.s()});
  progress(++step, nsteps, figure_note.substr(0, 44), tf.s());

  // Report, from the data written above.
  Timer tr;
  ReportInputs ri{study_path, c, o, all, stages, figures, figure_note, sweep.csv, sweep.notes, 1 + sweep.traces, warnings_since(warnings_mark),
                  out / "figures"};
  std::string report = report_markdown(ri);
  stages.push_back({"report", tr.s()});
  const json sj = study_json(ri, total.s());
  io::write_atomic((out / "study.json").string(), sj.dump(1) + "\n");
  report += "Wall time " + g3(total.s()) + " s (stages in `study.json`).\n";
  io::write_atomic((out / "report.md").string(), report);
  io::write_atomic((out / "report.html").string(),
                   report_html(report, report_figures(out / "figures"), o.view.is_null() ? nullptr : &o.view, "photocharge study: " + (study_path.empty() ? std::string("built-in default") : study_path)));
  throw_if_stopped();
  move_into_place(out, final_out);
  std::fprintf(stderr, "photocharge: study done in %.1f s; report: %s\n", total.s(), (out_shown / "report.md").string().c_str());
  return 0;
}

}  // namespace photocharge::study
