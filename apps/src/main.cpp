// The photocharge command line: one binary, subcommands (DESIGN.md "Command line contract").
// Exit status: 0 success, 2 bad input or usage, 1 any other failure.
#include <csignal>
#include <cstdlib>
#include <string>
#include <iostream>

#include "commands.hpp"
#include "photocharge/apps/files.hpp"
#include "photocharge/apps/version.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/common/error.hpp"


namespace {
int run_main(int argc, char** argv) {
  using namespace photocharge;
  CLI::App app{"photocharge: UV charge management of free-falling test masses", "photocharge"};
  app.set_version_flag("--version", std::string(photocharge::version));
  app.require_subcommand(1);
  cli::Action run;
  cli::add_geometry(app, run);
  cli::add_inspect(app, run);
  cli::add_trace(app, run);
  cli::add_table(app, run);
  cli::add_map(app, run);
  cli::add_capacitance(app, run);
  cli::add_emission(app, run);
  cli::add_linearize(app, run);
  cli::add_simulate(app, run);
  cli::add_run(app, run);
  cli::add_bench(app, run);
  // An unknown first word is named as such (CLI11 would only say that a subcommand is required).
  if (argc > 1 && argv[1][0] != '-') {
    bool known = false;
    std::string names;
    for (const auto* sub : app.get_subcommands([](const CLI::App*) { return true; })) {
      known |= sub->get_name() == argv[1];
      names += (names.empty() ? "" : " | ") + sub->get_name();
    }
    if (!known) {
      std::cerr << "photocharge: error: unknown subcommand '" << argv[1] << "' (" << names << ")\n";
      return 2;
    }
  }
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
    io::remove_temporaries();
    std::cerr << "photocharge: error: " << e.located() << "\n";
    return 2;
  } catch (const Interrupted&) {
    io::remove_temporaries();
    std::cerr << "photocharge: error: interrupted; no output was written\n";
    return 1;
  } catch (const std::bad_alloc&) {
    io::remove_temporaries();
    std::cerr << "photocharge: error: out of memory (an input asks for more than this machine has; see docs/errors.md for the limits)\n";
    return 1;
  } catch (const std::exception& e) {
    io::remove_temporaries();
    std::cerr << "photocharge: error: " << e.what() << "\n";
    return 1;
  }
}
}  // namespace

int main(int argc, char** argv) {
  // The out-of-process mesh importer is this binary again (DESIGN: assimp hang guard).
  if (argc == 5 && std::string(argv[1]) == "__import-mesh")
    return photocharge::run_mesh_import_helper(argv[2], std::strtod(argv[3], nullptr), std::strtol(argv[4], nullptr, 10));
  photocharge::set_mesh_import_helper("/proc/self/exe");
  photocharge::cli::install_stop_signals();
  const int rc = run_main(argc, argv);
  std::cout.flush();
  photocharge::cli::finish_process();
  return rc;
}
