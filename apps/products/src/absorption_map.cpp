#include "photocharge/products/absorption_map.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <sstream>

#include "photocharge/raytrace/embree_scene.hpp"

#include "photocharge/common/units.hpp"

namespace photocharge::products {

namespace {
/// Viridis through 9 control points (perceptually uniform), t in [0, 1].
std::array<int, 3> viridis(double t) {
  static const double c[9][3] = {{68, 1, 84},    {71, 44, 122},  {59, 81, 139},  {44, 113, 142}, {33, 144, 141},
                                 {39, 173, 129}, {92, 200, 99},  {170, 220, 50}, {253, 231, 37}};
  t = std::clamp(t, 0.0, 1.0) * 8;
  const int i = std::min(7, static_cast<int>(t));
  const double f = t - i;
  return {static_cast<int>(std::lround(c[i][0] + f * (c[i + 1][0] - c[i][0]))), static_cast<int>(std::lround(c[i][1] + f * (c[i + 1][1] - c[i][1]))),
          static_cast<int>(std::lround(c[i][2] + f * (c[i + 1][2] - c[i][2])))};
}

}  // namespace

std::string absorption_map_ply(const SensorModel& m, const raytrace::TraceResult& r) {
  const std::size_t nt = m.triangles.size(), nsrc = r.triangle_absorbed.size();
  std::vector<double> total(nt, 0), area(nt);
  double dmax = 0;
  for (std::size_t t = 0; t < nt; ++t) {
    area[t] = m.triangle_area_m2(t);
    for (std::size_t s = 0; s < nsrc; ++s) total[t] += r.triangle_absorbed[s][t];
    if (area[t] > 0) dmax = std::max(dmax, total[t] / area[t]);
  }
  std::ostringstream o;
  o << "ply\nformat ascii 1.0\ncomment photocharge absorption map: coordinates in mm; face densities in W/m^2 per W emitted\n"
    << "comment face colour: viridis of log10(total density / max) over 4 decades; surface_name: the face's surface\n";
  for (std::size_t s = 0; s < m.surfaces.size(); ++s) o << "comment surface " << s << " = " << m.surfaces[s].name << "\n";
  o << "element vertex " << m.vertices_m.size() << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "element face " << nt << "\nproperty list uchar int vertex_indices\nproperty int surface\nproperty list uchar uchar surface_name\n"
    << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    << "property float density_total_W_per_m2_per_W\n";
  for (const auto& s : r.table.sources) o << "property float density_" << s.name << "_W_per_m2_per_W\n";
  o << "end_header\n";
  o.precision(7);
  for (const auto& p : m.vertices_m) o << p.x() / units::mm << " " << p.y() / units::mm << " " << p.z() / units::mm << "\n";
  for (std::size_t t = 0; t < nt; ++t) {
    const auto& tri = m.triangles[t];
    const std::string& name = m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].name;
    const double d = area[t] > 0 ? total[t] / area[t] : 0;
    const auto c = viridis((d > 0 && dmax > 0) ? 1.0 + std::log10(d / dmax) / 4.0 : 0.0);
    o << "3 " << tri[0] << " " << tri[1] << " " << tri[2] << " " << m.triangle_surface[t] << " " << std::min<std::size_t>(name.size(), 255);
    for (std::size_t i = 0; i < std::min<std::size_t>(name.size(), 255); ++i) o << " " << static_cast<int>(static_cast<unsigned char>(name[i]));
    o << " " << c[0] << " " << c[1] << " " << c[2] << " " << d;
    for (std::size_t s = 0; s < nsrc; ++s) o << " " << (area[t] > 0 ? r.triangle_absorbed[s][t] / area[t] : 0);
    o << "\n";
  }
  return o.str();
}

namespace {

int dominant_axis(const Eigen::Vector3d& n) {
  int a = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(n[i]) > std::abs(n[a])) a = i;
  return a;
}

