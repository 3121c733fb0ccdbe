#include "photocharge/io/files.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <signal.h>

#include <algorithm>
#include <atomic>
#include <cctype>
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

namespace {
/// The nearest folder of `p` that exists must be a folder this process can write in (a missing
/// part of the path is created by the commands that write folders).
void check_writable_ancestor(const std::string& shown, const fs::path& p) {
  std::error_code ec;
  fs::path a = fs::absolute(p, ec);
  while (!a.empty() && !fs::exists(a, ec) && a != a.parent_path()) a = a.parent_path();
  if (a.empty()) return;
  if (!fs::is_directory(a, ec)) throw InputError(shown, 0, 0, "'" + a.string() + "' is not a folder; nothing can be written under it");
  if (::access(a.c_str(), W_OK | X_OK) != 0)
    throw InputError(shown, 0, 0, "the folder '" + a.string() + "' is not writable: " + errno_text());
}
}  // namespace

void check_output_file(const std::string& path) {
  check_output_target(path);
  const fs::path dir = fs::path(resolve_output(path)).parent_path();
  std::error_code ec;
  if (!dir.empty() && !fs::is_directory(dir, ec))
    throw InputError(path, 0, 0, "the folder '" + dir.string() + "' does not exist (create it first)");
}

void check_output_target(const std::string& path) {
  if (path.empty()) throw InputError("an output path is empty");
  if (path.back() == '/') throw InputError(path, 0, 0, "an output file name ends in '/'");
  const std::string target = resolve_output(path);
  check_writable_ancestor(path, fs::path(target).parent_path().empty() ? fs::path(".") : fs::path(target).parent_path());
  struct stat st{};
  if (::lstat(target.c_str(), &st) == 0) {
    if (S_ISDIR(st.st_mode)) throw InputError(path, 0, 0, "is a folder; an output file cannot replace it");
    if (!S_ISREG(st.st_mode))
      throw InputError(path, 0, 0, "is not a regular file (a device, FIFO or socket); refusing to replace it");
    if (is_input(st)) throw InputError(path, 0, 0, "is one of this command's inputs; refusing to overwrite it");
  }
}

namespace {
std::mutex g_commit_mu;                  // held by a commit in progress and by remove_temporaries
std::set<std::string> g_created_folders;  // guarded by g_mu: removed (if empty) by remove_temporaries

/// A short hidden name beside `target` (the target's own name may already be at NAME_MAX),
/// unique per process.
std::string temporary_beside(const std::string& target, const char* suffix) {
  fs::path dir = fs::path(target).parent_path();
  if (dir.empty()) dir = ".";
  return (dir / (".pc" + std::to_string(::getpid()) + "-" + std::to_string(g_counter++) + suffix)).string();
}

/// Writes `content` into a new temporary beside `path` (checked as an output target) with the
/// target's permission bits; returns its name, registered for the stop watchdog. Nothing is left
/// behind on a failure.
std::string stage_temporary(const std::string& path, std::string_view content) {
  check_output_target(path);
  const std::string target = resolve_output(path);
  struct stat old{};
  const bool exists = ::lstat(target.c_str(), &old) == 0;
  struct Temporary {
    std::string path;
    int fd = -1;
    bool kept = false;
    ~Temporary() {
      if (fd >= 0) ::close(fd);
      if (!kept) {
        ::unlink(path.c_str());
        unregister_temporary(path);
      }
    }
  } tmp{temporary_beside(target, ".tmp")};
  register_temporary(tmp.path);
  auto fail = [&](const std::string& what) { throw IoError(path + ": " + what + ": " + errno_text()); };
  tmp.fd = ::open(tmp.path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, exists ? (old.st_mode & 07777) : 0666);
  if (tmp.fd < 0) fail("cannot create a file in " + fs::path(tmp.path).parent_path().string());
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
  tmp.kept = true;
  return tmp.path;
}
}  // namespace

