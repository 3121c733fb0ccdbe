// Walk-on-spheres capacitance of the TM (see capacitance.hpp and docs/physics.md).
#include "photocharge/electrostatics/capacitance.hpp"

#include <Random123/philox.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <thread>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/raytrace/embree_scene.hpp"

namespace photocharge::electrostatics {

namespace {

using Eigen::Vector3d;
constexpr long long kChunk = 1024;      // walks per chunk (the unit of reduction)
constexpr long long kWaveChunks = 32;   // chunks between convergence checks
constexpr long kMaxSteps = 100000;      // a walk longer than this is stopped (counted as outside)
constexpr double kPi = units::pi;

/// Uniforms in (0, 1) from Philox4x64-10: counter (walk, step, draw, 0), key (seed, "CAP-WOS").
class WalkRng {
 public:
  WalkRng(unsigned long long seed, long long walk) {
    key_ = {{seed, 0x4341502d574f53ULL}};
    ctr_ = {{static_cast<uint64_t>(walk), 0, 0, 0}};
  }
  std::array<double, 4> draw(uint64_t step, uint64_t k = 0) {
    ctr_[1] = step;
    ctr_[2] = k;
    const auto r = rng_(ctr_, key_);
    return {u01(r[0]), u01(r[1]), u01(r[2]), u01(r[3])};
  }

