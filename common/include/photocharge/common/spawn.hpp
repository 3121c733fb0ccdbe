#pragma once
// Starting a program without a shell (posix_spawn: safe in a multithreaded process, no string is
// ever interpreted): the one way photocharge starts processes (the figures' python, the mesh
// importer helper).
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <unistd.h>

#include <string>
#include <vector>

extern char** environ;

namespace photocharge {

struct SpawnIo {
  int stdin_fd = -1;          ///< >= 0: the child's stdin is this descriptor (else /dev/null)
  int stdout_fd = -1;         ///< >= 0: the child's stdout is this descriptor
  std::string stdout_path;    ///< else this file (created, truncated); empty: /dev/null
  bool stderr_to_stdout = false;  ///< else stderr goes to /dev/null
  bool own_process_group = false; ///< so that the caller can kill the child and its children at once
};

/// Starts argv (argv[0] a path or a name looked up in PATH) with stdin from /dev/null (or stdin_fd), default
/// SIGINT / SIGTERM handling and an empty signal mask (the caller may block them). Returns the
/// child's pid, or -1 with `error` set to the posix_spawn error number.
inline pid_t spawn_program(const std::vector<std::string>& argv, const SpawnIo& io, int& error) {
  posix_spawn_file_actions_t fa;
  posix_spawnattr_t attr;
  posix_spawn_file_actions_init(&fa);
  posix_spawnattr_init(&attr);
  if (io.stdin_fd >= 0) posix_spawn_file_actions_adddup2(&fa, io.stdin_fd, 0);
  else posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  if (io.stdout_fd >= 0) posix_spawn_file_actions_adddup2(&fa, io.stdout_fd, 1);
  else if (!io.stdout_path.empty()) posix_spawn_file_actions_addopen(&fa, 1, io.stdout_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0666);
  else posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  if (io.stderr_to_stdout) posix_spawn_file_actions_adddup2(&fa, 1, 2);
  else posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  sigset_t empty, defaults;
  sigemptyset(&empty);
  sigemptyset(&defaults);
  sigaddset(&defaults, SIGINT);
  sigaddset(&defaults, SIGTERM);
  posix_spawnattr_setsigmask(&attr, &empty);
  posix_spawnattr_setsigdefault(&attr, &defaults);
  short flags = POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF;
  if (io.own_process_group) {
    flags |= POSIX_SPAWN_SETPGROUP;
    posix_spawnattr_setpgroup(&attr, 0);
  }
  posix_spawnattr_setflags(&attr, flags);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  error = posix_spawnp(&pid, argv.at(0).c_str(), &fa, &attr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  posix_spawnattr_destroy(&attr);
  return error == 0 ? pid : -1;
}

}  // namespace photocharge
