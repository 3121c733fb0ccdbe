#pragma once
// The photon transport kernel of the tracer (private to raytrace): per-photon random numbers,
// the triangle records a hit reads, the Fresnel cache, one chunk's tallies and the Transport
// that runs one photon from its source until it escapes, is absorbed or is cut off. Kept in a
// header so that the tracer's wave loop inlines run_photon.
#include <Random123/philox.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "photocharge/raytrace/embree_scene.hpp"
#include "photocharge/raytrace/optics.hpp"
#include "photocharge/raytrace/sampling.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::raytrace::detail {

constexpr double kSigmaPerFwhm = 1.0 / 2.354820045030949;  // 1 / (2 sqrt(2 ln 2))

/// Four uniforms in (0, 1) per event from Philox4x32-10: counter (photon lo, photon hi, event,
/// source), key (seed lo, seed hi).
class PhotonRng {
 public:
  PhotonRng(unsigned long long seed, int source, long long photon) {
    key_ = {{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32)}};
    ctr_ = {{static_cast<uint32_t>(photon), static_cast<uint32_t>(static_cast<unsigned long long>(photon) >> 32), 0u,
             static_cast<uint32_t>(source)}};
  }
  std::array<double, 4> event(uint32_t e) {
    ctr_[2] = e;
    const auto r = rng_(ctr_, key_);
    return {u01(r[0]), u01(r[1]), u01(r[2]), u01(r[3])};
  }

 private:
  static double u01(uint32_t x) { return (static_cast<double>(x) + 0.5) * (1.0 / 4294967296.0); }
  r123::Philox4x32 rng_;
  r123::Philox4x32::ctr_type ctr_;
  r123::Philox4x32::key_type key_;
};

/// Fixed-point scale of the per-triangle tallies: 2^32 units per photon's power (int64 holds
/// 2^31 photons' worth on one triangle).
constexpr double kFixedScale = 4294967296.0;

/// One chunk's sums. Cache-line aligned: the tallies of a wave sit side by side in one vector
/// and different threads write their scalars on every ray.
struct alignas(64) Tally {
  std::vector<double> surface, pair_tm, pair_h;
  /// Per-triangle power of the whole source in fixed point (2^-32 of one photon's power), one
  /// array per worker thread (the chunk's thread's): integer sums are the same in any order, so
  /// the total does not depend on which thread ran which chunk, and the memory is threads x
  /// triangles, not one array per chunk of a wave. Null: no per-triangle tallies.
  int64_t* triangle_fixed = nullptr;
  std::vector<std::pair<long, double>> cell_hits;  ///< (cell, power) in the order of the absorptions
  /// One photon's absorptions until it ends (reused from photon to photon): see run_photon.
  struct Deposit {
    std::size_t triangle;
    double power;
    long cell;
    float u, v;
  };
  std::vector<Deposit> photon;
  double escaped = 0, terminated = 0;
  long long rays = 0;
  std::vector<float> rays_recorded;
  std::vector<AbsorptionEvent> events;  ///< TraceOptions::record_absorptions: the chunk's, in photon order (power per photon)
  /// With record_absorptions: every photon's absorbed power per (surface, wavelength bin), the
  /// totals a recorded prefix is scaled to.
  std::vector<double> surface_bin;
  void init(std::size_t ns, std::size_t np, std::size_t nb, int64_t* triangles, bool by_bin = false) {
    surface.assign(ns, 0);
    surface_bin.assign(by_bin ? ns * nb : 0, 0);
    pair_tm.assign(np * nb, 0);
    pair_h.assign(np * nb, 0);
    triangle_fixed = triangles;
    escaped = terminated = 0;
    rays = 0;
    rays_recorded.clear();
    cell_hits.clear();
    events.clear();
  }
};

/// Everything the transport reads about a hit triangle, packed together: one or two cache lines
/// per hit instead of a miss in each of several per-triangle arrays.
struct alignas(64) TriangleRecord {
  Eigen::Vector3d v0, e1, e2;  ///< first vertex and the two edges from it (hit = v0 + u e1 + v e2)
  Eigen::Vector3d normal;      ///< unit, from the winding
  int surface = 0, material = 0, pair = -1;
  bool tm_side = false;
};

