// photocharge inspect SENSOR.toml [--json]
#include <cstdio>
#include <iostream>
#include <optional>
#include <nlohmann/json.hpp>

#include "cli.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::cli {

void add_inspect(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("inspect", "Surfaces, areas, pairs, gaps, capacitance and mesh checks of a sensor");
  struct Opts {
    std::string sensor, capacitance, field;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("SENSOR", o->sensor, "SENSOR.toml")->required();
  cmd->add_flag("--json", o->json, "print JSON instead of a table");
  cmd->add_option("--capacitance", o->capacitance, "CAP.json of this sensor (photocharge capacitance): show its C_T");
  cmd->add_option("--field", o->field, "FIELD.json of this sensor (photocharge field): show its C_T, with --capacitance both methods side by side");
  cmd->callback([o, &run] {
    run = [o]() -> int {
      io::LoadedSensor ls = io::read_sensor(o->sensor);
      for (const auto& w : ls.warnings) warn(w);
      SensorModel& m = ls.model;
      const auto [checks, pairing] = checked_geometry(ls);
      // A quick probe of the sources (2000 photons each): one that hits nothing or lights one
      // body only is worth knowing before a long trace.
      if (!m.sources.empty()) {
        raytrace::TraceOptions probe;
        probe.photons_per_source = 2000;
        probe.threads = 1;
        probe.max_bounces = ls.max_bounces;
        probe.roulette_weight = ls.roulette_weight;
        probe.stop = &stop_flag();
        bool traceable = true;
        try {
          raytrace::validate_for_trace(m, probe);
        } catch (const InputError&) {
          traceable = false;  // the trace command says why
        }
        if (traceable)
          for (const auto& w : io::absorption_warnings(raytrace::trace(m, pairing, probe).table)) warn("probe: " + w);
      }
      std::optional<io::SensorCapacitance> cap;
      if (!o->capacitance.empty()) {
        cap = io::read_capacitance(o->capacitance);
        if (!cap->mesh_sha256.empty() && cap->mesh_sha256 != ls.mesh_sha256)
          warn(o->capacitance + " was computed for another mesh (sha256 " + cap->mesh_sha256.substr(0, 12) + "...)");
      }
      nlohmann::json field, side;
      std::vector<std::string> disagreements;
      if (!o->field.empty()) {
        try {
          field = nlohmann::json::parse(io::read_file(o->field));
        } catch (const nlohmann::json::exception& e) {
          throw InputError(o->field, 0, 0, std::string("not JSON: ") + e.what());
        }
        if (!field.is_object() || field.value("schema", "") != "photocharge.field/1") throw InputError(o->field, 0, 0, "not a photocharge.field/1 file");
        if (cap) {
          nlohmann::json cap_json;
          try {
            cap_json = nlohmann::json::parse(io::read_file(o->capacitance));
          } catch (const nlohmann::json::exception& e) {
            throw InputError(o->capacitance, 0, 0, std::string("not JSON: ") + e.what());
          }
          side = methods_side_by_side(cap_json, field, ls.mesh_sha256, o->field, disagreements);
        } else {
          std::vector<std::string> none;
          methods_side_by_side({{"C_T_pF", 0}, {"C_T_stderr_pF", 0}, {"surfaces", nlohmann::json::array()}}, field, ls.mesh_sha256, o->field, none);
        }
      }
      for (const auto& w : disagreements) warn(w);
      const auto areas = m.surface_areas_m2();
      std::vector<int> tri_count(m.surfaces.size(), 0);
      for (int s : m.triangle_surface) ++tri_count[s];
      if (o->json) {
        nlohmann::json j = inspect_json(ls, checks, pairing);
        if (cap) j["field_capacitance"] = {{"file", o->capacitance}, {"C_T_pF", cap->C_T_F / units::pF}, {"C_T_stderr_pF", cap->C_T_stderr_F / units::pF}};
        if (!field.is_null())
          j["fem_capacitance"] = {{"file", o->field},
                                  {"C_T_pF", field["capacitance"]["C_T_pF"]},
                                  {"C_T_discretisation_pF", field["capacitance"]["C_T_discretisation_pF"]}};
        if (!side.is_null()) j["field_comparison"] = side;
        std::cout << j.dump(2) << "\n";
        return 0;
      }
      std::printf("sensor %s  (mesh %s, %zu triangles)\n\n", o->sensor.c_str(), ls.mesh_path.c_str(), m.triangles.size());
      std::printf("%-22s %-10s %-10s %-8s %9s %12s\n", "surface", "body", "electrode", "material", "triangles", "area_mm2");
      for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
        const auto& sf = m.surfaces[s];
        std::printf("%-22s %-10s %-10s %-8s %9d %12.3f\n", sf.name.c_str(), std::string(to_string(sf.body)).c_str(),
                    sf.body == Body::test_mass ? "-" : std::string(to_string(sf.electrode)).c_str(),
                    m.materials[sf.material].name.c_str(), tri_count[s], areas[s] / 1e-6);
      }
      std::printf("\n%-22s %14s %18s %10s %10s\n", "pair (TM -)", "tm_area_mm2", "housing_area_mm2", "gap_mm", "C_pF");
      for (const auto& p : pairing.pairs)
        std::printf("%-22s %14.3f %18.3f %10.4f %10.4f\n", p.housing.c_str(), p.tm_area_m2 / 1e-6, p.housing_area_m2 / 1e-6,
                    p.gap_m / 1e-3, units::epsilon0_F_per_m * p.tm_area_m2 / p.gap_m / units::pF);
      std::printf("\n%zu pairs; capacitance estimate (sum eps0 A / d) %.3f pF\n", pairing.pairs.size(), pairing.capacitance_F / units::pF);
      if (cap)
        std::printf("field capacitance C_T %.3f +- %.3f pF (%s), %+.1f %% against the parallel-plate estimate\n", cap->C_T_F / units::pF,
                    cap->C_T_stderr_F / units::pF, o->capacitance.c_str(), 100 * (cap->C_T_F / pairing.capacitance_F - 1));
      if (!field.is_null())
        std::printf("finite-element C_T %.3f +- %.3f pF (%s, discretisation estimate)\n", field["capacitance"]["C_T_pF"].get<double>(),
                    field["capacitance"]["C_T_discretisation_pF"].get<double>(), o->field.c_str());
      if (!side.is_null()) std::printf("\n%s", methods_table(side).c_str());
      std::printf("\nchecks: test mass %s, %s; housing %s; %d self-intersections, %d degenerate triangles, %d non-manifold edges\n",
                  !checks.test_mass_present ? "absent" : checks.test_mass_closed ? "closed" : "OPEN",
                  checks.test_mass_outward ? "outward" : "NOT outward",
                  checks.housing_faces_cavity ? "faces the cavity" : "PARTLY faces away", checks.self_intersections,
                  checks.degenerate_triangles, checks.non_manifold_edges);
      for (const auto& s : m.sources)
        std::printf("source %-10s at (%.2f, %.2f, %.2f) mm towards (%.3f, %.3f, %.3f), %s, %.1f nm, FWHM %.1f nm\n", s.name.c_str(),
                    s.position_m.x() / units::mm, s.position_m.y() / units::mm, s.position_m.z() / units::mm, s.direction.x(),
                    s.direction.y(), s.direction.z(), std::string(to_string(s.profile)).c_str(), s.center_nm, s.fwhm_nm);
      return 0;
    };
  });
}

}  // namespace photocharge::cli
