// The figures: plots.py written beside its data and run by python3 without a shell; the map's
// data files.
#include <bit>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <unistd.h>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/builtin_data.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "photocharge/products/absorption_map.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::products {

static_assert(std::endian::native == std::endian::little, "the .npy writer assumes a little-endian machine");

namespace fs = std::filesystem;

namespace {
/// Debian's python3 (matplotlib installs there; a PATH python3 may lack it).
std::string python3() { return fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3"; }
}  // namespace

FigureSession::FigureSession(const std::string& dir, bool summary) {
  io::write_atomic((fs::path(dir) / "plots.py").string(), io::builtin::plots_py);
  std::vector<std::string> argv = {python3(), (fs::path(dir) / "plots.py").string(), dir, "--serve"};
  if (summary) argv.emplace_back("--summary");
  child_ = std::make_unique<services::ChildProgram>(argv, (fs::path(dir) / "plots.log").string());
}

void FigureSession::scenario_written(const std::string& name, bool field_plant) {
  if (name.find_first_of("\r\n") != std::string::npos) return;
  const std::lock_guard<std::mutex> lock(mu_);
  (void)child_->send((field_plant ? "field " : "scenario ") + name);  // false if it has ended: finish() says why
}

PlotOutcome FigureSession::finish() {
  if (!child_->running()) return PlotOutcome::no_matplotlib;  // no python3 to start
  {
    const std::lock_guard<std::mutex> lock(mu_);
    (void)child_->send("go");
  }  // false if it has ended already: its status says why
  const int rc = child_->wait();
  return rc == 0 ? PlotOutcome::drawn : rc == 3 ? PlotOutcome::no_matplotlib : PlotOutcome::failed;
}

PlotOutcome run_plots(const std::string& dir, const std::vector<std::string>& args) {
  io::write_atomic((fs::path(dir) / "plots.py").string(), io::builtin::plots_py);
  // Without a shell.
  const std::string py = python3();
  if (services::run_program({py, "-c", "import matplotlib, numpy"}, "") != 0) return PlotOutcome::no_matplotlib;
  std::vector<std::string> argv = {py, (fs::path(dir) / "plots.py").string()};
  argv.insert(argv.end(), args.begin(), args.end());
  return services::run_program(argv, (fs::path(dir) / "plots.log").string()) == 0 ? PlotOutcome::drawn : PlotOutcome::failed;
}

bool draw_map_figures(const std::string& dir, const std::string& fig_dir) {
  switch (run_plots(dir, {"--map", dir, fig_dir})) {
    case PlotOutcome::drawn: return true;
    case PlotOutcome::no_matplotlib: services::warn("figures skipped: python3 with matplotlib is not available"); return false;
    case PlotOutcome::failed: break;
  }
  throw io::IoError("the map figures failed: " + last_log_line((fs::path(dir) / "plots.log").string()));
}

std::string last_log_line(const std::string& log) {
  std::string text;
  try {
    text = io::read_file(log, 1 << 20);
  } catch (const std::exception&) {
    return "no log";
  }
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
  const std::size_t nl = text.rfind('\n');
  std::string line = nl == std::string::npos ? text : text.substr(nl + 1);
  if (line.size() > 300) line = line.substr(0, 300) + "...";
  return line.empty() ? "no message" : line;
}

void write_map_files(const std::string& dir, const MapData& d) {
  io::make_directory(dir);
  io::write_atomic((fs::path(dir) / "density.npy").string(), npy_bytes(d.density));
  io::write_atomic((fs::path(dir) / "stderr.npy").string(), npy_bytes(d.stderr_));
  io::write_atomic((fs::path(dir) / "map.json").string(), d.meta.dump(1) + "\n");
}

}  // namespace photocharge::products
