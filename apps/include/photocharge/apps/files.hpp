#pragma once
// File helpers for apps: bounded reads of regular files only, atomic writes (a short temporary
// name in the target's folder, then a rename) so a failed or interrupted command never leaves a
// partial output behind and never replaces a file it was not asked to write.
#include <cstdint>
#include <stdexcept>
#include <string>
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
/// Refuses (InputError) an output folder path that exists and is not a folder; call before the work.
void check_output_folder(const std::string& path);
/// Creates a directory (and parents); throws InputError when a non-directory is in the way and
/// IoError when it cannot be created.
void make_directory(const std::string& path);

/// Temporary files and folders in progress: removed by remove_temporaries() when the process
/// must stop at once (a second past SIGINT / SIGTERM).
void register_temporary(const std::string& path);
void unregister_temporary(const std::string& path);
void remove_temporaries() noexcept;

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
