// photocharge electrons: photoelectrons from the traced absorption sites through the sensor's
// field (study/electrons.hpp).
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/field_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/operations/electrons.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::operations {

// Every operation runs under the process services and writes the products of its results.
using namespace photocharge::services;
using namespace photocharge::products;

namespace fs = std::filesystem;
namespace pe = photoelectrons;

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

/// The sensor of a FIELD.json: --sensor, else its provenance's: as written, beside it, or (a
/// relative path, written from where its run started, such as a study's) from a folder above it.
/// The mesh's SHA-256 is checked against the field's afterwards.
std::string sensor_of(const ElectronsRequest& rq, const nlohmann::json& field) {
  if (!rq.sensor.empty()) return rq.sensor;
  const std::string s = field.value("provenance", nlohmann::json::object()).value("sensor", std::string());
  if (s.empty()) throw InputError(rq.field, 0, 0, "names no sensor in its provenance: give --sensor SENSOR.toml");
  if (fs::exists(s)) return s;
  const fs::path beside = fs::path(rq.field).parent_path() / fs::path(s).filename();
  if (fs::exists(beside)) return beside.string();
  if (fs::path(s).is_relative()) {
    std::error_code ec;
    for (fs::path up = fs::absolute(rq.field, ec).parent_path(); !ec && !up.empty(); up = up.parent_path()) {
      if (fs::exists(up / s)) return (up / s).string();
      if (up == up.root_path()) break;
    }
  }
  throw InputError(rq.field, 0, 0, "its sensor '" + s + "' is not found (give --sensor SENSOR.toml)");
}

/// The emission properties of a surface: its [photoemission.surfaces] entry, else its body's.
const emission::SurfaceEmission& emission_of(const emission::EmissionConfig& c, const Surface& s) {
  const auto it = c.surfaces.find(s.name);
  if (it != c.surfaces.end()) return it->second;
  return s.body == Body::test_mass ? c.test_mass : c.housing;
}

/// One source's emission sites: every recorded absorption where the yield is positive and the
/// photon energy above the work function. With `scale_to` (the sites of a prefix of the trace's
/// photons; every photon's absorbed power per (surface, wavelength bin), [surface * bins + bin]):
/// each surface's sites scaled so that the electrons it emits per joule are the whole trace's (its
/// power per bin times the bin's yield over the photon energy); `unsampled` gets the emission of
/// surfaces the prefix never reached, as a fraction of the source's.
std::vector<pe::EmissionSite> source_sites(const SensorModel& m, const std::vector<raytrace::AbsorptionEvent>& events, const AbsorptionTable& t,
                                           const Source& src, const emission::EmissionConfig& c, const Pairing& pairing,
                                           std::vector<emission::EscapeSpec>& specs, const std::vector<double>* scale_to, double& unsampled) {
  std::vector<pe::EmissionSite> sites;
  sites.reserve(events.size());
  std::vector<int> spec_of(m.surfaces.size(), -1);
  for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
    const emission::EscapeSpec sp = emission_of(c, m.surfaces[s]).escape(c.peak_fraction);
    const auto it = std::find(specs.begin(), specs.end(), sp);
    spec_of[s] = static_cast<int>(it - specs.begin());
    if (it == specs.end()) specs.push_back(sp);
  }
  // Per surface and wavelength bin: the photon energy, E_max and the yield (looked up once, not
  // per absorption).
  const std::size_t nb = c.spectral ? t.wavelength_bins_nm.size() : 1;
  std::vector<double> photon_J(nb), e_max(m.surfaces.size() * nb), yield(m.surfaces.size() * nb);
  for (std::size_t b = 0; b < nb; ++b) {
    const double lambda = c.spectral ? t.wavelength_bins_nm[b] : src.center_nm;
    photon_J[b] = units::photon_energy_J(lambda);
    for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
      const emission::SurfaceEmission& se = emission_of(c, m.surfaces[s]);
      e_max[s * nb + b] = photon_J[b] / units::elementary_charge_C - se.work_function_eV;
      yield[s * nb + b] = se.yield_at(lambda, src.center_nm);
    }
  }
  // Electrons per joule of one (surface, bin) cell's absorbed power (0 where none can leave).
  auto per_J = [&](std::size_t surface, std::size_t bin) {
    const std::size_t k = surface * nb + (c.spectral ? bin : 0);
    return e_max[k] > 0 && yield[k] > 0 ? yield[k] / photon_J[c.spectral ? bin : 0] : 0.0;
  };
  std::vector<double> scale;
  unsampled = 0;
  if (scale_to) {
    const std::size_t tb = t.wavelength_bins_nm.size();  // the trace's bins
    if (scale_to->size() != m.surfaces.size() * tb) throw std::logic_error("source_sites: per (surface, bin) totals of another shape");
    std::vector<double> full(m.surfaces.size(), 0.0), prefix(m.surfaces.size(), 0.0);
    for (std::size_t s = 0; s < m.surfaces.size(); ++s)
      for (std::size_t b = 0; b < tb; ++b) full[s] += (*scale_to)[s * tb + b] * per_J(s, b);
    for (const auto& e : events) {
      const auto s = static_cast<std::size_t>(m.triangle_surface[e.triangle]);
      prefix[s] += e.power * per_J(s, e.bin);
    }
    scale.assign(m.surfaces.size(), 1.0);
    double total = 0, missed = 0;
    for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
      total += full[s];
      if (prefix[s] > 0) scale[s] = full[s] / prefix[s];
      else missed += full[s];
    }
    unsampled = total > 0 ? missed / total : 0.0;
  }
  for (const auto& e : events) {
    const int surface = m.triangle_surface[e.triangle];
    const std::size_t b = c.spectral ? static_cast<std::size_t>(e.bin) : 0, k = static_cast<std::size_t>(surface) * nb + b;
    const double em = e_max[k], y = yield[k];
    if (!(em > 0) || !(y > 0) || !(e.power > 0)) continue;
    const auto& tri = m.triangles[e.triangle];
    const Eigen::Vector3d& a = m.vertices_m[static_cast<std::size_t>(tri[0])];
    const Eigen::Vector3d p = a + static_cast<double>(e.u) * (m.vertices_m[static_cast<std::size_t>(tri[1])] - a) +
                              static_cast<double>(e.v) * (m.vertices_m[static_cast<std::size_t>(tri[2])] - a);
    const double w = scale.empty() ? 1.0 : scale[static_cast<std::size_t>(surface)];
    const int channel = e.triangle < pairing.triangle_pair.size() ? pairing.triangle_pair[e.triangle] : -1;
    sites.push_back({surface, p, e.power * w * y / photon_J[b], em, spec_of[static_cast<std::size_t>(surface)], channel});
  }
  return sites;
}

