// Parametric LPF-like gravitational reference sensor (GRS) generator.
//
// Construction: every axis gets one sorted list of breakpoints shared by all walls (housing
// bounds, TM bounds, electrode, groove and port edges), refined to the maximum edge length.
// Each wall is the tensor grid of two of those lists, so the six walls meet edge to edge
// without T-junctions. A cell is a port (hole), an electrode, a groove (a V-shaped channel
// fanned from its centre at the groove depth) or bare wall. The TM faces use their own lists
// (TM bounds and the groove mid-lines), so that each TM triangle's centroid lies over an
// electrode or over bare wall, not over a groove (cells start and end on groove mid-lines and are
// at least 3 groove widths wide after refinement): the pairing of DESIGN.md then gives one pair
// per electrode and per wall.
#include "photocharge/geometry/grs.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge {

std::string_view to_string(Face f) {
  static constexpr std::array<std::string_view, 6> names{"+x", "-x", "+y", "-y", "+z", "-z"};
  return names[static_cast<int>(f)];
}

std::optional<Face> face_from_string(std::string_view s) {
  for (int i = 0; i < 6; ++i)
    if (to_string(static_cast<Face>(i)) == s) return static_cast<Face>(i);
  return std::nullopt;
}

namespace {

struct FaceFrame {
  int axis;  // normal axis
  int sign;  // +1 / -1
  int u, v;  // in-plane axes
  int uv_handedness;  // e_u x e_v = uv_handedness * e_axis
};

FaceFrame frame(Face f) {
  const int i = static_cast<int>(f);
  const int axis = i / 2;
  const int sign = (i % 2 == 0) ? 1 : -1;
  switch (axis) {
    case 0: return {0, sign, 1, 2, +1};
    case 1: return {1, sign, 0, 2, -1};
    default: return {2, sign, 0, 1, +1};
  }
}

std::string face_word(Face f) {
  static constexpr std::array<const char*, 6> w{"x_pos", "x_neg", "y_pos", "y_neg", "z_pos", "z_neg"};
  return w[static_cast<int>(f)];
}

struct Rect2 {
  double u0, u1, v0, v1;
  bool contains(double u, double v) const { return u > u0 && u < u1 && v > v0 && v < v1; }
  bool overlaps(const Rect2& o) const { return u0 < o.u1 && o.u0 < u1 && v0 < o.v1 && o.v0 < v1; }
  Rect2 expanded(double d) const { return {u0 - d, u1 + d, v0 - d, v1 + d}; }
};

Rect2 to_rect(const WallRect& r) {
  return {r.center_u_m - r.size_u_m / 2, r.center_u_m + r.size_u_m / 2, r.center_v_m - r.size_v_m / 2,
          r.center_v_m + r.size_v_m / 2};
}

std::vector<double> refine(std::vector<double> points, double max_edge) {
  std::sort(points.begin(), points.end());
  points.erase(std::unique(points.begin(), points.end()), points.end());
  std::vector<double> out;
  for (std::size_t i = 0; i + 1 < points.size(); ++i) {
    const double a = points[i], b = points[i + 1];
    const int n = std::max(1, static_cast<int>(std::ceil((b - a) / max_edge - 1e-9)));
    for (int k = 0; k < n; ++k) out.push_back(k == 0 ? a : a + (b - a) * k / n);
  }
  out.push_back(points.back());
  return out;
}

/// +-half and the points strictly between them.
std::vector<double> inside(const std::vector<double>& points, double half) {
  std::vector<double> kept{-half, half};
  for (double p : points)
    if (p > -half && p < half) kept.push_back(p);
  return kept;
}

void require_positive(double value, const std::string& what) {
  if (!(value > 0) || !std::isfinite(value)) throw InputError(what + " must be a positive finite number");
}

class MeshBuilder {
 public:
  explicit MeshBuilder(SensorModel& m) : m_(m) {}
  int vertex(const Eigen::Vector3d& p) {
    const std::array<double, 3> key{p.x(), p.y(), p.z()};
    auto [it, inserted] = index_.try_emplace(key, static_cast<int>(m_.vertices_m.size()));
    if (inserted) m_.vertices_m.push_back(p);
    return it->second;
  }
  void triangle(int a, int b, int c, int surface, bool reverse) {
    if (reverse) std::swap(b, c);
    m_.triangles.push_back({a, b, c});
    m_.triangle_surface.push_back(surface);
  }

