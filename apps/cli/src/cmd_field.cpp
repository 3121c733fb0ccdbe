// photocharge field SENSOR.toml --out FIELD [--max-edge-mm H] [--rim-edge-mm R] [--order 1|2] [--threads T] [--json]
//                   [--slice AXIS=MM ... [--bias-V V] [--vtm-V V]]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>

#include "cli.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"

namespace photocharge::cli {

namespace {
/// FIELD from --out: a stem; a trailing .json or .vtu is dropped.
std::string field_stem(std::string out) {
  for (const char* ext : {".json", ".vtu"}) {
    const std::string e(ext);
    if (out.size() > e.size() && out.compare(out.size() - e.size(), e.size(), e) == 0) return out.substr(0, out.size() - e.size());
  }
  return out;
}
}  // namespace

void add_field(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("field",
                                 "The sensor's electrostatic field by finite elements: a tetrahedral mesh of the gap, every conductor's potential "
                                 "and the Maxwell capacitance matrix (FIELD.vtu, FIELD.coarse.vtu at twice the mesh size, FIELD.json)");
  struct Opts {
    std::string sensor, out;
    double max_edge_mm = 0, rim_edge_mm = 0;
    int order = 2;
    int threads = 0;
    bool json = false;
    std::vector<std::string> slices;
    double bias_V = 1.0, vtm_V = 0.0;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("SENSOR", o->sensor, "SENSOR.toml")->required();
  cmd->add_option("--out", o->out, "FIELD: writes FIELD.vtu and FIELD.json")->required();
  cmd->add_option("--max-edge-mm", o->max_edge_mm, "largest tetrahedron edge, mm (default: half the smallest TM-housing gap)");
  cmd->add_option("--rim-edge-mm", o->rim_edge_mm, "edge at the rims where surfaces at different potentials meet, mm (default: max-edge / 4)");
  cmd->add_option("--order", o->order, "Lagrange element order, 1 or 2 (default 2)");
  cmd->add_option("--threads", o->threads, "worker threads of the assembly (default: all cores)");
  cmd->add_flag("--json", o->json, "also print FIELD.json on stdout");
  cmd->add_option("--slice", o->slices, "AXIS=MM (repeatable): a figure FIELD.slice-<plane>.png of the potential and |E| on that plane");
  cmd->add_option("--bias-V", o->bias_V, "the slices' mode: bias electrodes at +V / -V (default 1)");
  cmd->add_option("--vtm-V", o->vtm_V, "the slices' mode: the TM's potential (default 0)");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      if (o->order != 1 && o->order != 2) throw InputError("--order must be 1 or 2");
      if (!std::isfinite(o->max_edge_mm) || o->max_edge_mm < 0) throw InputError("--max-edge-mm must be positive and finite");
      if (!std::isfinite(o->rim_edge_mm) || o->rim_edge_mm < 0) throw InputError("--rim-edge-mm must be positive and finite");
      std::vector<SlicePlane> planes;
      for (const auto& t : o->slices) planes.push_back(parse_slice(t));
      if (!std::isfinite(o->bias_V) || std::abs(o->bias_V) > 1e4) throw InputError("--bias-V must be finite, |V| <= 1e4");
      if (!std::isfinite(o->vtm_V) || std::abs(o->vtm_V) > 1e4) throw InputError("--vtm-V must be finite, |V| <= 1e4");
      const std::string stem = field_stem(o->out);
      io::check_output_file(stem + ".json");
      io::check_output_file(stem + ".vtu");
      io::check_output_file(stem + ".coarse.vtu");
      io::LoadedSensor ls = io::read_sensor(o->sensor);
      for (const auto& w : ls.warnings) warn(w);
      io::check_output_target(stem + ".json");
      io::check_output_target(stem + ".vtu");
      io::check_output_target(stem + ".coarse.vtu");
      for (const auto& p : planes) {
        io::check_output_target(stem + ".slice-" + p.label() + ".png");
        double lo = 1e300, hi = -1e300;
        for (const auto& v : ls.model.vertices_m) {
          lo = std::min(lo, v[p.axis]);
          hi = std::max(hi, v[p.axis]);
        }
        if (!(p.value_m > lo && p.value_m < hi))
          throw InputError("--slice " + p.label() + " does not cross the sensor (" + std::string(1, "xyz"[p.axis]) + " from " +
                           std::to_string(lo / units::mm) + " to " + std::to_string(hi / units::mm) + " mm)");
      }
      FieldRequest rq;
      rq.max_edge_m = o->max_edge_mm * units::mm;
      rq.rim_edge_m = o->rim_edge_mm * units::mm;
      rq.order = o->order;
      rq.threads = o->threads;
      const FieldRun r = compute_field(ls, rq);
      SliceMode mode;
      mode.bias_V = o->bias_V;
      mode.vtm_V = o->vtm_V;
      const nlohmann::json j = write_field(stem, ls, r, planes, mode);
      if (o->json) std::cout << j.dump(1) << "\n";
      const double pF = units::pF;
      std::fprintf(stderr,
                   "photocharge: C_T = %.5g pF (discretisation %.2g pF) from P%d on %zu nodes, %zu tetrahedra; %zu conductors; %.1f s "
                   "(mesh %.1f, coarse %.1f, assembly %.1f, factorisation %.1f, solves %.1f) -> %s.vtu, %s.coarse.vtu, %s.json\n",
                   r.result.maxwell_F(0, 0) / pF, j["capacitance"]["C_T_discretisation_pF"].get<double>(), r.result.space.order,
                   r.result.space.nodes_m.size(), r.result.space.cells.size(), r.result.conductors.size(), r.total_s, r.meshing_s, r.coarse_s,
                   r.result.timings.assembly_s, r.result.timings.factorisation_s, r.result.timings.solves_s, stem.c_str(), stem.c_str(), stem.c_str());
      return 0;
    };
  });
}

}  // namespace photocharge::cli
