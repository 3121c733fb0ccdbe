// Mesh checks and TM-housing pairing. The only translation unit that includes CGAL.
#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <queue>

#include "photocharge/geometry/analysis.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge {

namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using Vector = K::Vector_3;
using Ray = K::Ray_3;
using Triangle = K::Triangle_3;
using TriIt = std::vector<Triangle>::const_iterator;
using Primitive = CGAL::AABB_triangle_primitive<K, TriIt>;
using Tree = CGAL::AABB_tree<CGAL::AABB_traits<K, Primitive>>;

Point to_point(const Eigen::Vector3d& p) { return {p.x(), p.y(), p.z()}; }

/// Triangle soup of the model with an AABB tree over it.
class SceneTree {
 public:
  explicit SceneTree(const SensorModel& m) {
    tris_.reserve(m.triangles.size());
    for (const auto& t : m.triangles)
      tris_.emplace_back(to_point(m.vertices_m[t[0]]), to_point(m.vertices_m[t[1]]), to_point(m.vertices_m[t[2]]));
    tree_.insert(tris_.begin(), tris_.end());
    tree_.build();
  }

  struct Hit {
    int triangle = -1;
    double distance_m = 0;
  };

  /// First triangle hit by the ray from `origin` along `dir`, skipping triangle `self`.
  Hit shoot(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, int self) const {
    Hit h;
    if (tris_.empty() || dir.squaredNorm() == 0) return h;
    const Point o = to_point(origin);
    const Ray ray(o, Vector(dir.x(), dir.y(), dir.z()));
    const auto begin = tris_.begin();
    auto skip = [&](const TriIt& id) { return static_cast<int>(id - begin) == self; };
    const auto result = tree_.first_intersection(ray, skip);
    if (!result) return h;
    h.triangle = static_cast<int>(result->second - begin);
    if (const Point* p = boost::get<Point>(&result->first)) {
      h.distance_m = std::sqrt(CGAL::to_double(CGAL::squared_distance(o, *p)));
    } else if (const K::Segment_3* s = boost::get<K::Segment_3>(&result->first)) {
      h.distance_m = std::sqrt(std::min(CGAL::to_double(CGAL::squared_distance(o, s->source())),
                                        CGAL::to_double(CGAL::squared_distance(o, s->target()))));
    }
    return h;
  }

  /// Pairs of triangles that intersect other than at a shared vertex or edge (counted on the
  /// worker threads; an integer sum, so the same for any thread count).
  int self_intersections(const SensorModel& m) const {
    return tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, tris_.size(), 256), 0,
        [&](const tbb::blocked_range<std::size_t>& r, int n) {
          std::vector<TriIt> candidates;
          for (std::size_t i = r.begin(); i < r.end(); ++i) n += intersections_of(m, i, candidates);
          return n;
        },
        [](int a, int b) { return a + b; });
  }

 private:
  int intersections_of(const SensorModel& m, std::size_t i, std::vector<TriIt>& candidates) const {
    int count = 0;
    {
      if (tris_[i].is_degenerate()) return 0;
      candidates.clear();
      tree_.all_intersected_primitives(tris_[i], std::back_inserter(candidates));
      for (const TriIt& it : candidates) {
        const std::size_t j = static_cast<std::size_t>(it - tris_.begin());
        if (j <= i || tris_[j].is_degenerate()) continue;
        int shared = 0;
        for (int a : m.triangles[i])
          for (int b : m.triangles[j]) shared += a == b;
        if (shared == 0) {
          ++count;
          continue;
        }
        // Neighbours touch at their shared vertex or edge; they intersect only if a slightly
        // shrunken copy of one still meets the other.
        const Point c = CGAL::centroid(tris_[i]);
        auto shrink = [&](const Point& p) { return p + (c - p) * 1e-6; };
        const Triangle small(shrink(tris_[i][0]), shrink(tris_[i][1]), shrink(tris_[i][2]));
        if (CGAL::do_intersect(small, tris_[j])) ++count;
      }
    }
    return count;
  }

  std::vector<Triangle> tris_;
  Tree tree_;
};

/// f(t) for every t < n on the worker threads; each result lands in its own slot, so what the
/// caller sums from them (in index order) does not depend on the threads. The tree's queries are
/// read-only.
template <class T, class F>
std::vector<T> per_triangle(std::size_t n, F&& f) {
  std::vector<T> out(n);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 256), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t t = r.begin(); t < r.end(); ++t) out[t] = f(t);
  });
  return out;
}

using Edge = std::pair<int, int>;
Edge undirected(int a, int b) { return a < b ? Edge{a, b} : Edge{b, a}; }


