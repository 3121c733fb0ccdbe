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
#include "photocharge/study/absorption_map.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::cli {

namespace fs = std::filesystem;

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
      const AbsorptionTable table = io::read_absorption(o->abs);
      const nlohmann::json aj = io::parse_json_file(o->abs);
      const nlohmann::json prov = aj.value("provenance", nlohmann::json::object());
      io::LoadedSensor sensor = io::read_sensor(o->sensor);
      for (const auto& w : sensor.warnings) warn(w);
      const Pairing pairing = checked_geometry(sensor).pairing;
      if (!table.mesh_sha256.empty() && table.mesh_sha256 != sensor.mesh_sha256)
        throw InputError(o->abs, 0, 0, "was traced from another mesh (sha256 " + table.mesh_sha256.substr(0, 12) + "…, " + o->sensor + " has " +
                                           sensor.mesh_sha256.substr(0, 12) + "…)");
      const fs::path out(o->out);
      for (const char* f : {"map.json", "density.npy", "stderr.npy", "map.ply"}) io::check_output_target((out / f).string());
      raytrace::TraceOptions to;
      to.seed = table.seed;
      to.photons_per_source = prov.contains("photons_requested") && prov["photons_requested"].is_number_integer()
                                  ? prov["photons_requested"].get<long long>()
                                  : table.photons_per_source;
      to.target_stderr = prov.value("target_stderr", 0.0);
      if (to.target_stderr > 0 && !prov.contains("photons_requested"))
        throw InputError(o->abs, 0, 0, "traced to a target stderr by an older photocharge: rerun the trace to map it");
      to.max_photons_per_source = prov.value("max_photons", to.max_photons_per_source);
      if (to.photons_per_source <= 0) throw InputError(o->abs, 0, 0, "provenance.photons_per_source: missing or not positive");
      // The rerun is the table's trace: no more photons than a trace may have (its own limit).
      constexpr long long kMaxPhotons = 1000000000000LL;
      if (to.photons_per_source > kMaxPhotons || to.max_photons_per_source > kMaxPhotons)
        throw InputError(o->abs, 0, 0, "claims more than 1e12 photons per source, more than photocharge trace traces: not a table it wrote");
      for (const auto& s : table.sources)
        if (s.photons > kMaxPhotons) throw InputError(o->abs, 0, 0, "source '" + s.name + "' claims more than 1e12 photons: not a table photocharge trace wrote");
      to.threads = cap_threads(o->threads, "--threads");
      to.polarization = sensor.polarization;
      to.max_bounces = sensor.max_bounces;
      to.roulette_weight = sensor.roulette_weight;
      to.triangle_tallies = true;
      to.stop = &stop_flag();
      const study::MapLayout layout(sensor.model, o->cell_mm * units::mm);
      if (layout.cell_count() > 50000000) throw InputError("--cell-mm: " + std::to_string(layout.cell_count()) + " cells; at most 5e7 (coarser cells)");
      to.hit_cells = &layout;
      raytrace::TraceResult r = raytrace::trace(sensor.model, pairing, to);
      // The rerun must be the table's trace: the same fractions to the last bit and the same rays.
      if (prov.contains("rays") && prov["rays"].is_number_integer() && prov["rays"].get<long long>() != r.rays)
        throw InputError(o->abs, 0, 0, "rerunning its trace on " + o->sensor + " does not give its numbers (" + std::to_string(r.rays) +
                                           " rays, the table " + std::to_string(prov["rays"].get<long long>()) +
                                           "): another sensor file, [trace] options or photocharge version?");
      for (std::size_t s = 0; s < r.table.sources.size(); ++s) {
        const SourceAbsorption* a = table.find_source(r.table.sources[s].name);
        const SourceAbsorption& b = r.table.sources[s];
        // Every fraction of the table, bit for bit: surfaces, bodies, escape and pairs.
        bool same = a && a->surfaces.size() == b.surfaces.size() && a->pairs.size() == b.pairs.size() && a->photons == b.photons &&
                    a->escaped == b.escaped;
        // The bodies' totals as the file states them (the reader sums the surfaces instead).
        if (same && aj["sources"].is_array())
          for (const auto& js : aj["sources"])
            if (js.is_object() && js.value("name", std::string()) == b.name)
              for (const auto& [key, v] : {std::pair<const char*, double>{"test_mass_absorbed", b.test_mass_absorbed}, {"housing_absorbed", b.housing_absorbed}})
                if (js.contains(key) && !(js[key].is_number() && js[key].get<double>() == v)) same = false;
        for (std::size_t k = 0; same && k < a->surfaces.size(); ++k) same = a->surfaces[k].absorbed == b.surfaces[k].absorbed;
        for (std::size_t k = 0; same && k < a->pairs.size(); ++k)
          same = a->pairs[k].tm_absorbed == b.pairs[k].tm_absorbed && a->pairs[k].housing_absorbed == b.pairs[k].housing_absorbed;
        if (!same)
          throw InputError(o->abs, 0, 0, "rerunning its trace on " + o->sensor + " does not give its numbers (source '" + r.table.sources[s].name +
                                             "'): another sensor file, [trace] options or photocharge version?");
      }
      study::MapData d = study::illumination_map(sensor.model, layout, r);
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
      io::write_atomic((fs::path(scratch) / "map.ply").string(), study::absorption_map_ply(sensor.model, r));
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
