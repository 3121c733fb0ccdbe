// photocharge electrons: photoelectrons from the traced absorption sites through the sensor's
// field (operations/electrons.hpp): the inputs read and checked together, the sites' trace, the
// flight ensemble per source and mode, and the files' text.
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <sstream>

#include "photocharge/common/error.hpp"
#include "photocharge/common/names.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/field_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/operations/electrons.hpp"
#include "electron_inputs.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::operations::electron_inputs {

// Every operation runs under the process services and writes the products of its results.
using namespace photocharge::services;
using namespace photocharge::products;

namespace fs = std::filesystem;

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

const char* const kRoles[5] = {"bias_pos", "bias_neg", "injection", "sensing", "ground"};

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


/// The request's own ranges, before any file is read.
void check_request(const ElectronsRequest& rq) {
  if (rq.vtm_V.size() < 2) throw InputError("--vtm: at least two potentials are needed");
  for (std::size_t i = 0; i < rq.vtm_V.size(); ++i) {
    if (!std::isfinite(rq.vtm_V[i]) || std::abs(rq.vtm_V[i]) > 1e3) throw InputError("--vtm: potentials must be finite and within +-1e3 V");
    if (i && !(rq.vtm_V[i] > rq.vtm_V[i - 1])) throw InputError("--vtm: the potentials must increase");
  }
  if (rq.vtm_V.size() > 10001) throw InputError("--vtm: at most 10001 potentials");
  if (rq.trajectories < 0 || rq.trajectories > 100000) throw InputError("--trajectories must be in [0, 1e5]");
}

/// Whether the request flies this mode ("<source> +" or "<source> -"; all when it names none).
bool wanted(const ElectronsRequest& rq, const std::string& mode) {
  return rq.modes.empty() || std::find(rq.modes.begin(), rq.modes.end(), mode) != rq.modes.end();
}


/// The field's capacitances (C_T and the TM's couplings) as a SensorCapacitance.
io::SensorCapacitance field_capacitance(const ElectronsRequest& rq, const nlohmann::json& field, const std::string& field_sha) {
  io::SensorCapacitance cap;
  try {
    const auto& c = field.at("capacitance");
    cap.C_T_F = c.at("C_T_pF").get<double>() * units::pF;
    for (const auto& k : c.at("tm_coupling")) cap.surface_C_F[k.at("surface").get<std::string>()] = k.at("C_pF").get<double>() * units::pF;
  } catch (const nlohmann::json::exception& e) {
    throw InputError(rq.field, 0, 0, std::string("capacitance: ") + e.what());
  }
  cap.mesh_sha256 = field_sha;
  cap.path = rq.field;
  return cap;
}

/// The TM follows the electrodes through its couplings (the field's Maxwell matrix): its
/// potential per volt on conductor k, 0 unless the coupling is capacitive.
std::vector<double> tm_following(const ElectronsRequest& rq, const io::LoadedField& field, emission::TmCoupling coupling) {
  const std::size_t nk = field.conductors.size();
  std::vector<double> kappa(nk, 0.0);
  try {
    const auto& M = field.json.at("capacitance").at("maxwell_pF");
    const double c00 = M.at(0).at(0).get<double>();
    if (!(c00 > 0)) throw InputError(rq.field, 0, 0, "capacitance.maxwell_pF[0][0] must be positive");
    for (std::size_t k = 1; k < nk; ++k) kappa[k] = coupling == emission::TmCoupling::capacitive ? -M.at(0).at(k).get<double>() / c00 : 0.0;
  } catch (const nlohmann::json::exception& e) {
    throw InputError(rq.field, 0, 0, std::string("capacitance.maxwell_pF: ") + e.what());
  }
  return kappa;
}