/// A cube net's panel for the face on `axis` at side `sign` of a box [lo, hi]: the -z face in the
/// middle (x right, y up), +-x to its left and right, +-y above and below, +z beyond +x; the
/// coordinates run on across every fold.
MapPanel net_panel(int axis, int sign, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, const std::string& sheet, const std::string& what) {
  MapPanel p;
  p.sheet = sheet;
  const char* ax = "xyz";
  p.name = std::string(sign > 0 ? "+" : "-") + ax[axis] + " " + what;
  const Eigen::Vector3d X = Eigen::Vector3d::UnitX(), Y = Eigen::Vector3d::UnitY(), Z = Eigen::Vector3d::UnitZ();
  const double zl = lo.z(), zh = hi.z();
  if (axis == 2 && sign < 0) {
    p.U = X, p.V = Y;
  } else if (axis == 0 && sign > 0) {
    p.U = Z, p.ou_m = hi.x() - zl, p.V = Y;
  } else if (axis == 0) {
    p.U = -Z, p.ou_m = lo.x() + zl, p.V = Y;
  } else if (axis == 1 && sign > 0) {
    p.U = X, p.V = Z, p.ov_m = hi.y() - zl;
  } else if (axis == 1) {
    p.U = X, p.V = -Z, p.ov_m = lo.y() + zl;
  } else {
    p.U = -X, p.ou_m = 2 * hi.x() + zh - zl, p.V = Y;
  }
  return p;
}

}  // namespace

