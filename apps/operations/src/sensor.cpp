// A sensor's description (inspect --json), its capacitance by walk on spheres and CAP.json, and
// its files (mesh and SENSOR.toml as one set).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <unistd.h>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/electrostatics/capacitance.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/grs.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::operations {

// Every operation runs under the process services.
using namespace photocharge::services;

namespace {
nlohmann::json electrode_json(const Surface& s) {
  if (s.body == Body::test_mass) return nullptr;
  return std::string(to_string(s.electrode));
}
}  // namespace

nlohmann::json inspect_json(const io::LoadedSensor& ls, const MeshChecks& checks, const Pairing& pairing) {
  const SensorModel& m = ls.model;
  const auto areas = m.surface_areas_m2();
  std::vector<int> tri_count(m.surfaces.size(), 0);
  for (int s : m.triangle_surface) ++tri_count[s];
  nlohmann::json j;
  j["sensor"] = ls.path;
  j["mesh"] = ls.mesh_path;
  j["mesh_sha256"] = ls.mesh_sha256;
  j["triangles"] = m.triangles.size();
  j["surfaces"] = nlohmann::json::array();
  for (std::size_t s = 0; s < m.surfaces.size(); ++s)
    j["surfaces"].push_back({{"name", m.surfaces[s].name},
                             {"body", to_string(m.surfaces[s].body)},
                             {"electrode", electrode_json(m.surfaces[s])},
                             {"material", m.materials[m.surfaces[s].material].name},
                             {"triangles", tri_count[s]},
                             {"area_m2", areas[s]}});
  j["pairs"] = nlohmann::json::array();
  for (const auto& p : pairing.pairs)
    j["pairs"].push_back({{"housing", p.housing}, {"tm_area_m2", p.tm_area_m2}, {"housing_area_m2", p.housing_area_m2}, {"gap_m", p.gap_m}});
  j["capacitance_pF"] = pairing.capacitance_F / units::pF;
  j["checks"] = {{"test_mass_present", checks.test_mass_present},
                 {"test_mass_closed", checks.test_mass_closed},
                 {"test_mass_outward", checks.test_mass_outward},
                 {"housing_faces_cavity", checks.housing_faces_cavity},
                 {"self_intersections", checks.self_intersections},
                 {"degenerate_triangles", checks.degenerate_triangles},
                 {"non_manifold_edges", checks.non_manifold_edges},
                 {"warnings", checks.warnings}};
  j["sources"] = nlohmann::json::array();
  for (const auto& s : m.sources)
    j["sources"].push_back({{"name", s.name},
                            {"position_mm", {s.position_m.x() / units::mm, s.position_m.y() / units::mm, s.position_m.z() / units::mm}},
                            {"direction", {s.direction.x(), s.direction.y(), s.direction.z()}},
                            {"profile", to_string(s.profile)},
                            {"center_nm", s.center_nm},
                            {"fwhm_nm", s.fwhm_nm}});
  return j;
}

namespace {
std::string mm_box(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  const Eigen::Vector3d d = (hi - lo) / units::mm;
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.4g x %.4g x %.4g mm", d.x(), d.y(), d.z());
  return buf;
}
}  // namespace

void check_tm_in_housing(const io::LoadedSensor& ls) {
  if (const TmHousingFit f = tm_housing_fit(ls.model); f.both_present) {
    const std::string tm = "the test mass (" + mm_box(f.tm_lo_m, f.tm_hi_m) + ")";
    const std::string housing = "the housing (" + mm_box(f.housing_lo_m, f.housing_hi_m) + ")";
    if (f.crossing_triangles > 0)
      throw InputError(ls.path, 0, 0, tm + " intersects the housing: " + std::to_string(f.crossing_triangles) +
                                          " TM triangles cross housing triangles (the TM must float free in the cavity)");
    if ((f.housing_lo_m.array() >= f.tm_lo_m.array()).all() && (f.housing_hi_m.array() <= f.tm_hi_m.array()).all())
      throw InputError(ls.path, 0, 0, housing + " lies inside " + tm +
                                          ": the housing must enclose the TM (check the bodies of the [[surfaces]] entries and mesh.unit)");
    constexpr double kMinClearance_m = 1e-6;  // the smallest gap a pair may have (DESIGN.md "Pairs")
    if (f.clearance_m < kMinClearance_m) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "%.3g um", f.clearance_m / 1e-6);
      throw InputError(ls.path, 0, 0, tm + " touches the housing: their closest approach is " + std::string(buf) +
                                          ", less than 1 um (the TM must float free in the cavity)");
    }
  }
}