 private:
  SensorModel& m_;
  std::map<std::array<double, 3>, int> index_;
};

}  // namespace

GrsConfig default_grs_config() {
  GrsConfig c;
  const double mm = units::mm;
  auto add = [&](const std::string& name, Electrode role, Face f, double cu, double cv, double su, double sv) {
    c.electrodes.push_back({name, role, {f, cu * mm, cv * mm, su * mm, sv * mm}});
  };
  // x sensing/actuation: 2 per +-x face, 14.5 (y) x 36.0 (z) at y = -+10.
  for (Face f : {Face::x_pos, Face::x_neg}) {
    const std::string w = face_word(f);
    add(w + "_sense_1", Electrode::sensing, f, -10.0, 0.0, 14.5, 36.0);
    add(w + "_sense_2", Electrode::sensing, f, +10.0, 0.0, 14.5, 36.0);
  }
  // y sensing: 2 per +-y face, 38.2 (x) x 7.1 (z) at z = -+15; y injection 38.2 x 16.0 centred.
  for (Face f : {Face::y_pos, Face::y_neg}) {
    const std::string w = face_word(f);
    add(w + "_sense_1", Electrode::sensing, f, 0.0, -15.0, 38.2, 7.1);
    add(w + "_sense_2", Electrode::sensing, f, 0.0, +15.0, 38.2, 7.1);
    add(w + "_inj", Electrode::injection, f, 0.0, 0.0, 38.2, 16.0);
  }
  // z sensing = bias electrodes: 6.5 (x) x 37.0 (y) at x = -+15; bias_pos on -z, bias_neg on +z
  // (source paper: +V_bias on the -z electrodes). z injection: 16.0 (x) x 12.0 (y) at y = -+12.
  for (Face f : {Face::z_pos, Face::z_neg}) {
    const std::string w = face_word(f);
    const Electrode bias = f == Face::z_neg ? Electrode::bias_pos : Electrode::bias_neg;
    add(w + "_bias_1", bias, f, -15.0, 0.0, 6.5, 37.0);
    add(w + "_bias_2", bias, f, +15.0, 0.0, 6.5, 37.0);
    add(w + "_inj_1", Electrode::injection, f, 0.0, -12.0, 16.0, 12.0);
    add(w + "_inj_2", Electrode::injection, f, 0.0, +12.0, 16.0, 12.0);
  }
  // UV ports near corners of the -z face: port_1 in the -z wall outside the TM footprint, port_2
  // low in the -x wall next to its edge with the -z wall.
  c.ports.push_back({"port_1", {Face::z_neg, 25.0 * mm, 24.45 * mm, 1.6 * mm, 1.6 * mm}});
  c.ports.push_back({"port_2", {Face::x_neg, -15.0 * mm, -24.8 * mm, 1.6 * mm, 1.6 * mm}});
  GrsSource tm;
  tm.name = "led_tm";
  tm.port = "port_1";
  // Aims tuned (README "Ray tracing"): led_tm points at the TM centre, 18 deg above the -z plane
  // (TM / housing split close to the source paper's Geant4 values); led_eh shines 12 deg below
  // the z plane across the gap under the TM onto the -z housing (the bias_pos electrode
  // z_neg_bias_1 and the wall around it), so that housing photoemission dominates.
  tm.azimuth_deg = 224.36;
  tm.elevation_deg = 18.0;
  GrsSource eh = tm;
  eh.name = "led_eh";
  eh.port = "port_2";
  eh.azimuth_deg = 270.0;  // towards -z in the -x wall's (y, z) plane
  eh.elevation_deg = 78.0;  // above the -x wall plane: 12 deg below the z plane
  eh.half_angle_deg = 3.0;
  c.sources = {tm, eh};
  c.gold.name = "gold";
  c.gold.reflection = Reflection::fresnel;
  c.gold.optical_constants.name = "Au-JC1972";
  c.gold.scattering = Scattering::specular;
  return c;
}