/// The last few unpolarised Fresnel reflectances of one photon, keyed by (material, incidence
/// cosine). A photon bouncing specularly between the axis-aligned walls of a box-shaped cavity
/// meets the same few cosines again and again (each reflection flips one direction component
/// exactly), so most bounces reuse an exact earlier result instead of two square roots and a
/// division. Hits return the identical number: the cache cannot change a result.
class FresnelCache {
 public:
  double get(int material, double c, const IndexOfRefraction& nk) {
    for (const Entry& x : e_)
      if (x.c == c && x.material == material) return x.R;
    const double R = fresnel_unpolarized(c, nk.n, nk.k);
    e_[next_] = {c, R, material};
    next_ = (next_ + 1) % e_.size();
    return R;
  }

 private:
  struct Entry {
    double c = -1, R = 0;
    int material = -1;
  };
  std::array<Entry, 4> e_{};
  std::size_t next_ = 0;
};

struct Interaction {
  double R;                // reflected fraction of the weight
  Eigen::Vector3d out;     // new direction
  bool specular;
};

class Transport {
 public:
  Transport(const SensorModel& m, const Pairing& p, const TraceOptions& o, const std::vector<double>& bins)
      : m_(m), opt_(o), bins_(bins), scene_(m.vertices_m, m.triangles) {
    const std::size_t nt = m.triangles.size();
    tri_.resize(nt);
    for (std::size_t t = 0; t < nt; ++t) {
      TriangleRecord& r = tri_[t];
      const auto& v = m.triangles[t];
      r.v0 = m.vertices_m[v[0]];
      r.e1 = m.vertices_m[v[1]] - r.v0;
      r.e2 = m.vertices_m[v[2]] - r.v0;
      r.normal = m.triangle_normal(t);
      r.surface = m.triangle_surface[t];
      r.material = m.surfaces[m.triangle_surface[t]].material;
      r.pair = p.triangle_pair[t];
      r.tm_side = m.surfaces[m.triangle_surface[t]].body == Body::test_mass;
    }
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
    for (const auto& v : m.vertices_m) {
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    offset_m_ = 1e-6 * std::max(1e-9, (hi - lo).maxCoeff()) + 1e-12;
    np_ = p.pairs.size();
    for (const auto& s : m.sources) cone_cos_max_.push_back(std::cos(s.half_angle_rad));
  }

  std::size_t pairs() const { return np_; }

  template <bool Record>
  void run_photon(int source_index, long long photon, Tally& t) const {
    const Source& src = m_.sources[source_index];
    PhotonRng rng(opt_.seed, source_index, photon);
    const auto e0 = rng.event(0);
    Eigen::Vector3d local = Eigen::Vector3d::UnitZ();
    switch (src.profile) {
      case Profile::isotropic: local = sample_isotropic(e0[0], e0[1]); break;
      case Profile::cone: local = sample_cone_cos(e0[0], e0[1], cone_cos_max_[source_index]); break;
      case Profile::lambertian: local = sample_cos_power(e0[0], e0[1], src.exponent); break;
      case Profile::gaussian: local = sample_gaussian_beam(e0[0], e0[1], src.half_angle_rad); break;
    }
    Eigen::Vector3d dir = Frame(src.direction).to_world(local).normalized();
    double lambda = src.center_nm;
    if (src.fwhm_nm > 0) {
      const double z = std::clamp(box_muller(e0[2], e0[3]).first, -3.0 / kSigmaPerFwhm, 3.0 / kSigmaPerFwhm);
      lambda = src.center_nm + z * kSigmaPerFwhm * src.fwhm_nm;
    }
    const int bin = bin_of(lambda);
    // n, k of every Fresnel material at this photon's wavelength, once per photon.
    constexpr std::size_t kCached = 8;
    std::array<IndexOfRefraction, kCached> nk_cache{};
    const std::size_t nmat = m_.materials.size();
    for (std::size_t i = 0; i < std::min(nmat, kCached); ++i)
      if (m_.materials[i].reflection == Reflection::fresnel) nk_cache[i] = interpolate(m_.materials[i].optical_constants, lambda);

    Eigen::Vector3d pos = src.position_m;
    double w = 1.0;
    Stokes stokes{1, 0, 0, 0};
    Eigen::Vector3d basis_a = Frame(dir).t;  // the Stokes basis a-axis, perpendicular to dir
    FresnelCache fresnel_cache;
    // The photon's absorptions are held until it ends. Russian roulette keeps the expected power
    // but not each photon's: a survivor's doubled weight can make one photon deposit more than
    // its power, so a closed cavity's fractions could exceed 1. A photon that met the roulette
    // has every deposit (and its escape or cut-off) divided by its own total, so each photon
    // carries exactly its power; by the roulette's martingale property (the deposits before a
    // roulette draw are independent of it, and the draw has mean zero) the bias of this ratio is
    // of order roulette_weight^2 (1e-8 at the default), far below the statistics. A photon that
    // never met it is tallied exactly as it was absorbed.
    t.photon.clear();
    bool rouletted = false;
    double escaped = 0, terminated = 0;
    int bounce = 0;
    for (; bounce < opt_.max_bounces; ++bounce) {
      EmbreeScene::Hit hit;
      ++t.rays;
      if constexpr (Record) {  // benchmarks only (TraceOptions::record_rays)
        for (int c = 0; c < 3; ++c) t.rays_recorded.push_back(static_cast<float>(pos[c]));
        for (int c = 0; c < 3; ++c) t.rays_recorded.push_back(static_cast<float>(dir[c]));
      }
      if (!scene_.intersect(pos, dir, hit)) {
        escaped = w;
        w = 0;
        break;
      }
      const std::size_t tri = static_cast<std::size_t>(hit.triangle);
      const TriangleRecord& r = tri_[tri];
      // Interact on the side the photon came from: the winding does not matter.
      Eigen::Vector3d n = r.normal;
      if (n.dot(dir) > 0) n = -n;
      const auto e = rng.event(static_cast<uint32_t>(bounce + 1));
      const Material& mat = m_.materials[static_cast<std::size_t>(r.material)];
      const std::size_t mi = static_cast<std::size_t>(r.material);
      const IndexOfRefraction nk = mat.reflection != Reflection::fresnel ? IndexOfRefraction{1, 0}
                                   : mi < kCached                     ? nk_cache[mi]
                                                                      : interpolate(mat.optical_constants, lambda);
      const Interaction in = interact(mat, r.material, nk, dir, n, e, stokes, basis_a, fresnel_cache);
      const double absorbed = w * (1.0 - in.R);
      if (absorbed > 0)
        t.photon.push_back({tri, absorbed, opt_.hit_cells ? opt_.hit_cells->cell(tri, r.v0 + hit.u * r.e1 + hit.v * r.e2) : -1L,
                            static_cast<float>(hit.u), static_cast<float>(hit.v)});
      w *= in.R;
      if (w <= 0) break;
      if (w < opt_.roulette_weight) {
        rouletted = true;
        if (e[3] < 0.5) {  // killed; the survivors carry its weight on average
          w = 0;
          break;
        }
        w *= 2.0;
      }
      pos = r.v0 + hit.u * r.e1 + hit.v * r.e2 + offset_m_ * n;
      dir = in.out;
    }
    if (bounce == opt_.max_bounces) terminated = w;
    double scale = 1.0;
    if (rouletted) {
      double total = escaped + terminated;
      for (const auto& d : t.photon) total += d.power;
      scale = total > 0 ? 1.0 / total : 0.0;
    }
    for (const auto& d : t.photon) {
      const double a = d.power * scale;
      deposit(t, d.triangle, tri_[d.triangle], bin, a);
      if (d.cell >= 0) t.cell_hits.push_back({d.cell, a});
      if (opt_.record_absorptions && (opt_.record_absorptions_photons <= 0 || photon < opt_.record_absorptions_photons))
        t.events.push_back({static_cast<uint32_t>(d.triangle), static_cast<uint16_t>(bin), d.u, d.v, a});
    }
    if (escaped > 0) t.escaped += escaped * scale;
    if (bounce == opt_.max_bounces) t.terminated += terminated * scale;
  }

 private:
  int bin_of(double lambda) const {
    const double w = bins_.size() > 1 ? bins_[1] - bins_[0] : 1.0;
    const long i = std::lround((lambda - bins_[0]) / w);
    return static_cast<int>(std::clamp<long>(i, 0, static_cast<long>(bins_.size()) - 1));
  }

  void deposit(Tally& t, std::size_t tri, const TriangleRecord& r, int bin, double a) const {
    t.surface[static_cast<std::size_t>(r.surface)] += a;
    if (!t.surface_bin.empty()) t.surface_bin[static_cast<std::size_t>(r.surface) * bins_.size() + static_cast<std::size_t>(bin)] += a;
    if (t.triangle_fixed) t.triangle_fixed[tri] += static_cast<int64_t>(a * kFixedScale + 0.5);  // a >= 0: rounded
    if (r.pair >= 0) (r.tm_side ? t.pair_tm : t.pair_h)[static_cast<std::size_t>(r.pair) * bins_.size() + bin] += a;
  }

  Interaction interact(const Material& mat, int material, const IndexOfRefraction& nk, const Eigen::Vector3d& dir,
                       const Eigen::Vector3d& n, const std::array<double, 4>& e, Stokes& stokes, Eigen::Vector3d& basis_a,
                       FresnelCache& fresnel_cache) const {
    const double cos_i = std::clamp(-dir.dot(n), 0.0, 1.0);
    Scattering sc = mat.scattering;
    if (sc == Scattering::mixed) sc = e[0] < mat.specular_fraction ? Scattering::specular : Scattering::lambertian;
    Interaction in{0, Eigen::Vector3d::Zero(), false};
    if (sc == Scattering::ggx) {
      const Frame f(n);
      const Eigen::Vector3d v = f.to_local(-dir);
      const Eigen::Vector3d mh = sample_ggx_vndf(v, mat.roughness, e[1], e[2]);
      const Eigen::Vector3d o = 2.0 * v.dot(mh) * mh - v;
      if (o.z() <= 0) return in;  // shadowed by the microsurface: treated as absorbed there
      const double R = mat.reflection == Reflection::fresnel ? fresnel_unpolarized(v.dot(mh), nk.n, nk.k) : mat.reflectance;
      in.R = R * ggx_smith_g1(o, mat.roughness);
      in.out = f.to_world(o).normalized();
      stokes = {1, 0, 0, 0};
      return in;
    }
    if (sc == Scattering::specular) {
      in.out = dir - 2.0 * dir.dot(n) * n;  // unit to rounding: |d - 2(d.n)n| = |d| for unit n
      in.specular = true;
    } else {
      in.out = Frame(n).to_world(sample_cos_power(e[1], e[2], 1.0)).normalized();
    }
    if (mat.reflection == Reflection::constant) {
      in.R = mat.reflectance;
      return in;
    }
    if (!opt_.polarization || !in.specular) {
      in.R = fresnel_cache.get(material, cos_i, nk);
      stokes = {1, 0, 0, 0};
      return in;
    }
    const FresnelAmplitudes F = fresnel(cos_i, nk.n, nk.k);
    // Polarisation along specular paths: rotate the Stokes basis to this bounce's s axis.
    Eigen::Vector3d es = dir.cross(n);
    if (es.norm() > 1e-12) {
      es.normalize();
      const Eigen::Vector3d b = dir.cross(basis_a);
      rotate_stokes(stokes, es.dot(basis_a), es.dot(b));
      basis_a = es;
    }
    in.R = reflect_stokes(F, stokes);
    return in;
  }

  const SensorModel& m_;
  const TraceOptions& opt_;
  const std::vector<double>& bins_;
  EmbreeScene scene_;
  std::vector<TriangleRecord> tri_;
  std::vector<double> cone_cos_max_;
  double offset_m_ = 0;
  std::size_t np_ = 0;
};

}  // namespace photocharge::raytrace::detail