namespace {
/// The TM's enclosed volume (divergence theorem over its triangles) against its bounding box: a
/// flat or collapsed TM encloses nothing (and its walks would run to the cap).
void check_tm_volume(const io::LoadedSensor& ls) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  double volume = 0;
  for (std::size_t t = 0; t < ls.model.triangles.size(); ++t) {
    if (ls.model.surfaces[static_cast<std::size_t>(ls.model.triangle_surface[t])].body != Body::test_mass) continue;
    const auto& v = ls.model.triangles[t];
    const Eigen::Vector3d& a = ls.model.vertices_m[v[0]];
    const Eigen::Vector3d& b = ls.model.vertices_m[v[1]];
    const Eigen::Vector3d& c = ls.model.vertices_m[v[2]];
    volume += a.dot(b.cross(c)) / 6;
    for (const auto* p : {&a, &b, &c}) {
      lo = lo.cwiseMin(*p);
      hi = hi.cwiseMax(*p);
    }
  }
  const double diag = (hi - lo).norm();
  if (!(std::abs(volume) > 1e-9 * diag * diag * diag))
    throw InputError(ls.path, 0, 0, "the test mass encloses no volume (" + std::to_string(std::abs(volume) * 1e9) + " mm^3 for a " +
                                        std::to_string(diag * 1e3) + " mm bounding-box diagonal): a flat or collapsed TM has no capacitance");
}
}  // namespace

void check_pairs_found(const io::LoadedSensor& ls, const Pairing& pairing) {
  const SensorModel& m = ls.model;
  const bool tm = std::any_of(m.triangle_surface.begin(), m.triangle_surface.end(),
                              [&](int s) { return m.surfaces[static_cast<std::size_t>(s)].body == Body::test_mass; });
  if (tm && pairing.pairs.empty())
    throw InputError(ls.path, 0, 0, "the test mass faces no housing surface (0 pairs): the rays along the TM's outward normals meet no housing "
                                    "surface (check that the housing's normals face the cavity and that it encloses the TM)");
}

CheckedGeometry checked_geometry(io::LoadedSensor& ls) {
  // How the bodies sit does not depend on their triangles' winding: refused before any warning.
  check_tm_in_housing(ls);
  CheckedGeometry g;
  g.checks = check_mesh(ls.model, true);
  // One closed body: a shell inside it (a hollow TM) or a second body beside it leaves a region
  // that is neither gap nor TM, which neither the field's mesher nor the walks can take.
  if (g.checks.test_mass_closed && g.checks.test_mass_shells > 1)
    throw InputError(ls.path, 0, 0, "the test mass is " + std::to_string(g.checks.test_mass_shells) +
                                        " separate closed shells (a shell inside it, or a second body): the TM must be one closed surface");
  for (const auto& w : g.checks.warnings) warn(w);
  if (g.checks.test_mass_closed) check_tm_volume(ls);
  g.pairing = compute_pairs(ls.model);
  check_pairs_found(ls, g.pairing);
  for (const auto& w : pairing_warnings(g.pairing)) warn(w);
  return g;
}