/// Housing surfaces face the cavity. A triangle that sees the TM on one side only (the first
/// thing its centroid's ray meets along or against its normal) faces the cavity when that side
/// is its front; a surface with such triangles is judged by them alone (a housing modelled as a
/// thick shell has outer faces that meet the shell itself on both sides, which say nothing).
/// Otherwise: along the normal a ray meets geometry, against it it escapes.
void check_housing_orientation(SensorModel& m, bool fix_orientation, MeshChecks& c) {
  const std::size_t nt = m.triangles.size();
  SceneTree tree(m);
  std::vector<double> in_area(m.surfaces.size(), 0), out_area(m.surfaces.size(), 0);
  std::vector<double> tm_in(m.surfaces.size(), 0), tm_out(m.surfaces.size(), 0);
  // Per housing triangle: bit 0 a hit along the normal, bit 1 against it; bit 2 the hit along
  // it is the TM, bit 3 the hit against it is.
  const auto sides = per_triangle<unsigned char>(nt, [&](std::size_t t) -> unsigned char {
    if (m.surfaces[m.triangle_surface[t]].body != Body::housing) return 0;
    const Eigen::Vector3d n = m.triangle_normal(t), p = m.triangle_centroid(t);
    const int f = tree.shoot(p, n, static_cast<int>(t)).triangle, b = tree.shoot(p, -n, static_cast<int>(t)).triangle;
    auto tm = [&](int k) { return k >= 0 && m.surfaces[m.triangle_surface[static_cast<std::size_t>(k)]].body == Body::test_mass; };
    return static_cast<unsigned char>((f >= 0 ? 1 : 0) | (b >= 0 ? 2 : 0) | (tm(f) ? 4 : 0) | (tm(b) ? 8 : 0));
  });
  for (std::size_t t = 0; t < nt; ++t) {
    const int s = m.triangle_surface[t];
    if (m.surfaces[s].body != Body::housing) continue;
    const bool front = sides[t] & 1, back = sides[t] & 2, tm_front = sides[t] & 4, tm_back = sides[t] & 8;
    const double a = m.triangle_area_m2(t);
    if (front && !back) in_area[s] += a;
    if (back && !front) out_area[s] += a;
    if (tm_front && !tm_back) tm_in[s] += a;
    if (tm_back && !tm_front) tm_out[s] += a;
  }
  for (std::size_t s = 0; s < m.surfaces.size(); ++s)
    if (tm_in[s] + tm_out[s] > 0) {
      in_area[s] = tm_in[s];
      out_area[s] = tm_out[s];
    }
  for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
    if (m.surfaces[s].body != Body::housing || out_area[s] == 0) continue;
    const double total = in_area[s] + out_area[s];
    if (out_area[s] > 0.99 * total && fix_orientation) {
      for (std::size_t t = 0; t < nt; ++t)
        if (m.triangle_surface[t] == static_cast<int>(s)) std::swap(m.triangles[t][1], m.triangles[t][2]);
      c.warnings.push_back("housing surface '" + m.surfaces[s].name + "' faced away from the cavity; flipped");
    } else if (out_area[s] > 0.01 * total) {
      c.housing_faces_cavity = false;
      c.warnings.push_back("housing surface '" + m.surfaces[s].name + "': " +
                           std::to_string(static_cast<int>(std::round(100 * out_area[s] / total))) +
                           " % of its area faces away from the cavity");
    }
  }
}

}  // namespace

