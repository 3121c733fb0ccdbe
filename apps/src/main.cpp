// The photocharge command line: one binary, subcommands (DESIGN.md "Command line contract").
// Exit status: 0 success, 2 bad input or usage, 1 any other failure.
#include <csignal>
#include <iostream>

#include "commands.hpp"
#include "photocharge/apps/version.hpp"
#include "photocharge/geometry/error.hpp"


int main(int argc, char** argv) {
  using namespace photocharge;
  CLI::App app{"photocharge: UV charge management of free-falling test masses", "photocharge"};
  app.set_version_flag("--version", std::string(photocharge::version));
  app.require_subcommand(1);
  cli::Action run;
  cli::add_geometry(app, run);
  cli::add_inspect(app, run);
  cli::add_trace(app, run);
  cli::add_emission(app, run);
  cli::add_linearize(app, run);
  cli::add_simulate(app, run);
  cli::add_run(app, run);
  cli::add_bench(app, run);
  std::signal(SIGINT, cli::on_stop_signal);
  std::signal(SIGTERM, cli::on_stop_signal);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "photocharge: error: " << e.what() << "\n";
    return 2;
  }
  try {
    return run ? run() : 2;
  } catch (const InputError& e) {
    std::cerr << "photocharge: error: " << e.located() << "\n";
    return 2;
  } catch (const Interrupted&) {
    std::cerr << "photocharge: error: interrupted; no output was written\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "photocharge: error: " << e.what() << "\n";
    return 1;
  }
}
