// Over 600 lines: SENSOR.toml and the generator's GRS.toml read and write through the same list
// bounds, name checks and number / string formatting (one file keeps those helpers private).
#include "photocharge/io/sensor_io.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <map>
#include <sstream>

#include "photocharge/common/names.hpp"
#include "photocharge/io/builtin_data.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "sensor_tables.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::io {

std::vector<std::pair<int, std::vector<double>>> parse_numeric_csv(const std::string& text, const std::string& file,
                                                                   const std::vector<std::string>& columns);

namespace {
constexpr double kMaxCoordinate_m = 1000.0;  // a vertex farther than 1 km from the origin is a unit mistake
}  // namespace

namespace fs = std::filesystem;

namespace {

OpticalConstants parse_optical_csv(const std::string& text, const std::string& file) {
  OpticalConstants oc;
  for (const auto& [lineno, v] : parse_numeric_csv(text, file, {"wavelength_nm", "n", "k"})) {
    if (v[0] <= 0 || v[1] <= 0 || v[2] < 0)
      throw InputError(file, lineno, 1, "wavelength_nm and n must be positive and k non-negative");
    if (v[0] > 1e6 || v[1] > 1e3 || v[2] > 1e3)
      throw InputError(file, lineno, 1, "out of range: wavelength_nm <= 1e6, n <= 1000, k <= 1000");
    if (!oc.wavelength_nm.empty() && v[0] <= oc.wavelength_nm.back())
      throw InputError(file, lineno, 1, "wavelengths must be strictly increasing");
    oc.wavelength_nm.push_back(v[0]);
    oc.n.push_back(v[1]);
    oc.k.push_back(v[2]);
  }
  if (oc.wavelength_nm.size() < 2) throw InputError(file, 0, 0, "an optical-constants table needs at least two rows");
  return oc;
}

bool matches(const std::string& pattern, const std::string& name) {
  if (!pattern.empty() && pattern.back() == '*') return name.compare(0, pattern.size() - 1, pattern, 0, pattern.size() - 1) == 0;
  return pattern == name;
}

}  // namespace

std::vector<std::pair<int, std::vector<double>>> parse_numeric_csv(const std::string& text, const std::string& file,
                                                                   const std::vector<std::string>& columns) {
  std::string want;
  for (const auto& c : columns) want += (want.empty() ? "" : ",") + c;
  std::vector<std::pair<int, std::vector<double>>> rows;
  std::istringstream in(text);
  std::string line;
  int lineno = 0;
  bool header = false;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const auto first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    if (!header) {
      std::string h;
      for (char ch : line)
        if (ch != ' ' && ch != '\t') h.push_back(ch);
      if (h != want) throw InputError(file, lineno, 1, "expected the header '" + want + "'");
      header = true;
      continue;
    }
    std::vector<double> v(columns.size());
    std::size_t pos = 0;
    for (std::size_t c = 0; c < columns.size(); ++c) {
      const std::size_t end = line.find(',', pos);
      const std::string field = line.substr(pos, end == std::string::npos ? std::string::npos : end - pos);
      std::size_t used = 0;
      try {
        v[c] = std::stod(field, &used);
      } catch (...) {
        used = 0;
      }
      const auto rest = field.find_first_not_of(" \t", used);
      if (used == 0 || rest != std::string::npos || !std::isfinite(v[c]))
        throw InputError(file, lineno, static_cast<int>(pos) + 1, "expected a finite number");
      if ((c + 1 < columns.size() && end == std::string::npos) || (c + 1 == columns.size() && end != std::string::npos))
        throw InputError(file, lineno, static_cast<int>(pos) + 1, "expected exactly " + std::to_string(columns.size()) + " columns " + want);
      pos = end + 1;
    }
    rows.push_back({lineno, std::move(v)});
  }
  if (!header) throw InputError(file, 0, 0, "empty table: expected the header '" + want + "'");
  return rows;
}

OpticalConstants load_optical_constants(const std::string& name_or_path, const std::string& base_dir) {
  OpticalConstants oc;
  if (name_or_path == "Au-JC1972") {
    oc = parse_optical_csv(builtin::gold_jc1972_csv, "Au-JC1972");
  } else {
    fs::path p(name_or_path);
    if (p.is_relative() && !base_dir.empty()) p = fs::path(base_dir) / p;
    oc = parse_optical_csv(read_file(p.string()), p.string());
  }
  oc.name = name_or_path;
  return oc;
}

