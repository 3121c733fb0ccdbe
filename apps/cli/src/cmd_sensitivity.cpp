// photocharge sensitivity STUDY.toml [--out DIR] [--threads T] [--figures all|none]: Sobol indices
// of the plants' numbers over the study's [uncertainty] inputs (photocharge::study).
#include <memory>
#include <string>

#include "cli.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/study/study.hpp"

namespace photocharge::cli {

void add_sensitivity(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("sensitivity", "First-order and total Sobol indices of the plants' numbers over a study's [uncertainty] inputs");
  struct Opts {
    std::string study, out = "photocharge-sensitivity";
    int threads = 0;
    std::string figures = "all";
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("STUDY", o->study, "STUDY.toml with an [uncertainty] table")->required();
  cmd->add_option("--out", o->out, "output folder (default photocharge-sensitivity)");
  cmd->add_option("--threads", o->threads, "worker threads (default: the study's [trace] threads, else all cores)");
  cmd->add_option("--figures", o->figures, "all (default: the indices' bar chart) or none");
  cmd->callback([o, &run] {
    run = [o]() {
      if (o->figures != "all" && o->figures != "none") throw InputError("--figures must be all or none (not '" + o->figures + "')");
      return study::run_sensitivity(o->study, o->out, o->threads, o->figures == "all" ? study::Figures::all : study::Figures::none);
    };
  });
}

}  // namespace photocharge::cli