/// Crossings of zero by linear interpolation on the grid (the field's curve is tabulated).
nlohmann::json zero_crossings(const std::vector<double>& v, const std::vector<double>& r) {
  nlohmann::json out = nlohmann::json::array();
  for (std::size_t i = 0; i + 1 < v.size(); ++i) {
    if (r[i] == 0 && (i == 0 || r[i - 1] != 0)) out.push_back({{"vtm_V", v[i]}, {"stable", i + 1 < v.size() && r[i + 1] < (i > 0 ? r[i - 1] : r[i])}});
    if ((r[i] < 0 && r[i + 1] > 0) || (r[i] > 0 && r[i + 1] < 0)) {
      const double x = v[i] - r[i] * (v[i + 1] - v[i]) / (r[i + 1] - r[i]);
      // dV/dt = e rate / C_T: stable where the rate falls through zero.
      out.push_back({{"vtm_V", x}, {"stable", r[i + 1] < r[i]}});
    }
  }
  return out;
}

const char* kRoles[] = {"bias_pos", "bias_neg", "injection", "sensing", "ground"};

std::string vtp(const std::vector<std::vector<Eigen::Vector3d>>& paths, const std::vector<int>& fate, const std::vector<int>& from,
                const std::vector<double>& energy) {
  std::ostringstream o;
  o.precision(9);
  std::size_t np = 0;
  for (const auto& p : paths) np += p.size();
  o << "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\">\n<PolyData>\n<Piece NumberOfPoints=\"" << np
    << "\" NumberOfVerts=\"0\" NumberOfLines=\"" << paths.size() << "\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">\n<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n";
  for (const auto& p : paths)
    for (const auto& x : p) o << x.x() << ' ' << x.y() << ' ' << x.z() << '\n';
  o << "</DataArray>\n</Points>\n<Lines>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n";
  std::size_t k = 0;
  for (const auto& p : paths) {
    for (std::size_t i = 0; i < p.size(); ++i) o << k++ << (i + 1 < p.size() ? ' ' : '\n');
  }
  o << "</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n";
  k = 0;
  for (const auto& p : paths) o << (k += p.size()) << '\n';
  o << "</DataArray>\n</Lines>\n<CellData>\n<DataArray type=\"Int32\" Name=\"landed_on\" format=\"ascii\">\n";
  for (int f : fate) o << f << '\n';
  o << "</DataArray>\n<DataArray type=\"Int32\" Name=\"emitted_from\" format=\"ascii\">\n";
  for (int f : from) o << f << '\n';
  o << "</DataArray>\n<DataArray type=\"Float64\" Name=\"energy_eV\" format=\"ascii\">\n";
  for (double e : energy) o << e << '\n';
  o << "</DataArray>\n</CellData>\n</Piece>\n</PolyData>\n</VTKFile>\n";
  return o.str();
}

}  // namespace

