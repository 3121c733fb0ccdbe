// photocharge map ABSORPTION.json --sensor SENSOR.toml --out DIR [--cell-mm H] [--threads T]
// Illumination maps for a design review: the trace of ABSORPTION.json rerun (same seed and
// photons: the same numbers, checked) with the absorbed power tallied on a fine grid in the plane
// of each unfolded wall and TM face.
#include <unistd.h>

#include <bit>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "photocharge/io/builtin_data.hpp"
#include "cli.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/products/absorption_map.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::cli {

namespace fs = std::filesystem;

TracedInputs read_traced_inputs(const std::string& abs, const std::string& sensor_path) {
  TracedInputs in;
  in.table = io::read_absorption(abs);
  in.abs_json = io::parse_json_file(abs);
  in.sensor = io::read_sensor(sensor_path);
  for (const auto& w : in.sensor.warnings) warn(w);
  in.pairing = checked_geometry(in.sensor).pairing;
  if (!in.table.mesh_sha256.empty() && in.table.mesh_sha256 != in.sensor.mesh_sha256)
    throw InputError(abs, 0, 0, "was traced from another mesh (sha256 " + in.table.mesh_sha256.substr(0, 12) + "…, " + sensor_path + " has " +
                                    in.sensor.mesh_sha256.substr(0, 12) + "…)");
  return in;
}

void add_map(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("map", "Illumination maps: walls and TM faces unfolded, per source and summed, electrodes outlined (PNG, .npy, PLY)");
  struct Opts {
    std::string abs, sensor, out;
    double cell_mm = 0.5;
    int threads = 0;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("ABSORPTION", o->abs, "ABSORPTION.json written by photocharge trace")->required();
  cmd->add_option("--sensor", o->sensor, "the SENSOR.toml it was traced from")->required();
  cmd->add_option("--out", o->out, "output folder (map.json, density.npy, stderr.npy, map.ply, map_*.png)")->required();
  cmd->add_option("--cell-mm", o->cell_mm, "side of the map's cells in the walls' planes, mm (default 0.5, at most 1)");
  cmd->add_option("--threads", o->threads, "worker threads (default: all cores; the numbers do not depend on it)");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      if (!(o->cell_mm >= 0.05 && o->cell_mm <= 1.0)) throw InputError("--cell-mm must be in [0.05, 1] mm");
      io::check_output_folder(o->out);
      TracedInputs in = read_traced_inputs(o->abs, o->sensor);
      const AbsorptionTable& table = in.table;
      const nlohmann::json& aj = in.abs_json;
      io::LoadedSensor& sensor = in.sensor;
      const Pairing& pairing = in.pairing;
      const fs::path out(o->out);
      for (const char* f : {"map.json", "density.npy", "stderr.npy", "map.ply"}) io::check_output_target((out / f).string());
      const products::MapLayout layout(sensor.model, o->cell_mm * units::mm);
      if (layout.cell_count() > 50000000) throw InputError("--cell-mm: " + std::to_string(layout.cell_count()) + " cells; at most 5e7 (coarser cells)");
      raytrace::TraceOptions to = operations::rerun_options(o->abs, table, aj, sensor, cap_threads(o->threads, "--threads"));
      to.triangle_tallies = true;
      to.hit_cells = &layout;
      raytrace::TraceResult r = operations::rerun_trace(o->abs, table, aj, sensor, o->sensor, pairing, to);
      products::MapData d = products::illumination_map(sensor.model, layout, r);
      d.meta["provenance"] = {{"version", photocharge::version}, {"absorption", o->abs}, {"sensor", o->sensor},
                              {"mesh_sha256", sensor.mesh_sha256}, {"seed", to.seed}, {"photons_per_source", r.table.photons_per_source}};
      io::require_finite(d.meta, o->abs);
      for (const auto& row : d.density)
        for (double v : row)
          if (!std::isfinite(v)) throw InputError(o->abs, 0, 0, "the map is not finite");
      // The whole set (data, figures, plots.py and its log) is made in a private scratch folder
      // and put in place together: an interrupted or failed map leaves the previous one as it was.
      io::OutputSet outs;
      outs.folder(out.string());
      const std::string scratch = outs.scratch_folder(out.string());
      write_map_files(scratch, d);
      io::write_atomic((fs::path(scratch) / "map.ply").string(), products::absorption_map_ply(sensor.model, r));
      const bool figs = draw_map_figures(scratch, scratch);
      outs.adopt_all(scratch, out.string());
      throw_if_stopped();
      outs.commit();
      std::fprintf(stderr, "photocharge: map of %zu cells (%.3g mm, %s; trace %.2f s, %d threads) -> %s%s\n", layout.cell_count(), o->cell_mm,
                   layout.box_like() ? "cube nets" : "one panel per surface", r.trace_time_s, r.table.threads, o->out.c_str(),
                   figs ? " (map_*.png)" : "");
      return 0;
    };
  });
}

}  // namespace photocharge::cli
