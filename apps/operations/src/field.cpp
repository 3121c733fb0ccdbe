// `photocharge field`: the gap's tetrahedral mesh (TetGen, run without a shell in a private
// temporary folder) at two resolutions, the finite-element basis on each, FIELD.vtu and
// FIELD.json.
#include <stdlib.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <cerrno>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <thread>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/field_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/products/absorption_map.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::operations {

// Every operation runs under the process services and writes the products of its results.
using namespace photocharge::services;
using namespace photocharge::products;

namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// MemAvailable of /proc/meminfo in bytes (0 when unknown).
double available_memory_bytes() {
  std::ifstream f("/proc/meminfo");
  std::string key;
  double kb = 0;
  std::string unit;
  while (f >> key >> kb >> unit)
    if (key == "MemAvailable:") return kb * 1024.0;
  return 0;
}

/// Free bytes on the file system of `dir` (statvfs), or -1 when unknown.
double free_bytes(const std::string& dir) {
  struct statvfs st{};
  if (::statvfs(dir.c_str(), &st) != 0) return -1;
  return static_cast<double>(st.f_bavail) * static_cast<double>(st.f_frsize);
}

/// Scratch folders are named photocharge-field-<pid>-XXXXXX: a folder of a process that no longer
/// runs (killed, so its destructor never ran) is removed by the next one. Only this user's.
void remove_dead_scratch_folders() {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(fs::temp_directory_path(ec), ec)) {
    const std::string n = e.path().filename().string();
    static const std::string prefix = "photocharge-field-";
    if (n.rfind(prefix, 0) != 0) continue;
    const std::size_t dash = n.find('-', prefix.size());
    if (dash == std::string::npos || dash == prefix.size()) continue;
    const std::string pid_text = n.substr(prefix.size(), dash - prefix.size());
    if (pid_text.find_first_not_of("0123456789") != std::string::npos || pid_text.size() > 9) continue;
    struct stat st{};
    if (::lstat(e.path().c_str(), &st) != 0 || !S_ISDIR(st.st_mode) || st.st_uid != ::getuid()) continue;
    const pid_t pid = static_cast<pid_t>(std::stol(pid_text));
    if (pid == ::getpid() || ::kill(pid, 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to judge)
    fs::remove_all(e.path(), ec);
  }
}

/// An IoError naming a full file system when `dir`'s has less than 1 MiB left, else nothing.
void throw_if_full(const std::string& dir) {
  const double left = free_bytes(dir);
  if (left >= 0 && left < (1 << 20))
    throw io::IoError("the temporary folder " + dir + " is full (" + std::to_string(static_cast<long long>(left)) +
                      " bytes free): the mesher cannot write its files; set TMPDIR to a folder with room");
}

/// A private temporary folder, removed (with what the mesher wrote) when the scope ends.
class ScratchFolder {
 public:
  ScratchFolder() {
    remove_dead_scratch_folders();
    std::string tmpl = (fs::temp_directory_path() / ("photocharge-field-" + std::to_string(::getpid()) + "-XXXXXX")).string();
    if (!::mkdtemp(tmpl.data())) {
      photocharge::operations::throw_if_full(fs::temp_directory_path().string());
      throw io::IoError("cannot create a temporary folder in " + fs::temp_directory_path().string());
    }
    path_ = tmpl;
    io::register_temporary(path_);
  }
  ~ScratchFolder() {
    std::error_code ec;
    fs::remove_all(path_, ec);
    io::unregister_temporary(path_);
  }
  ScratchFolder(const ScratchFolder&) = delete;
  ScratchFolder& operator=(const ScratchFolder&) = delete;
  const std::string& path() const { return path_; }
  /// An IoError naming a full file system when the folder's has less than 1 MiB left, else none.
  void throw_if_full() const { photocharge::operations::throw_if_full(fs::path(path_).parent_path().string()); }

 private:
  std::string path_;
};