MapLayout::MapLayout(const SensorModel& m, double cell_m) : cell_m_(cell_m) {
  const std::size_t nt = m.triangles.size();
  tri_panel_.assign(nt, -1);
  std::vector<double> area(nt);
  std::vector<Eigen::Vector3d> normal(nt), centroid(nt);
  double aligned[2] = {0, 0}, total[2] = {0, 0};
  Eigen::Vector3d tlo = Eigen::Vector3d::Constant(1e300), thi = -tlo, hlo = tlo, hhi = -tlo;
  auto body = [&](std::size_t t) { return m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body == Body::test_mass ? 1 : 0; };
  for (std::size_t t = 0; t < nt; ++t) {
    area[t] = m.triangle_area_m2(t);
    normal[t] = m.triangle_normal(t);
    centroid[t] = m.triangle_centroid(t);
    const int b = body(t);
    total[b] += area[t];
    if (normal[t].cwiseAbs().maxCoeff() > 0.999) aligned[b] += area[t];
    for (int v : m.triangles[t]) {
      (b ? tlo : hlo) = (b ? tlo : hlo).cwiseMin(m.vertices_m[static_cast<std::size_t>(v)]);
      (b ? thi : hhi) = (b ? thi : hhi).cwiseMax(m.vertices_m[static_cast<std::size_t>(v)]);
    }
  }
  const bool has_tm = total[1] > 0;
  box_ = total[0] > 0 && aligned[0] >= 0.8 * total[0] && (!has_tm || aligned[1] >= 0.8 * total[1]);
  if (box_) {
    // The housing's inner walls: per side, the area-weighted median plane of its axis-aligned
    // triangles beyond the TM (the bounding box without a TM).
    Eigen::Vector3d wlo = hlo, whi = hhi;
    if (has_tm) {
      for (int a = 0; a < 3; ++a)
        for (int sgn : {-1, 1}) {
          std::vector<std::pair<double, double>> c;  // (coordinate, area)
          double sum = 0;
          for (std::size_t t = 0; t < nt; ++t)
            if (!body(t) && std::abs(normal[t][a]) > 0.999 && (sgn > 0 ? centroid[t][a] > thi[a] : centroid[t][a] < tlo[a])) {
              c.push_back({centroid[t][a], area[t]});
              sum += area[t];
            }
          if (c.empty()) continue;
          std::sort(c.begin(), c.end());
          double acc = 0;
          for (const auto& [x, w] : c)
            if ((acc += w) >= 0.5 * sum) {
              (sgn > 0 ? whi : wlo)[a] = x;
              break;
            }
        }
    }
    for (int b = 0; b < (has_tm ? 2 : 1); ++b) {
      const Eigen::Vector3d& lo = b ? tlo : wlo;
      const Eigen::Vector3d& hi = b ? thi : whi;
      const std::size_t first = panels_.size();
      for (int a : {2, 0, 1})
        for (int sgn : {-1, 1}) panels_.push_back(net_panel(a, sgn, lo, hi, b ? "test_mass" : "housing", b ? "TM face" : "wall"));
      for (std::size_t t = 0; t < nt; ++t) {
        if (body(t) != b) continue;
        double best = 1e300;
        for (std::size_t k = first; k < panels_.size(); ++k) {
          const int a = panels_[k].name[1] == 'x' ? 0 : panels_[k].name[1] == 'y' ? 1 : 2;
          const double plane = panels_[k].name[0] == '+' ? hi[a] : lo[a];
          const double d = std::abs(centroid[t][a] - plane);
          if (d < best) best = d, tri_panel_[t] = static_cast<int>(k);
        }
      }
    }
  } else {
    // One panel per surface, in the plane of its area-weighted normal, side by side.
    double cursor = 0;
    for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
      Eigen::Vector3d n = Eigen::Vector3d::Zero();
      for (std::size_t t = 0; t < nt; ++t)
        if (static_cast<std::size_t>(m.triangle_surface[t]) == s) n += area[t] * normal[t];
      if (n.norm() < 1e-12) n = Eigen::Vector3d::UnitZ();
      n.normalize();
      MapPanel p;
      p.name = m.surfaces[s].name;
      p.sheet = "surfaces";
      Eigen::Vector3d helper = Eigen::Vector3d::Zero();
      helper[(dominant_axis(n) + 1) % 3] = 1;
      p.U = n.cross(helper).normalized();
      p.V = n.cross(p.U);
      double umin = 1e300, umax = -1e300, vmin = 1e300;
      for (std::size_t t = 0; t < nt; ++t)
        if (static_cast<std::size_t>(m.triangle_surface[t]) == s) {
          tri_panel_[t] = static_cast<int>(panels_.size());
          for (int v : m.triangles[t]) {
            const auto& x = m.vertices_m[static_cast<std::size_t>(v)];
            umin = std::min(umin, x.dot(p.U));
            umax = std::max(umax, x.dot(p.U));
            vmin = std::min(vmin, x.dot(p.V));
          }
        }
      if (umin > umax) continue;
      p.ou_m = cursor - umin;
      p.ov_m = -vmin;
      cursor += umax - umin + 5e-3;
      panels_.push_back(p);
    }
  }
  // Each panel's cell grid covers its triangles' layout coordinates.
  for (std::size_t k = 0; k < panels_.size(); ++k) {
    double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
    for (std::size_t t = 0; t < nt; ++t) {
      if (tri_panel_[t] != static_cast<int>(k)) continue;
      for (int v : m.triangles[t]) {
        const Eigen::Vector2d uv = layout_uv(t, m.vertices_m[static_cast<std::size_t>(v)]);
        umin = std::min(umin, uv.x()), umax = std::max(umax, uv.x()), vmin = std::min(vmin, uv.y()), vmax = std::max(vmax, uv.y());
      }
    }
    MapPanel& p = panels_[k];
    if (umin > umax) continue;  // no triangles
    p.u0_m = std::floor(umin / cell_m_) * cell_m_;
    p.v0_m = std::floor(vmin / cell_m_) * cell_m_;
    p.nu = std::max(1, static_cast<int>(std::ceil((umax - p.u0_m) / cell_m_ - 1e-9)));
    p.nv = std::max(1, static_cast<int>(std::ceil((vmax - p.v0_m) / cell_m_ - 1e-9)));
    p.first_cell = cells_;
    cells_ += static_cast<std::size_t>(p.nu) * static_cast<std::size_t>(p.nv);
  }
}

Eigen::Vector2d MapLayout::layout_uv(std::size_t t, const Eigen::Vector3d& x) const {
  const MapPanel& p = panels_[static_cast<std::size_t>(tri_panel_[t])];
  return {p.ou_m + x.dot(p.U), p.ov_m + x.dot(p.V)};
}

long MapLayout::cell(std::size_t t, const Eigen::Vector3d& x) const {
  const int k = tri_panel_[t];
  if (k < 0) return -1;
  const MapPanel& p = panels_[static_cast<std::size_t>(k)];
  if (p.nu == 0) return -1;
  const Eigen::Vector2d uv = layout_uv(t, x);
  const long iu = std::clamp(static_cast<long>(std::floor((uv.x() - p.u0_m) / cell_m_)), 0L, static_cast<long>(p.nu) - 1);
  const long iv = std::clamp(static_cast<long>(std::floor((uv.y() - p.v0_m) / cell_m_)), 0L, static_cast<long>(p.nv) - 1);
  return static_cast<long>(p.first_cell) + iu * p.nv + iv;
}

