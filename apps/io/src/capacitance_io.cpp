#include "photocharge/io/capacitance_io.hpp"

#include <algorithm>
#include <cmath>

#include "photocharge/io/absorption_io.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::io {

using nlohmann::json;

namespace {
double parallel_plate_F(const Pairing& pairing, std::size_t surface) {
  for (std::size_t p = 0; p < pairing.pairs.size(); ++p)
    if (static_cast<std::size_t>(pairing.pair_surface[p]) == surface)
      return units::epsilon0_F_per_m * pairing.pairs[p].tm_area_m2 / pairing.pairs[p].gap_m;
  return -1;  // faces no TM area
}
}  // namespace

json capacitance_json(const SensorModel& m, const Pairing& pairing, const electrostatics::CapacitanceResult& r, const json& provenance) {
  const double pF = units::pF;
  json j;
  j["format"] = kCapacitanceFormat;
  j["provenance"] = provenance;
  j["C_T_pF"] = r.C_T_F / pF;
  j["C_T_stderr_pF"] = r.C_T_stderr_F / pF;
  j["parallel_plate_pF"] = pairing.capacitance_F / pF;
  j["surfaces"] = json::array();
  for (const auto& h : r.housing) {
    const Surface& s = m.surfaces[static_cast<std::size_t>(h.surface)];
    const double pp = parallel_plate_F(pairing, static_cast<std::size_t>(h.surface));
    j["surfaces"].push_back({{"surface", s.name},
                             {"electrode", std::string(to_string(s.electrode))},
                             {"C_pF", h.C_F / pF},
                             {"stderr_pF", h.stderr_F / pF},
                             {"parallel_plate_pF", pp >= 0 ? json(pp / pF) : json(nullptr)}});
  }
  // The sum rule: with the TM enclosed the housing surfaces carry all of C_T, nothing couples
  // outside (through openings to the housing's outer side or infinity).
  const double diff = r.C_T_F - r.housing_sum_F;
  const double sigma = std::hypot(r.C_T_stderr_F, r.housing_sum_stderr_F);
  j["sum_rule"] = {{"housing_sum_pF", r.housing_sum_F / pF},
                   {"housing_sum_stderr_pF", r.housing_sum_stderr_F / pF},
                   {"outside_pF", r.outside_F / pF},
                   {"outside_stderr_pF", r.outside_stderr_F / pF},
                   {"C_T_minus_housing_sum_pF", diff / pF},
                   {"difference_sigma", sigma > 0 ? diff / sigma : 0.0},
                   {"enclosed", r.escaped_walks == 0}};
  j["method"] = {{"name", r.gauss_mid_gap ? "walk on spheres (mid-gap Gaussian surface, cosine-weighted first sphere, control variates 1/2 and the "
                                          "parallel plates' potential along the walk)"
                                        : "walk on spheres (Gaussian surface, cosine-weighted first sphere, control variate 1/2)"},
                 {"walks", r.walks},
                 {"steps", r.steps},
                 {"escaped_walks", r.escaped_walks},
                 {"truncated_walks", r.truncated_walks},
                 {"min_gap_mm", std::isfinite(r.min_gap_m) ? json(r.min_gap_m / units::mm) : json(nullptr)},
                 {"gauss_offset_mm", r.gauss_offset_m / units::mm},
                 {"gauss_surface", r.gauss_mid_gap ? "mid-gap" : "uniform"},
                 {"gauss_area_mm2", r.gauss_area_m2 / (units::mm * units::mm)},
                 {"shell_mm", r.shell_m / units::mm},
                 {"seed", r.seed},
                 {"threads", r.threads},
                 {"wall_s", r.wall_s}};
  return j;
}

SensorCapacitance sensor_capacitance(const SensorModel& m, const Pairing& pairing, const electrostatics::CapacitanceResult& r) {
  SensorCapacitance c;
  c.C_T_F = r.C_T_F;
  c.C_T_stderr_F = r.C_T_stderr_F;
  c.parallel_plate_F = pairing.capacitance_F;
  for (const auto& h : r.housing) c.surface_C_F[m.surfaces[static_cast<std::size_t>(h.surface)].name] = h.C_F;
  return c;
}

SensorCapacitance read_capacitance(const std::string& path) { return read_capacitance_json(parse_json_file(path), path); }

