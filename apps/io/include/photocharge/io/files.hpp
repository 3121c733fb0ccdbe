#pragma once
// File helpers for apps: bounded reads of regular files only, atomic writes (a short temporary
// name in the target's folder, then a rename) so a failed or interrupted command never leaves a
// partial output behind and never replaces a file it was not asked to write.
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace photocharge::io {

/// An I/O failure that is not the user's input (disk full, permission denied on write): exit 1.
class IoError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Inputs larger than this are refused (TOML, JSON, CSV, checkpoints): 256 MiB.
inline constexpr std::uint64_t kMaxTextInputBytes = 256ull << 20;
/// Meshes larger than this are refused: 4 GiB.
inline constexpr std::uint64_t kMaxMeshBytes = 4ull << 30;

/// Checks that `path` names a regular file (after symlinks) of at most `limit` bytes and records
/// it as one of this process's inputs (an output may not replace it). Throws InputError.
void check_input_file(const std::string& path, std::uint64_t limit = kMaxTextInputBytes);
/// Reads a whole regular file of at most `limit` bytes (never blocks on a FIFO or a device);
/// records it as an input. Throws InputError(path) when it cannot be read.
std::string read_file(const std::string& path, std::uint64_t limit = kMaxTextInputBytes);

/// Writes `content` to `path` atomically: a temporary file in the same folder, then a rename.
/// - a symlink is followed: its target is replaced, the link stays;
/// - an existing target that is not a regular file (device, FIFO, socket, folder) is refused;
/// - a target that is one of this command's inputs is refused;
/// - an existing target keeps its permission bits; a new one gets 0666 & ~umask.
/// Refusals are InputError (exit 2); write failures are IoError (exit 1).
void write_atomic(const std::string& path, const std::string& content);
/// The same checks as write_atomic without writing: call before a long computation so a bad
/// output target is refused before any work is done.
void check_output_target(const std::string& path);
/// check_output_target, and the file's folder must exist (for commands that write one file
/// where they are told rather than a folder of their own).
void check_output_file(const std::string& path);
/// Refuses (InputError) an output folder path that exists and is not a folder, or whose nearest
/// existing folder is not writable; call before the work.
void check_output_folder(const std::string& path);
/// Creates a directory (and parents); throws InputError when a non-directory is in the way and
/// IoError when it cannot be created.
void make_directory(const std::string& path);

/// Temporary files and folders in progress: removed by remove_temporaries() when the process
/// must stop at once (a second past SIGINT / SIGTERM), with the folders an uncommitted
/// OutputSet created (when empty). It waits for a commit in progress; `ending_process`: no commit
/// starts after it (the caller is about to _exit).
void register_temporary(const std::string& path);
void unregister_temporary(const std::string& path);
void remove_temporaries(bool ending_process = false) noexcept;

/// All of one command's output files as one transaction: each is staged (written to a temporary
/// beside its target, or produced there by another program), then commit() puts them all in place
/// together. An interruption (the stop watchdog) waits for a commit in progress and never starts
/// inside one; a rename that fails part-way gives the targets already replaced their previous
/// contents back. Nothing committed: the destructor removes every staged file and every folder
/// the set created (so a failed command leaves neither half a set nor an empty folder).
class OutputSet {
 public:
  OutputSet() = default;
  OutputSet(const OutputSet&) = delete;
  OutputSet& operator=(const OutputSet&) = delete;
  ~OutputSet();
  /// Creates `path` (and parents) if missing, remembering what it created: removed again when
  /// nothing is committed. InputError when a non-folder is in the way, IoError when it fails.
  void folder(const std::string& path);
  /// Stages `content` for `path` (checked as by write_atomic; its folder must exist).
  void stage(const std::string& path, std::string_view content);
  /// A fresh hidden folder beside the targets in `dir` for another program's outputs (figures);
  /// adopt() then stages each file it wrote. Removed with the set.
  std::string scratch_folder(const std::string& dir);
  /// Stages the file `produced` (written by another program, in the same file system) for
  /// `path`; refuses a missing or non-regular file with IoError.
  void adopt(const std::string& produced, const std::string& path);
  /// adopt() for every regular file directly in `scratch` (hidden ones skipped) into `dir`.
  void adopt_all(const std::string& scratch, const std::string& dir);
  /// Puts every staged file in place (in the order staged) and forgets the set.
  void commit();
  bool empty() const { return files_.empty(); }

 private:
  struct File {
    std::string target, temporary;
  };
  std::vector<File> files_;
  std::vector<std::string> created_, scratch_;
  bool committed_ = false;
};

/// Holds off the stop watchdog's removal of temporaries (and so the end of the process) while a
/// group of renames is under way; OutputSet::commit takes it.
class CommitSection {
 public:
  CommitSection();
  ~CommitSection();
  CommitSection(const CommitSection&) = delete;
  CommitSection& operator=(const CommitSection&) = delete;
};

/// Removes `.NAME.pcPID.staging` / `.NAME.pcPID.old` folders in `parent` left by a process that is
/// gone (SIGKILL leaves them); a live process's are kept.
void remove_stale_staging(const std::string& parent);

/// True when `path` (resolved) is inside `folder` (resolved) or is it.
bool path_within(const std::string& path, const std::string& folder);
/// Takes a file off the input list (a checkpoint that is resumed and then rewritten in place).
void forget_input(const std::string& path);
/// Forgets every recorded input: a new command begins in the same process (the Python module
/// calls it at the start of each call, so that one call's inputs do not bind the next).
void forget_inputs();
/// Every input recorded so far (resolved paths), for checks against an output folder.
std::vector<std::string> recorded_inputs();

}  // namespace photocharge::io
