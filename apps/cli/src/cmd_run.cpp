// photocharge run [STUDY.toml] [--out DIR] [--threads T] [--figures all|summary|none]: the end-to-end study (photocharge::study).
#include <cstdio>
#include <memory>
#include <string>

#include "cli.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/study/study.hpp"

namespace photocharge::cli {

void add_run(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("run", "End-to-end study: geometry -> trace -> emission -> control -> figures and report");
  struct Opts {
    std::string study, out = "photocharge-results";
    int threads = 0;
    bool list = false;
    std::string figures = "all";
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("STUDY", o->study, "STUDY.toml (default: the built-in study on the default sensor)");
  cmd->add_option("--out", o->out, "output folder (default photocharge-results)");
  cmd->add_option("--threads", o->threads, "worker threads for the trace and the scenarios (default: the study's [trace] threads, else all cores)");
  cmd->add_option("--figures", o->figures, "all (default), summary (actuator, absorption, variation, field and sweep figures) or none");
  cmd->add_flag("--list-scenarios", o->list, "list the built-in scenarios a STUDY.toml may name in [scenarios] and exit");
  cmd->callback([o, &run] {
    run = [o]() {
      if (o->list) {
        std::fputs(study::builtin_scenarios_text().c_str(), stdout);
        return 0;
      }
      if (o->figures != "all" && o->figures != "summary" && o->figures != "none")
        throw InputError("--figures must be all, summary or none (not '" + o->figures + "')");
      const study::Figures f = o->figures == "all" ? study::Figures::all : o->figures == "summary" ? study::Figures::summary : study::Figures::none;
      return study::run_study(o->study, o->out, o->threads, f);
    };
  });
}

}  // namespace photocharge::cli
