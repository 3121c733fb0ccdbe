// The gap's closed boundary (caps on the housing's openings), the conductors, the tetrahedra's
// quality and the P1/P2 node numbering.
#include <algorithm>
#include <cmath>
#include <map>
#include <string>

#include "photocharge/common/error.hpp"
#include "photocharge/electrostatics/field.hpp"

namespace photocharge::electrostatics {

namespace {

using Edge = std::pair<int, int>;

/// Directed boundary edges of the given triangles: edges (a, b) whose reverse (b, a) does not
/// occur, and the count of undirected edges used more than twice (non-manifold).
std::map<Edge, int> open_edges(const SensorModel& m, Body body, int& nonmanifold) {
  std::map<Edge, int> directed;
  std::map<Edge, int> undirected;
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    if (m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body != body) continue;
    const auto& tri = m.triangles[t];
    for (int k = 0; k < 3; ++k) {
      const int a = tri[static_cast<std::size_t>(k)], b = tri[static_cast<std::size_t>((k + 1) % 3)];
      ++directed[{a, b}];
      ++undirected[{std::min(a, b), std::max(a, b)}];
    }
  }
  nonmanifold = 0;
  for (const auto& [e, n] : undirected)
    if (n > 2) ++nonmanifold;
  std::map<Edge, int> open;
  for (const auto& [e, n] : directed)
    if (!directed.count({e.second, e.first})) open[e] = n;
  return open;
}

/// Volume enclosed by triangles with outward winding (divergence theorem).
double enclosed_volume(const std::vector<Eigen::Vector3d>& p, const std::vector<std::array<int, 3>>& tris) {
  double v = 0;
  for (const auto& t : tris) v += p[static_cast<std::size_t>(t[0])].dot(p[static_cast<std::size_t>(t[1])].cross(p[static_cast<std::size_t>(t[2])]));
  return v / 6.0;
}

}  // namespace

GapBoundary gap_boundary_welded(const SensorModel& model, double min_gap_m);

std::vector<Conductor> field_conductors(const SensorModel& model) {
  std::vector<Conductor> c;
  Conductor tm{"test_mass", "test_mass", {}};
  for (std::size_t s = 0; s < model.surfaces.size(); ++s)
    if (model.surfaces[s].body == Body::test_mass) tm.surfaces.push_back(static_cast<int>(s));
  c.push_back(tm);
  for (std::size_t s = 0; s < model.surfaces.size(); ++s) {
    const Surface& sf = model.surfaces[s];
    if (sf.body == Body::housing && sf.electrode != Electrode::ground)
      c.push_back({sf.name, std::string(to_string(sf.electrode)), {static_cast<int>(s)}});
  }
  return c;
}

GapBoundary gap_boundary(const SensorModel& model, double min_gap_m) {
  if (!(min_gap_m > 0) || !std::isfinite(min_gap_m)) throw InputError("min_gap_m must be positive and finite");
  if (model.test_mass_surface_count() == 0) throw InputError("the sensor has no test-mass surface");
  // Coincident vertices welded (a mesh written face by face repeats its edges' vertices), so that
  // closedness and the openings are read from the topology.
  SensorModel welded = model;
  {
    std::map<std::array<double, 3>, int> index;
    std::vector<int> remap(model.vertices_m.size());
    welded.vertices_m.clear();
    for (std::size_t i = 0; i < model.vertices_m.size(); ++i) {
      const Eigen::Vector3d& p = model.vertices_m[i];
      const auto [it, fresh] = index.try_emplace({p.x(), p.y(), p.z()}, static_cast<int>(welded.vertices_m.size()));
      if (fresh) welded.vertices_m.push_back(p);
      remap[i] = it->second;
    }
    for (auto& t : welded.triangles)
      for (int& v : t) v = remap[static_cast<std::size_t>(v)];
  }
  return gap_boundary_welded(welded, min_gap_m);
}