electrostatics::CapacitanceOptions capacitance_options(const io::LoadedSensor& ls, const MeshChecks& checks, double target_rel_stderr,
                                                       unsigned long long seed, long long threads, long long max_walks) {
  if (!(target_rel_stderr > 0 && target_rel_stderr <= 0.5)) throw InputError("--target-stderr must be in (0, 0.5]");
  if (max_walks < 1000 || max_walks > 10000000000LL) throw InputError("--max-walks must be in 1000..1e10");
  if (!checks.test_mass_present) throw InputError(ls.path, 0, 0, "the sensor has no test-mass surface: the capacitance needs a TM");
  if (!checks.test_mass_closed) throw InputError(ls.path, 0, 0, "the test mass is not closed: the capacitance needs a closed TM surface");
  // The walks take the side of a housing triangle opposite its normal for the housing's outside:
  // a surface that partly faces away from the TM would swallow them there.
  if (!checks.housing_faces_cavity)
    throw InputError(ls.path, 0, 0, "a housing surface partly faces away from the test mass (see the warning above): the capacitance needs every housing "
                                    "surface's normals toward the cavity (fix the mesh's winding)");
  check_tm_volume(ls);
  electrostatics::CapacitanceOptions opt;
  opt.target_rel_stderr = target_rel_stderr;
  opt.seed = seed;
  opt.threads = cap_threads(threads, "--threads");
  opt.max_walks = max_walks;
  opt.min_walks = std::min<long long>(opt.min_walks, max_walks);
  opt.gauss_mid_gap = true;  // docs/physics.md "The mid-gap surface"
  return opt;
}

nlohmann::json capacitance_output_json(const io::LoadedSensor& ls, const Pairing& pairing, const electrostatics::CapacitanceOptions& opt,
                                       electrostatics::CapacitanceResult& r) {
  try {
    r = electrostatics::tm_capacitance(ls.model, opt);
  } catch (const InputError& e) {
    throw InputError(ls.path, 0, 0, e.what());
  }
  const nlohmann::json prov = {{"version", photocharge::version},  {"sensor", ls.path},
                               {"mesh", ls.mesh_path},             {"mesh_sha256", ls.mesh_sha256},
                               {"seed", opt.seed},                 {"target_rel_stderr", opt.target_rel_stderr},
                               {"walks", r.walks},                 {"threads", r.threads},
                               {"wall_s", r.wall_s}};
  check_capacitance_result(r, ls.path);
  nlohmann::json j = io::capacitance_json(ls.model, pairing, r, prov);
  j["method"]["target_reached"] = r.C_T_stderr_F <= opt.target_rel_stderr * r.C_T_F;
  io::require_finite(j, ls.path);
  return j;
}

void check_capacitance_result(const electrostatics::CapacitanceResult& r, const std::string& sensor) {
  const double pF = units::pF;
  if (!(r.C_T_F > 3 * r.C_T_stderr_F))
    throw std::runtime_error(sensor + ": the walk on spheres did not resolve C_T (" + std::to_string(r.C_T_F / pF) + " +- " +
                             std::to_string(r.C_T_stderr_F / pF) + " pF after " + std::to_string(r.walks) +
                             " walks): more walks (--max-walks), or check that the housing encloses the TM; nothing was written");
}

std::string capacitance_target_warning(const electrostatics::CapacitanceResult& r, double target_rel_stderr) {
  const double rel = r.C_T_stderr_F / r.C_T_F;
  if (rel <= target_rel_stderr) return "";
  return "the target relative stderr " + std::to_string(target_rel_stderr) + " was not reached: " + std::to_string(r.walks) +
         " walks (the cap) give " + std::to_string(rel) + " (raise --max-walks)";
}

void write_sensor_files(const std::string& dir, const SensorModel& model, const std::string& format) {
  const std::string mesh_name = "sensor." + format;
  io::OutputSet outs;  // the mesh and its SENSOR.toml together, or neither (nor a new empty folder)
  outs.folder(dir);
  outs.stage((std::filesystem::path(dir) / mesh_name).string(), export_mesh_bytes(model, format, units::mm));
  outs.stage((std::filesystem::path(dir) / "sensor.toml").string(), io::sensor_toml(model, mesh_name, "mm"));
  throw_if_stopped();
  outs.commit();
}

}  // namespace photocharge::operations
