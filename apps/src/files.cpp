#include "photocharge/apps/files.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <set>
#include <utility>

#include "photocharge/common/error.hpp"

namespace photocharge::io {

namespace fs = std::filesystem;

namespace {

std::mutex g_mu;
std::set<std::pair<dev_t, ino_t>> g_input_ids;  // guarded by g_mu
std::vector<std::string> g_input_paths;          // guarded by g_mu
std::set<std::string> g_temporaries;             // guarded by g_mu
std::atomic<unsigned> g_counter{0};

std::string errno_text() { return std::strerror(errno); }

std::string mib(std::uint64_t bytes) { return std::to_string(bytes >> 20) + " MiB"; }

void record_input(const std::string& path, const struct stat& st) {
  std::error_code ec;
  const fs::path canon = fs::weakly_canonical(path, ec);
  const std::lock_guard<std::mutex> lock(g_mu);
  if (g_input_ids.insert({st.st_dev, st.st_ino}).second) g_input_paths.push_back(ec ? path : canon.string());
}

bool is_input(const struct stat& st) {
  const std::lock_guard<std::mutex> lock(g_mu);
  return g_input_ids.count({st.st_dev, st.st_ino}) > 0;
}

/// The file an output path really names: a symlink is followed (a dangling one is refused).
std::string resolve_output(const std::string& path) {
  struct stat lst{};
  if (::lstat(path.c_str(), &lst) != 0 || !S_ISLNK(lst.st_mode)) return path;
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) throw InputError(path, 0, 0, "is a symlink to nothing (dangling); refusing to write through it");
  std::error_code ec;
  const fs::path target = fs::canonical(path, ec);
  if (ec) throw InputError(path, 0, 0, "cannot resolve the symlink: " + ec.message());
  return target.string();
}

}  // namespace

void check_input_file(const std::string& path, std::uint64_t limit) {
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) throw InputError(path, 0, 0, "cannot open file: " + errno_text());
  if (S_ISDIR(st.st_mode)) throw InputError(path, 0, 0, "is a folder, not a file");
  if (!S_ISREG(st.st_mode)) throw InputError(path, 0, 0, "not a regular file (a device, FIFO or socket cannot be an input)");
  if (static_cast<std::uint64_t>(st.st_size) > limit)
    throw InputError(path, 0, 0, "the file is larger than the " + mib(limit) + " limit for this kind of input");
  record_input(path, st);
}

std::string read_file(const std::string& path, std::uint64_t limit) {
  check_input_file(path, limit);
  // O_NONBLOCK: if the file was swapped for a FIFO since the check, the open does not block.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) throw InputError(path, 0, 0, "cannot open file: " + errno_text());
  struct stat st{};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw InputError(path, 0, 0, "not a regular file (a device, FIFO or socket cannot be an input)");
  }
  std::string data;
  data.reserve(static_cast<std::size_t>(st.st_size));
  char buf[1 << 16];
  while (true) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const std::string why = errno_text();
      ::close(fd);
      throw InputError(path, 0, 0, "cannot read file: " + why);
    }
    if (n == 0) break;
    data.append(buf, static_cast<std::size_t>(n));
    if (data.size() > limit) {
      ::close(fd);
      throw InputError(path, 0, 0, "the file is larger than the " + mib(limit) + " limit for this kind of input");
    }
  }
  ::close(fd);
  return data;
}

void check_output_target(const std::string& path) {
  if (path.empty()) throw InputError("an output path is empty");
  if (path.back() == '/') throw InputError(path, 0, 0, "an output file name ends in '/'");
  const std::string target = resolve_output(path);
  struct stat st{};
  if (::lstat(target.c_str(), &st) == 0) {
    if (S_ISDIR(st.st_mode)) throw InputError(path, 0, 0, "is a folder; an output file cannot replace it");
    if (!S_ISREG(st.st_mode))
      throw InputError(path, 0, 0, "is not a regular file (a device, FIFO or socket); refusing to replace it");
    if (is_input(st)) throw InputError(path, 0, 0, "is one of this command's inputs; refusing to overwrite it");
  }
}