MapData illumination_map(const SensorModel& m, const MapLayout& L, const raytrace::TraceResult& r) {
  using nlohmann::json;
  const double mm = units::mm, h = L.cell_m(), cell_area = h * h;
  const std::size_t nt = m.triangles.size(), nc = L.cell_count(), ns = r.cell_absorbed.size();
  MapData d;
  d.density.assign(ns + 1, std::vector<double>(nc, 0));
  d.stderr_.assign(ns + 1, std::vector<double>(nc, 0));
  for (std::size_t s = 0; s < ns; ++s)
    for (std::size_t k = 0; k < nc; ++k) {
      d.density[s][k] = r.cell_absorbed[s][k] / cell_area;
      d.stderr_[s][k] = r.cell_stderr[s][k] / cell_area;
      d.density[ns][k] += d.density[s][k];
      d.stderr_[ns][k] += d.stderr_[s][k] * d.stderr_[s][k];  // independent sources: variances add
    }
  for (auto& v : d.stderr_[ns]) v = std::sqrt(v);
  json& j = d.meta;
  j["format"] = "photocharge.map/1";
  j["cell_mm"] = h / mm;
  j["layout"] = L.box_like() ? "cube_net" : "per_surface";
  j["density_unit"] = "W/m^2 per W emitted (each source; the last row sums the sources at equal emitted power)";
  j["rows"] = json::array();
  for (const auto& s : r.table.sources) j["rows"].push_back(s.name);
  j["rows"].push_back("total");
  j["panels"] = json::array();
  for (const auto& p : L.panels())
    j["panels"].push_back({{"name", p.name}, {"sheet", p.sheet}, {"u0_mm", p.u0_m / mm}, {"v0_mm", p.v0_m / mm}, {"nu", p.nu}, {"nv", p.nv},
                           {"first_cell", p.first_cell}, {"U", {p.U.x(), p.U.y(), p.U.z()}}, {"V", {p.V.x(), p.V.y(), p.V.z()}},
                           {"ou_mm", p.ou_m / mm}, {"ov_mm", p.ov_m / mm}});
  // Outlines: triangle edges between different surfaces (or panels), per surface and panel.
  std::map<std::pair<int, int>, std::vector<std::size_t>> edges;
  for (std::size_t t = 0; t < nt; ++t)
    for (int e = 0; e < 3; ++e) {
      const int a = m.triangles[t][e], b = m.triangles[t][(e + 1) % 3];
      edges[{std::min(a, b), std::max(a, b)}].push_back(t);
    }
  std::map<std::pair<int, int>, json> segs;  // (surface, panel) -> segments
  for (const auto& [key, tris] : edges)
    for (std::size_t t : tris) {
      if (L.panel_of(t) < 0) continue;
      bool interior = false;
      for (std::size_t o : tris)
        interior |= o != t && m.triangle_surface[o] == m.triangle_surface[t] && L.panel_of(o) == L.panel_of(t);
      if (interior) continue;
      const Eigen::Vector2d a = L.layout_uv(t, m.vertices_m[static_cast<std::size_t>(key.first)]) / mm;
      const Eigen::Vector2d b = L.layout_uv(t, m.vertices_m[static_cast<std::size_t>(key.second)]) / mm;
      if ((a - b).norm() < 1e-6) continue;  // an edge seen end-on (a wall perpendicular to the panel)
      segs[{m.triangle_surface[t], L.panel_of(t)}].push_back({a.x(), a.y(), b.x(), b.y()});
    }
  j["outlines"] = json::array();
  for (auto& [key, sg] : segs)
    j["outlines"].push_back({{"surface", m.surfaces[static_cast<std::size_t>(key.first)].name}, {"panel", key.second}, {"segments", sg}});
  // Labels: each surface at its projected centroid on each panel it fills (not the thin groove rings).
  std::map<std::pair<int, int>, std::array<double, 7>> acc;  // area, sum u, sum v, umin, umax, vmin, vmax
  for (std::size_t t = 0; t < nt; ++t) {
    if (L.panel_of(t) < 0) continue;
    Eigen::Vector2d q[3];
    for (int i = 0; i < 3; ++i) q[i] = L.layout_uv(t, m.vertices_m[static_cast<std::size_t>(m.triangles[t][i])]) / mm;
    const double a = 0.5 * std::abs((q[1] - q[0]).x() * (q[2] - q[0]).y() - (q[1] - q[0]).y() * (q[2] - q[0]).x());
    const Eigen::Vector2d c = (q[0] + q[1] + q[2]) / 3;
    auto& x = acc.try_emplace({m.triangle_surface[t], L.panel_of(t)}, std::array<double, 7>{0, 0, 0, 1e300, -1e300, 1e300, -1e300}).first->second;
    x[0] += a, x[1] += a * c.x(), x[2] += a * c.y();
    for (const auto& p : q) x[3] = std::min(x[3], p.x()), x[4] = std::max(x[4], p.x()), x[5] = std::min(x[5], p.y()), x[6] = std::max(x[6], p.y());
  }
  j["labels"] = json::array();
  for (const auto& [key, x] : acc) {
    const double box = (x[4] - x[3]) * (x[6] - x[5]);
    if (x[0] < 1.0 || x[0] < 0.25 * box) continue;  // < 1 mm^2 or a thin ring
    const Surface& s = m.surfaces[static_cast<std::size_t>(key.first)];
    j["labels"].push_back({{"surface", s.name}, {"electrode", s.body == Body::test_mass ? "" : std::string(to_string(s.electrode))},
                           {"panel", key.second}, {"u_mm", x[1] / x[0]}, {"v_mm", x[2] / x[0]}, {"area_mm2", x[0]}});
  }
  // First-hit spots: where each source's axis meets the geometry.
  const raytrace::EmbreeScene scene(m.vertices_m, m.triangles);
  j["spots"] = json::array();
  for (const auto& src : m.sources) {
    raytrace::EmbreeScene::Hit hit;
    if (!scene.intersect(src.position_m, src.direction, hit) || L.panel_of(static_cast<std::size_t>(hit.triangle)) < 0) {
      j["spots"].push_back({{"source", src.name}, {"panel", nullptr}});
      continue;
    }
    const std::size_t t = static_cast<std::size_t>(hit.triangle);
    // Embree's distance is single precision: the exact point on the hit triangle's plane.
    const Eigen::Vector3d n = m.triangle_normal(t), v0 = m.vertices_m[static_cast<std::size_t>(m.triangles[t][0])];
    const double dn = src.direction.dot(n);
    const double tx = std::abs(dn) > 1e-12 ? (v0 - src.position_m).dot(n) / dn : hit.t;
    const Eigen::Vector3d x = src.position_m + tx * src.direction;
    const Eigen::Vector2d uv = L.layout_uv(t, x) / mm;
    j["spots"].push_back({{"source", src.name}, {"panel", L.panel_of(t)},
                          {"surface", m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].name},
                          {"u_mm", uv.x()}, {"v_mm", uv.y()}, {"point_mm", {x.x() / mm, x.y() / mm, x.z() / mm}}});
  }
  // The map's integral against the trace's totals: every absorbed photon lands in a cell.
  j["totals"] = json::array();
  for (std::size_t s = 0; s < ns; ++s) {
    double integral = 0;
    for (double v : r.cell_absorbed[s]) integral += v;
    const auto& src = r.table.sources[s];
    j["totals"].push_back({{"source", src.name}, {"map_integral", integral}, {"absorbed", src.test_mass_absorbed + src.housing_absorbed}});
  }
  return d;
}

std::string npy_bytes(const std::vector<std::vector<double>>& rows) {
  const std::size_t cols = rows.empty() ? 0 : rows.front().size();
  std::string header = "{'descr': '<f8', 'fortran_order': False, 'shape': (" + std::to_string(rows.size()) + ", " + std::to_string(cols) + "), }";
  const std::size_t total = 10 + header.size() + 1;
  header += std::string((64 - total % 64) % 64, ' ') + "\n";
  std::string out("\x93NUMPY\x01\x00", 8);
  out += static_cast<char>(header.size() & 0xff);
  out += static_cast<char>((header.size() >> 8) & 0xff);
  out += header;
  for (const auto& r : rows) out.append(reinterpret_cast<const char*>(r.data()), r.size() * sizeof(double));
  return out;
}

}  // namespace photocharge::products