namespace {

/// The cavity: TM half-size T and the housing's half-sizes H per axis.
struct Cavity {
  double T;
  std::array<double, 3> H;
};

Eigen::Vector3d point(const FaceFrame& fr, double plane, double u, double v) {
  Eigen::Vector3d p;
  p[fr.axis] = plane;
  p[fr.u] = u;
  p[fr.v] = v;
  return p;
}

bool leaves_wall(const Rect2& r, const FaceFrame& fr, const Cavity& cav) {
  return r.u0 < -cav.H[fr.u] || r.u1 > cav.H[fr.u] || r.v0 < -cav.H[fr.v] || r.v1 > cav.H[fr.v];
}

/// Sizes, electrodes (inside their walls, grooves included, not overlapping) and ports (inside
/// their walls, clear of every electrode's groove). Throws InputError naming the part.
void validate_layout(const GrsConfig& c, const Cavity& cav) {
  const double w = c.groove_width_m;
  std::set<std::string> names{"tm"};
  for (const auto& e : c.electrodes) {
    if (e.name.empty()) throw InputError("an electrode has an empty name");
    if (!names.insert(e.name).second) throw InputError("duplicate surface name '" + e.name + "'");
    require_positive(e.rect.size_u_m, "electrode '" + e.name + "' size");
    require_positive(e.rect.size_v_m, "electrode '" + e.name + "' size");
    if (leaves_wall(to_rect(e.rect).expanded(w), frame(e.rect.face), cav))
      throw InputError("electrode '" + e.name + "' (with its groove) leaves its " + std::string(to_string(e.rect.face)) + " wall");
  }
  for (std::size_t i = 0; i < c.electrodes.size(); ++i)
    for (std::size_t j = i + 1; j < c.electrodes.size(); ++j) {
      const auto &a = c.electrodes[i], &b = c.electrodes[j];
      if (a.rect.face != b.rect.face) continue;
      if (to_rect(a.rect).expanded(w).overlaps(to_rect(b.rect).expanded(w)))
        throw InputError("electrodes '" + a.name + "' and '" + b.name + "' overlap (grooves included)");
    }
  for (const auto& p : c.ports) {
    require_positive(p.rect.size_u_m, "port '" + p.name + "' size");
    require_positive(p.rect.size_v_m, "port '" + p.name + "' size");
    const Rect2 r = to_rect(p.rect);
    if (leaves_wall(r, frame(p.rect.face), cav))
      throw InputError("port '" + p.name + "' leaves its " + std::string(to_string(p.rect.face)) + " wall");
    for (const auto& e : c.electrodes)
      if (e.rect.face == p.rect.face && r.overlaps(to_rect(e.rect).expanded(w)))
        throw InputError("port '" + p.name + "' overlaps electrode '" + e.name + "'");
  }
}

using Breakpoints = std::array<std::vector<double>, 3>;  // per axis, sorted, refined to max_edge

/// Housing grid lines: the walls' edges, the TM's edges, every electrode with its groove and
/// every port, refined to max_edge.
Breakpoints housing_breakpoints(const GrsConfig& c, const Cavity& cav) {
  Breakpoints hb;
  for (int a = 0; a < 3; ++a) hb[a] = {-cav.H[a], cav.H[a], -cav.T, cav.T};
  auto add_rect = [&](const WallRect& wr, double grow) {
    const FaceFrame fr = frame(wr.face);
    const Rect2 r = to_rect(wr);
    for (double g : {0.0, grow}) {
      if (g < 0) continue;
      hb[fr.u].insert(hb[fr.u].end(), {r.u0 - g, r.u1 + g});
      hb[fr.v].insert(hb[fr.v].end(), {r.v0 - g, r.v1 + g});
    }
  };
  for (const auto& e : c.electrodes) add_rect(e.rect, c.groove_width_m > 0 ? c.groove_width_m : -1.0);
  for (const auto& p : c.ports) add_rect(p.rect, -1.0);
  for (auto& list : hb) list = refine(list, c.max_edge_m);
  return hb;
}

/// TM grid lines: its edges and the electrodes' outlines moved to the grooves' middles (so that
/// no TM triangle straddles a groove's centre line), refined to max_edge.
Breakpoints tm_breakpoints(const GrsConfig& c, const Cavity& cav) {
  Breakpoints tb;
  const double w = c.groove_width_m;
  for (const auto& e : c.electrodes) {
    const FaceFrame fr = frame(e.rect.face);
    const Rect2 r = to_rect(e.rect);
    tb[fr.u].insert(tb[fr.u].end(), {r.u0 - w / 2, r.u1 + w / 2});
    tb[fr.v].insert(tb[fr.v].end(), {r.v0 - w / 2, r.v1 + w / 2});
  }
  for (auto& list : tb) list = refine(inside(list, cav.T), c.max_edge_m);
  return tb;
}

constexpr int kHole = -2, kGroove = -1, kOutside = -3;

/// Classifies the cells of one housing face: kHole (a port), kGroove, or the id of the surface
/// (an electrode, else the wall).
std::vector<int> classify_cells(const GrsConfig& c, Face face, const std::vector<double>& us, const std::vector<double>& vs,
                                int wall_surface) {
  const int nu = static_cast<int>(us.size()) - 1, nv = static_cast<int>(vs.size()) - 1;
  std::vector<int> cls(static_cast<std::size_t>(nu) * nv);
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const double uc = 0.5 * (us[i] + us[i + 1]), vc = 0.5 * (vs[j] + vs[j + 1]);
      int k = wall_surface;
      for (const auto& p : c.ports)
        if (p.rect.face == face && to_rect(p.rect).contains(uc, vc)) k = kHole;
      for (std::size_t e = 0; e < c.electrodes.size() && k != kHole; ++e) {
        const auto& el = c.electrodes[e];
        if (el.rect.face != face) continue;
        if (to_rect(el.rect).contains(uc, vc)) k = static_cast<int>(e) + 1;
        else if (c.groove_width_m > 0 && to_rect(el.rect).expanded(c.groove_width_m).contains(uc, vc)) k = kGroove;
      }
      cls[static_cast<std::size_t>(i) * nv + j] = k;
    }
  return cls;
}