// Measured on the default sensor (P2): TetGen gives about 1.6 tetrahedra per (V_gap / V_max)
// plus 3.3 per boundary triangle; a P2 mesh has about 1.45 nodes per tetrahedron; the run's peak
// memory is about 3.0 kB per fine P2 node (the factor, the pattern, the basis).
constexpr double kTetsPerVolume = 1.6, kTetsPerTriangle = 3.3, kP2NodesPerTet = 1.45, kP1NodesPerTet = 0.2, kBytesPerNode = 3000;
/// The largest |C_T(h) - C_T(2h)| / C_T a field may have (DESIGN.md "The field"; errors.md).
constexpr double kMaxDiscretisation = 0.1;

}  // namespace

/// TetGen with the volume bound of the regular tetrahedron of edge edge_m: -p a piecewise-linear
/// complex, -q1.6 radius-edge ratio <= 1.6 (quality refinement), -m the sizing function at the
/// points (gap.mtr), -A region attributes, -a the regions' volume bounds, -z zero-based
/// numbering, -Q quiet.
electrostatics::TetMesh mesh_gap(const electrostatics::GapBoundary& boundary, double edge_m, double rim_edge_m) {
  const double v_max = std::pow(edge_m, 3) / (6 * std::sqrt(2.0));
  ScratchFolder tmp;
  const std::string smesh = (fs::path(tmp.path()) / "gap.smesh").string();
  {
    std::ofstream f(smesh);
    f << io::tetgen_smesh(boundary, v_max);
    std::ofstream m((fs::path(tmp.path()) / "gap.mtr").string());
    m << io::tetgen_mtr(boundary, edge_m, rim_edge_m);
    f.close();
    m.close();
    if (!f || !m) {
      tmp.throw_if_full();
      throw io::IoError("cannot write the mesher's input in " + tmp.path());
    }
  }
  const std::string log = (fs::path(tmp.path()) / "tetgen.log").string();
  const int rc = run_program({"tetgen", "-pzq1.6mAaQ", smesh}, log);
  if (rc != 0) tmp.throw_if_full();
  if (rc == -1 && !fs::exists(fs::path(tmp.path()) / "gap.1.ele"))
    throw std::runtime_error("the mesher could not be started or failed: is TetGen installed (scripts/setup: tetgen)?");
  if (rc != 0) throw std::runtime_error("the mesher (TetGen) failed on the gap (exit " + std::to_string(rc) + "): the sensor's surfaces may intersect");
  try {
    return io::read_tetgen((fs::path(tmp.path()) / "gap.1").string());
  } catch (const io::IoError&) {
    tmp.throw_if_full();  // a truncated output on a full disk says so
    throw;
  }
}