ElectronInputs read_inputs(const ElectronsRequest& rq) {
  ElectronInputs in;
  in.table = io::read_absorption(rq.absorption);
  in.abs_json = io::parse_json_file(rq.absorption);
  in.config = io::read_emission_config(rq.config, in.table);
  // The planar model's settings: a config that names traced rates or a field for its own plant
  // is read for its emission settings alone.
  in.config.traced.reset();
  in.config.traced_field.reset();
  in.electrons = rq.electrons ? *rq.electrons : in.config.electrons.electrons;
  in.site_photons_asked = rq.site_photons ? *rq.site_photons : in.config.electrons.site_photons;
  if (in.site_photons_asked < 0 || in.site_photons_asked > 1000000000000LL) throw InputError("--site-photons must be in [0, 1e12] (0: every photon)");
  in.seed = rq.seed ? *rq.seed : in.config.electrons.seed;
  if (in.electrons < 100 || in.electrons > 1000000000LL) throw InputError("--electrons must be in [100, 1e9] per source");
  in.field = io::read_field(rq.field);
  in.sensor_path = sensor_of(rq, in.field.json);
  in.sensor = io::read_sensor(in.sensor_path);
  for (const auto& w : in.sensor.warnings) warn(w);
  in.pairing = checked_geometry(in.sensor).pairing;
  in.field_sha = in.field.json.value("provenance", nlohmann::json::object()).value("mesh_sha256", std::string());
  if (in.field_sha != in.sensor.mesh_sha256)
    throw InputError(rq.field, 0, 0, "was computed for another mesh than " + in.sensor_path + "'s (sha256 " + in.field_sha.substr(0, 12) + "...)");
  if (!in.table.mesh_sha256.empty() && in.table.mesh_sha256 != in.sensor.mesh_sha256)
    throw InputError(rq.absorption, 0, 0, "was traced from another mesh than " + in.sensor_path + "'s");
  const SensorModel& m = in.sensor.model;
  if (in.field.space.surface_count != static_cast<int>(m.surfaces.size()))
    throw InputError(rq.field, 0, 0, "has " + std::to_string(in.field.space.surface_count) + " surfaces, the sensor " + std::to_string(m.surfaces.size()));
  io::check_field_conductors(in.field, m, in.sensor_path);
  for (const auto& s : in.table.sources)
    if (!in.config.source_power_W.count(s.name)) throw InputError(rq.config, 0, 0, "source '" + s.name + "' of " + rq.absorption + " has no [sources." + s.name + "] power_nW");
  // The planar model beside it, with the field's capacitances.
  const io::SensorCapacitance cap = field_capacitance(rq, in.field.json, in.field_sha);
  in.planar = emission_setup(in.table, in.config, rq.absorption, rq.config, rq.field, &cap);
  in.kappa = tm_following(rq, in.field, in.planar.config.tm_coupling);
  return in;
}


SiteTrace site_trace(const ElectronsRequest& rq, const ElectronInputs& in) {
  const SensorModel& m = in.sensor.model;
  raytrace::TraceOptions to = rerun_options(rq.absorption, in.table, in.abs_json, in.sensor, rq.threads);
  to.record_absorptions = true;
  // A prefix of the photons for the sites only when it is shorter than every source's trace.
  long long table_photons = 0;
  for (const auto& s : in.table.sources) table_photons = std::max(table_photons, s.photons);
  SiteTrace st;
  st.prefix = in.site_photons_asked > 0 && in.site_photons_asked < table_photons;
  if (st.prefix) to.record_absorptions_photons = in.site_photons_asked;
  const bool given = rq.trace && rq.trace->absorptions.size() == m.sources.size() && rq.trace->absorptions_photons == to.record_absorptions_photons;
  // The modes asked for (all by default); a source none of them lights is not traced again.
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
    for (const auto& src : m.sources) to.skip_sources.push_back(!wanted(rq, src.name + " +") && !wanted(rq, src.name + " -"));
  if (given) st.given = rq.trace;
  else st.rerun = rerun_trace(rq.absorption, in.table, in.abs_json, in.sensor, in.sensor_path, in.pairing, to);
  return st;
}

}  // namespace photocharge::operations::electron_inputs