MeshChecks check_mesh(SensorModel& m, bool fix_orientation) {
  MeshChecks c;
  const std::size_t nt = m.triangles.size();
  std::map<Edge, int> edge_count;
  for (std::size_t t = 0; t < nt; ++t) {
    const auto& tri = m.triangles[t];
    if (tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] || m.triangle_area_m2(t) < 1e-18)
      ++c.degenerate_triangles;
    for (int k = 0; k < 3; ++k) ++edge_count[undirected(tri[k], tri[(k + 1) % 3])];
  }
  for (const auto& [e, n] : edge_count) c.non_manifold_edges += n > 2;

  // Test mass: closed, consistently oriented, outward.
  std::vector<int> tm;
  for (std::size_t t = 0; t < nt; ++t)
    if (m.surfaces[m.triangle_surface[t]].body == Body::test_mass) tm.push_back(static_cast<int>(t));
  c.test_mass_present = !tm.empty();
  if (c.test_mass_present) {
    std::map<Edge, std::vector<int>> tm_edges;
    for (int t : tm) {
      const auto& tri = m.triangles[t];
      for (int k = 0; k < 3; ++k) tm_edges[undirected(tri[k], tri[(k + 1) % 3])].push_back(t);
    }
    c.test_mass_closed = std::all_of(tm_edges.begin(), tm_edges.end(), [](const auto& kv) { return kv.second.size() == 2; });
    if (!c.test_mass_closed) {
      const auto open = std::count_if(tm_edges.begin(), tm_edges.end(), [](const auto& kv) { return kv.second.size() != 2; });
      c.warnings.push_back("test mass: the mesh is not closed (" + std::to_string(open) +
                           " edges not shared by exactly two TM triangles); its orientation cannot be checked and light may "
                           "enter it");
    }
    if (c.test_mass_closed) {
      // Propagate a consistent winding over each connected component, then make it outward.
      auto has_directed = [&](int t, int a, int b) {
        const auto& tri = m.triangles[t];
        for (int k = 0; k < 3; ++k)
          if (tri[k] == a && tri[(k + 1) % 3] == b) return true;
        return false;
      };
      std::map<int, int> flip;  // triangle -> 0/1
      int flipped = 0;
      for (int seed : tm) {
        if (flip.count(seed)) continue;
        flip[seed] = 0;
        std::queue<int> q;
        q.push(seed);
        std::vector<int> component;
        while (!q.empty()) {
          const int t = q.front();
          q.pop();
          component.push_back(t);
          const auto& tri = m.triangles[t];
          for (int k = 0; k < 3; ++k) {
            int a = tri[k], b = tri[(k + 1) % 3];
            if (flip[t]) std::swap(a, b);
            for (int n : tm_edges[undirected(a, b)]) {
              if (n == t || flip.count(n)) continue;
              // Consistent neighbour traverses the edge as b -> a.
              flip[n] = has_directed(n, b, a) ? 0 : 1;
              q.push(n);
            }
          }
        }
        double volume = 0;
        for (int t : component) {
          auto tri = m.triangles[t];
          if (flip[t]) std::swap(tri[1], tri[2]);
          volume += m.vertices_m[tri[0]].dot(m.vertices_m[tri[1]].cross(m.vertices_m[tri[2]])) / 6.0;
        }
        if (volume < 0)
          for (int t : component) flip[t] ^= 1;
        ++c.test_mass_shells;
      }
      for (const auto& [t, f] : flip) flipped += f;
      c.test_mass_outward = flipped == 0;
      if (flipped > 0 && fix_orientation) {
        for (const auto& [t, f] : flip)
          if (f) std::swap(m.triangles[t][1], m.triangles[t][2]);
        c.warnings.push_back("test mass: " + std::to_string(flipped) + " triangles were inward or inconsistently wound; flipped to outward");
        c.test_mass_outward = true;
      }
    }
  }

  check_housing_orientation(m, fix_orientation, c);
  {
    SceneTree tree(m);
    c.self_intersections = tree.self_intersections(m);
  }
  const auto areas = m.surface_areas_m2();
  for (std::size_t s = 0; s < m.surfaces.size(); ++s)
    if (!(areas[s] > 0)) c.warnings.push_back("surface '" + m.surfaces[s].name + "' has zero area");
  return c;
}

