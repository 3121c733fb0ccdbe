#pragma once
// The figures: apps/plots/plots.py (built into the binary) written beside the data it draws and
// run by Debian's python3 without a shell; the map's data files it reads.
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "photocharge/products/absorption_map.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::products {

/// Writes plots.py into dir and runs it with args (no shell), its output in dir/plots.log.
enum class PlotOutcome { drawn, no_matplotlib, failed };
PlotOutcome run_plots(const std::string& dir, const std::vector<std::string>& args);
/// A study's figures from one python process (`plots.py DIR --serve [--summary]`): started once the
/// trace's and the emission's files are in DIR, it draws their figures while the study goes on;
/// finish() lets it draw the rest and waits. Its output is DIR/plots.log.
class FigureSession {
 public:
  FigureSession(const std::string& dir, bool summary);
  /// The scenario's sim/NAME files (sim-field/NAME with field_plant) are written: its closed-loop
  /// figure is drawn now, beside the study's other stages (safe from any thread; a name with a line
  /// break waits for finish()).
  void scenario_written(const std::string& name, bool field_plant = false);
  /// Draws the remaining figures and waits for them (a stop request throws Interrupted).
  PlotOutcome finish();

 private:
  std::unique_ptr<services::ChildProgram> child_;
  std::mutex mu_;
};
/// Draws the map figures (`plots.py --map DIR FIG_DIR`, written into DIR) when python3 with
/// matplotlib is there; false (with a warning) when it is not; a failed drawing is an IoError
/// with the log's last line.
bool draw_map_figures(const std::string& dir, const std::string& fig_dir);
/// The last line of a plots.log (for an error message), at most 300 characters.
std::string last_log_line(const std::string& log);
/// map.json, density.npy and stderr.npy into dir.
void write_map_files(const std::string& dir, const MapData& data);

}  // namespace photocharge::products