namespace {

/// [materials.*]: the model's materials; returns name -> index.
std::map<std::string, int> read_materials(const TomlReader& root, const std::string& base, SensorModel& m) {
  // Materials.
  std::map<std::string, int> material_index;
  if (auto mats = root.table("materials")) {
    for (const auto& name : mats->keys()) {
      auto t = mats->table(name);
      Material mat;
      mat.name = name;
      const std::string refl = t->string("reflection");
      auto r = reflection_from_string(refl);
      if (!r) throw t->error("reflection", "unknown reflection '" + refl + "' (fresnel | constant)");
      mat.reflection = *r;
      if (mat.reflection == Reflection::fresnel) {
        const std::string oc = t->string("optical_constants");
        try {
          mat.optical_constants = load_optical_constants(oc, base);
        } catch (const InputError& e) {
          if (e.line() > 0) throw;
          throw t->error("optical_constants", e.located());
        }
      } else {
        mat.reflectance = t->number("reflectance");
        if (mat.reflectance < 0 || mat.reflectance > 1) throw t->error("reflectance", "must be in [0, 1]");
      }
      const std::string sc = t->string_or("scattering", "specular");
      auto s = scattering_from_string(sc);
      if (!s) throw t->error("scattering", "unknown scattering '" + sc + "' (specular | lambertian | mixed | ggx)");
      mat.scattering = *s;
      mat.specular_fraction = t->number_or("specular_fraction", mat.scattering == Scattering::mixed ? 0.5 : 1.0);
      if (mat.specular_fraction < 0 || mat.specular_fraction > 1) throw t->error("specular_fraction", "must be in [0, 1]");
      mat.roughness = t->number_or("roughness", mat.scattering == Scattering::ggx ? 0.1 : 0.0);
      if (mat.scattering == Scattering::ggx && !(mat.roughness > 0 && mat.roughness <= 1))
        throw t->error("roughness", "must be in (0, 1]");
      t->finish();
      material_index[name] = static_cast<int>(m.materials.size());
      m.materials.push_back(std::move(mat));
    }
  }

  return material_index;
}

/// A [[surfaces]] entry: a part name or prefix pattern and what the matched parts are.
struct Entry {
  std::string name;
  Body body;
  Electrode electrode;
  int material;
  TomlReader reader;
  bool used = false;
};

std::vector<Entry> read_surface_entries(const TomlReader& root, const std::map<std::string, int>& material_index) {
  // Surfaces: entries matched against the mesh's named parts.
  std::vector<Entry> entries;
  int tm_entries = 0;
  for (const auto& t : root.tables("surfaces")) {
    const std::string name = t.string("name");
    const std::string body = t.string("body");
    auto b = body_from_string(body);
    if (!b) throw t.error("body", "unknown body '" + body + "' (test_mass | housing)");
    const std::string el = t.string_or("electrode", "ground");
    auto e = electrode_from_string(el);
    if (!e) throw t.error("electrode", "unknown electrode role '" + el + "' (bias_pos | bias_neg | injection | sensing | ground)");
    if (!t.has("material")) throw t.error_here("surface '" + name + "' has no material");
    const std::string mat = t.string("material");
    auto mi = material_index.find(mat);
    if (mi == material_index.end()) throw t.error("material", "unknown material '" + mat + "'");
    if (*b == Body::test_mass && ++tm_entries > 1)
      throw t.error("body", "a second test_mass body; at most one [[surfaces]] entry may be the test mass");
    t.finish();
    entries.push_back({name, *b, *e, mi->second, t});
  }

  return entries;
}

void read_sources(const TomlReader& root, SensorModel& m) {
  // Sources.
  for (const auto& t : bounded_tables(root, "sources")) {
    Source s;
    s.name = t.string("name");
    check_name(t, s.name);
    const auto pos = t.numbers("position_mm");
    if (pos.size() != 3) throw t.error("position_mm", "expected three numbers");
    for (double x : pos)
      if (std::abs(x) > 1e6) throw t.error("position_mm", "must be within +-1e6 mm");
    s.position_m = Eigen::Vector3d(pos[0], pos[1], pos[2]) * units::mm;
    const auto dir = t.numbers("direction");
    if (dir.size() != 3) throw t.error("direction", "expected three numbers");
    const Eigen::Vector3d d(dir[0], dir[1], dir[2]);
    if (!(d.norm() > 0)) throw t.error("direction", "zero-length direction");
    if (!std::isfinite(d.norm())) throw t.error("direction", "components too large (their length overflows)");
    s.direction = d.normalized();
    const std::string prof = t.string_or("profile", "cone");
    auto p = profile_from_string(prof);
    if (!p) throw t.error("profile", "unknown profile '" + prof + "' (isotropic | cone | lambertian | gaussian)");
    s.profile = *p;
    const double half = t.number_or("half_angle_deg", 0.0);
    if (half < 0 || half > 90) throw t.error("half_angle_deg", "must be in [0, 90]");
    if (s.profile == Profile::gaussian && !(half > 0)) throw t.error("half_angle_deg", "a gaussian profile needs a positive width");
    s.half_angle_rad = half * units::pi / 180;
    s.exponent = t.number_or("exponent", 1.0);
    if (s.exponent < 0 || s.exponent > 1e4) throw t.error("exponent", "must be in [0, 10000]");
    s.center_nm = t.number_or("center_nm", 250.0);
    if (!(s.center_nm > 0 && s.center_nm <= 1e5)) throw t.error("center_nm", "must be in (0, 1e5] nm");
    s.fwhm_nm = t.number_or("fwhm_nm", 0.0);
    if (s.fwhm_nm < 0) throw t.error("fwhm_nm", "must be >= 0 (0 = monochromatic)");
    if (s.fwhm_nm > 1000) throw t.error("fwhm_nm", "must be at most 1000 nm (the spectrum is tallied in 2 nm bins)");
    if (s.center_nm - 3 * s.fwhm_nm <= 0) throw t.error("fwhm_nm", "the spectrum (centre +- 3 FWHM) reaches non-positive wavelengths");
    for (const auto& o : m.sources)
      if (o.name == s.name) throw t.error("name", "duplicate source name '" + s.name + "'");
    t.finish();
    m.sources.push_back(s);
  }
}

void read_trace_options(const TomlReader& root, LoadedSensor& out) {
  if (auto t = root.table("trace")) {
    out.polarization = t->boolean_or("polarization", false);
    const long long bounces = t->integer_or("max_bounces", 1000);
    if (bounces < 1 || bounces > 100000) throw t->error("max_bounces", "must be in 1..100000");
    out.max_bounces = static_cast<int>(bounces);
    out.roulette_weight = t->number_or("roulette_weight", 1e-4);
    if (!(out.roulette_weight >= 0 && out.roulette_weight < 1)) throw t->error("roulette_weight", "must be in [0, 1)");
    t->finish();
  }
}

/// Imports the mesh and gives each part the surface of the [[surfaces]] entry that names it.
/// The mesh's scale against its declared unit and the sources against the bodies: a TM larger
/// than 1 m or smaller than 1 mm, or a source inside the TM, cannot be meant (error); a source
/// farther outside the housing's bounding box than half its size may be (warning, in out.warnings).
void check_scale(const TomlReader& mesh, LoadedSensor& out) {
  const SensorModel& m = out.model;
  Eigen::Vector3d tlo = Eigen::Vector3d::Constant(1e300), thi = -tlo, hlo = tlo, hhi = -tlo;
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    const bool tm = m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body == Body::test_mass;
    for (int c : m.triangles[t]) {
      const Eigen::Vector3d& v = m.vertices_m[static_cast<std::size_t>(c)];
      (tm ? tlo : hlo) = (tm ? tlo : hlo).cwiseMin(v);
      (tm ? thi : hhi) = (tm ? thi : hhi).cwiseMax(v);
    }
  }
  const std::string unit = "mesh.unit = \"" + out.unit + "\"";
  if (thi.x() >= tlo.x()) {
    const double size = (thi - tlo).maxCoeff();
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.4g m", size);
    if (size > 1.0) throw mesh.error("unit", std::string("the test mass is ") + buf + " across (more than 1 m): is " + unit + " right?");
    if (size < 1e-3) throw mesh.error("unit", std::string("the test mass is ") + buf + " across (less than 1 mm): is " + unit + " right?");
    // A source inside the TM (its box, then the exact test against the closed surface).
    for (const auto& src : m.sources) {
      const Eigen::Vector3d& p = src.position_m;
      if ((p.array() < tlo.array()).any() || (p.array() > thi.array()).any()) continue;
      double omega = 0;
      for (std::size_t t = 0; t < m.triangles.size(); ++t) {
        if (m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body != Body::test_mass) continue;
        omega += signed_solid_angle_sr(p, m.vertices_m[m.triangles[t][0]], m.vertices_m[m.triangles[t][1]], m.vertices_m[m.triangles[t][2]]);
      }
      if (std::abs(omega) > 2 * units::pi)
        throw mesh.error("unit", "source '" + src.name + "' sits inside the test mass: is " + unit + " right (the sources' positions are in mm)?");
    }
  }
  if (hhi.x() >= hlo.x())
    for (const auto& src : m.sources) {
      const Eigen::Vector3d& p = src.position_m;
      const Eigen::Vector3d margin = Eigen::Vector3d::Constant(0.5 * (hhi - hlo).maxCoeff());
      if ((p.array() < (hlo - margin).array()).any() || (p.array() > (hhi + margin).array()).any())
        out.warnings.push_back("source '" + src.name + "' lies outside the housing's bounding box (by more than half its size): is " + unit +
                               " right (the sources' positions are in mm)?");
    }
}