void write_atomic(const std::string& path, const std::string& content) {
  OutputSet one;
  one.stage(path, content);
  one.commit();
}

CommitSection::CommitSection() { g_commit_mu.lock(); }
CommitSection::~CommitSection() { g_commit_mu.unlock(); }

OutputSet::~OutputSet() {
  for (const File& f : files_) {
    ::unlink(f.temporary.c_str());
    unregister_temporary(f.temporary);
  }
  for (const std::string& d : scratch_) {
    std::error_code ec;
    fs::remove_all(d, ec);
    unregister_temporary(d);
  }
  if (committed_) return;
  for (const std::string& d : created_) {  // deepest first; only if nothing else appeared there
    ::rmdir(d.c_str());
    const std::lock_guard<std::mutex> lock(g_mu);
    g_created_folders.erase(d);
  }
}

void OutputSet::folder(const std::string& path) {
  if (path.empty()) throw InputError("an output folder path is empty");
  std::error_code ec;
  std::vector<std::string> missing;
  for (fs::path p = fs::absolute(path, ec); !p.empty() && !fs::exists(p, ec); p = p.parent_path()) {
    missing.push_back(p.string());
    if (p == p.parent_path()) break;
  }
  make_directory(path);
  const std::lock_guard<std::mutex> lock(g_mu);
  for (const auto& d : missing) {  // deepest first
    created_.push_back(d);
    g_created_folders.insert(d);
  }
}

void OutputSet::stage(const std::string& path, std::string_view content) {
  check_output_target(path);
  for (const File& f : files_)
    if (f.target == path || (path_within(f.target, path) && path_within(path, f.target)))
      throw InputError(path, 0, 0, "is named twice among this command's outputs");
  File f{path, stage_temporary(path, content)};
  files_.push_back(std::move(f));
}

std::string OutputSet::scratch_folder(const std::string& dir) {
  const std::string d = temporary_beside((fs::path(dir) / "x").string(), ".scratch");
  std::error_code ec;
  if (!fs::create_directory(d, ec) || ec) throw IoError(d + ": cannot create a folder" + (ec ? ": " + ec.message() : std::string()));
  register_temporary(d);
  scratch_.push_back(d);
  return d;
}