GapBoundary gap_boundary_welded(const SensorModel& model, double min_gap_m) {
  GapBoundary g;
  g.surface_count = static_cast<int>(model.surfaces.size());
  g.points_m = model.vertices_m;
  g.triangles = model.triangles;
  g.marker = model.triangle_surface;

  int nm = 0;
  if (!open_edges(model, Body::test_mass, nm).empty() || nm > 0)
    throw InputError("the TM's mesh is not closed (open or non-manifold edges): the field needs a closed TM");
  std::map<Edge, int> open = open_edges(model, Body::housing, nm);
  if (nm > 0) throw InputError("the housing's mesh has " + std::to_string(nm) + " non-manifold edges: the field needs a manifold housing");

  // Chain the housing's open edges into loops and close each with a fan from its centroid. A
  // housing edge (a, b) with no (b, a) is the rim of an opening; the cap traverses it as (b, a),
  // so the caps share the housing's orientation (normals into the cavity).
  std::map<int, int> next;
  for (const auto& [e, n] : open) {
    if (n > 1 || next.count(e.first)) throw InputError("the housing's openings touch each other at a vertex: they cannot be capped");
    next[e.first] = e.second;
  }
  while (!next.empty()) {
    std::vector<int> loop;
    int v = next.begin()->first;
    while (next.count(v)) {
      loop.push_back(v);
      const int w = next[v];
      next.erase(v);
      v = w;
    }
    if (v != loop.front()) throw InputError("an opening of the housing is not a closed loop of edges");
    Eigen::Vector3d c = Eigen::Vector3d::Zero(), normal = Eigen::Vector3d::Zero();
    for (int i : loop) c += model.vertices_m[static_cast<std::size_t>(i)];
    c /= static_cast<double>(loop.size());
    double size = 0;
    for (std::size_t k = 0; k < loop.size(); ++k) {
      const Eigen::Vector3d& a = model.vertices_m[static_cast<std::size_t>(loop[k])];
      const Eigen::Vector3d& b = model.vertices_m[static_cast<std::size_t>(loop[(k + 1) % loop.size()])];
      normal += (b - c).cross(a - c);  // the cap's winding (b, a, c)
      size = std::max(size, (a - c).norm());
    }
    const double area = 0.5 * normal.norm();
    if (!(area > 0)) throw InputError("an opening of the housing has no area");
    normal.normalize();
    for (int i : loop)
      if (std::abs((model.vertices_m[static_cast<std::size_t>(i)] - c).dot(normal)) > 1e-6 * size)
        throw InputError("opening " + std::to_string(g.cap_count + 1) + " of the housing is not planar: close it in the mesh");
    const int ci = static_cast<int>(g.points_m.size());
    g.points_m.push_back(c);
    const int marker = g.surface_count + g.cap_count;
    for (std::size_t k = 0; k < loop.size(); ++k) {
      const int a = loop[k], b = loop[(k + 1) % loop.size()];
      const Eigen::Vector3d n = (model.vertices_m[static_cast<std::size_t>(b)] - c).cross(model.vertices_m[static_cast<std::size_t>(a)] - c);
      if (!(n.dot(normal) > 0))
        throw InputError("opening " + std::to_string(g.cap_count + 1) + " of the housing is not star-shaped from its centre: close it in the mesh");
      g.triangles.push_back({b, a, ci});
      g.marker.push_back(marker);
    }
    g.cap_area_m2 += area;
    ++g.cap_count;
  }

  // Rims: points whose triangles belong to more than one potential group (a conductor, or the
  // 0 V reference of ground surfaces and caps).
  {
    const std::vector<Conductor> cond = field_conductors(model);
    std::vector<int> group(static_cast<std::size_t>(g.surface_count), -1);
    for (std::size_t c = 0; c < cond.size(); ++c)
      for (int sf : cond[c].surfaces) group[static_cast<std::size_t>(sf)] = static_cast<int>(c);
    std::vector<int> first(g.points_m.size(), -2);
    g.rim.assign(g.points_m.size(), 0);
    for (std::size_t t = 0; t < g.triangles.size(); ++t) {
      const int mk = g.marker[t];
      const int grp = mk < g.surface_count ? group[static_cast<std::size_t>(mk)] : -1;
      for (int v : g.triangles[t]) {
        int& f = first[static_cast<std::size_t>(v)];
        if (f == -2) f = grp;
        else if (f != grp) g.rim[static_cast<std::size_t>(v)] = 1;
      }
    }
  }

  // Volumes: the housing + caps wind into the cavity (inward), the TM outward.
  std::vector<std::array<int, 3>> tm, housing;
  for (std::size_t t = 0; t < g.triangles.size(); ++t) {
    const int mk = g.marker[t];
    const bool is_tm = mk < g.surface_count && model.surfaces[static_cast<std::size_t>(mk)].body == Body::test_mass;
    (is_tm ? tm : housing).push_back(g.triangles[t]);
  }
  const double v_tm = enclosed_volume(g.points_m, tm);
  const double v_housing = -enclosed_volume(g.points_m, housing);
  if (!(v_tm > 0)) throw InputError("the TM's mesh encloses no volume with outward normals");
  if (!(v_housing > v_tm)) throw InputError("the housing (with its openings capped) does not enclose the TM with normals into the cavity");
  g.gap_volume_m3 = v_housing - v_tm;

  // A point inside the TM and one in the gap: step from the largest TM triangle's centroid along
  // its normal, inside by a tenth of its inradius (or of the gap), outside by a quarter gap; the
  // inside point is checked by the TM's winding number.
  std::size_t best = 0;
  double best_area = -1;
  for (std::size_t t = 0; t < model.triangles.size(); ++t)
    if (model.surfaces[static_cast<std::size_t>(model.triangle_surface[t])].body == Body::test_mass && model.triangle_area_m2(t) > best_area) {
      best_area = model.triangle_area_m2(t);
      best = t;
    }
  const auto& bt = model.triangles[best];
  const Eigen::Vector3d& a = model.vertices_m[static_cast<std::size_t>(bt[0])];
  const Eigen::Vector3d& b = model.vertices_m[static_cast<std::size_t>(bt[1])];
  const Eigen::Vector3d& cc = model.vertices_m[static_cast<std::size_t>(bt[2])];
  const double perimeter = (b - a).norm() + (cc - b).norm() + (a - cc).norm();
  const double inradius = 2 * best_area / perimeter;
  const Eigen::Vector3d centroid = model.triangle_centroid(best), n = model.triangle_normal(best);
  g.tm_inside_m = centroid - n * std::min(0.1 * inradius, 0.25 * min_gap_m);
  g.vacuum_point_m = centroid + n * std::min(0.1 * inradius, 0.25 * min_gap_m);
  double w = 0;
  for (const auto& t : tm)
    w += signed_solid_angle_sr(g.tm_inside_m, g.points_m[static_cast<std::size_t>(t[0])], g.points_m[static_cast<std::size_t>(t[1])],
                               g.points_m[static_cast<std::size_t>(t[2])]);
  if (std::abs(w / (4 * 3.141592653589793) - 1) > 1e-3) throw InputError("no point inside the TM was found: its mesh self-intersects");
  return g;
}