void load_mesh_parts(const TomlReader& mesh, double unit_m, std::vector<Entry>& entries, LoadedSensor& out) {
  SensorModel& m = out.model;
  // Mesh and part matching.
  std::vector<MeshPart> parts;
  try {
    check_input_file(out.mesh_path, kMaxMeshBytes);
    parts = import_mesh(out.mesh_path, unit_m);
  } catch (const InputError& e) {
    throw mesh.error("file", e.located());
  }
  std::vector<int> part_surface;
  for (const auto& part : parts) {
    if (!is_surface_name(part.name))
      throw mesh.error("file", "mesh part '" + printable(part.name) + "': a part's name is 1-64 letters, digits, '_', '-', '+', '.' or inner spaces (it names CSV rows, tables and map comments); rename the part in the mesh (an unnamed part takes the file's name)");
    // An exact name wins; otherwise exactly one pattern may match (two would silently pick one).
    Entry* best = nullptr;
    for (auto& e : entries)
      if (e.name == part.name) best = &e;
    if (!best)
      for (auto& e : entries) {
        if (!matches(e.name, part.name)) continue;
        if (best)
          throw e.reader.error("name", "surface patterns '" + best->name + "' and '" + e.name + "' both match mesh part '" + part.name +
                                           "': make them disjoint or add an entry with the part's exact name");
        best = &e;
      }
    if (!best) throw mesh.error("file", "mesh part '" + part.name + "' is not named by any [[surfaces]] entry");
    best->used = true;
    const int sid = static_cast<int>(m.surfaces.size());
    m.surfaces.push_back({part.name, best->body, best->electrode, best->material});
    part_surface.push_back(sid);
  }
  for (const auto& e : entries)
    if (!e.used && e.name.back() != '*') throw e.reader.error("name", "surface '" + e.name + "' names no part of the mesh");
  for (const auto& part : parts)
    for (const auto& v : part.vertices_m) {
      if (!v.allFinite()) throw mesh.error("file", "mesh part '" + part.name + "' has a vertex that is not finite (NaN or inf)");
      if (v.cwiseAbs().maxCoeff() > kMaxCoordinate_m)
        throw mesh.error("file", "mesh part '" + part.name + "' has a vertex " + std::to_string(v.cwiseAbs().maxCoeff()) +
                                      " m from the origin (more than 1 km: is mesh.unit right?)");
    }
  append_parts(m, parts, part_surface);
  out.mesh_sha256 = sha256_hex(read_file(out.mesh_path, kMaxMeshBytes));
  check_scale(mesh, out);
}

}  // namespace