void write_atomic(const std::string& path, const std::string& content) {
  check_output_target(path);  // a few stats; commands also call it before their work
  const std::string target = resolve_output(path);
  struct stat old{};
  const bool exists = ::lstat(target.c_str(), &old) == 0;
  fs::path dir = fs::path(target).parent_path();
  if (dir.empty()) dir = ".";
  // A short name (the target's own name may already be at NAME_MAX), hidden, unique per process;
  // removed on every failure and registered for the stop watchdog meanwhile.
  struct Temporary {
    std::string path;
    int fd = -1;
    bool renamed = false;
    ~Temporary() {
      if (fd >= 0) ::close(fd);
      if (!renamed) ::unlink(path.c_str());
      unregister_temporary(path);
    }
  } tmp{(dir / (".pc" + std::to_string(::getpid()) + "-" + std::to_string(g_counter++) + ".tmp")).string()};
  register_temporary(tmp.path);
  auto fail = [&](const std::string& what) { throw IoError(path + ": " + what + ": " + errno_text()); };
  tmp.fd = ::open(tmp.path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, exists ? (old.st_mode & 07777) : 0666);
  if (tmp.fd < 0) fail("cannot create a file in " + dir.string());
  if (exists && ::fchmod(tmp.fd, old.st_mode & 07777) != 0) fail("cannot keep the file's permissions");
  for (std::size_t off = 0; off < content.size();) {
    const ssize_t w = ::write(tmp.fd, content.data() + off, content.size() - off);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) fail("write failed");
    off += static_cast<std::size_t>(w);
  }
  const int fd = tmp.fd;
  tmp.fd = -1;
  if (::close(fd) != 0) fail("write failed");
  if (::rename(tmp.path.c_str(), target.c_str()) != 0) fail("cannot rename the temporary file into place");
  tmp.renamed = true;
}

void check_output_folder(const std::string& path) {
  if (path.empty()) throw InputError("an output folder path is empty");
  std::error_code ec;
  if (fs::exists(path, ec) && !fs::is_directory(path, ec)) throw InputError(path, 0, 0, "exists and is not a folder");
}

void make_directory(const std::string& path) {
  std::error_code ec;
  if (fs::exists(path, ec) && !fs::is_directory(path, ec)) throw InputError(path, 0, 0, "exists and is not a folder");
  fs::create_directories(path, ec);
  if (ec || !fs::is_directory(path)) throw IoError(path + ": cannot create folder" + (ec ? ": " + ec.message() : std::string()));
}

void register_temporary(const std::string& path) {
  const std::lock_guard<std::mutex> lock(g_mu);
  g_temporaries.insert(path);
}

void unregister_temporary(const std::string& path) {
  const std::lock_guard<std::mutex> lock(g_mu);
  g_temporaries.erase(path);
}

void remove_temporaries() noexcept {
  // Called at most once, when the process is about to _exit: take what is there without waiting
  // on a lock another thread may hold forever.
  std::unique_lock<std::mutex> lock(g_mu, std::try_to_lock);
  for (int i = 0; i < 100 && !lock.owns_lock(); ++i) {
    ::usleep(2000);
    lock.try_lock();
  }
  if (!lock.owns_lock()) return;
  for (const auto& p : g_temporaries) {
    std::error_code ec;
    fs::remove_all(p, ec);
  }
  g_temporaries.clear();
}

bool path_within(const std::string& path, const std::string& folder) {
  std::error_code e1, e2;
  const fs::path p = fs::weakly_canonical(path, e1), f = fs::weakly_canonical(folder, e2);
  if (e1 || e2) return false;
  auto pi = p.begin();
  for (auto fi = f.begin(); fi != f.end(); ++fi, ++pi) {
    if (fi->empty()) continue;  // trailing separator
    if (pi == p.end() || *pi != *fi) return false;
  }
  return true;
}

void forget_input(const std::string& path) {
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) return;
  std::error_code ec;
  const std::string canon = fs::weakly_canonical(path, ec).string();
  const std::lock_guard<std::mutex> lock(g_mu);
  g_input_ids.erase({st.st_dev, st.st_ino});
  std::erase(g_input_paths, canon);
}

void forget_inputs() {
  const std::lock_guard<std::mutex> lock(g_mu);
  g_input_ids.clear();
  g_input_paths.clear();
}

std::vector<std::string> recorded_inputs() {
  const std::lock_guard<std::mutex> lock(g_mu);
  return g_input_paths;
}

}  // namespace photocharge::io