TetMesh refine_uniformly(const TetMesh& mesh) {
  TetMesh r;
  r.vertices_m = mesh.vertices_m;
  std::map<Edge, int> mid;
  auto midpoint = [&](int i, int j) {
    const Edge key{std::min(i, j), std::max(i, j)};
    auto it = mid.find(key);
    if (it == mid.end()) {
      it = mid.emplace(key, static_cast<int>(r.vertices_m.size())).first;
      r.vertices_m.push_back(0.5 * (mesh.vertices_m[static_cast<std::size_t>(i)] + mesh.vertices_m[static_cast<std::size_t>(j)]));
    }
    return it->second;
  };
  auto add = [&](std::array<int, 4> t) {
    const auto& p = r.vertices_m;
    const double det = (p[static_cast<std::size_t>(t[1])] - p[static_cast<std::size_t>(t[0])])
                           .dot((p[static_cast<std::size_t>(t[2])] - p[static_cast<std::size_t>(t[0])]).cross(p[static_cast<std::size_t>(t[3])] - p[static_cast<std::size_t>(t[0])]));
    if (det < 0) std::swap(t[1], t[2]);
    r.tets.push_back(t);
  };
  r.tets.reserve(8 * mesh.tets.size());
  for (const auto& t : mesh.tets) {
    const int v0 = t[0], v1 = t[1], v2 = t[2], v3 = t[3];
    const int m01 = midpoint(v0, v1), m02 = midpoint(v0, v2), m03 = midpoint(v0, v3);
    const int m12 = midpoint(v1, v2), m13 = midpoint(v1, v3), m23 = midpoint(v2, v3);
    add({v0, m01, m02, m03});
    add({m01, v1, m12, m13});
    add({m02, m12, v2, m23});
    add({m03, m13, m23, v3});
    // The octahedron: a diagonal (p, q) and the cycle of the other four around it.
    const std::array<std::array<int, 6>, 3> cuts{{{m01, m23, m02, m03, m13, m12}, {m02, m13, m01, m03, m23, m12}, {m03, m12, m01, m02, m23, m13}}};
    std::size_t best = 0;
    double best_len = 1e300;
    for (std::size_t c = 0; c < 3; ++c) {
      const double len = (r.vertices_m[static_cast<std::size_t>(cuts[c][0])] - r.vertices_m[static_cast<std::size_t>(cuts[c][1])]).squaredNorm();
      if (len < best_len) {
        best_len = len;
        best = c;
      }
    }
    const auto& c = cuts[best];
    for (int k = 0; k < 4; ++k) add({c[0], c[1], c[static_cast<std::size_t>(2 + k)], c[static_cast<std::size_t>(2 + (k + 1) % 4)]});
  }
  for (std::size_t f = 0; f < mesh.faces.size(); ++f) {
    const int a = mesh.faces[f][0], b = mesh.faces[f][1], c = mesh.faces[f][2];
    const int ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
    for (const auto& nf : {std::array<int, 3>{a, ab, ca}, std::array<int, 3>{ab, b, bc}, std::array<int, 3>{ca, bc, c}, std::array<int, 3>{ab, bc, ca}}) {
      r.faces.push_back(nf);
      r.face_marker.push_back(mesh.face_marker[f]);
    }
  }
  return r;
}