LoadedSensor read_sensor(const std::string& path) {
  const toml::table doc = parse_toml_file(path);
  const TomlReader root(doc, path);
  const std::string base = fs::path(path).parent_path().string();
  LoadedSensor out;
  out.path = path;
  SensorModel& m = out.model;

  auto mesh = root.table("mesh");
  if (!mesh) throw root.error_here("missing required table [mesh]");
  const std::string mesh_file = mesh->string("file");
  out.unit = mesh->string_or("unit", "m");
  const double unit_m = units::length_unit_m(out.unit);
  if (unit_m == 0) throw mesh->error("unit", "unknown unit '" + out.unit + "' (m | cm | mm | um)");
  mesh->finish();
  fs::path mp(mesh_file);
  if (mp.is_relative()) mp = fs::path(base) / mp;
  out.mesh_path = mp.string();

  const std::map<std::string, int> material_index = read_materials(root, base, m);
  std::vector<Entry> entries = read_surface_entries(root, material_index);
  read_sources(root, m);
  read_trace_options(root, out);
  root.finish();
  load_mesh_parts(*mesh, unit_m, entries, out);
  return out;
}

std::string relocatable_sensor_text(const std::string& path) {
  toml::table doc = parse_toml_file(path);
  const std::filesystem::path base = std::filesystem::absolute(path).parent_path();
  auto absolute = [&](toml::table* t, const char* key) {
    if (!t) return;
    auto* v = t->get_as<std::string>(key);
    if (!v || v->get().empty() || std::filesystem::path(v->get()).is_absolute()) return;
    const std::filesystem::path p = base / v->get();
    std::error_code ec;
    if (std::filesystem::exists(p, ec)) t->insert_or_assign(key, p.lexically_normal().string());  // else a built-in name
  };
  absolute(doc["mesh"].as_table(), "file");
  if (auto* mats = doc["materials"].as_table())
    for (auto& [name, m] : *mats) absolute(m.as_table(), "optical_constants");
  std::ostringstream o;
  o << toml::toml_formatter(doc) << "\n";
  return o.str();
}