void OutputSet::adopt(const std::string& produced, const std::string& path) {
  struct stat st{};
  if (::lstat(produced.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) throw IoError(produced + ": was not written");
  check_output_target(path);
  // Moved beside its target first (the scratch folder may go before the commit), as a staged file.
  const std::string tmp = temporary_beside(resolve_output(path), ".tmp");
  register_temporary(tmp);
  if (::rename(produced.c_str(), tmp.c_str()) != 0) {
    const std::string why = errno_text();
    unregister_temporary(tmp);
    throw IoError(path + ": cannot stage the file: " + why);
  }
  files_.push_back({path, tmp});
}

void OutputSet::adopt_all(const std::string& scratch, const std::string& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  for (fs::directory_iterator it(scratch, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    if (!n.empty() && n[0] != '.' && it->is_regular_file(ec)) names.push_back(n);
  }
  if (ec) throw IoError(scratch + ": cannot list the staged files: " + ec.message());
  std::sort(names.begin(), names.end());  // a fixed order, whatever the directory's
  for (const auto& n : names) adopt((fs::path(scratch) / n).string(), (fs::path(dir) / n).string());
}

void OutputSet::commit() {
  const CommitSection hold;
  // The previous contents of the targets, hard-linked aside first so a failed rename part-way
  // can put them back (a file system without hard links: no roll-back, as a single write).
  struct Done {
    std::string target, backup;
  };
  std::vector<Done> done;
  auto roll_back = [&] {
    for (auto it = done.rbegin(); it != done.rend(); ++it) {
      if (!it->backup.empty()) ::rename(it->backup.c_str(), it->target.c_str());
      else ::unlink(it->target.c_str());
    }
  };
  for (const File& f : files_) {
    std::string target;
    try {
      check_output_target(f.target);
      target = resolve_output(f.target);
    } catch (...) {
      roll_back();
      throw;
    }
    std::string backup;
    struct stat st{};
    if (::lstat(target.c_str(), &st) == 0) {
      backup = temporary_beside(target, ".bak");
      if (::link(target.c_str(), backup.c_str()) != 0) backup.clear();
      else register_temporary(backup);
    }
    if (::rename(f.temporary.c_str(), target.c_str()) != 0) {
      const std::string why = errno_text();
      if (!backup.empty()) {
        ::unlink(backup.c_str());
        unregister_temporary(backup);
      }
      roll_back();
      for (const auto& d : done)
        if (!d.backup.empty()) unregister_temporary(d.backup);
      throw IoError(f.target + ": cannot rename the temporary file into place: " + why);
    }
    unregister_temporary(f.temporary);
    done.push_back({target, backup});
  }
  for (const auto& d : done)
    if (!d.backup.empty()) {
      ::unlink(d.backup.c_str());
      unregister_temporary(d.backup);
    }
  files_.clear();
  committed_ = true;
  const std::lock_guard<std::mutex> lock(g_mu);
  for (const auto& d : created_) g_created_folders.erase(d);
}

void remove_stale_staging(const std::string& parent) {
  std::error_code ec;
  for (fs::directory_iterator it(parent.empty() ? "." : parent, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    // .NAME.pcPID.staging, .NAME.pcPID.old (a study), .pcPID-N.tmp|.bak|.scratch (a file set)
    std::size_t at = std::string::npos;
    bool ours = false;
    for (const char* tail : {".staging", ".old"}) {
      const std::string t(tail);
      if (name.size() > t.size() && name.compare(name.size() - t.size(), t.size(), t) == 0) {
        const std::size_t pc = name.rfind(".pc", name.size() - t.size());
        if (name[0] == '.' && pc != std::string::npos && pc > 0) {
          at = pc + 3;
          ours = true;
        }
      }
    }
    if (!ours && name.rfind(".pc", 0) == 0) {
      for (const char* tail : {".tmp", ".bak", ".scratch"})
        if (name.size() > std::strlen(tail) && name.compare(name.size() - std::strlen(tail), std::strlen(tail), tail) == 0) ours = true;
      at = 3;
    }
    if (!ours) continue;
    std::size_t end_digits = at;
    while (end_digits < name.size() && std::isdigit(static_cast<unsigned char>(name[end_digits]))) ++end_digits;
    if (end_digits == at || end_digits - at > 9) continue;
    const long pid = std::stol(name.substr(at, end_digits - at));
    if (pid <= 0 || pid == ::getpid() || ::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;
    std::error_code rm;
    fs::remove_all(it->path(), rm);
  }
}

void check_output_folder(const std::string& path) {
  if (path.empty()) throw InputError("an output folder path is empty");
  std::error_code ec;
  if (fs::exists(path, ec) && !fs::is_directory(path, ec)) throw InputError(path, 0, 0, "exists and is not a folder");
  check_writable_ancestor(path, path);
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

void remove_temporaries(bool ending_process) noexcept {
  // A commit in progress is a few renames: let it finish (up to 10 s), then start none.
  std::unique_lock<std::mutex> commit(g_commit_mu, std::try_to_lock);
  for (int i = 0; i < 5000 && !commit.owns_lock(); ++i) {
    ::usleep(2000);
    commit.try_lock();
  }
  if (ending_process && commit.owns_lock()) commit.release();  // held until _exit: no commit starts
  // Take what is there without waiting on a lock another thread may hold forever.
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
  std::vector<std::string> folders(g_created_folders.begin(), g_created_folders.end());
  std::sort(folders.begin(), folders.end(), [](const std::string& a, const std::string& b) { return a.size() > b.size(); });
  for (const auto& d : folders) ::rmdir(d.c_str());  // only if empty: deepest first
  g_created_folders.clear();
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