double tet_quality(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, const Eigen::Vector3d& d) {
  const double v = std::abs((b - a).dot((c - a).cross(d - a))) / 6.0;
  const double l2 = ((b - a).squaredNorm() + (c - a).squaredNorm() + (d - a).squaredNorm() + (c - b).squaredNorm() + (d - b).squaredNorm() +
                     (d - c).squaredNorm()) /
                    6.0;
  return 6 * std::sqrt(2.0) * v / std::pow(l2, 1.5);
}

FieldSpace field_space(const TetMesh& mesh, int order, int surface_count) {
  if (order != 1 && order != 2) throw InputError("order must be 1 or 2");
  FieldSpace s;
  s.order = order;
  s.nodes_m = mesh.vertices_m;
  s.faces = mesh.faces;
  s.face_marker = mesh.face_marker;
  s.surface_count = surface_count;
  s.cells.resize(mesh.tets.size());
  std::map<Edge, int> mid;
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    auto& cell = s.cells[t];
    cell.fill(-1);
    for (int k = 0; k < 4; ++k) cell[static_cast<std::size_t>(k)] = mesh.tets[t][static_cast<std::size_t>(k)];
    if (order == 1) continue;
    for (int e = 0; e < 6; ++e) {
      const int i = cell[static_cast<std::size_t>(kTetEdges[e][0])], j = cell[static_cast<std::size_t>(kTetEdges[e][1])];
      const Edge key{std::min(i, j), std::max(i, j)};
      auto it = mid.find(key);
      if (it == mid.end()) {
        it = mid.emplace(key, static_cast<int>(s.nodes_m.size())).first;
        s.nodes_m.push_back(0.5 * (s.nodes_m[static_cast<std::size_t>(i)] + s.nodes_m[static_cast<std::size_t>(j)]));
      }
      cell[static_cast<std::size_t>(4 + e)] = it->second;
    }
  }
  if (order == 2) {
    s.face_mid.resize(s.faces.size());
    for (std::size_t f = 0; f < s.faces.size(); ++f)
      for (int e = 0; e < 3; ++e) {
        const int i = s.faces[f][static_cast<std::size_t>(e)], j = s.faces[f][static_cast<std::size_t>((e + 1) % 3)];
        const auto it = mid.find({std::min(i, j), std::max(i, j)});
        if (it == mid.end()) throw InputError("a boundary face of the mesh is not a face of its tetrahedra");
        s.face_mid[f][static_cast<std::size_t>(e)] = it->second;
      }
  }
  return s;
}

}  // namespace photocharge::electrostatics