std::string sensor_toml(const SensorModel& m, const std::string& mesh_file, const std::string& unit) {
  std::ostringstream o;
  o << "# photocharge sensor model\n[mesh]\nfile = " << quoted(mesh_file) << "\nunit = " << quoted(unit) << "\n";
  for (const auto& mat : m.materials) {
    o << "\n[materials." << mat.name << "]\nreflection = " << quoted(std::string(to_string(mat.reflection))) << "\n";
    if (mat.reflection == Reflection::fresnel) o << "optical_constants = " << quoted(mat.optical_constants.name) << "\n";
    else o << "reflectance = " << fmt(mat.reflectance) << "\n";
    o << "scattering = " << quoted(std::string(to_string(mat.scattering))) << "\n";
    if (mat.scattering == Scattering::mixed) o << "specular_fraction = " << fmt(mat.specular_fraction) << "\n";
    if (mat.scattering == Scattering::ggx) o << "roughness = " << fmt(mat.roughness) << "\n";
  }
  for (const auto& s : m.surfaces) {
    o << "\n[[surfaces]]\nname = " << quoted(s.name) << "\nbody = " << quoted(std::string(to_string(s.body))) << "\n";
    if (s.body == Body::housing) o << "electrode = " << quoted(std::string(to_string(s.electrode))) << "\n";
    o << "material = " << quoted(m.materials[s.material].name) << "\n";
  }
  for (const auto& s : m.sources) {
    const Eigen::Vector3d p = s.position_m / units::mm;
    o << "\n[[sources]]\nname = " << quoted(s.name) << "\nposition_mm = [" << fmt(p.x()) << ", " << fmt(p.y()) << ", "
      << fmt(p.z()) << "]\ndirection = [" << fmt(s.direction.x()) << ", " << fmt(s.direction.y()) << ", "
      << fmt(s.direction.z()) << "]\nprofile = " << quoted(std::string(to_string(s.profile))) << "\n";
    if (s.profile == Profile::cone || s.profile == Profile::gaussian)
      o << "half_angle_deg = " << fmt(s.half_angle_rad * 180 / units::pi) << "\n";
    if (s.profile == Profile::lambertian) o << "exponent = " << fmt(s.exponent) << "\n";
    o << "center_nm = " << fmt(s.center_nm) << "\nfwhm_nm = " << fmt(s.fwhm_nm) << "\n";
  }
  return o.str();
}

}  // namespace photocharge::io