SensorCapacitance read_capacitance_json(const json& j, const std::string& path) {
  auto fail = [&](const std::string& where, const std::string& what) -> void { throw InputError(path, 0, 0, where + ": " + what); };
  if (!j.is_object() || !j.contains("format") || !j["format"].is_string()) fail("format", "not a photocharge capacitance file (no \"format\" key)");
  if (j["format"] != kCapacitanceFormat)
    fail("format", "expected \"" + std::string(kCapacitanceFormat) + "\", found \"" + j["format"].get<std::string>() + "\"");
  auto number = [&](const json& o, const std::string& where, const char* key, double lo, double hi) {
    if (!o.contains(key) || !o[key].is_number()) fail(where + key, "expected a number");
    const double v = o[key].get<double>();
    if (!std::isfinite(v) || v < lo || v > hi) fail(where + key, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return v;
  };
  SensorCapacitance c;
  c.path = path;
  c.C_T_F = number(j, "", "C_T_pF", 1e-6, 1e9) * units::pF;
  c.C_T_stderr_F = number(j, "", "C_T_stderr_pF", 0, 1e9) * units::pF;
  if (j.contains("parallel_plate_pF") && j["parallel_plate_pF"].is_number()) c.parallel_plate_F = number(j, "", "parallel_plate_pF", 0, 1e9) * units::pF;
  if (j.contains("provenance") && j["provenance"].is_object() && j["provenance"].contains("mesh_sha256") &&
      j["provenance"]["mesh_sha256"].is_string())
    c.mesh_sha256 = j["provenance"]["mesh_sha256"];
  if (!j.contains("surfaces") || !j["surfaces"].is_array()) fail("surfaces", "expected an array");
  std::size_t i = 0;
  double sum = 0, var = 0;
  for (const auto& s : j["surfaces"]) {
    const std::string w = "surfaces[" + std::to_string(i++) + "].";
    if (!s.is_object() || !s.contains("surface") || !s["surface"].is_string()) fail(w + "surface", "expected a name");
    const std::string name = s["surface"];
    if (c.surface_C_F.count(name)) fail(w + "surface", "duplicate surface '" + name + "'");
    // A coupling can come out slightly negative within its error on a surface the TM barely
    // sees: accepted within 3 of its standard errors (and then taken as 0), not beyond.
    const double C = number(s, w, "C_pF", -1e9, 1e9);
    const double e = s.contains("stderr_pF") ? number(s, w, "stderr_pF", 0, 1e9) : 0.0;
    if (C < -3 * e - 1e-12) fail(w + "C_pF", "a coupling of " + std::to_string(C) + " pF is negative beyond 3 standard errors: no field solution gives that");
    c.surface_C_F[name] = std::max(0.0, C) * units::pF;
    sum += std::max(0.0, C);
    var += e * e;
  }
  // The couplings of an enclosed conductor sum to at most its C_T (the rest couples outside).
  const double C_T_pF = c.C_T_F / units::pF, tol = 3 * std::sqrt(var + std::pow(c.C_T_stderr_F / units::pF, 2)) + 1e-9 * C_T_pF;
  if (sum > C_T_pF + tol)
    fail("surfaces", "the couplings sum to " + std::to_string(sum) + " pF, more than C_T = " + std::to_string(C_T_pF) +
                         " pF beyond 3 standard errors: no field solution gives that");
  return c;
}

void check_capacitance_surfaces(const SensorCapacitance& cap, const AbsorptionTable& table, const std::string& table_path) {
  if (table.surfaces.empty()) return;  // a table without its surface list: nothing to hold the file against
  const std::string file = cap.path.empty() ? std::string("the capacitance") : cap.path;
  for (const auto& s : table.surfaces) {
    if (s.body != Body::housing) continue;
    if (!cap.surface_C_F.count(s.name))
      throw InputError(file, 0, 0, "surfaces: names no coupling of housing surface '" + s.name + "' of " + table_path +
                                       " (a capacitance file must cover every housing surface of its sensor)");
  }
  for (const auto& [name, C] : cap.surface_C_F) {
    const AbsorptionSurface* a = table.find_surface(name);
    if (!a || a->body != Body::housing)
      throw InputError(file, 0, 0, "surfaces: '" + name + "' is not a housing surface of " + table_path + " (a capacitance file of another sensor?)");
  }
}

}  // namespace photocharge::io