FieldRun compute_field(io::LoadedSensor& ls, const FieldRequest& rq) {
  const auto t0 = Clock::now();
  if (rq.order != 1 && rq.order != 2) throw InputError("--order must be 1 or 2");
  if (!(rq.max_edge_m >= 0) || !std::isfinite(rq.max_edge_m)) throw InputError("--max-edge-mm must be positive and finite");
  if (!(rq.max_memory_bytes >= 0) || !std::isfinite(rq.max_memory_bytes)) throw InputError("the memory limit must be positive and finite");
  FieldRun run;
  run.threads = cap_threads(rq.threads, "--threads");
  checked_geometry(ls);
  const SensorModel& model = ls.model;
  const TmHousingFit fit = tm_housing_fit(model);
  run.min_gap_m = fit.clearance_m;
  run.max_edge_m = rq.max_edge_m > 0 ? rq.max_edge_m : 0.5 * run.min_gap_m;
  const double mm = units::mm;
  // The mesh size first (the rims' default derives from it: a bad --max-edge-mm is named as such).
  if (run.max_edge_m > run.min_gap_m * (1 + 1e-4))
    throw InputError(ls.path, 0, 0,
                     "the smallest TM-housing gap (" + std::to_string(run.min_gap_m / mm) + " mm) is below the mesh size --max-edge-mm (" +
                         std::to_string(run.max_edge_m / mm) + " mm): at least one element must span every gap");
  if (run.max_edge_m < 1e-3 * run.min_gap_m)
    throw InputError("--max-edge-mm must be at least 1/1000 of the smallest TM-housing gap (" + std::to_string(run.min_gap_m / mm) + " mm)");
  if (!(rq.rim_edge_m >= 0) || !std::isfinite(rq.rim_edge_m)) throw InputError("--rim-edge-mm must be positive and finite");
  run.rim_edge_m = rq.rim_edge_m > 0 ? rq.rim_edge_m : 0.25 * run.max_edge_m;
  if (run.rim_edge_m > run.max_edge_m * (1 + 1e-4)) throw InputError("--rim-edge-mm must not exceed --max-edge-mm");
  if (run.rim_edge_m < 1e-3 * run.min_gap_m)
    throw InputError("--rim-edge-mm must be at least 1/1000 of the smallest TM-housing gap (" + std::to_string(run.min_gap_m / units::mm) + " mm)");
  try {
    run.boundary = electrostatics::gap_boundary(model, run.min_gap_m);
  } catch (const InputError& e) {
    throw InputError(ls.path, 0, 0, e.what());
  }
  // Two resolutions: the mesher at max_edge_m (the result) and at twice it (the estimate).
  const double v_max = std::pow(run.max_edge_m, 3) / (6 * std::sqrt(2.0));
  const double tets = kTetsPerVolume * run.boundary.gap_volume_m3 / v_max + kTetsPerTriangle * static_cast<double>(run.boundary.triangles.size());
  const double nodes = tets * (rq.order == 2 ? kP2NodesPerTet : kP1NodesPerTet);
  run.memory_estimate_bytes = kBytesPerNode * nodes;
  const double limit = rq.max_memory_bytes > 0 ? rq.max_memory_bytes : available_memory_bytes();
  if (limit > 0 && run.memory_estimate_bytes > limit)
    throw InputError("the field at --max-edge-mm " + std::to_string(run.max_edge_m / mm) + " needs about " +
                     std::to_string(run.memory_estimate_bytes / (1u << 30)) + " GiB (" + std::to_string(static_cast<long long>(nodes)) +
                     " nodes), more than the " + std::to_string(limit / (1u << 30)) + " GiB available: a larger --max-edge-mm");
  {
    const auto tm = Clock::now();
    electrostatics::TetMesh coarse_mesh = mesh_gap(run.boundary, 2 * run.max_edge_m, 2 * run.rim_edge_m);
    run.meshing_s = seconds_since(tm);
    throw_if_stopped();
    const auto tc = Clock::now();
    run.coarse = electrostatics::solve_field_basis(model, coarse_mesh, rq.order, run.threads);
    const electrostatics::FieldResult& coarse = run.coarse;
    run.coarse_maxwell_F = coarse.maxwell_F;
    run.coarse_coupling_F = coarse.tm_coupling_F;
    run.coarse_outside_F = coarse.outside_F;
    run.coarse_nodes = static_cast<long long>(coarse.space.nodes_m.size());
    run.coarse_cells = static_cast<long long>(coarse.space.cells.size());
    run.coarse_s = seconds_since(tc);
  }
  throw_if_stopped();
  const auto tm = Clock::now();
  electrostatics::TetMesh mesh = mesh_gap(run.boundary, run.max_edge_m, run.rim_edge_m);
  run.meshing_s += seconds_since(tm);
  throw_if_stopped();
  run.result = electrostatics::solve_field_basis(model, mesh, rq.order, run.threads);
  // A field whose two resolutions disagree on C_T by more than kMaxDiscretisation of it is not
  // resolved (a TM small against its housing at the gap's default mesh size): refused, not reported.
  const double ct = run.result.maxwell_F(0, 0), ct_coarse = run.coarse_maxwell_F(0, 0);
  if (!(std::abs(ct - ct_coarse) <= kMaxDiscretisation * std::abs(ct))) {
    char buf[320];
    std::snprintf(buf, sizeof buf,
                  "the field is not resolved: C_T = %.4g pF at --max-edge-mm %.4g against %.4g pF at twice it, more than %.0f %% apart (a TM small "
                  "against its housing?): give a smaller mesh size (field --max-edge-mm, STUDY.toml [field] max_edge_mm)",
                  ct / units::pF, run.max_edge_m / mm, ct_coarse / units::pF, 100 * kMaxDiscretisation);
    throw InputError(ls.path, 0, 0, buf);
  }
  run.total_s = seconds_since(t0);
  return run;
}

