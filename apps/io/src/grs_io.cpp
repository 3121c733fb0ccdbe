// GRS.toml: the parametric generator's configuration, read (every key range-checked) and written.
#include <algorithm>
#include <cmath>
#include <sstream>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "sensor_tables.hpp"

namespace photocharge::io {

// ---------------- GRS.toml ----------------

namespace {
WallRect read_rect(const TomlReader& t) {
  WallRect r;
  const std::string face = t.string("face");
  auto f = face_from_string(face);
  if (!f) throw t.error("face", "unknown face '" + face + "' (+x | -x | +y | -y | +z | -z)");
  r.face = *f;
  const auto c = t.numbers("center_mm");
  if (c.size() != 2) throw t.error("center_mm", "expected two numbers (in-wall u, v)");
  const auto s = t.numbers("size_mm");
  if (s.size() != 2) throw t.error("size_mm", "expected two numbers (in-wall u, v)");
  if (!(s[0] > 0 && s[1] > 0)) throw t.error("size_mm", "sizes must be positive");
  if (s[0] > 1e4 || s[1] > 1e4) throw t.error("size_mm", "sizes must be at most 10000 mm");
  if (std::abs(c[0]) > 1e4 || std::abs(c[1]) > 1e4) throw t.error("center_mm", "must be within +-10000 mm");
  r.center_u_m = c[0] * units::mm;
  r.center_v_m = c[1] * units::mm;
  r.size_u_m = s[0] * units::mm;
  r.size_v_m = s[1] * units::mm;
  return r;
}

/// A generator length in mm: positive and at most 10 m (beyond that the mesh is meaningless and
/// its coordinates overflow).
double positive(const TomlReader& t, std::string_view key, double fallback) {
  const double v = t.number_or(key, fallback);
  if (!(v > 0)) throw t.error(key, "must be positive");
  if (v > 1e4) throw t.error(key, "must be at most 10000 mm");
  return v;
}
/// [layout]: whether electrodes, ports and sources keep their place or follow the walls.
void read_grs_layout(const TomlReader& root, GrsConfig& c) {
  const double mm = units::mm;
  if (auto t = root.table("layout")) {
    const std::string f = t->string_or("follow", "absolute");
    if (f == "absolute") c.layout = LayoutFollow::absolute;
    else if (f == "walls") c.layout = LayoutFollow::walls;
    else throw t->error("follow", "must be absolute or walls");
    c.layout_reference_tm_size_m = positive(*t, "reference_tm_size_mm", c.layout_reference_tm_size_m / mm) * mm;
    if (c.layout_reference_tm_size_m > 1e4 * mm) throw t->error("reference_tm_size_mm", "must be at most 10000 mm");
    if (t->has("reference_gaps_mm")) {
      const std::vector<double> g = t->numbers("reference_gaps_mm");
      if (g.size() != 3) throw t->error("reference_gaps_mm", "must be [x, y, z] in mm");
      for (int a = 0; a < 3; ++a) {
        if (!(g[a] > 0 && g[a] <= 1e4)) throw t->error("reference_gaps_mm", "gaps must be in (0, 10000] mm");
        c.layout_reference_gap_m[a] = g[a] * mm;
      }
    }
    t->finish();
  }
}

/// [material]: the one material of every surface.
void read_grs_material(const TomlReader& root, GrsConfig& c) {
  if (auto t = root.table("material")) {
    const std::string refl = t->string_or("reflection", "fresnel");
    auto r = reflection_from_string(refl);
    if (!r) throw t->error("reflection", "unknown reflection '" + refl + "' (fresnel | constant)");
    c.gold.reflection = *r;
    c.gold.optical_constants.name = t->string_or("optical_constants", "Au-JC1972");
    c.gold.reflectance = t->number_or("reflectance", 0.0);
    if (c.gold.reflectance < 0 || c.gold.reflectance > 1) throw t->error("reflectance", "must be in [0, 1]");
    const std::string sc = t->string_or("scattering", "specular");
    auto s = scattering_from_string(sc);
    if (!s) throw t->error("scattering", "unknown scattering '" + sc + "'");
    c.gold.scattering = *s;
    c.gold.specular_fraction = t->number_or("specular_fraction", 1.0);
    c.gold.roughness = t->number_or("roughness", 0.0);
    t->finish();
  }
}

/// [[electrodes]] and [[ports]]: rectangles in the walls.
void read_grs_openings(const TomlReader& root, GrsConfig& c) {
  if (root.has("electrodes")) {
    c.electrodes.clear();
    for (const auto& t : bounded_tables(root, "electrodes")) {
      GrsElectrode e;
      e.name = t.string("name");
      const std::string role = t.string_or("role", "sensing");
      auto r = electrode_from_string(role);
      if (!r) throw t.error("role", "unknown electrode role '" + role + "'");
      e.role = *r;
      e.rect = read_rect(t);
      t.finish();
      c.electrodes.push_back(e);
    }
  }
  if (root.has("ports")) {
    c.ports.clear();
    for (const auto& t : bounded_tables(root, "ports")) {
      GrsPort p;
      p.name = t.string("name");
      p.rect = read_rect(t);
      t.finish();
      c.ports.push_back(p);
    }
  }
}

/// [[sources]]: the LEDs behind the ports.
void read_grs_sources(const TomlReader& root, GrsConfig& c) {
  const double mm = units::mm;
  if (root.has("sources")) {
    c.sources.clear();
    for (const auto& t : bounded_tables(root, "sources")) {
      GrsSource s;
      s.name = t.string("name");
      check_name(t, s.name);
      s.port = t.string("port");
      s.azimuth_deg = t.number_or("azimuth_deg", 0.0);
      s.elevation_deg = t.number_or("elevation_deg", 15.0);
      if (s.elevation_deg < -90 || s.elevation_deg > 90) throw t.error("elevation_deg", "must be in [-90, 90]");
      s.standoff_m = t.number_or("standoff_mm", 1e-3) * mm;
      if (s.standoff_m < 0 || s.standoff_m > 1e4 * mm) throw t.error("standoff_mm", "must be in [0, 10000] mm");
      const std::string prof = t.string_or("profile", "cone");
      auto p = profile_from_string(prof);
      if (!p) throw t.error("profile", "unknown profile '" + prof + "'");
      s.profile = *p;
      s.half_angle_deg = t.number_or("half_angle_deg", 5.0);
      if (s.half_angle_deg < 0 || s.half_angle_deg > 90) throw t.error("half_angle_deg", "must be in [0, 90]");
      s.center_nm = positive(t, "center_nm", 250.0);
      s.fwhm_nm = t.number_or("fwhm_nm", 11.0);
      if (s.fwhm_nm < 0 || s.fwhm_nm > 1000) throw t.error("fwhm_nm", "must be in [0, 1000] nm");
      t.finish();
      c.sources.push_back(s);
    }
  }
}

}  // namespace

SensorModel build_sensor(const GrsConfig& config, const std::string& base_dir) {
  SensorModel m = build_grs(config);
  for (auto& mat : m.materials)
    if (mat.reflection == Reflection::fresnel && mat.optical_constants.wavelength_nm.empty())
      mat.optical_constants = load_optical_constants(mat.optical_constants.name, base_dir);
  return m;
}

GrsConfig read_grs_config(const std::string& path) { return read_grs_config(parse_toml_file(path), path); }

GrsConfig read_grs_config(const toml::table& doc, const std::string& path) {
  const TomlReader root(doc, path);
  GrsConfig c = default_grs_config();
  const double mm = units::mm;
  if (auto t = root.table("test_mass")) {
    c.tm_size_m = positive(*t, "size_mm", c.tm_size_m / mm) * mm;
    t->finish();
  }
  if (auto t = root.table("gaps")) {
    c.gap_x_m = positive(*t, "x_mm", c.gap_x_m / mm) * mm;
    c.gap_y_m = positive(*t, "y_mm", c.gap_y_m / mm) * mm;
    c.gap_z_m = positive(*t, "z_mm", c.gap_z_m / mm) * mm;
    t->finish();
  }
  if (auto t = root.table("mesh")) {
    c.max_edge_m = positive(*t, "max_edge_mm", c.max_edge_m / mm) * mm;
    t->finish();
  }
  if (auto t = root.table("grooves")) {
    c.groove_width_m = t->number_or("width_mm", c.groove_width_m / mm) * mm;
    if (c.groove_width_m < 0 || c.groove_width_m > 1e4 * mm) throw t->error("width_mm", "must be in [0, 10000] mm (0 = no grooves)");
    c.groove_depth_m = positive(*t, "depth_mm", c.groove_depth_m / mm) * mm;
    t->finish();
  }
  read_grs_layout(root, c);
  read_grs_material(root, c);
  read_grs_openings(root, c);
  read_grs_sources(root, c);
  root.finish();
  // Memory: the mesh has about 2 x 6 faces x (extent / max_edge)^2 triangles.
  const double extent = c.tm_size_m + 2 * std::max({c.gap_x_m, c.gap_y_m, c.gap_z_m});
  const double triangles = 24 * std::pow(extent / c.max_edge_m, 2);
  if (triangles > 2e7)
    throw InputError(path, 0, 0,
                     "mesh.max_edge_mm: about " + std::to_string(static_cast<long long>(triangles)) +
                         " triangles for this size; the generator's limit is 2e7 (raise mesh.max_edge_mm)");
  try {
    (void)build_grs(c);  // validates electrodes, ports and sources
  } catch (const InputError& e) {
    throw InputError(path, 0, 0, e.what());
  }
  return c;
}

std::string grs_toml(const GrsConfig& c) {
  const double mm = units::mm;
  std::ostringstream o;
  o << "# photocharge GRS generator configuration (LPF-like gravitational reference sensor).\n"
    << "# Lengths in mm, centred on the test mass. In-wall coordinates (u, v): +-x walls (y, z),\n"
    << "# +-y walls (x, z), +-z walls (x, y). A list given here replaces the default list.\n\n"
    << "[test_mass]\nsize_mm = " << fmt(c.tm_size_m / mm) << "\n\n"
    << "[gaps]\nx_mm = " << fmt(c.gap_x_m / mm) << "\ny_mm = " << fmt(c.gap_y_m / mm) << "\nz_mm = " << fmt(c.gap_z_m / mm) << "\n\n"
    << "[mesh]\nmax_edge_mm = " << fmt(c.max_edge_m / mm) << "   # mesh resolution; at least 6 x groove width\n\n"
    << "[grooves]\nwidth_mm = " << fmt(c.groove_width_m / mm) << "   # V-shaped isolation grooves around electrodes; 0 = none\n"
    << "depth_mm = " << fmt(c.groove_depth_m / mm) << "\n\n"
    << "[layout]   # absolute: electrode and port places as given | walls: given for the reference housing, scaled with it\n"
    << "follow = " << quoted(c.layout == LayoutFollow::walls ? "walls" : "absolute") << "\nreference_tm_size_mm = "
    << fmt(c.layout_reference_tm_size_m / mm) << "\nreference_gaps_mm = [" << fmt(c.layout_reference_gap_m[0] / mm) << ", "
    << fmt(c.layout_reference_gap_m[1] / mm) << ", " << fmt(c.layout_reference_gap_m[2] / mm) << "]\n\n"
    << "[material]   # all surfaces are gold\nreflection = " << quoted(std::string(to_string(c.gold.reflection)))
    << "\noptical_constants = " << quoted(c.gold.optical_constants.name) << "\nscattering = "
    << quoted(std::string(to_string(c.gold.scattering))) << "\n";
  for (const auto& e : c.electrodes)
    o << "\n[[electrodes]]\nname = " << quoted(e.name) << "\nrole = " << quoted(std::string(to_string(e.role)))
      << "\nface = " << quoted(std::string(to_string(e.rect.face))) << "\ncenter_mm = [" << fmt(e.rect.center_u_m / mm) << ", "
      << fmt(e.rect.center_v_m / mm) << "]\nsize_mm = [" << fmt(e.rect.size_u_m / mm) << ", " << fmt(e.rect.size_v_m / mm) << "]\n";
  for (const auto& p : c.ports)
    o << "\n[[ports]]\nname = " << quoted(p.name) << "\nface = " << quoted(std::string(to_string(p.rect.face)))
      << "\ncenter_mm = [" << fmt(p.rect.center_u_m / mm) << ", " << fmt(p.rect.center_v_m / mm) << "]\nsize_mm = ["
      << fmt(p.rect.size_u_m / mm) << ", " << fmt(p.rect.size_v_m / mm) << "]\n";
  for (const auto& s : c.sources)
    o << "\n[[sources]]\nname = " << quoted(s.name) << "\nport = " << quoted(s.port) << "\nazimuth_deg = " << fmt(s.azimuth_deg)
      << "   # in the wall plane, from u towards v\nelevation_deg = " << fmt(s.elevation_deg)
      << "   # above the wall plane\nstandoff_mm = " << fmt(s.standoff_m / mm) << "\nprofile = "
      << quoted(std::string(to_string(s.profile))) << "\nhalf_angle_deg = " << fmt(s.half_angle_deg)
      << "\ncenter_nm = " << fmt(s.center_nm) << "\nfwhm_nm = " << fmt(s.fwhm_nm) << "\n";
  return o.str();
}

}  // namespace photocharge::io
