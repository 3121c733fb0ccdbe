// photocharge view ABSORPTION.json --sensor SENSOR.toml --out VIEW.html [--threads T]
// The interactive 3-D view of where the sensor absorbs each source's UV: the trace of
// ABSORPTION.json rerun (same seed and photons: the same numbers, checked) with its per-triangle
// tallies, written as one self-contained HTML page (three.js inlined; no network, no other file).
#include <cstdio>
#include <filesystem>

#include "cli.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/products/view.hpp"

namespace photocharge::cli {

void add_view(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("view",
                                 "The interactive 3-D view of the absorbed UV per face, per source and in total (one self-contained HTML page: "
                                 "rotate, zoom, pan, surface names on hover)");
  struct Opts {
    std::string abs, sensor, out;
    int threads = 0;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("ABSORPTION", o->abs, "ABSORPTION.json written by photocharge trace")->required();
  cmd->add_option("--sensor", o->sensor, "the SENSOR.toml it was traced from")->required();
  cmd->add_option("--out", o->out, "the HTML page to write (VIEW.html)")->required();
  cmd->add_option("--threads", o->threads, "worker threads of the rerun trace (default: all cores; the numbers do not depend on it)");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      io::check_output_file(o->out);  // its folder must be there: found now, not after the trace
      TracedInputs in = read_traced_inputs(o->abs, o->sensor);
      raytrace::TraceOptions to = operations::rerun_options(o->abs, in.table, in.abs_json, in.sensor, cap_threads(o->threads, "--threads"));
      to.triangle_tallies = true;
      const raytrace::TraceResult r = operations::rerun_trace(o->abs, in.table, in.abs_json, in.sensor, o->sensor, in.pairing, to);
      nlohmann::json data;
      try {
        data = products::view_data(in.sensor.model, r);
      } catch (const std::runtime_error& e) {
        throw InputError(o->abs, 0, 0, e.what());
      }
      const std::string line = "photocharge " + std::string(photocharge::version) + ", " + o->abs + " (seed " + std::to_string(to.seed) + ", " +
                               std::to_string(r.table.photons_per_source) + " photons per source), sensor " + o->sensor + ", mesh sha256 " +
                               in.sensor.mesh_sha256.substr(0, 16) + "…; density: absorbed power per face area per watt the source emits";
      throw_if_stopped();
      io::write_atomic(o->out, products::view_page(data, "Absorbed UV: " + std::filesystem::path(o->sensor).filename().string(), line));
      std::fprintf(stderr, "photocharge: 3-D view of %zu faces, %zu layers -> %s\n", in.sensor.model.triangles.size(), data["layers"].size(),
                   o->out.c_str());
      return 0;
    };
  });
}

}  // namespace photocharge::cli