/// The coarse resolution's VTU beside the fine one: STEM.coarse.vtu for STEM.vtu.
static std::string coarse_vtu_name(const std::string& vtu_name) {
  const std::string stem = vtu_name.size() > 4 && vtu_name.compare(vtu_name.size() - 4, 4, ".vtu") == 0 ? vtu_name.substr(0, vtu_name.size() - 4) : vtu_name;
  return stem + ".coarse.vtu";
}

nlohmann::json field_output_json(const io::LoadedSensor& ls, const FieldRun& run, const std::string& vtu_name) {
  const auto& r = run.result;
  const double pF = units::pF;
  const std::size_t nc = r.conductors.size();
  nlohmann::json conductors = nlohmann::json::array();
  for (const auto& c : r.conductors) {
    nlohmann::json names = nlohmann::json::array();
    for (int s : c.surfaces) names.push_back(ls.model.surfaces[static_cast<std::size_t>(s)].name);
    conductors.push_back({{"name", c.name}, {"role", c.role}, {"surfaces", names}, {"array", "phi_" + c.name}});
  }
  nlohmann::json maxwell = nlohmann::json::array(), error = nlohmann::json::array();
  for (std::size_t i = 0; i < nc; ++i) {
    nlohmann::json row = nlohmann::json::array(), erow = nlohmann::json::array();
    for (std::size_t j = 0; j < nc; ++j) {
      const auto I = static_cast<Eigen::Index>(i), J = static_cast<Eigen::Index>(j);
      row.push_back(r.maxwell_F(I, J) / pF);
      erow.push_back(std::abs(r.maxwell_F(I, J) - run.coarse_maxwell_F(I, J)) / pF);
    }
    maxwell.push_back(row);
    error.push_back(erow);
  }
  nlohmann::json couplings = nlohmann::json::array();
  double ground_sum = 0;
  for (std::size_t s = 0; s < ls.model.surfaces.size(); ++s) {
    const Surface& sf = ls.model.surfaces[s];
    if (sf.body != Body::housing) continue;
    couplings.push_back({{"surface", sf.name},
                         {"electrode", std::string(to_string(sf.electrode))},
                         {"C_pF", r.tm_coupling_F[s] / pF},
                         {"discretisation_pF", std::abs(r.tm_coupling_F[s] - run.coarse_coupling_F[s]) / pF}});
    if (sf.electrode == Electrode::ground) ground_sum += r.tm_coupling_F[s];
  }
  // Mesh statistics of the fine mesh.
  std::vector<double> q = r.cell_quality;
  std::sort(q.begin(), q.end());
  double smallest_edge = 1e300;
  for (const auto& c : r.space.cells)
    for (const auto& e : electrostatics::kTetEdges)
      smallest_edge = std::min(smallest_edge, (r.space.nodes_m[static_cast<std::size_t>(c[static_cast<std::size_t>(e[0])])] -
                                               r.space.nodes_m[static_cast<std::size_t>(c[static_cast<std::size_t>(e[1])])])
                                                  .norm());
  std::vector<double> conductor_edge(nc, 1e300);
  for (std::size_t f = 0; f < r.space.faces.size(); ++f) {
    const int mk = r.space.face_marker[f];
    for (std::size_t k = 0; k < nc; ++k)
      if (std::find(r.conductors[k].surfaces.begin(), r.conductors[k].surfaces.end(), mk) != r.conductors[k].surfaces.end())
        for (int e = 0; e < 3; ++e)
          conductor_edge[k] = std::min(conductor_edge[k], (r.space.nodes_m[static_cast<std::size_t>(r.space.faces[f][static_cast<std::size_t>(e)])] -
                                                           r.space.nodes_m[static_cast<std::size_t>(r.space.faces[f][static_cast<std::size_t>((e + 1) % 3)])])
                                                              .norm());
  }
  nlohmann::json per_conductor = nlohmann::json::object();
  for (std::size_t k = 0; k < nc; ++k) per_conductor[r.conductors[k].name] = conductor_edge[k];
  const std::size_t vertices = [&] {
    int mx = -1;
    for (const auto& c : r.space.cells)
      for (int k = 0; k < 4; ++k) mx = std::max(mx, c[static_cast<std::size_t>(k)]);
    return static_cast<std::size_t>(mx + 1);
  }();
  const double ct = r.maxwell_F(0, 0), ct_coarse = run.coarse_maxwell_F(0, 0);
  nlohmann::json j = {
      {"schema", "photocharge.field/1"},
      {"mesh_file", vtu_name},
      {"order", r.space.order},
      {"conductors", conductors},
      {"surface_count", r.space.surface_count},
      {"reference", "every ground surface of the housing and the caps closing its openings (0 V)"},
      {"mesh",
       {{"mesher", "TetGen 1.5 -pzq1.6mAaQ: volume bound max_edge_m^3 / (6 sqrt 2), sizes max_edge_m and rim_edge_m at the rims"},
        {"max_edge_m", run.max_edge_m},
        {"rim_edge_m", run.rim_edge_m},
        {"min_gap_m", run.min_gap_m},
        {"nodes", r.space.nodes_m.size()},
        {"vertices", vertices},
        {"tetrahedra", r.space.cells.size()},
        {"boundary_faces", r.space.faces.size()},
        {"interior_nodes", r.interior_nodes},
        {"factor_nonzeros", r.factor_nonzeros},
        {"caps", run.boundary.cap_count},
        {"cap_area_m2", run.boundary.cap_area_m2},
        {"gap_volume_m3", run.boundary.gap_volume_m3},
        {"quality_measure", "6 sqrt(2) V / l_rms^3 (1: regular)"},
        {"quality_min", q.front()},
        {"quality_median", q[q.size() / 2]},
        {"smallest_edge_m", smallest_edge},
        {"smallest_boundary_edge_m", per_conductor},
        {"coarse",
         {{"max_edge_m", 2 * run.max_edge_m},
          {"rim_edge_m", 2 * run.rim_edge_m},
          {"nodes", run.coarse_nodes},
          {"tetrahedra", run.coarse_cells},
          {"mesh_file", coarse_vtu_name(vtu_name)}}}}},
      {"capacitance",
       {{"C_T_pF", ct / pF},
        {"C_T_discretisation_pF", std::abs(ct - ct_coarse) / pF},
        {"C_T_coarse_pF", ct_coarse / pF},
        {"discretisation", "|C(h) - C(2h)| between the meshes at max_edge_m and twice it (the same surface triangulation, split as the quality bound needs)"},
        {"maxwell_pF", maxwell},
        {"maxwell_discretisation_pF", error},
        {"tm_coupling", couplings},
        {"ground_sum_pF", ground_sum / pF},
        {"outside_pF", r.outside_F / pF},
        {"outside_discretisation_pF", std::abs(r.outside_F - run.coarse_outside_F) / pF}}},
      {"timings_s",
       {{"meshing", run.meshing_s},
        {"coarse_solve", run.coarse_s},
        {"assembly", r.timings.assembly_s},
        {"factorisation", r.timings.factorisation_s},
        {"solves", r.timings.solves_s},
        {"total", run.total_s}}},
      {"memory_estimate_bytes", run.memory_estimate_bytes},
      {"provenance",
       {{"version", photocharge::version},
        {"sensor", ls.path},
        {"mesh", ls.mesh_path},
        {"mesh_sha256", ls.mesh_sha256},
        {"order", r.space.order},
        {"max_edge_m", run.max_edge_m},
        {"rim_edge_m", run.rim_edge_m},
        {"threads", run.threads}}}};
  io::require_finite(j, ls.path);
  return j;
}