/// One housing face, normals into the cavity (-sign e_axis): flat cells as two triangles, groove
/// cells as a fan to a point on the groove floor, which meets its groove neighbours' floor edges.
/// The face's groove surface is created on its first groove cell.
void mesh_housing_face(const GrsConfig& c, const Cavity& cav, Face face, const Breakpoints& hb, int wall_surface,
                       SensorModel& m, MeshBuilder& mb) {
  const FaceFrame fr = frame(face);
  const auto& us = hb[fr.u];
  const auto& vs = hb[fr.v];
  const int nu = static_cast<int>(us.size()) - 1, nv = static_cast<int>(vs.size()) - 1;
  const std::vector<int> cls = classify_cells(c, face, us, vs, wall_surface);
  auto cell = [&](int i, int j) {
    if (i < 0 || j < 0 || i >= nu || j >= nv) return kOutside;
    return cls[static_cast<std::size_t>(i) * nv + j];
  };
  const bool reverse = fr.uv_handedness != -fr.sign;
  const double plane = fr.sign * cav.H[fr.axis];
  const double floor = fr.sign * (cav.H[fr.axis] + c.groove_depth_m);
  int groove_surface = -1;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const int k = cell(i, j);
      if (k == kHole) continue;
      const int c00 = mb.vertex(point(fr, plane, us[i], vs[j]));
      const int c10 = mb.vertex(point(fr, plane, us[i + 1], vs[j]));
      const int c11 = mb.vertex(point(fr, plane, us[i + 1], vs[j + 1]));
      const int c01 = mb.vertex(point(fr, plane, us[i], vs[j + 1]));
      if (k >= 0) {
        mb.triangle(c00, c10, c11, k, reverse);
        mb.triangle(c00, c11, c01, k, reverse);
        continue;
      }
      if (groove_surface < 0) {
        groove_surface = static_cast<int>(m.surfaces.size());
        m.surfaces.push_back({"groove_" + face_word(face), Body::housing, Electrode::ground, 0});
      }
      const double um = 0.5 * (us[i] + us[i + 1]), vm = 0.5 * (vs[j] + vs[j + 1]);
      std::vector<int> ring{c00};
      if (cell(i, j - 1) == kGroove) ring.push_back(mb.vertex(point(fr, floor, um, vs[j])));
      ring.push_back(c10);
      if (cell(i + 1, j) == kGroove) ring.push_back(mb.vertex(point(fr, floor, us[i + 1], vm)));
      ring.push_back(c11);
      if (cell(i, j + 1) == kGroove) ring.push_back(mb.vertex(point(fr, floor, um, vs[j + 1])));
      ring.push_back(c01);
      if (cell(i - 1, j) == kGroove) ring.push_back(mb.vertex(point(fr, floor, us[i], vm)));
      const int o = mb.vertex(point(fr, floor, um, vm));
      for (std::size_t r = 0; r < ring.size(); ++r) mb.triangle(ring[r], ring[(r + 1) % ring.size()], o, groove_surface, reverse);
    }
}