Pairing compute_pairs(const SensorModel& m) {
  Pairing p;
  const std::size_t nt = m.triangles.size();
  p.triangle_pair.assign(nt, -1);
  SceneTree tree(m);
  const std::size_t ns = m.surfaces.size();
  std::vector<double> tm_area(ns, 0), tm_area_gap(ns, 0), housing_area(ns, 0);
  std::vector<int> tri_target(nt, -1);
  const auto hits = per_triangle<SceneTree::Hit>(nt, [&](std::size_t t) { return tree.shoot(m.triangle_centroid(t), m.triangle_normal(t), static_cast<int>(t)); });
  for (std::size_t t = 0; t < nt; ++t) {
    const int s = m.triangle_surface[t];
    const auto& hit = hits[t];
    if (hit.triangle < 0) continue;
    const int hs = m.triangle_surface[hit.triangle];
    const double a = m.triangle_area_m2(t);
    if (m.surfaces[s].body == Body::test_mass && m.surfaces[hs].body == Body::housing) {
      tm_area[hs] += a;
      tm_area_gap[hs] += a * hit.distance_m;
      tri_target[t] = hs;
    } else if (m.surfaces[s].body == Body::housing && m.surfaces[hs].body == Body::test_mass) {
      housing_area[s] += a;
      tri_target[t] = s;
    }
  }
  std::vector<int> pair_of_surface(ns, -1);
  for (std::size_t s = 0; s < ns; ++s) {
    if (m.surfaces[s].body != Body::housing || tm_area[s] <= 0) continue;
    pair_of_surface[s] = static_cast<int>(p.pairs.size());
    PairGeometry g;
    g.housing = m.surfaces[s].name;
    g.tm_area_m2 = tm_area[s];
    g.housing_area_m2 = housing_area[s];
    g.gap_m = tm_area_gap[s] / tm_area[s];
    p.pairs.push_back(g);
    p.pair_surface.push_back(static_cast<int>(s));
    p.capacitance_F += units::epsilon0_F_per_m * g.tm_area_m2 / g.gap_m;
  }
  for (std::size_t t = 0; t < nt; ++t)
    if (tri_target[t] >= 0) p.triangle_pair[t] = pair_of_surface[tri_target[t]];
  // A TM triangle whose corners (moved a quarter of the way to its centroid) face another
  // housing surface than its centroid straddles an outline: its whole area went to one side.
  // Grounded surfaces that no TM centroid faces (grooves) do not count.
  p.straddling_tm_area_m2.assign(p.pairs.size(), 0.0);
  const auto straddling = per_triangle<unsigned char>(nt, [&](std::size_t t) -> unsigned char {
    const int hs = tri_target[t];
    if (hs < 0 || m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body != Body::test_mass) return 0;
    const Eigen::Vector3d c = m.triangle_centroid(t), n = m.triangle_normal(t);
    bool straddles = false;
    for (int k = 0; k < 3 && !straddles; ++k) {
      const Eigen::Vector3d q = 0.75 * m.vertices_m[static_cast<std::size_t>(m.triangles[t][k])] + 0.25 * c;
      const auto hit = tree.shoot(q, n, static_cast<int>(t));
      if (hit.triangle < 0) continue;
      const int other = m.triangle_surface[static_cast<std::size_t>(hit.triangle)];
      const Surface& os = m.surfaces[static_cast<std::size_t>(other)];
      // A grounded surface that faces no TM centroid (a groove) is neutral.
      straddles = other != hs && os.body == Body::housing && (pair_of_surface[static_cast<std::size_t>(other)] >= 0 || os.electrode != Electrode::ground);
    }
    return straddles ? 1 : 0;
  });
  for (std::size_t t = 0; t < nt; ++t)
    if (straddling[t])
      p.straddling_tm_area_m2[static_cast<std::size_t>(pair_of_surface[static_cast<std::size_t>(tri_target[t])])] += m.triangle_area_m2(t);
  return p;
}

std::vector<std::string> pairing_warnings(const Pairing& p) {
  std::vector<std::string> w;
  for (std::size_t k = 0; k < p.pairs.size(); ++k) {
    const double f = p.straddling_tm_area_m2[k] / p.pairs[k].tm_area_m2;
    if (f > 0.02)
      w.push_back("pair '" + p.pairs[k].housing + "': " + std::to_string(static_cast<int>(std::lround(100 * f))) +
                  " % of its TM area lies on triangles that also face a neighbouring electrode (the TM mesh does not follow the "
                  "electrode outlines), so its area and capacitance are uncertain by up to that much");
  }
  return w;
}

TmHousingFit tm_housing_fit(const SensorModel& m) {
  TmHousingFit f;
  std::vector<Triangle> body[2];
  std::vector<Point> corners[2];
  Eigen::Vector3d lo[2], hi[2];
  for (int b = 0; b < 2; ++b) {
    lo[b] = Eigen::Vector3d::Constant(1e300);
    hi[b] = -lo[b];
  }
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    const int b = m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body == Body::test_mass ? 0 : 1;
    const auto& v = m.triangles[t];
    body[b].emplace_back(to_point(m.vertices_m[v[0]]), to_point(m.vertices_m[v[1]]), to_point(m.vertices_m[v[2]]));
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d& p = m.vertices_m[v[k]];
      corners[b].push_back(to_point(p));
      lo[b] = lo[b].cwiseMin(p);
      hi[b] = hi[b].cwiseMax(p);
    }
  }
  if (body[0].empty() || body[1].empty()) return f;
  f.both_present = true;
  f.tm_lo_m = lo[0];
  f.tm_hi_m = hi[0];
  f.housing_lo_m = lo[1];
  f.housing_hi_m = hi[1];
  Tree tree[2];
  for (int b = 0; b < 2; ++b) {
    std::erase_if(body[b], [](const Triangle& t) { return t.is_degenerate(); });
    tree[b].insert(body[b].begin(), body[b].end());
    tree[b].build();
    tree[b].accelerate_distance_queries();
  }
  if (body[0].empty() || body[1].empty()) return f;
  // Each body's corners against the other body's tree; the minimum is a plain min, the same
  // for any order of evaluation.
  double d2 = 1e300;
  for (int b = 0; b < 2; ++b)
    for (const Point& p : corners[b]) d2 = std::min(d2, CGAL::to_double(tree[1 - b].squared_distance(p)));
  f.clearance_m = std::sqrt(d2);
  for (const Triangle& t : body[0]) f.crossing_triangles += tree[1].do_intersect(t) ? 1 : 0;
  return f;
}

}  // namespace photocharge