std::string SlicePlane::label() const {
  char b[64];
  std::snprintf(b, sizeof b, "%c%gmm", "xyz"[axis], value_m / units::mm);
  return b;
}

SlicePlane parse_slice(const std::string& text) {
  SlicePlane p;
  const auto eq = text.find('=');
  const std::string axis = eq == std::string::npos ? "" : text.substr(0, eq);
  if (axis != "x" && axis != "y" && axis != "z") throw InputError("--slice must be AXIS=MM with AXIS x, y or z (e.g. z=0), not '" + text + "'");
  p.axis = axis[0] - 'x';
  const std::string num = text.substr(eq + 1);
  std::size_t used = 0;
  double v = 0;
  try {
    v = std::stod(num, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != num.size() || !std::isfinite(v) || std::abs(v) > 1e4)
    throw InputError("--slice must be AXIS=MM with a finite position in mm (|MM| <= 1e4), not '" + text + "'");
  p.value_m = v * units::mm;
  return p;
}

namespace {

/// The mode's potentials per conductor.
std::vector<double> mode_volts(const std::vector<electrostatics::Conductor>& conductors, const SliceMode& m) {
  std::vector<double> v;
  for (const auto& c : conductors)
    v.push_back(c.role == "test_mass" ? m.vtm_V : c.role == "bias_pos" ? m.bias_V : c.role == "bias_neg" ? -m.bias_V : 0.0);
  return v;
}

/// slice.json, slice_phi.npy and slice_E.npy of one plane into dir: the potential and |E| on a
/// grid of square cells (about 400 across the mesh) and the traces of the boundary faces.
void write_slice_files(const std::string& dir, const SensorModel& model, const electrostatics::FieldResult& r, const SlicePlane& plane,
                       const SliceMode& mode) {
  const auto& s = r.space;
  const int a = plane.axis, u = (a + 1) % 3, w = (a + 2) % 3;
  const int iu = std::min(u, w), iw = std::max(u, w);  // the figure's horizontal and vertical axes in x, y, z order
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (const auto& p : s.nodes_m) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  if (plane.value_m <= lo[a] || plane.value_m >= hi[a])
    throw InputError("--slice " + plane.label() + " does not cross the gap (" + std::string(1, "xyz"[a]) + " from " + std::to_string(lo[a] / units::mm) +
                     " to " + std::to_string(hi[a] / units::mm) + " mm)");
  const double cell = std::max(hi[iu] - lo[iu], hi[iw] - lo[iw]) / 400.0;
  const int nu = static_cast<int>(std::ceil((hi[iu] - lo[iu]) / cell)), nv = static_cast<int>(std::ceil((hi[iw] - lo[iw]) / cell));
  const std::vector<double> volts = mode_volts(r.conductors, mode);
  Eigen::VectorXd phi = Eigen::VectorXd::Zero(r.basis[0].size());
  for (std::size_t k = 0; k < volts.size(); ++k) phi += volts[k] * r.basis[k];
  const electrostatics::FieldEvaluator ev(s);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<std::vector<double>> pot(static_cast<std::size_t>(nv), std::vector<double>(static_cast<std::size_t>(nu), nan)), emag = pot;
  for (int j = 0; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      Eigen::Vector3d p;
      p[a] = plane.value_m;
      p[iu] = lo[iu] + (i + 0.5) * cell;
      p[iw] = lo[iw] + (j + 0.5) * cell;
      pot[static_cast<std::size_t>(j)][static_cast<std::size_t>(i)] = ev.potential(phi, p);
      emag[static_cast<std::size_t>(j)][static_cast<std::size_t>(i)] = ev.field(phi, p).norm();
    }
  // The traces: each boundary face cut by the plane gives a segment, labelled by its surface.
  nlohmann::json segments = nlohmann::json::array();
  for (std::size_t f = 0; f < s.faces.size(); ++f) {
    std::vector<Eigen::Vector3d> cut;
    for (int e = 0; e < 3; ++e) {
      const Eigen::Vector3d& p = s.nodes_m[static_cast<std::size_t>(s.faces[f][static_cast<std::size_t>(e)])];
      const Eigen::Vector3d& q = s.nodes_m[static_cast<std::size_t>(s.faces[f][static_cast<std::size_t>((e + 1) % 3)])];
      const double dp = p[a] - plane.value_m, dq = q[a] - plane.value_m;
      if ((dp < 0) != (dq < 0)) cut.push_back(p + (q - p) * (dp / (dp - dq)));
    }
    if (cut.size() != 2) continue;
    const int mk = s.face_marker[f];
    const bool cap = mk >= s.surface_count;
    const Surface* sf = cap ? nullptr : &model.surfaces[static_cast<std::size_t>(mk)];
    const std::string role = cap ? "cap" : sf->body == Body::test_mass ? "test_mass" : std::string(to_string(sf->electrode));
    segments.push_back({{"surface", cap ? std::string("cap") : sf->name},
                        {"role", role},
                        {"mm", {cut[0][iu] / units::mm, cut[0][iw] / units::mm, cut[1][iu] / units::mm, cut[1][iw] / units::mm}}});
  }
  const nlohmann::json meta = {{"plane", plane.label()},
                               {"axis", std::string(1, "xyz"[a])},
                               {"value_mm", plane.value_m / units::mm},
                               {"u_axis", std::string(1, "xyz"[iu])},
                               {"v_axis", std::string(1, "xyz"[iw])},
                               {"u0_mm", lo[iu] / units::mm},
                               {"v0_mm", lo[iw] / units::mm},
                               {"cell_mm", cell / units::mm},
                               {"nu", nu},
                               {"nv", nv},
                               {"bias_V", mode.bias_V},
                               {"vtm_V", mode.vtm_V},
                               {"order", s.order},
                               {"segments", segments}};
  io::write_atomic((fs::path(dir) / "slice.json").string(), meta.dump());
  io::write_atomic((fs::path(dir) / "slice_phi.npy").string(), npy_bytes(pot));
  io::write_atomic((fs::path(dir) / "slice_E.npy").string(), npy_bytes(emag));
}

}  // namespace

nlohmann::json write_field(const std::string& stem, const io::LoadedSensor& ls, const FieldRun& run, const std::vector<SlicePlane>& slices,
                           const SliceMode& mode) {
  const fs::path base(stem);
  const std::string vtu_name = base.filename().string() + ".vtu";
  const nlohmann::json j = field_output_json(ls, run, vtu_name);
  for (const auto* r : {&run.result, &run.coarse})
    for (const auto& b : r->basis)
      if (!b.allFinite()) throw std::runtime_error("field: a basis potential is not finite; nothing was written");
  io::OutputSet outs;
  outs.stage(stem + ".vtu", io::field_vtu(run.result));
  outs.stage(stem + ".coarse.vtu", io::field_vtu(run.coarse));
  outs.stage(stem + ".json", j.dump(1) + "\n");
  const std::string dir = base.parent_path().empty() ? "." : base.parent_path().string();
  for (const auto& plane : slices) {
    const std::string scratch = outs.scratch_folder(dir);
    write_slice_files(scratch, ls.model, run.result, plane, mode);
    const PlotOutcome drawn = run_plots(scratch, {"--slice", scratch, scratch});
    if (drawn == PlotOutcome::no_matplotlib) {
      warn("the slice figures were skipped: python3 with matplotlib is not available");
      break;
    }
    if (drawn == PlotOutcome::failed)
      throw io::IoError("the slice figure failed: " + last_log_line((fs::path(scratch) / "plots.log").string()));
    outs.adopt((fs::path(scratch) / "slice.png").string(), stem + ".slice-" + plane.label() + ".png");
  }
  throw_if_stopped();
  outs.commit();
  return j;
}

nlohmann::json methods_side_by_side(const nlohmann::json& cap, const nlohmann::json& field, const std::string& mesh_sha256, const std::string& field_name,
                                    std::vector<std::string>& warnings) {
  try {
    if (field.at("provenance").at("mesh_sha256").get<std::string>() != mesh_sha256)
      throw InputError(field_name, 0, 0, "was computed for another mesh (sha256 " + field["provenance"]["mesh_sha256"].get<std::string>().substr(0, 12) + "...)");
    nlohmann::json rows = nlohmann::json::array();
    auto row = [&](const std::string& what, double w, double ws, double f, double fs) {
      const double combined = std::hypot(ws, fs);
      const double sigma = combined > 0 ? (f - w) / combined : (f == w ? 0.0 : std::numeric_limits<double>::infinity());
      const bool agree = std::abs(sigma) <= 3;
      rows.push_back({{"quantity", what},
                      {"walk_on_spheres_pF", w},
                      {"walk_on_spheres_stderr_pF", ws},
                      {"fem_pF", f},
                      {"fem_discretisation_pF", fs},
                      {"difference_pF", f - w},
                      {"difference_sigma", sigma},
                      {"agree", agree}});
      if (!agree)
        warnings.push_back(what + ": the walk on spheres (" + std::to_string(w) + " +- " + std::to_string(ws) + " pF) and the finite elements (" +
                           std::to_string(f) + " +- " + std::to_string(fs) + " pF) differ by " + std::to_string(std::abs(sigma)) +
                           " combined standard uncertainties (more than 3)");
    };
    const auto& fc = field.at("capacitance");
    row("C_T", cap.at("C_T_pF").get<double>(), cap.at("C_T_stderr_pF").get<double>(), fc.at("C_T_pF").get<double>(),
        fc.at("C_T_discretisation_pF").get<double>());
    std::map<std::string, nlohmann::json> fem;
    for (const auto& k : fc.at("tm_coupling")) fem[k.at("surface").get<std::string>()] = k;
    for (const auto& s : cap.at("surfaces")) {
      const std::string name = s.at("surface").get<std::string>();
      const auto it = fem.find(name);
      if (it == fem.end()) continue;
      row(name, s.at("C_pF").get<double>(), s.at("stderr_pF").get<double>(), it->second.at("C_pF").get<double>(),
          it->second.at("discretisation_pF").get<double>());
    }
    return {{"field", field_name}, {"threshold_sigma", 3}, {"rows", rows}};
  } catch (const nlohmann::json::exception& e) {
    throw InputError(field_name, 0, 0, std::string("a key of FIELD.json or CAP.json is missing: ") + e.what());
  }
}

std::string methods_table(const nlohmann::json& sbs) {
  std::string out = "quantity                 walk on spheres (pF)      finite elements (pF)      difference\n";
  char line[256];
  for (const auto& r : sbs.at("rows")) {
    std::snprintf(line, sizeof line, "%-24s %9.4f +- %-9.4f    %9.4f +- %-9.4f    %+.2f sigma%s\n", r["quantity"].get<std::string>().c_str(),
                  r["walk_on_spheres_pF"].get<double>(), r["walk_on_spheres_stderr_pF"].get<double>(), r["fem_pF"].get<double>(),
                  r["fem_discretisation_pF"].get<double>(), r["difference_sigma"].get<double>(), r["agree"].get<bool>() ? "" : "  (disagree)");
    out += line;
  }
  return out;
}

}  // namespace photocharge::operations
