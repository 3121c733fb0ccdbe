#include <sched.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <iostream>
#include <mutex>
#include <set>
#include <exception>
#include <thread>

#include "photocharge/services/runtime.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/common/spawn.hpp"
#include "photocharge/common/error.hpp"

namespace photocharge::services {

namespace {
std::atomic<bool> g_stop{false};
// 0 running, 1 main is returning, 2 the watchdog ends the process.
std::atomic<int> g_state{0};
std::mutex g_children_mu;
std::set<pid_t> g_children;  // guarded by g_children_mu
sigset_t g_stop_signals;

void kill_children() {
  std::unique_lock<std::mutex> lock(g_children_mu, std::try_to_lock);
  if (!lock.owns_lock()) return;
  for (pid_t p : g_children) ::kill(p, SIGKILL);
}

/// Waits for SIGINT / SIGTERM; sets the stop flag; a second later, if the command has not
/// stopped by itself, removes its temporaries, kills its children and ends the process.
void watchdog() {
  int sig = 0;
  while (sigwait(&g_stop_signals, &sig) != 0) {
  }
  g_stop.store(true);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(kStopGraceMs);
  while (std::chrono::steady_clock::now() < deadline) {
    if (g_state.load() != 0) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  int expected = 0;
  if (!g_state.compare_exchange_strong(expected, 2)) return;
  kill_children();
  io::remove_temporaries(/*ending_process=*/true);
  static const char msg[] = "photocharge: error: interrupted; no output was written\n";
  if (mpi::rank() == 0) (void)!::write(2, msg, sizeof msg - 1);  // under mpirun: once, from rank 0
  ::_exit(1);
}
}  // namespace

int cap_threads(long long requested, const std::string& what) {
  if (requested < 0) throw InputError(what + " must be >= 0 (0 = all cores)");
  const long long cores = std::max(1u, std::thread::hardware_concurrency());
  const long long cap = 4 * cores;
  if (requested > cap) {
    warn(what + " " + std::to_string(requested) + " is more than 4 x the " + std::to_string(cores) + " cores; using " + std::to_string(cap));
    return static_cast<int>(cap);
  }
  return static_cast<int>(requested);
}

void parallel_indices(std::size_t n, int workers, const std::function<void(std::size_t)>& work) {
  std::vector<std::exception_ptr> failures(n);
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false};
  auto run = [&] {
    for (std::size_t i; !failed.load() && (i = next.fetch_add(1)) < n;) {
      try {
        work(i);
      } catch (...) {
        failures[i] = std::current_exception();
        failed.store(true);
      }
    }
  };
  const std::size_t w = std::min<std::size_t>(n, static_cast<std::size_t>(std::max(1, workers)));
  std::vector<std::thread> pool;
  for (std::size_t k = 1; k < w; ++k) pool.emplace_back(run);
  run();
  for (auto& t : pool) t.join();
  for (const auto& f : failures)
    if (f) std::rethrow_exception(f);
}

namespace {
std::mutex g_warnings_mu;
std::vector<std::string> g_warnings;  // guarded by g_warnings_mu: every warning this process printed
}  // namespace

void warn(const std::string& what) {
  if (mpi::rank() != 0) return;  // under mpirun every rank reads the same inputs: rank 0 says it once
  {
    const std::lock_guard<std::mutex> lock(g_warnings_mu);
    g_warnings.push_back(what);
  }
  std::cerr << "photocharge: warning: " << what << "\n";
}

std::size_t warning_count() {
  const std::lock_guard<std::mutex> lock(g_warnings_mu);
  return g_warnings.size();
}

std::vector<std::string> warnings_since(std::size_t mark) {
  const std::lock_guard<std::mutex> lock(g_warnings_mu);
  if (mark >= g_warnings.size()) return {};
  return {g_warnings.begin() + static_cast<std::ptrdiff_t>(mark), g_warnings.end()};
}
const std::atomic<bool>& stop_flag() { return g_stop; }
void request_stop() { g_stop.store(true); }
void clear_stop() { g_stop.store(false); }
void throw_if_stopped() {
  if (g_stop.load()) throw Interrupted();
}

namespace {
pthread_t g_watchdog_thread;
std::atomic<bool> g_watchdog_ready{false};
/// A thread that a library started before main (a threaded BLAS starts its pool when it is
/// loaded) has the stop signals unblocked, and the kernel may deliver them there: this handler
/// passes them on to the watchdog, which has them blocked and waits for them.
extern "C" void forward_stop_signal(int sig) {
  if (g_watchdog_ready.load()) pthread_kill(g_watchdog_thread, sig);
}
}  // namespace

void install_stop_signals() {
  sigemptyset(&g_stop_signals);
  sigaddset(&g_stop_signals, SIGINT);
  sigaddset(&g_stop_signals, SIGTERM);
  // Blocked in every thread started from here on (threads inherit the mask); only the watchdog
  // receives them.
  pthread_sigmask(SIG_BLOCK, &g_stop_signals, nullptr);
  std::thread w(watchdog);
  g_watchdog_thread = w.native_handle();
  g_watchdog_ready.store(true);
  w.detach();
  struct sigaction sa {};
  sa.sa_handler = forward_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

void finish_process() {
  int expected = 0;
  if (!g_state.compare_exchange_strong(expected, 1))
    while (true) std::this_thread::sleep_for(std::chrono::seconds(1));  // the watchdog is ending the process
}

namespace {
/// Under mpirun every rank is bound to its own core(s) (Open MPI's default); a program rank 0
/// starts (the figures' python, while the other ranks wait asleep in mpi::finalize) would
/// inherit that binding and run its worker processes on one core. For the scope of a spawn the
/// calling thread's affinity is every CPU of the machine (the kernel keeps it within the cgroup's
/// set), so the child gets them all; the thread's own binding is restored afterwards. One
/// process without mpirun: untouched.
class AllCpusForAChild {
 public:
  AllCpusForAChild() {
    if (mpi::size() <= 1 || sched_getaffinity(0, sizeof saved_, &saved_) != 0) return;
    cpu_set_t all;
    CPU_ZERO(&all);
    const long n = std::min<long>(sysconf(_SC_NPROCESSORS_CONF), CPU_SETSIZE);
    for (long i = 0; i < n; ++i) CPU_SET(static_cast<int>(i), &all);
    active_ = sched_setaffinity(0, sizeof all, &all) == 0;
  }
  ~AllCpusForAChild() {
    if (active_) sched_setaffinity(0, sizeof saved_, &saved_);
  }
  AllCpusForAChild(const AllCpusForAChild&) = delete;
  AllCpusForAChild& operator=(const AllCpusForAChild&) = delete;

 private:
  cpu_set_t saved_{};
  bool active_ = false;
};
}  // namespace

namespace {
/// Starts argv in its own process group, registered for the stop path, stdin from stdin_fd (-1:
/// /dev/null). Returns its pid, or -1.
pid_t start_child(const std::vector<std::string>& argv, const std::string& log_path, int stdin_fd) {
  if (argv.empty()) throw std::invalid_argument("run_program: empty argv");
  SpawnIo io;
  io.stdin_fd = stdin_fd;
  io.stdout_path = log_path;
  io.stderr_to_stdout = !log_path.empty();
  io.own_process_group = true;
  int rc = 0;
  const std::lock_guard<std::mutex> lock(g_children_mu);  // registered before a stop can look
  const AllCpusForAChild cpus;
  const pid_t pid = spawn_program(argv, io, rc);
  if (rc != 0) return -1;
  g_children.insert(pid);
  return pid;
}

void kill_group(pid_t pid) {
  ::kill(-pid, SIGKILL);  // its process group: python and anything it started
  ::kill(pid, SIGKILL);
}

/// Waits for a child start_child started; a stop request kills it (killed = true).
int wait_child(pid_t pid, bool& killed) {
  int status = 0;
  killed = false;
  while (true) {
    const pid_t w = ::waitpid(pid, &status, WNOHANG);
    if (w == pid) break;
    if (w < 0 && errno != EINTR) break;
    if (g_stop.load() && !killed) {
      kill_group(pid);
      killed = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  {
    const std::lock_guard<std::mutex> lock(g_children_mu);
    g_children.erase(pid);
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}
}  // namespace

int run_program(const std::vector<std::string>& argv, const std::string& log_path) {
  const pid_t pid = start_child(argv, log_path, -1);
  if (pid < 0) return -1;
  bool killed = false;
  const int rc = wait_child(pid, killed);
  if (killed) throw Interrupted();
  return rc;
}

ChildProgram::ChildProgram(const std::vector<std::string>& argv, const std::string& log_path) {
  // A socket pair rather than a pipe: send() with MSG_NOSIGNAL to a child that has ended is an
  // error to handle, not a SIGPIPE that ends this process. Close-on-exec: no other child
  // inherits the caller's end (its input would never end).
  int fds[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, fds) != 0) return;
  pid_ = start_child(argv, log_path, fds[0]);
  ::close(fds[0]);
  if (pid_ < 0) {
    ::close(fds[1]);
    return;
  }
  input_fd_ = fds[1];
}

bool ChildProgram::send(const std::string& line) {
  if (input_fd_ < 0) return false;
  const std::string text = line + "\n";
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::send(input_fd_, text.data() + done, text.size() - done, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += static_cast<std::size_t>(n);
  }
  return true;
}

int ChildProgram::wait() {
  if (pid_ < 0) return -1;
  if (input_fd_ >= 0) ::close(input_fd_);
  input_fd_ = -1;
  const pid_t pid = pid_;
  pid_ = -1;
  bool killed = false;
  const int rc = wait_child(pid, killed);
  if (killed) throw Interrupted();
  return rc;
}

ChildProgram::~ChildProgram() {
  if (input_fd_ >= 0) ::close(input_fd_);
  if (pid_ < 0) return;
  kill_group(pid_);
  bool killed = false;
  (void)wait_child(pid_, killed);
}

}  // namespace photocharge::services
