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

SensorModel build_grs(const GrsConfig& c) {
  require_positive(c.tm_size_m, "test_mass.size_mm");
  require_positive(c.gap_x_m, "gaps.x_mm");
  require_positive(c.gap_y_m, "gaps.y_mm");
  require_positive(c.gap_z_m, "gaps.z_mm");
  require_positive(c.max_edge_m, "mesh.max_edge_mm");
  const double w = c.groove_width_m, depth = c.groove_depth_m;
  if (!(w >= 0) || !std::isfinite(w)) throw InputError("grooves.width_mm must be >= 0");
  if (w > 0) {
    require_positive(depth, "grooves.depth_mm");
    if (c.max_edge_m < 6 * w * (1 - 1e-9))  // 1.2 mm over 0.2 mm grooves is allowed despite rounding
      throw InputError("mesh.max_edge_mm must be at least 6 x grooves.width_mm (TM triangles must not sit over a groove)");
  }
  const double T = c.tm_size_m / 2;
  const std::array<double, 3> H{T + c.gap_x_m, T + c.gap_y_m, T + c.gap_z_m};

  // Validate electrodes and ports.
  std::set<std::string> names{"tm"};
  for (const auto& e : c.electrodes) {
    if (e.name.empty()) throw InputError("an electrode has an empty name");
    if (!names.insert(e.name).second) throw InputError("duplicate surface name '" + e.name + "'");
    require_positive(e.rect.size_u_m, "electrode '" + e.name + "' size");
    require_positive(e.rect.size_v_m, "electrode '" + e.name + "' size");
    const FaceFrame fr = frame(e.rect.face);
    const Rect2 r = to_rect(e.rect).expanded(w);
    if (r.u0 < -H[fr.u] || r.u1 > H[fr.u] || r.v0 < -H[fr.v] || r.v1 > H[fr.v])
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
    const FaceFrame fr = frame(p.rect.face);
    const Rect2 r = to_rect(p.rect);
    if (r.u0 < -H[fr.u] || r.u1 > H[fr.u] || r.v0 < -H[fr.v] || r.v1 > H[fr.v])
      throw InputError("port '" + p.name + "' leaves its " + std::string(to_string(p.rect.face)) + " wall");
    for (const auto& e : c.electrodes)
      if (e.rect.face == p.rect.face && r.overlaps(to_rect(e.rect).expanded(w)))
        throw InputError("port '" + p.name + "' overlaps electrode '" + e.name + "'");
  }

  // Breakpoint lists.
  std::array<std::vector<double>, 3> hb, tb;
  for (int a = 0; a < 3; ++a) hb[a] = {-H[a], H[a], -T, T};
  auto add_rect = [&](const WallRect& wr, double grow, std::array<std::vector<double>, 3>& lists) {
    const FaceFrame fr = frame(wr.face);
    const Rect2 r = to_rect(wr);
    for (double g : {0.0, grow}) {
      if (g < 0) continue;
      lists[fr.u].push_back(r.u0 - g);
      lists[fr.u].push_back(r.u1 + g);
      lists[fr.v].push_back(r.v0 - g);
      lists[fr.v].push_back(r.v1 + g);
    }
  };
  for (const auto& e : c.electrodes) add_rect(e.rect, w > 0 ? w : -1.0, hb);
  for (const auto& p : c.ports) add_rect(p.rect, -1.0, hb);
  for (const auto& e : c.electrodes) {
    const FaceFrame fr = frame(e.rect.face);
    const Rect2 r = to_rect(e.rect);
    tb[fr.u].insert(tb[fr.u].end(), {r.u0 - w / 2, r.u1 + w / 2});
    tb[fr.v].insert(tb[fr.v].end(), {r.v0 - w / 2, r.v1 + w / 2});
  }
  for (int a = 0; a < 3; ++a) {
    hb[a] = refine(hb[a], c.max_edge_m);
    tb[a] = refine(inside(tb[a], T), c.max_edge_m);
  }

  SensorModel m;
  m.materials = {c.gold};
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  for (const auto& e : c.electrodes) m.surfaces.push_back({e.name, Body::housing, e.role, 0});
  std::array<int, 6> wall_id{}, groove_id{};
  for (int f = 0; f < 6; ++f) {
    wall_id[f] = static_cast<int>(m.surfaces.size());
    m.surfaces.push_back({"wall_" + face_word(static_cast<Face>(f)), Body::housing, Electrode::ground, 0});
  }
  groove_id.fill(-1);
  MeshBuilder mb(m);

  auto point = [&](const FaceFrame& fr, double plane, double u, double v) {
    Eigen::Vector3d p;
    p[fr.axis] = plane;
    p[fr.u] = u;
    p[fr.v] = v;
    return p;
  };

  // Housing walls.
  for (int fi = 0; fi < 6; ++fi) {
    const Face face = static_cast<Face>(fi);
    const FaceFrame fr = frame(face);
    const auto& us = hb[fr.u];
    const auto& vs = hb[fr.v];
    const int nu = static_cast<int>(us.size()) - 1, nv = static_cast<int>(vs.size()) - 1;
    // Classify cells: -2 hole, -1 groove, >= 0 surface id.
    std::vector<int> cls(static_cast<std::size_t>(nu) * nv);
    for (int i = 0; i < nu; ++i)
      for (int j = 0; j < nv; ++j) {
        const double uc = 0.5 * (us[i] + us[i + 1]), vc = 0.5 * (vs[j] + vs[j + 1]);
        int k = wall_id[fi];
        for (const auto& p : c.ports)
          if (p.rect.face == face && to_rect(p.rect).contains(uc, vc)) k = -2;
        for (std::size_t e = 0; e < c.electrodes.size() && k != -2; ++e) {
          const auto& el = c.electrodes[e];
          if (el.rect.face != face) continue;
          if (to_rect(el.rect).contains(uc, vc)) k = static_cast<int>(e) + 1;
          else if (w > 0 && to_rect(el.rect).expanded(w).contains(uc, vc)) k = -1;
        }
        cls[static_cast<std::size_t>(i) * nv + j] = k;
      }
    auto cell = [&](int i, int j) {
      if (i < 0 || j < 0 || i >= nu || j >= nv) return -3;
      return cls[static_cast<std::size_t>(i) * nv + j];
    };
    // Housing normals point into the cavity: -sign * e_axis.
    const bool reverse = fr.uv_handedness != -fr.sign;
    const double plane = fr.sign * H[fr.axis];
    const double floor = fr.sign * (H[fr.axis] + depth);
    for (int i = 0; i < nu; ++i)
      for (int j = 0; j < nv; ++j) {
        const int k = cell(i, j);
        if (k == -2) continue;
        const int c00 = mb.vertex(point(fr, plane, us[i], vs[j]));
        const int c10 = mb.vertex(point(fr, plane, us[i + 1], vs[j]));
        const int c11 = mb.vertex(point(fr, plane, us[i + 1], vs[j + 1]));
        const int c01 = mb.vertex(point(fr, plane, us[i], vs[j + 1]));
        if (k >= 0) {
          mb.triangle(c00, c10, c11, k, reverse);
          mb.triangle(c00, c11, c01, k, reverse);
          continue;
        }
        if (groove_id[fi] < 0) {
          groove_id[fi] = static_cast<int>(m.surfaces.size());
          m.surfaces.push_back({"groove_" + face_word(face), Body::housing, Electrode::ground, 0});
        }
        const double um = 0.5 * (us[i] + us[i + 1]), vm = 0.5 * (vs[j] + vs[j + 1]);
        std::vector<int> ring{c00};
        if (cell(i, j - 1) == -1) ring.push_back(mb.vertex(point(fr, floor, um, vs[j])));
        ring.push_back(c10);
        if (cell(i + 1, j) == -1) ring.push_back(mb.vertex(point(fr, floor, us[i + 1], vm)));
        ring.push_back(c11);
        if (cell(i, j + 1) == -1) ring.push_back(mb.vertex(point(fr, floor, um, vs[j + 1])));
        ring.push_back(c01);
        if (cell(i - 1, j) == -1) ring.push_back(mb.vertex(point(fr, floor, us[i], vm)));
        const int o = mb.vertex(point(fr, floor, um, vm));
        for (std::size_t r = 0; r < ring.size(); ++r)
          mb.triangle(ring[r], ring[(r + 1) % ring.size()], o, groove_id[fi], reverse);
      }
  }

  // Test-mass faces, normals outward (+sign * e_axis).
  for (int fi = 0; fi < 6; ++fi) {
    const FaceFrame fr = frame(static_cast<Face>(fi));
    const auto& us = tb[fr.u];
    const auto& vs = tb[fr.v];
    const bool reverse = fr.uv_handedness != fr.sign;
    const double plane = fr.sign * T;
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

  // Sources behind their ports.
  for (const auto& s : c.sources) {
    const GrsPort* port = nullptr;
    for (const auto& p : c.ports)
      if (p.name == s.port) port = &p;
    if (!port) throw InputError("source '" + s.name + "' names an unknown port '" + s.port + "'");
    if (!(s.standoff_m >= 0) || !std::isfinite(s.standoff_m))
      throw InputError("source '" + s.name + "' standoff_mm must be >= 0");
    const FaceFrame fr = frame(port->rect.face);
    Source src;
    src.name = s.name;
    src.position_m = point(fr, fr.sign * (H[fr.axis] + s.standoff_m), port->rect.center_u_m, port->rect.center_v_m);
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
    m.sources.push_back(src);
  }
  return m;
}

}  // namespace photocharge