ElectronsResult trace_electrons(const ElectronsRequest& rq) {
  const auto t0 = Clock::now();
  if (rq.vtm_V.size() < 2) throw InputError("--vtm: at least two potentials are needed");
  for (std::size_t i = 0; i < rq.vtm_V.size(); ++i) {
    if (!std::isfinite(rq.vtm_V[i]) || std::abs(rq.vtm_V[i]) > 1e3) throw InputError("--vtm: potentials must be finite and within +-1e3 V");
    if (i && !(rq.vtm_V[i] > rq.vtm_V[i - 1])) throw InputError("--vtm: the potentials must increase");
  }
  if (rq.vtm_V.size() > 10001) throw InputError("--vtm: at most 10001 potentials");
  if (rq.trajectories < 0 || rq.trajectories > 100000) throw InputError("--trajectories must be in [0, 1e5]");

  // Inputs: the table (and its trace), the emission configuration, the field, the sensor.
  const AbsorptionTable table = io::read_absorption(rq.absorption);
  const nlohmann::json aj = io::parse_json_file(rq.absorption);
  emission::EmissionConfig config = io::read_emission_config(rq.config, table);
  // The planar model's settings: a config that names traced rates or a field for its own plant
  // is read for its emission settings alone.
  config.traced.reset();
  config.traced_field.reset();
  const long long electrons = rq.electrons ? *rq.electrons : config.electrons.electrons;
  const long long site_photons_asked = rq.site_photons ? *rq.site_photons : config.electrons.site_photons;
  if (site_photons_asked < 0 || site_photons_asked > 1000000000000LL) throw InputError("--site-photons must be in [0, 1e12] (0: every photon)");
  const unsigned long long seed = rq.seed ? *rq.seed : config.electrons.seed;
  if (electrons < 100 || electrons > 1000000000LL) throw InputError("--electrons must be in [100, 1e9] per source");
  const io::LoadedField field = io::read_field(rq.field);
  const std::string sensor_path = sensor_of(rq, field.json);
  io::LoadedSensor sensor = io::read_sensor(sensor_path);
  for (const auto& w : sensor.warnings) warn(w);
  const Pairing pairing = checked_geometry(sensor).pairing;
  const std::string field_sha = field.json.value("provenance", nlohmann::json::object()).value("mesh_sha256", std::string());
  if (field_sha != sensor.mesh_sha256)
    throw InputError(rq.field, 0, 0, "was computed for another mesh than " + sensor_path + "'s (sha256 " + field_sha.substr(0, 12) + "...)");
  if (!table.mesh_sha256.empty() && table.mesh_sha256 != sensor.mesh_sha256)
    throw InputError(rq.absorption, 0, 0, "was traced from another mesh than " + sensor_path + "'s");
  const SensorModel& m = sensor.model;
  if (field.space.surface_count != static_cast<int>(m.surfaces.size()))
    throw InputError(rq.field, 0, 0, "has " + std::to_string(field.space.surface_count) + " surfaces, the sensor " + std::to_string(m.surfaces.size()));
  io::check_field_conductors(field, m, sensor_path);
  for (const auto& s : table.sources)
    if (!config.source_power_W.count(s.name)) throw InputError(rq.config, 0, 0, "source '" + s.name + "' of " + rq.absorption + " has no [sources." + s.name + "] power_nW");

  // The planar model beside it, with the field's capacitances.
  io::SensorCapacitance cap;
  try {
    const auto& c = field.json.at("capacitance");
    cap.C_T_F = c.at("C_T_pF").get<double>() * units::pF;
    for (const auto& k : c.at("tm_coupling")) cap.surface_C_F[k.at("surface").get<std::string>()] = k.at("C_pF").get<double>() * units::pF;
  } catch (const nlohmann::json::exception& e) {
    throw InputError(rq.field, 0, 0, std::string("capacitance: ") + e.what());
  }
  cap.mesh_sha256 = field_sha;
  cap.path = rq.field;
  const EmissionSetup planar = emission_setup(table, config, rq.absorption, rq.config, rq.field, &cap);
  const emission::EmissionConfig& cfg = planar.config;

  // The TM follows the electrodes through its couplings (the field's Maxwell matrix).
  const std::size_t nk = field.conductors.size();
  std::vector<double> kappa(nk, 0.0);
  try {
    const auto& M = field.json.at("capacitance").at("maxwell_pF");
    const double c00 = M.at(0).at(0).get<double>();
    if (!(c00 > 0)) throw InputError(rq.field, 0, 0, "capacitance.maxwell_pF[0][0] must be positive");
    for (std::size_t k = 1; k < nk; ++k) kappa[k] = cfg.tm_coupling == emission::TmCoupling::capacitive ? -M.at(0).at(k).get<double>() / c00 : 0.0;
  } catch (const nlohmann::json::exception& e) {
    throw InputError(rq.field, 0, 0, std::string("capacitance.maxwell_pF: ") + e.what());
  }

  // The trace rerun with its absorptions.
  const auto tt = Clock::now();
  raytrace::TraceOptions to = rerun_options(rq.absorption, table, aj, sensor, rq.threads);
  to.record_absorptions = true;
  // A prefix of the photons for the sites only when it is shorter than every source's trace.
  long long table_photons = 0;
  for (const auto& s : table.sources) table_photons = std::max(table_photons, s.photons);
  const bool prefix = site_photons_asked > 0 && site_photons_asked < table_photons;
  if (prefix) to.record_absorptions_photons = site_photons_asked;
  // The caller's own trace of this table when it recorded the same photons; else the rerun.
  const bool given = rq.trace && rq.trace->absorptions.size() == m.sources.size() && rq.trace->absorptions_photons == to.record_absorptions_photons;
  // The modes asked for (all by default); a source none of them lights is not traced again.
  auto wanted = [&](const std::string& name) { return rq.modes.empty() || std::find(rq.modes.begin(), rq.modes.end(), name) != rq.modes.end(); };
  for (const std::string& name : rq.modes) {
    bool known = false;
    std::string all;
    for (const auto& src : m.sources)
      for (const char* sg : {" +", " -"}) {
        known |= name == src.name + sg;
        all += (all.empty() ? "'" : ", '") + src.name + sg + "'";
      }
    if (!known) throw InputError("--mode: no mode '" + name + "' (the modes: " + all + ")");
  }
  if (!rq.modes.empty())
    for (const auto& src : m.sources) to.skip_sources.push_back(!wanted(src.name + " +") && !wanted(src.name + " -"));
  raytrace::TraceResult rerun;
  if (!given) rerun = rerun_trace(rq.absorption, table, aj, sensor, sensor_path, pairing, to);
  const raytrace::TraceResult& tr = given ? *rq.trace : rerun;
  const double trace_s = seconds_since(tt);
  throw_if_stopped();

  const auto tf = Clock::now();
  // Flights read the P1 interpolant of the vertex potentials: the vertices' space and basis.
  std::vector<int> vertex_node;
  const electrostatics::FieldSpace vspace = electrostatics::vertex_space(field.space, vertex_node);
  const electrostatics::FlightMesh mesh(vspace);
  const pe::FaceLocator locator(vspace);
  const Eigen::Index nv = static_cast<Eigen::Index>(vertex_node.size());
  std::vector<Eigen::VectorXd> vbasis;
  for (const auto& b : field.basis) {
    Eigen::VectorXd x(nv);
    for (Eigen::Index i = 0; i < nv; ++i) x[i] = b[vertex_node[static_cast<std::size_t>(i)]];
    vbasis.push_back(std::move(x));
  }
  const double setup_s = seconds_since(tf);
  double sites_s = 0, launch_s = 0, potential_s = 0;
  const int markers = field.space.surface_count + field.caps;
  std::vector<char> tm_marker(static_cast<std::size_t>(markers), 0);
  for (std::size_t s = 0; s < m.surfaces.size(); ++s) tm_marker[s] = m.surfaces[s].body == Body::test_mass;
  std::vector<char> paired(m.surfaces.size(), 0);
  for (const auto& p : table.pairs) {
    for (std::size_t h = 0; h < m.surfaces.size(); ++h)
      if (m.surfaces[h].name == p.housing) paired[h] = 1;
  }

  // Drive phases: the injection electrodes carry dc + A sin(phase).
  bool has_injection = false;
  for (const auto& c : field.conductors) has_injection |= c.role == "injection";
  const bool oscillates = has_injection && cfg.injection_amplitude_V != 0;

  ElectronsResult res;
  res.vtm_V = rq.vtm_V;
  std::size_t v0 = 0;
  for (std::size_t i = 0; i < rq.vtm_V.size(); ++i)
    if (std::abs(rq.vtm_V[i]) < std::abs(rq.vtm_V[v0])) v0 = i;
  std::ostringstream rates, fates, md;
  rates << "mode,source,bias_V,vtm_V,rate_e_per_s,stderr_e_per_s,planar_field_couplings_rate_e_per_s\n";
  fates << "source,mode,bias_V,vtm_V,emitted_from,electrons,to_test_mass,to_same_surface";
  for (const char* r : kRoles) fates << ",to_" << r;
  fates << ",to_unpaired_surfaces,lost_port,stuck\n";
  md << "| mode | V_TM (V) | emitted from | electrons | to TM | same surface | bias+ | bias- | injection | sensing | ground | unpaired surfaces | port | stuck |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  nlohmann::json modes_json = nlohmann::json::array(), sources_json = nlohmann::json::array();
  double max_time = 0, max_error = 0, flight_s = 0, cells = 0;
  long long stuck = 0, flights = 0;
  std::vector<std::vector<Eigen::Vector3d>> paths;
  std::vector<int> path_fate, path_from;
  std::vector<double> path_energy;
  const long long max_cells = 100000;

  for (std::size_t s = 0; s < m.sources.size(); ++s) {
    const Source& src = m.sources[s];
    if (!wanted(src.name + " +") && !wanted(src.name + " -")) continue;
    const int ms = planar.model->source_index(src.name);
    std::vector<emission::EscapeSpec> specs;
    const auto ts = Clock::now();
    double unsampled = 0;
    const SourceAbsorption* sa = tr.table.find_source(src.name);
    const long long site_photons = prefix ? std::min(site_photons_asked, sa->photons) : sa->photons;
    const std::vector<pe::EmissionSite> sites =
        source_sites(m, tr.absorptions[s], tr.table, src, cfg, pairing, specs, prefix ? &tr.surface_bin_absorbed[s] : nullptr, unsampled);
    sites_s += seconds_since(ts);
    const double power = cfg.source_power_W.at(src.name);
    const emission::PhaseWindow window = cfg.source_pulse.count(src.name) ? cfg.source_pulse.at(src.name) : emission::PhaseWindow{};
    const bool phased = oscillates || !window.continuous();
    const int phases = phased ? cfg.electrons.phases : 1;
    nlohmann::json sj = {{"source", src.name}, {"power_nW", power / units::nW}, {"sites", sites.size()}, {"absorptions", tr.absorptions[s].size()},
                         {"phases", phases}, {"emission_e_per_s", 0.0}, {"tm_emission_fraction", 0.0},
                         {"site_photons", site_photons}};
    if (prefix) sj["unsampled_emission_fraction"] = unsampled;
    if (unsampled > 1e-3)
      warn("electrons: the first " + std::to_string(site_photons_asked) + " photons of source '" + src.name + "' reach no absorption on surfaces giving " +
           std::to_string(100 * unsampled) + " % of its photoelectrons: those surfaces emit none (more site photons)");
    if (sites.empty()) {
      sj["note"] = "no site emits (yield 0 or photons below the work function): rates 0";
      sj["tm_emission_fraction"] = 1.0;  // nothing from the housing either
      sources_json.push_back(sj);
    }
    pe::Launches L;
    if (!sites.empty()) {
      pe::LaunchOptions lo;
      lo.electrons = electrons;
      lo.seed = seed;
      lo.stream = static_cast<std::uint32_t>(s);
      lo.phases = phases;
      lo.threads = rq.threads;
      lo.locate_tolerance_m = 1e-7;  // the recorded points are float barycentrics: ~1e-10 m off their triangle
      const auto tl = Clock::now();
      L = pe::sample_launches(mesh, locator, sites, specs, lo);
      launch_s += seconds_since(tl);
      double weight_tm = 0;
      for (const auto& site : sites) weight_tm += tm_marker[static_cast<std::size_t>(site.surface)] ? site.electrons_per_J : 0.0;
      sj["emission_e_per_s"] = L.electrons_per_J * power;
      sj["tm_emission_fraction"] = weight_tm / L.electrons_per_J;
      sources_json.push_back(sj);
    }
    // The lit window's duty scales the rate (the light is on that fraction of the cycle).
    const double duty = window.continuous() ? 1.0 : window.duty;
    for (int sign : {1, -1}) {
      ElectronMode mode{static_cast<int>(s), sign, src.name + (sign > 0 ? " +" : " -"), sign * cfg.bias_V};
      if (!wanted(mode.name)) continue;
      std::vector<double> rate(rq.vtm_V.size(), 0.0), err(rq.vtm_V.size(), 0.0), pl(rq.vtm_V.size(), 0.0);
      std::vector<double> plain(rq.vtm_V.size(), 0.0), plain_err(rq.vtm_V.size(), 0.0);
      std::vector<std::array<double, 2>> beta(rq.vtm_V.size(), {0.0, 0.0});
      nlohmann::json fate_rows = nlohmann::json::array();
      // The static electrodes, the injection sum and the TM's share of each.
      Eigen::VectorXd stat = Eigen::VectorXd::Zero(nv), inj = stat;
      double tm_static = 0, tm_inj = 0;
      for (std::size_t k = 1; k < nk; ++k) {
        const std::string& role = field.conductors[k].role;
        const double V = role == "bias_pos" ? mode.bias_V : role == "bias_neg" ? -mode.bias_V : role == "injection" ? cfg.injection_dc_V : 0.0;
        if (V != 0) {
          stat += V * vbasis[k];
          tm_static += kappa[k] * V;
        }
        if (role == "injection") {
          inj += vbasis[k];
          tm_inj += kappa[k];
        }
      }
      // The planar model's escape per electron, the control variate (transport.hpp): each pair's
      // housing surface at its electrode's potential.
      const int channels = static_cast<int>(pairing.pairs.size());
      pe::PlanarControl control;
      if (cfg.electrons.planar_control && !sites.empty()) control = pe::PlanarControl(sites, specs, tm_marker, channels, phases);
      auto electrode_V = [&](Electrode role, double a) {
        return role == Electrode::bias_pos ? mode.bias_V : role == Electrode::bias_neg ? -mode.bias_V : role == Electrode::injection ? cfg.injection_dc_V + a : 0.0;
      };
      for (std::size_t iv = 0; iv < rq.vtm_V.size() && !sites.empty(); ++iv) {
        throw_if_stopped();
        const auto tp = Clock::now();
        std::vector<Eigen::VectorXd> u(static_cast<std::size_t>(phases));
        for (int j = 0; j < phases; ++j) {
          const double ph = window.continuous() ? 2 * units::pi * (j + 0.5) / phases
                                                : window.phase_deg * units::pi / 180 + 2 * units::pi * window.duty * (j + 0.5) / phases;
          const double a = oscillates ? cfg.injection_amplitude_V * std::sin(ph) : 0.0;
          const double tm_V = rq.vtm_V[iv] + tm_static + tm_inj * a;
          u[static_cast<std::size_t>(j)] = tm_V * vbasis[0] + stat + a * inj;
          if (cfg.electrons.planar_control)
            for (int k = 0; k < channels; ++k)
              control.barrier_eV(k, j) = tm_V - electrode_V(m.surfaces[static_cast<std::size_t>(pairing.pair_surface[static_cast<std::size_t>(k)])].electrode, a);
        }
        potential_s += seconds_since(tp);
        const auto tf0 = Clock::now();
        const pe::Landings land = pe::fly_launches(mesh, L, u, rq.threads, max_cells);
        flight_s += seconds_since(tf0);
        flights += L.size();
        stuck += land.stuck;
        cells += land.mean_cells * static_cast<double>(L.size());
        max_time = std::max(max_time, land.max_time_s);
        max_error = std::max(max_error, land.max_energy_error_eV);
        const pe::RateEstimate r = pe::net_rate(L, sites, land, tm_marker, 32, cfg.electrons.planar_control ? &control : nullptr);
        rate[iv] = duty * power * r.e_per_J;
        err[iv] = duty * power * r.stderr_e_per_J;
        plain[iv] = duty * power * r.plain_e_per_J;
        plain_err[iv] = duty * power * r.plain_stderr_e_per_J;
        beta[iv] = r.beta;
        if (iv == v0) {
          // Rows by emitting surface and, for the housing, by whether the site's triangle faces the
          // TM (a pair of the planar model) or not (beyond the TM's footprint, grooves, port walls):
          // the latter as surface + surfaces.
          const std::size_t ns = m.surfaces.size();
          std::vector<pe::EmissionSite> by_pairing = sites;
          for (auto& site : by_pairing)
            if (!tm_marker[static_cast<std::size_t>(site.surface)] && site.channel < 0) site.surface += static_cast<int>(ns);
          const pe::FateMatrix fm = pe::fate_matrix(L, by_pairing, land, static_cast<int>(2 * ns), markers);
          // Groups: the TM; housing triangles that face the TM, by role; housing triangles that face none.
          std::map<std::string, std::vector<double>> groups;  // name -> counts
          for (std::size_t e = 0; e < 2 * ns; ++e) {
            const Surface& es = m.surfaces[e % ns];
            const std::string g = es.body == Body::test_mass ? "test_mass"
                                  : e < ns                   ? "housing " + std::string(to_string(es.electrode)) + " facing the TM"
                                                             : std::string("housing facing no TM");
            auto& row = groups[g];
            row.resize(11, 0.0);
            for (int mk = 0; mk <= markers; ++mk) {
              const double n = static_cast<double>(fm.at(static_cast<int>(e), mk));
              if (n == 0) continue;
              row[0] += n;
              if (mk == markers) row[10] += n;                                   // stuck
              else if (mk >= field.space.surface_count) row[9] += n;             // through a port cap
              else if (mk == static_cast<int>(e % ns)) row[2] += n;              // the same surface
              else if (tm_marker[static_cast<std::size_t>(mk)]) row[1] += n;     // another TM surface
              else if (!paired[static_cast<std::size_t>(mk)]) row[8] += n;       // a housing surface with no pair at all
              else {
                const Electrode r = m.surfaces[static_cast<std::size_t>(mk)].electrode;
                const int ri = r == Electrode::bias_pos ? 0 : r == Electrode::bias_neg ? 1 : r == Electrode::injection ? 2 : r == Electrode::sensing ? 3 : 4;
                row[static_cast<std::size_t>(3 + ri)] += n;
              }
            }
          }
          for (const auto& [g, row] : groups) {
            if (row[0] == 0) continue;
            fates << src.name << ',' << mode.name << ',' << mode.bias_V << ',' << rq.vtm_V[iv] << ',' << g << ',' << static_cast<long long>(row[0]);
            md << "| " << mode.name << " | " << rq.vtm_V[iv] << " | " << g << " | " << static_cast<long long>(row[0]);
            nlohmann::json fr = {{"emitted_from", g}, {"electrons", static_cast<long long>(row[0])}};
            const char* names[] = {"to_test_mass", "to_same_surface", "to_bias_pos", "to_bias_neg", "to_injection", "to_sensing", "to_ground",
                                   "to_unpaired_surfaces", "lost_port", "stuck"};
            for (int c = 1; c < 11; ++c) {
              const double f = row[static_cast<std::size_t>(c)] / row[0];
              fates << ',' << fmt("%.6g", f);
              md << " | " << fmt("%.2f %%", 100 * f);
              fr[names[c - 1]] = f;
            }
            fates << '\n';
            md << " |\n";
            fate_rows.push_back(fr);
          }
          // A sample of trajectories of the first mode, at this potential.
          if (res.modes.empty() && rq.trajectories > 0) {
            electrostatics::FlightOptions fo;
            fo.max_cells = max_cells;
            for (long long i = 0; i < std::min<long long>(rq.trajectories, L.size()); ++i) {
              std::vector<Eigen::Vector3d> path;
              fo.path = &path;
              const auto f = electrostatics::fly(mesh, u[static_cast<std::size_t>(L.phase[static_cast<std::size_t>(i)])], L.cell[static_cast<std::size_t>(i)],
                                                 L.position_m[static_cast<std::size_t>(i)], L.velocity_m_per_s[static_cast<std::size_t>(i)], fo);
              paths.push_back(std::move(path));
              path_fate.push_back(f.landed ? f.marker : -1);
              path_from.push_back(sites[static_cast<std::size_t>(L.site[static_cast<std::size_t>(i)])].surface);
              path_energy.push_back(L.energy_eV[static_cast<std::size_t>(i)]);
            }
          }
        }
      }
      for (std::size_t iv = 0; iv < rq.vtm_V.size(); ++iv) {
        pl[iv] = planar.model->rate_e_per_s(ms, power, mode.bias_V, rq.vtm_V[iv]);
        rates << mode.name << ',' << src.name << ',' << mode.bias_V << ',' << rq.vtm_V[iv] << ',' << fmt("%.10g", rate[iv]) << ',' << fmt("%.6g", err[iv])
              << ',' << fmt("%.10g", pl[iv]) << '\n';
      }
      modes_json.push_back({{"mode", mode.name},
                            {"source", src.name},
                            {"bias_V", mode.bias_V},
                            {"vtm_V", rq.vtm_V[v0]},
                            {"rate_e_per_s", rate[v0]},
                            {"stderr_e_per_s", err[v0]},
                            {"planar_field_couplings_rate_e_per_s", pl[v0]},
                            {"counts_rate_e_per_s", plain[v0]},
                            {"counts_stderr_e_per_s", plain_err[v0]},
                            {"control_beta", {{"test_mass", beta[v0][0]}, {"housing", beta[v0][1]}}},
                            {"variance_reduction", err[v0] > 0 ? (plain_err[v0] / err[v0]) * (plain_err[v0] / err[v0]) : 1.0},
                            {"equilibria_V", zero_crossings(rq.vtm_V, rate)},
                            {"planar_equilibria_V", zero_crossings(rq.vtm_V, pl)},
                            {"fates", fate_rows}});
      res.modes.push_back(mode);
      res.rate_e_per_s.push_back(rate);
      res.stderr_e_per_s.push_back(err);
      res.planar_e_per_s.push_back(pl);
    }
  }
  const double tracing_s = seconds_since(tf);

  // The sign rule of the LPF ground tests: lighting the housing charges the TM negative for any
  // bias. Per source that lights mostly the housing (more of its light absorbed there than on the
  // TM: the light decides, not the yields' share of its photoelectrons): both modes' rates below
  // zero by more than 3 standard errors.
  nlohmann::json rule = nlohmann::json::array();
  for (const nlohmann::json& sj : sources_json) {
    const auto* ts = table.find_source(sj["source"].get<std::string>());
    if (!ts || !(ts->housing_absorbed > ts->test_mass_absorbed)) continue;
    // Both bias signs of the source (a source of which one mode was asked for gives no verdict).
    std::size_t a = res.modes.size(), b = res.modes.size(), s = 0;
    for (std::size_t k = 0; k < res.modes.size(); ++k) {
      if (m.sources[static_cast<std::size_t>(res.modes[k].source)].name != sj["source"].get<std::string>()) continue;
      s = static_cast<std::size_t>(res.modes[k].source);
      (res.modes[k].bias_sign > 0 ? a : b) = k;
    }
    if (a == res.modes.size() || b == res.modes.size()) continue;
    auto negative = [&](std::size_t k) { return res.rate_e_per_s[k][v0] < -3 * res.stderr_e_per_s[k][v0]; };
    auto planar_negative = [&](std::size_t k) { return res.planar_e_per_s[k][v0] < 0; };
    rule.push_back({{"source", m.sources[s].name},
                    {"tm_emission_fraction", sj["tm_emission_fraction"]},
                    {"tm_absorbed", ts->test_mass_absorbed},
                    {"housing_absorbed", ts->housing_absorbed},
                    {"quantum_yield", {{"test_mass", cfg.test_mass.quantum_yield}, {"housing", cfg.housing.quantum_yield}}},
                    {"vtm_V", rq.vtm_V[v0]},
                    {"bias_V", {res.modes[a].bias_V, res.modes[b].bias_V}},
                    {"field_holds", negative(a) && negative(b)},
                    {"planar_holds", planar_negative(a) && planar_negative(b)}});
  }

  const double period = 1.0 / cfg.electrons.drive_frequency_Hz;
  res.summary = {
      {"schema", "photocharge.electrons/1"},
      {"electrons_per_source", electrons},
      {"seed", seed},
      {"control", cfg.electrons.planar_control ? "planar" : "none"},
      {"vtm_V", rq.vtm_V},
      {"modes", modes_json},
      {"sources", sources_json},
      {"sign_rule", {{"statement", "lighting the housing charges the TM negative for any bias (LPF ground tests)"}, {"sources", rule}}},
      {"transit",
       {{"longest_flight_s", max_time},
        {"drive_period_s", period},
        {"ratio", max_time / period},
        {"static_field_assumption", max_time < 0.01 * period ? "holds (the longest flight is under 1 % of the drive period)"
                                                             : "questionable (a flight lasts 1 % of the drive period or more)"}}},
      {"energy", {{"max_error_eV", max_error}, {"bound", "kinetic plus potential energy at landing minus at emission, largest over every flight"}}},
      {"stuck", stuck},
      {"flights", flights},
      {"timings_s",
       {{"trace", trace_s},
        {"mesh_walk_setup", setup_s},
        {"sites", sites_s},
        {"launches", launch_s},
        {"potentials", potential_s},
        {"flights", flight_s},
        {"electrons_total", tracing_s},
        {"total", seconds_since(t0)}}},
      {"mean_tetrahedra_per_flight", flights ? cells / static_cast<double>(flights) : 0.0},
      {"electrons_per_s", flight_s > 0 ? static_cast<double>(flights) / flight_s : 0.0},
      {"method",
       "sites: every absorption of the rerun trace, weighted by power x yield / photon energy; launches once per source (Philox, counter = electron, "
       "stream = source): site by weight, energy from energy_distribution on [0, E_max], direction from angular_distribution; flights exact in the "
       "P1 field of the vertex potentials, tetrahedron to tetrahedron; the TM at V_TM plus its capacitive share of the electrodes; electron i at drive "
       "phase i mod phases; rate = emission x (TM electrons leaving - housing electrons arriving) / N, with the planar model's escape per electron as a "
       "control variate ([electrons] control; its mean in closed form; counts_rate_e_per_s is the counts alone), batch means over 32 batches"},
      {"provenance",
       {{"version", photocharge::version},
        {"absorption", rq.absorption},
        {"field", rq.field},
        {"emission", rq.config},
        {"sensor", sensor_path},
        {"mesh_sha256", sensor.mesh_sha256},
        {"absorption_sha256", io::absorption_fingerprint(table)},
        {"emission_sha256", io::emission_fingerprint(config)},
        {"field_sha256", io::field_fingerprint(rq.field)},
        {"threads", rq.threads}}}};
  io::require_finite(res.summary, "the electrons' summary");
  for (const auto& row : res.rate_e_per_s)
    for (double v : row)
      if (!std::isfinite(v)) throw std::runtime_error("a traced rate is not finite");
  res.rates_csv = rates.str();
  res.fates_csv = fates.str();
  res.fates_md = "# Photoelectron fates at V_TM = " + fmt("%g", rq.vtm_V[v0]) + " V\n\nFractions of the electrons emitted by each group (" +
                 std::to_string(electrons) + " per source, seed " + std::to_string(seed) + ").\n\n" + md.str();
  res.trajectories_vtp = vtp(paths, path_fate, path_from, path_energy);
  return res;
}