 private:
  static double u01(uint64_t x) { return (static_cast<double>(x >> 11) + 0.5) * (1.0 / 9007199254740992.0); }
  r123::Philox4x64 rng_;
  r123::Philox4x64::ctr_type ctr_;
  r123::Philox4x64::key_type key_;
};

/// An orthonormal basis (t, b) completing the unit vector n.
void basis(const Vector3d& n, Vector3d& t, Vector3d& b) {
  t = (std::abs(n.x()) < 0.9 ? Vector3d::UnitX() : Vector3d::UnitY()).cross(n).normalized();
  b = n.cross(t);
}

Vector3d uniform_direction(double u, double v) {
  const double z = 1 - 2 * u, r = std::sqrt(std::max(0.0, 1 - z * z)), phi = 2 * kPi * v;
  return {r * std::cos(phi), r * std::sin(phi), z};
}

/// The TM's welded triangles (vertices merged by exact position), checked closed and
/// consistently oriented: every directed edge once, its reverse once.
struct WeldedTm {
  std::vector<Vector3d> vertices;
  std::vector<std::array<int, 3>> triangles;
};

WeldedTm weld_test_mass(const SensorModel& m) {
  WeldedTm tm;
  std::map<std::array<double, 3>, int> index;
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    if (m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body != Body::test_mass) continue;
    std::array<int, 3> tri{};
    for (int c = 0; c < 3; ++c) {
      const Vector3d& p = m.vertices_m[static_cast<std::size_t>(m.triangles[t][c])];
      auto [it, inserted] = index.try_emplace({p.x(), p.y(), p.z()}, static_cast<int>(tm.vertices.size()));
      if (inserted) tm.vertices.push_back(p);
      tri[c] = it->second;
    }
    tm.triangles.push_back(tri);
  }
  if (tm.triangles.empty()) throw InputError("the sensor has no test-mass surface: the capacitance needs a TM");
  std::map<std::pair<int, int>, int> directed;
  for (const auto& t : tm.triangles)
    for (int c = 0; c < 3; ++c) ++directed[{t[c], t[(c + 1) % 3]}];
  long long open = 0, inconsistent = 0;
  for (const auto& [e, n] : directed) {
    auto rev = directed.find({e.second, e.first});
    if (n > 1) ++inconsistent;
    else if (rev == directed.end()) ++open;
  }
  if (open > 0)
    throw InputError("the test mass is not closed (" + std::to_string(open) +
                     " boundary edges): the capacitance needs a closed TM surface");
  if (inconsistent > 0)
    throw InputError("the test mass's triangles are not consistently oriented (" + std::to_string(inconsistent) + " edges)");
  double volume6 = 0;
  for (const auto& t : tm.triangles) volume6 += tm.vertices[t[0]].dot(tm.vertices[t[1]].cross(tm.vertices[t[2]]));
  if (!(volume6 > 0)) throw InputError("the test mass's normals point inward (the mesh checks orient them outward)");
  return tm;
}

/// The winding number of the closed TM about p (its triangles' solid angles): 1
/// inside, 0 outside.
double winding_number(const WeldedTm& tm, const Vector3d& p) {
  double omega = 0;
  for (const auto& t : tm.triangles) omega += signed_solid_angle_sr(p, tm.vertices[t[0]], tm.vertices[t[1]], tm.vertices[t[2]]);
  return omega / (4 * kPi);
}

/// The Gaussian surface: the welded TM with every vertex moved outward so that each adjacent
/// face plane moves by delta (d = M^+ b with M = sum w n n^T, b = sum w n over the vertex's faces,
/// eigenvalues below 5 % of the largest dropped): flat faces move parallel, edges and corners
/// are mitred, a finely faceted curved surface moves along its mean normal.
struct GaussSurface {
  std::vector<std::array<Vector3d, 3>> triangles;
  std::vector<Vector3d> normals;   // outward, unit
  std::vector<double> inv_gap;     // the linear control variate's slope, 1 / (local gap), or 0: none
  std::vector<int> pair_surface;   // the housing surface nearest the face (its couplings' control), or -1
  std::vector<double> cumulative;  // areas, cumulative
  double area_m2 = 0;
};

/// face_delta empty: every face plane moves by delta; else face f by face_delta[f].
GaussSurface gauss_surface(const WeldedTm& tm, double delta, const std::vector<double>& face_delta, const std::vector<double>& inv_gap,
                           const std::vector<int>& pair_surface) {
  const std::size_t nv = tm.vertices.size();
  std::vector<Eigen::Matrix3d> M(nv, Eigen::Matrix3d::Zero());
  std::vector<Vector3d> b(nv, Vector3d::Zero());
  for (std::size_t f = 0; f < tm.triangles.size(); ++f) {
    const auto& t = tm.triangles[f];
    const Vector3d cr = (tm.vertices[t[1]] - tm.vertices[t[0]]).cross(tm.vertices[t[2]] - tm.vertices[t[0]]);
    const double w = 0.5 * cr.norm();
    if (!(w > 0)) continue;
    const Vector3d n = cr.normalized();
    for (int c = 0; c < 3; ++c) {
      M[t[c]] += w * n * n.transpose();
      b[t[c]] += face_delta.empty() ? Vector3d(w * n) : Vector3d(w * face_delta[f] * n);
    }
  }
  std::vector<Vector3d> moved(nv);
  for (std::size_t v = 0; v < nv; ++v) {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(M[v]);
    const double lmax = es.eigenvalues().maxCoeff();
    Vector3d d = Vector3d::Zero();
    for (int i = 0; i < 3; ++i) {
      const double l = es.eigenvalues()[i];
      if (l > 0.05 * lmax) d += (es.eigenvectors().col(i).dot(b[v]) / l) * es.eigenvectors().col(i);
    }
    moved[v] = tm.vertices[v] + (face_delta.empty() ? Vector3d(delta * d) : d);
  }
  GaussSurface g;
  for (std::size_t f = 0; f < tm.triangles.size(); ++f) {
    const auto& t = tm.triangles[f];
    const std::array<Vector3d, 3> p{moved[t[0]], moved[t[1]], moved[t[2]]};
    const Vector3d cr = (p[1] - p[0]).cross(p[2] - p[0]);
    const double a = 0.5 * cr.norm();
    if (!(a > 0)) continue;
    g.triangles.push_back(p);
    g.normals.push_back(cr.normalized());
    g.inv_gap.push_back(inv_gap[f]);
    g.pair_surface.push_back(pair_surface[f]);
    g.area_m2 += a;
    g.cumulative.push_back(g.area_m2);
  }
  return g;
}

/// One chunk's sums. Per conductor slot (housing surfaces by surface index, slot ns = outside):
/// sum and sum of squares of the walk values x = W 1[ends there]; for C_T the control-variate
/// value y = W (1[not TM] - 1/2), whose mean is C_T because E[W | start point] = 0.
struct Tally {
  std::vector<double> sum, sum2;
  double y = 0, y2 = 0, h = 0, h2 = 0;  // C_T, and the housing total
  long long steps = 0, outside = 0, truncated = 0;
  void init(std::size_t slots) {
    sum.assign(slots, 0.0);
    sum2.assign(slots, 0.0);
    y = y2 = h = h2 = 0;
    steps = outside = truncated = 0;
  }
  void add(const Tally& o) {
    for (std::size_t k = 0; k < sum.size(); ++k) {
      sum[k] += o.sum[k];
      sum2[k] += o.sum2[k];
    }
    y += o.y;
    y2 += o.y2;
    h += o.h;
    h2 += o.h2;
    steps += o.steps;
    outside += o.outside;
    truncated += o.truncated;
  }
};

double stderr_of_mean(double s, double s2, double n) {
  if (n < 2) return std::numeric_limits<double>::infinity();
  return std::sqrt(std::max(0.0, (s2 - s * s / n) / (n - 1)) / n);
}

/// The parallel plates' linear potential of the walk's start face, psi(x) = (x - r).n / gap,
/// followed along the walk until a stopping step sigma: the walk's end, its leaving the bounding
/// sphere, or the first point with |psi| > 1 (a gap away from the start face's planes, where the
/// plates' potential is a poor model of the sensor's); `value` is psi(X_sigma). Every step
/// before sigma is a jump to a uniform point of a sphere, whose mean is its centre, so psi(X_k)
/// is a bounded martingale up to sigma and E[psi(X_sigma)] = psi(x1).
struct Linear {
  Vector3d r, n;
  double inv_gap = 0, value = 0;
  bool frozen = false;
  void at(const Vector3d& x) {
    if (frozen || inv_gap <= 0) return;
    value = (x - r).dot(n) * inv_gap;
    frozen = std::abs(value) > 1;
  }
};

class Walker {
 public:
  Walker(const SensorModel& m, const GaussSurface& g, double shell, unsigned long long seed)
      : m_(m), g_(g), shell_(shell), seed_(seed), scene_(m.vertices_m, m.triangles) {
    Vector3d lo = m.vertices_m.front(), hi = lo;
    for (const auto& v : m.vertices_m) {
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    center_ = 0.5 * (lo + hi);
    double r = 0;
    for (const auto& v : m.vertices_m) r = std::max(r, (v - center_).norm());
    bound_ = 1.01 * r + 1e-12;
    normals_.reserve(m.triangles.size());
    for (std::size_t t = 0; t < m.triangles.size(); ++t) normals_.push_back(m.triangle_normal(t));
  }

  /// Walk i: where it ends (a surface index, or -1 outside), its weight W / (eps0 |S|) and steps.
  void walk(long long i, Tally& t) const {
    WalkRng rng(seed_, i);
    const auto u = rng.draw(0, 0), w = rng.draw(0, 1);
    const std::size_t k = std::min(g_.triangles.size() - 1,
                                   static_cast<std::size_t>(std::upper_bound(g_.cumulative.begin(), g_.cumulative.end(), u[0] * g_.area_m2) -
                                                            g_.cumulative.begin()));
    const auto& tri = g_.triangles[k];
    const double r1 = std::sqrt(u[1]);
    const Vector3d r = (1 - r1) * tri[0] + r1 * (1 - u[2]) * tri[1] + r1 * u[2] * tri[2];
    const Vector3d& n = g_.normals[k];
    const double R = scene_.nearest(r, std::numeric_limits<double>::infinity()).distance_m;
    // Cosine-weighted direction about n, on the side s.
    Vector3d tx, ty;
    basis(n, tx, ty);
    const double rr = std::sqrt(u[3]), phi = 2 * kPi * w[0], cos_theta = std::sqrt(std::max(0.0, 1 - u[3]));
    const double s = w[1] < 0.5 ? 1.0 : -1.0;
    const Vector3d dir = rr * std::cos(phi) * tx + rr * std::sin(phi) * ty + s * cos_theta * n;
    const double W = 1.5 / R * s;  // times eps0 |S|
    long steps = 0;
    const double inv_gap = g_.inv_gap[k];
    Linear psi{r, n, inv_gap};
    const int end = run(r + R * dir, rng, steps, t, psi);
    t.steps += steps;
    const bool tm = end >= 0 && m_.surfaces[static_cast<std::size_t>(end)].body == Body::test_mass;
    // Control variates of zero mean: W / 2 (E[W] = 0), and W psi(X_sigma) - 1 / gap for the
    // linear psi = (x - r).n / gap: harmonic, so psi along the walk is a martingale and its value
    // at the stopping step sigma has the mean psi(x1), whose gradient the first sphere's
    // mean-value estimate gives exactly (docs/physics.md "The mid-gap surface").
    const double cv = inv_gap > 0 ? inv_gap - W * psi.value : 0.0;
    const double y = W * ((tm ? 0.0 : 1.0) - 0.5) + cv;
    t.y += y;
    t.y2 += y * y;
    // The couplings: W 1[ends on k], and for the surface k that the start face faces, the same
    // control with the plates' potential of that pair, psi + 1/2 (1 on k, 0 on the TM), whose
    // estimate has the mean 1 / gap: W (psi(X_sigma) + 1/2) - 1 / gap, subtracted. The housing
    // sum takes it whenever the face faces a housing surface.
    const int pair = g_.pair_surface[k];
    const double pair_cv = pair >= 0 ? cv - 0.5 * W : 0.0;
    const std::size_t slot = end >= 0 ? static_cast<std::size_t>(end) : m_.surfaces.size();
    const double at_end = tm ? 0.0 : W + (pair >= 0 && static_cast<std::size_t>(pair) == slot ? pair_cv : 0.0);
    if (!tm) {
      t.sum[slot] += at_end;
      t.sum2[slot] += at_end * at_end;
    }
    if (pair >= 0 && (tm || static_cast<std::size_t>(pair) != slot)) {
      t.sum[static_cast<std::size_t>(pair)] += pair_cv;
      t.sum2[static_cast<std::size_t>(pair)] += pair_cv * pair_cv;
    }
    if (end < 0 && !tm) ++t.outside;
    const double h = (!tm && end >= 0 ? W : 0.0) + pair_cv;
    t.h += h;
    t.h2 += h * h;
  }

 private:
  /// Walk on spheres from x to the first conductor within the shell: its surface index, or -1
  /// outside (the back of a housing sheet, infinity, or a walk stopped after kMaxSteps).
  int run(Vector3d x, WalkRng& rng, long& steps, Tally& t, Linear& psi) const {
    psi.at(x);
    for (steps = 1; steps <= kMaxSteps; ++steps) {
      const Vector3d off = x - center_;
      const double rho = off.norm();
      if (rho > bound_) {
        psi.frozen = true;  // the exterior return is not a sphere step: the control stops here
        // Outside the bounding sphere: it is reached again with probability bound / rho, at a
        // point of the exterior harmonic measure, density ~ |x - y|^-3 (inverted exactly in
        // u = cos of the angle to x).
        const auto q = rng.draw(static_cast<uint64_t>(steps), 1);
        if (q[0] > bound_ / rho) return -1;
        const double a = rho * rho + bound_ * bound_, b = 2 * rho * bound_;
        const double sq = q[1] * (1 / (rho - bound_) - 1 / (rho + bound_)) + 1 / (rho + bound_);
        const double cu = std::clamp((a - 1 / (sq * sq)) / b, -1.0, 1.0), su = std::sqrt(std::max(0.0, 1 - cu * cu));
        const Vector3d e = off / rho;
        Vector3d e1, e2;
        basis(e, e1, e2);
        const double ph = 2 * kPi * q[2];
        x = center_ + bound_ * (cu * e + su * std::cos(ph) * e1 + su * std::sin(ph) * e2);
        continue;
      }
      const auto near = scene_.nearest(x, std::numeric_limits<double>::infinity());
      if (near.distance_m < shell_) {
        const std::size_t tri = static_cast<std::size_t>(near.triangle);
        const int surface = m_.triangle_surface[tri];
        const bool housing = m_.surfaces[static_cast<std::size_t>(surface)].body == Body::housing;
        // Behind a housing sheet (its normals face the cavity) is the housing's outer side.
        if (housing && (x - near.point_m).dot(normals_[tri]) < 0) return -1;
        return surface;
      }
      const auto q = rng.draw(static_cast<uint64_t>(steps), 0);
      x += near.distance_m * uniform_direction(q[0], q[1]);
      psi.at(x);
    }
    ++t.truncated;
    return -1;
  }

  const SensorModel& m_;
  const GaussSurface& g_;
  double shell_;
  unsigned long long seed_;
  raytrace::EmbreeScene scene_;
  std::vector<Vector3d> normals_;
  Vector3d center_;
  double bound_ = 0;
};

void check_options(const CapacitanceOptions& o) {
  if (!(o.target_rel_stderr > 0 && o.target_rel_stderr <= 0.5)) throw InputError("target_rel_stderr must be in (0, 0.5]");
  if (o.min_walks < 100 || o.min_walks > 10000000000LL) throw InputError("min_walks must be in 100..1e10");
  if (o.max_walks < o.min_walks || o.max_walks > 10000000000LL) throw InputError("max_walks must be in min_walks..1e10");
  if (!(o.shell_rel > 0 && o.shell_rel <= 1e-2)) throw InputError("shell_rel must be in (0, 0.01]");
  if (!(o.gauss_rel > 0 && o.gauss_rel < 0.9)) throw InputError("gauss_rel must be in (0, 0.9)");
  if (o.threads < 0) throw InputError("threads must be >= 0");
}

}  // namespace

CapacitanceResult tm_capacitance(const SensorModel& m, const CapacitanceOptions& o) {
  check_options(o);
  const auto t0 = std::chrono::steady_clock::now();
  const WeldedTm tm = weld_test_mass(m);
  // The smallest TM-housing distance sets the scale of the shell and of the Gaussian surface.
  std::vector<std::array<int, 3>> housing_tris;
  std::vector<int> housing_surface;  // per housing triangle, its surface
  for (std::size_t t = 0; t < m.triangles.size(); ++t)
    if (m.surfaces[static_cast<std::size_t>(m.triangle_surface[t])].body == Body::housing) {
      housing_tris.push_back(m.triangles[t]);
      housing_surface.push_back(m.triangle_surface[t]);
    }
  double min_gap = std::numeric_limits<double>::infinity();
  std::unique_ptr<raytrace::EmbreeScene> housing;
  if (!housing_tris.empty()) {
    housing = std::make_unique<raytrace::EmbreeScene>(m.vertices_m, housing_tris);
    auto probe = [&](const Vector3d& p) {
      const auto q = housing->nearest(p, min_gap);
      if (q.triangle >= 0) min_gap = std::min(min_gap, q.distance_m);
    };
    for (const auto& v : tm.vertices) probe(v);
    for (const auto& t : tm.triangles) probe((tm.vertices[t[0]] + tm.vertices[t[1]] + tm.vertices[t[2]]) / 3);
  }
  if (!(min_gap > 0)) throw InputError("the test mass touches the housing: the capacitance needs a gap");
  // The housing must lie outside the TM (a housing inside it would be shielded from the walks).
  for (std::size_t k = 0, stride = std::max<std::size_t>(1, housing_tris.size() / 64); k < housing_tris.size(); k += stride) {
    const Vector3d c = (m.vertices_m[housing_tris[k][0]] + m.vertices_m[housing_tris[k][1]] + m.vertices_m[housing_tris[k][2]]) / 3;
    if (winding_number(tm, c) > 0.5) throw InputError("part of the housing lies inside the test mass");
  }
  double scale = min_gap;
  if (!std::isfinite(scale)) {  // no housing: an isolated TM, its size sets the scale
    Vector3d lo = tm.vertices.front(), hi = lo;
    for (const auto& v : tm.vertices) {
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    scale = 0.5 * (hi - lo).norm();
  }
  const double delta = o.gauss_rel * scale, shell = o.shell_rel * scale;
  std::vector<double> face_delta, inv_gap(tm.triangles.size(), 0.0);
  std::vector<int> pair_surface(tm.triangles.size(), -1);
  if (o.gauss_mid_gap && housing) {
    face_delta.assign(tm.triangles.size(), delta);
    // Each TM face's plane moves to gauss_rel of its own gap (its centroid's distance to the
    // housing, at most 4 smallest gaps), never less than the uniform offset; the control variate
    // is the potential of parallel plates at that gap.
    for (std::size_t f = 0; f < tm.triangles.size(); ++f) {
      const auto& t = tm.triangles[f];
      const auto q = housing->nearest((tm.vertices[t[0]] + tm.vertices[t[1]] + tm.vertices[t[2]]) / 3, 4 * min_gap);
      const double gap = q.triangle >= 0 ? q.distance_m : 4 * min_gap;
      face_delta[f] = std::max(delta, o.gauss_rel * gap);
      inv_gap[f] = 1 / gap;
      if (q.triangle >= 0) pair_surface[f] = housing_surface[static_cast<std::size_t>(q.triangle)];
    }
  }
  const GaussSurface g = gauss_surface(tm, delta, face_delta, inv_gap, pair_surface);
  if (housing)
    for (const auto& tri : g.triangles)
      for (const auto& p : tri)
        if (housing->nearest(p, 0.2 * delta).triangle >= 0)
          throw InputError("no Gaussian surface fits between the test mass and the housing (a housing part comes within " +
                           std::to_string(0.2 * delta * 1e3) + " mm of the TM's offset surface)");

  const int threads = o.threads > 0 ? o.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  tbb::task_arena arena(threads);
  std::unique_ptr<Walker> walker;
  arena.execute([&] { walker = std::make_unique<Walker>(m, g, shell, o.seed); });
  const std::size_t slots = m.surfaces.size() + 1;
  Tally total;
  total.init(slots);
  std::vector<Tally> tallies(static_cast<std::size_t>(kWaveChunks));
  long long done = 0;
  const double scale_F = units::epsilon0_F_per_m * g.area_m2;
  auto rel_stderr = [&] {
    const double n = static_cast<double>(done);
    return stderr_of_mean(total.y, total.y2, n) / std::abs(total.y / n);
  };
  while (done < o.min_walks || (done < o.max_walks && !(rel_stderr() <= o.target_rel_stderr))) {
    const long long last = std::min(o.max_walks, done + kWaveChunks * kChunk);
    const std::size_t nchunks = static_cast<std::size_t>((last - done + kChunk - 1) / kChunk);
    std::atomic<bool> stopped{false};
    arena.execute([&] {
      tbb::parallel_for(
          tbb::blocked_range<std::size_t>(0, nchunks, 1),
          [&](const tbb::blocked_range<std::size_t>& range) {
            for (std::size_t c = range.begin(); c < range.end(); ++c) {
              Tally& t = tallies[c];
              t.init(slots);
              const long long begin = done + static_cast<long long>(c) * kChunk, end = std::min(begin + kChunk, last);
              for (long long i = begin; i < end; ++i) {
                if ((i & 63) == 0 && o.stop && o.stop->load(std::memory_order_relaxed)) {
                  stopped = true;
                  return;
                }
                walker->walk(i, t);
              }
            }
          },
          tbb::simple_partitioner());
    });
    if (stopped || (o.stop && o.stop->load())) throw Interrupted();
    for (std::size_t c = 0; c < nchunks; ++c) total.add(tallies[c]);  // chunk order: thread-independent sums
    done = last;
    if (o.progress) {
      const double rel = rel_stderr();
      const double needed = std::max<double>(static_cast<double>(o.min_walks),
                                             std::isfinite(rel) ? static_cast<double>(done) * std::pow(rel / o.target_rel_stderr, 2) : 0.0);
      o.progress(std::min(1.0, static_cast<double>(done) / std::min(needed, static_cast<double>(o.max_walks))));
    }
  }

  CapacitanceResult r;
  const double n = static_cast<double>(done);
  r.C_T_F = scale_F * total.y / n;
  r.C_T_stderr_F = scale_F * stderr_of_mean(total.y, total.y2, n);
  for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
    if (m.surfaces[s].body != Body::housing) continue;
    r.housing.push_back({static_cast<int>(s), scale_F * total.sum[s] / n, scale_F * stderr_of_mean(total.sum[s], total.sum2[s], n)});
  }
  r.housing_sum_F = scale_F * total.h / n;
  r.housing_sum_stderr_F = scale_F * stderr_of_mean(total.h, total.h2, n);
  r.outside_F = scale_F * total.sum[slots - 1] / n;
  r.outside_stderr_F = scale_F * stderr_of_mean(total.sum[slots - 1], total.sum2[slots - 1], n);
  r.walks = done;
  r.steps = total.steps;
  r.escaped_walks = total.outside;
  r.truncated_walks = total.truncated;
  r.min_gap_m = min_gap;
  r.gauss_offset_m = delta;
  r.gauss_mid_gap = o.gauss_mid_gap && housing;
  r.shell_m = shell;
  r.gauss_area_m2 = g.area_m2;
  r.seed = o.seed;
  r.threads = threads;
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace photocharge::electrostatics
