#pragma once
// Process services of every long operation: stop requests (SIGINT / SIGTERM through a watchdog
// thread, or the Python module's KeyboardInterrupt), warnings on stderr, thread counts, work
// spread over threads, and child programs started without a shell.
#include <atomic>
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

namespace photocharge::services {

/// Set by SIGINT / SIGTERM; long runs check it and stop without writing output.
const std::atomic<bool>& stop_flag();
/// Sets / clears the stop flag from inside the process (the Python module's KeyboardInterrupt).
void request_stop();
void clear_stop();
/// Throws Interrupted when a stop was asked for.
void throw_if_stopped();
/// How long a command has to stop by itself after SIGINT / SIGTERM before the process removes
/// its temporary outputs and ends (exit 1).
inline constexpr int kStopGraceMs = 800;
/// Blocks SIGINT / SIGTERM in every thread and starts the watchdog that receives them. Call first
/// in main, before any thread exists.
void install_stop_signals();
/// Called when main returns: the watchdog no longer ends the process.
void finish_process();
/// Runs a program without a shell (argv[0] is a path or a name looked up in PATH), stdin from /dev/null, stdout
/// and stderr to log_path ("" = /dev/null); returns its exit status (-1 if it could not start
/// or was killed by a signal). A stop request kills it and throws Interrupted.
int run_program(const std::vector<std::string>& argv, const std::string& log_path);

/// A program started without a shell that runs beside the caller: its stdin a connection from
/// the caller (lines sent with send()), stdout and stderr to log_path. wait() ends its input and
/// waits for it; a stop request kills it (wait() then throws Interrupted), and so does the
/// destructor of one that was not waited for.
class ChildProgram {
 public:
  ChildProgram(const std::vector<std::string>& argv, const std::string& log_path);
  ~ChildProgram();
  ChildProgram(const ChildProgram&) = delete;
  ChildProgram& operator=(const ChildProgram&) = delete;
  /// Whether it started (and has not been waited for).
  bool running() const { return pid_ > 0; }
  /// Writes line and a newline to its stdin; false when it cannot read them (ended or not started).
  bool send(const std::string& line);
  /// Ends its stdin and waits: its exit status (-1 if it did not start or a signal killed it).
  int wait();

 private:
  int pid_ = -1;
  int input_fd_ = -1;
};

/// A thread count as asked for (0 = all cores), capped at 4 x the cores with a warning; a
/// negative one is an InputError naming `what`.
int cap_threads(long long requested, const std::string& what);

/// Runs work(i) for i in [0, n) on `workers` threads (the caller's among them). After a failure
/// no further index starts; the failure of the lowest index is rethrown, so which error is
/// reported does not depend on the threads.
void parallel_indices(std::size_t n, int workers, const std::function<void(std::size_t)>& work);

/// "photocharge: warning: ..." on stderr (rank 0 only under mpirun), kept for the report.
void warn(const std::string& what);
/// How many warnings this process has printed; the ones after a count (a study's, for its report).
std::size_t warning_count();
std::vector<std::string> warnings_since(std::size_t mark);

}  // namespace photocharge::services
