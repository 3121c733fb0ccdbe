// The photocharge command line: one binary, subcommands (DESIGN.md "Command line contract").
// Exit status: 0 success, 2 bad input or usage, 1 any other failure.
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <thread>
#include <cstdlib>
#include <string>
#include <iostream>

#include "cli.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/common/error.hpp"


namespace {
// A failing rank other than 0 says why only if the job is still there 2 s later: when every rank
// fails alike (the same bad input), rank 0's one line is the message and mpirun stops the rest.
std::string g_deferred_error;

/// One whole line in one write(2): under mpirun, Open MPI's own text on the same stderr can then
/// come before or after it but never inside it.
void write_line(const std::string& line) {
  std::cerr.flush();
  const std::string text = line.back() == '\n' ? line : line + "\n";
  for (std::size_t off = 0; off < text.size();) {
    const ssize_t w = ::write(2, text.data() + off, text.size() - off);
    if (w <= 0) break;
    off += static_cast<std::size_t>(w);
  }
}

void report(const std::string& line) {
  if (photocharge::services::mpi::rank() == 0) write_line(line);
  else g_deferred_error = "photocharge: error: rank " + std::to_string(photocharge::services::mpi::rank()) + ": " + line.substr(20) + "\n";
}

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
  cli::add_view(app, run);
  cli::add_capacitance(app, run);
  cli::add_field(app, run);
  cli::add_electrons(app, run);
  cli::add_emission(app, run);
  cli::add_linearize(app, run);
  cli::add_simulate(app, run);
  cli::add_run(app, run);
  cli::add_optimize(app, run);
  cli::add_sensitivity(app, run);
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
    report(std::string("photocharge: error: ") + e.what());
    return 2;
  }
  // Under mpirun with more than one rank: the subcommands that distribute their work; any other
  // would run N times and write its outputs N times.
  if (services::mpi::size() > 1) {
    const auto subs = app.get_subcommands();
    const std::string name = subs.empty() ? std::string() : subs.front()->get_name();
    if (name != "trace" && name != "simulate" && name != "run") {
      if (services::mpi::rank() == 0)
        write_line("photocharge: error: '" + name + "' does not run on several MPI ranks (trace, simulate and run do); run it as one process");
      return 2;
    }
  }
  try {
    return run ? run() : 2;
  } catch (const InputError& e) {
    io::remove_temporaries();
    report("photocharge: error: " + e.located());
    return 2;
  } catch (const Interrupted&) {
    io::remove_temporaries();
    report("photocharge: error: interrupted; no output was written");
    return 1;
  } catch (const std::bad_alloc&) {
    io::remove_temporaries();
    report("photocharge: error: out of memory (an input asks for more than this machine has; see docs/errors.md for the limits)");
    return 1;
  } catch (const std::exception& e) {
    io::remove_temporaries();
    report(std::string("photocharge: error: ") + e.what());
    return 1;
  }
}
}  // namespace

int main(int argc, char** argv) {
  // The out-of-process mesh importer is this binary again (DESIGN: assimp hang guard).
  if (argc == 5 && std::string(argv[1]) == "__import-mesh")
    return photocharge::run_mesh_import_helper(argv[2], std::strtod(argv[3], nullptr), std::strtol(argv[4], nullptr, 10));
  photocharge::set_mesh_import_helper("/proc/self/exe");
  photocharge::services::install_stop_signals();
  photocharge::services::mpi::init(&argc, &argv);
  const int rc = run_main(argc, argv);
  std::cout.flush();
  std::cerr.flush();
  // A rank that fails ends the whole job (the others may wait in a collective): MPI_Abort with
  // its status; mpirun then stops every rank, and rank 0 has written nothing.
  if (rc != 0 && photocharge::services::mpi::size() > 1) {
    if (!g_deferred_error.empty()) {
      std::this_thread::sleep_for(std::chrono::seconds(2));
      write_line(g_deferred_error);
    }
    photocharge::services::mpi::abort_job(rc);
  }
  photocharge::services::mpi::finalize();
  photocharge::services::finish_process();
  return rc;
}
