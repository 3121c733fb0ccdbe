#pragma once
// Subcommand registration: each adds itself to the CLI11 app and sets `run` when selected.
#include <CLI/CLI.hpp>
#include <functional>
#include <string>

namespace photocharge::cli {

using Action = std::function<int()>;

void add_geometry(CLI::App& app, Action& run);
void add_inspect(CLI::App& app, Action& run);

/// "photocharge: warning: ..." on stderr.
void warn(const std::string& what);

}  // namespace photocharge::cli