void write_electrons(const std::string& dir, const ElectronsResult& r, bool figure) {
  const fs::path out(dir);
  io::OutputSet outs;
  outs.folder(dir);
  const std::string scratch = outs.scratch_folder(dir);
  io::write_atomic((fs::path(scratch) / "electrons.json").string(), r.summary.dump(2) + "\n");
  io::write_atomic((fs::path(scratch) / "rates.csv").string(), r.rates_csv);
  io::write_atomic((fs::path(scratch) / "fates.csv").string(), r.fates_csv);
  io::write_atomic((fs::path(scratch) / "fates.md").string(), r.fates_md);
  io::write_atomic((fs::path(scratch) / "trajectories.vtp").string(), r.trajectories_vtp);
  switch (figure ? run_plots(scratch, {"--electrons", scratch, scratch}) : PlotOutcome::drawn) {
    case PlotOutcome::drawn: break;
    case PlotOutcome::no_matplotlib: warn("figures skipped: python3 with matplotlib is not available"); break;
    case PlotOutcome::failed: throw io::IoError("the electrons' figure failed: " + last_log_line((fs::path(scratch) / "plots.log").string()));
  }
  outs.adopt_all(scratch, dir);
  throw_if_stopped();
  outs.commit();
}

}  // namespace photocharge::operations
