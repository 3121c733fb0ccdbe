// photocharge optimize STUDY.toml [--out DIR] [--threads T] [--figures all|none]: the study's
// [optimize] search (photocharge::study).
#include <memory>
#include <string>

#include "cli.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/study/study.hpp"

namespace photocharge::cli {

void add_optimize(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("optimize", "Derivative-free optimisation of a study's design ([optimize] in STUDY.toml: NLopt's BOBYQA or COBYLA)");
  struct Opts {
    std::string study, out = "photocharge-optimum";
    int threads = 0;
    std::string figures = "all";
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("STUDY", o->study, "STUDY.toml with an [optimize] table")->required();
  cmd->add_option("--out", o->out, "output folder (default photocharge-optimum)");
  cmd->add_option("--threads", o->threads, "worker threads of each evaluation (default: the study's [trace] threads, else all cores)");
  cmd->add_option("--figures", o->figures, "all (default: the convergence figure) or none");
  cmd->callback([o, &run] {
    run = [o]() {
      if (o->figures != "all" && o->figures != "none") throw InputError("--figures must be all or none (not '" + o->figures + "')");
      return study::run_optimize(o->study, o->out, o->threads, o->figures == "all" ? study::Figures::all : study::Figures::none);
    };
  });
}

}  // namespace photocharge::cli
