#pragma once
// File helpers for apps: atomic writes (temporary name in the same folder, then rename) so a
// failed or interrupted command never leaves a partial output behind.
#include <string>

namespace photocharge::io {

/// Writes `content` to `path` through `path.tmp.<pid>` and a rename. Throws InputError on failure.
void write_atomic(const std::string& path, const std::string& content);
/// Reads a whole file; throws InputError(path) when it cannot be read.
std::string read_file(const std::string& path);
/// Creates a directory (and parents); throws InputError when it cannot.
void make_directory(const std::string& path);

}  // namespace photocharge::io