/// The TM's six faces (surface 0), normals outward (+sign e_axis).
void mesh_test_mass(const Cavity& cav, const Breakpoints& tb, MeshBuilder& mb) {
  for (int fi = 0; fi < 6; ++fi) {
    const FaceFrame fr = frame(static_cast<Face>(fi));
    const auto& us = tb[fr.u];
    const auto& vs = tb[fr.v];
    const bool reverse = fr.uv_handedness != fr.sign;
    const double plane = fr.sign * cav.T;
    for (std::size_t i = 0; i + 1 < us.size(); ++i)
      for (std::size_t j = 0; j + 1 < vs.size(); ++j) {
        const int c00 = mb.vertex(point(fr, plane, us[i], vs[j]));
        const int c10 = mb.vertex(point(fr, plane, us[i + 1], vs[j]));
        const int c11 = mb.vertex(point(fr, plane, us[i + 1], vs[j + 1]));
        const int c01 = mb.vertex(point(fr, plane, us[i], vs[j + 1]));
        mb.triangle(c00, c10, c11, 0, reverse);
        mb.triangle(c00, c11, c01, 0, reverse);
      }
  }
}

/// A source standoff_m behind the centre of its port, aimed by azimuth (in the wall's u-v plane)
/// and elevation (towards the cavity).
Source place_source(const GrsSource& s, const GrsConfig& c, const Cavity& cav) {
  const GrsPort* port = nullptr;
  for (const auto& p : c.ports)
    if (p.name == s.port) port = &p;
  if (!port) throw InputError("source '" + s.name + "' names an unknown port '" + s.port + "'");
  if (!(s.standoff_m >= 0) || !std::isfinite(s.standoff_m)) throw InputError("source '" + s.name + "' standoff_m must be >= 0");
  const FaceFrame fr = frame(port->rect.face);
  Source src;
  src.name = s.name;
  src.position_m = point(fr, fr.sign * (cav.H[fr.axis] + s.standoff_m), port->rect.center_u_m, port->rect.center_v_m);
  const double az = s.azimuth_deg * units::pi / 180, el = s.elevation_deg * units::pi / 180;
  Eigen::Vector3d d = Eigen::Vector3d::Zero();
  d[fr.u] = std::cos(el) * std::cos(az);
  d[fr.v] = std::cos(el) * std::sin(az);
  d[fr.axis] = -fr.sign * std::sin(el);
  src.direction = d.normalized();
  src.profile = s.profile;
  src.half_angle_rad = s.half_angle_deg * units::pi / 180;
  src.center_nm = s.center_nm;
  src.fwhm_nm = s.fwhm_nm;
  return src;
}

}  // namespace

GrsConfig resolved_layout(const GrsConfig& c) {
  GrsConfig r = c;
  r.layout = LayoutFollow::absolute;
  if (c.layout == LayoutFollow::absolute) return r;
  require_positive(c.layout_reference_tm_size_m, "layout_reference_tm_size_m");
  for (double g : c.layout_reference_gap_m) require_positive(g, "layout_reference_gap_m");
  const std::array<double, 3> gap{c.gap_x_m, c.gap_y_m, c.gap_z_m};
  std::array<double, 3> scale{};
  for (int a = 0; a < 3; ++a) scale[a] = (c.tm_size_m + 2 * gap[a]) / (c.layout_reference_tm_size_m + 2 * c.layout_reference_gap_m[a]);
  auto fix = [&](WallRect& w) {
    const int f = static_cast<int>(w.face) / 2;  // x, y or z wall
    const int au = f == 0 ? 1 : 0, av = f == 2 ? 1 : 2;
    w.center_u_m *= scale[au];
    w.size_u_m *= scale[au];
    w.center_v_m *= scale[av];
    w.size_v_m *= scale[av];
  };
  for (auto& e : r.electrodes) fix(e.rect);
  for (auto& p : r.ports) fix(p.rect);
  return r;
}

SensorModel build_grs(const GrsConfig& config) {
  const GrsConfig c = resolved_layout(config);
  require_positive(c.tm_size_m, "tm_size_m");
  require_positive(c.gap_x_m, "gap_x_m");
  require_positive(c.gap_y_m, "gap_y_m");
  require_positive(c.gap_z_m, "gap_z_m");
  require_positive(c.max_edge_m, "max_edge_m");
  const double w = c.groove_width_m;
  if (!(w >= 0) || !std::isfinite(w)) throw InputError("groove_width_m must be >= 0");
  if (w > 0) {
    require_positive(c.groove_depth_m, "groove_depth_m");
    if (c.max_edge_m < 6 * w * (1 - 1e-9))  // 1.2 mm over 0.2 mm grooves is allowed despite rounding
      throw InputError("max_edge_m must be at least 6 x groove_width_m (TM triangles must not sit over a groove)");
  }
  const Cavity cav{c.tm_size_m / 2, {c.tm_size_m / 2 + c.gap_x_m, c.tm_size_m / 2 + c.gap_y_m, c.tm_size_m / 2 + c.gap_z_m}};
  validate_layout(c, cav);
  const Breakpoints hb = housing_breakpoints(c, cav), tb = tm_breakpoints(c, cav);

  SensorModel m;
  m.materials = {c.gold};
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  for (const auto& e : c.electrodes) m.surfaces.push_back({e.name, Body::housing, e.role, 0});
  std::array<int, 6> wall_id{};
  for (int f = 0; f < 6; ++f) {
    wall_id[f] = static_cast<int>(m.surfaces.size());
    m.surfaces.push_back({"wall_" + face_word(static_cast<Face>(f)), Body::housing, Electrode::ground, 0});
  }
  MeshBuilder mb(m);
  for (int f = 0; f < 6; ++f) mesh_housing_face(c, cav, static_cast<Face>(f), hb, wall_id[f], m, mb);
  mesh_test_mass(cav, tb, mb);
  for (const auto& s : c.sources) m.sources.push_back(place_source(s, c, cav));
  return m;
}

}  // namespace photocharge
