// Monte Carlo UV photon transport (see tracer.hpp).
#include "photocharge/raytrace/tracer.hpp"

#include <Random123/philox.h>
#include <tbb/blocked_range.h>
#include <tbb/partitioner.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <thread>

#include "photocharge/common/error.hpp"
#include "photocharge/raytrace/embree_scene.hpp"
#include "photocharge/raytrace/optics.hpp"
#include "photocharge/raytrace/sampling.hpp"

namespace photocharge::raytrace {

namespace {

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
  };
  std::vector<Deposit> photon;
  double escaped = 0, terminated = 0;
  long long rays = 0;
  std::vector<float> rays_recorded;
  void init(std::size_t ns, std::size_t np, std::size_t nb, int64_t* triangles) {
    surface.assign(ns, 0);
    pair_tm.assign(np * nb, 0);
    pair_h.assign(np * nb, 0);
    triangle_fixed = triangles;
    escaped = terminated = 0;
    rays = 0;
    rays_recorded.clear();
    cell_hits.clear();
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
        t.photon.push_back({tri, absorbed, opt_.hit_cells ? opt_.hit_cells->cell(tri, r.v0 + hit.u * r.e1 + hit.v * r.e2) : -1L});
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

/// Batch-means standard error of sum(S_c)/N from per-chunk sums S_c over n_c photons.
double batch_stderr(const std::vector<double>& sums, const std::vector<long long>& n) {
  const std::size_t C = sums.size();
  if (C < 2) return 0;
  double S = 0, N = 0;
  for (std::size_t c = 0; c < C; ++c) {
    S += sums[c];
    N += static_cast<double>(n[c]);
  }
  const double mean = S / N;
  double var = 0;
  for (std::size_t c = 0; c < C; ++c) {
    const double d = sums[c] / static_cast<double>(n[c]) - mean;
    const double f = static_cast<double>(n[c]) / N;
    var += f * f * d * d;
  }
  return std::sqrt(var * static_cast<double>(C) / static_cast<double>(C - 1));
}

}  // namespace

std::vector<double> wavelength_bins(const std::vector<Source>& sources, double width) {
  if (sources.empty()) return {250.0};
  double lo = 1e300, hi = -1e300;
  for (const auto& s : sources) {
    lo = std::min(lo, s.center_nm - 3 * s.fwhm_nm);
    hi = std::max(hi, s.center_nm + 3 * s.fwhm_nm);
  }
  const double ref = sources.front().center_nm;
  const long k0 = static_cast<long>(std::floor((lo - ref) / width + 0.5));
  const long k1 = static_cast<long>(std::ceil((hi - ref) / width - 0.5));
  std::vector<double> bins;
  for (long k = k0; k <= k1; ++k) bins.push_back(ref + static_cast<double>(k) * width);
  return bins;
}

void validate_for_trace(const SensorModel& m, const TraceOptions& o) {
  if (o.photons_per_source <= 0) throw InputError("photons_per_source must be positive");
  if (o.threads < 0) throw InputError("threads must be >= 0");
  if (m.triangles.empty()) throw InputError("the sensor has no triangles");
  for (const auto& s : m.sources) {
    if (!(s.direction.norm() > 0.5)) throw InputError("source '" + s.name + "' has a zero-length direction");
    if (s.fwhm_nm < 0) throw InputError("source '" + s.name + "' has a negative FWHM");
    for (const auto& mat : m.materials) {
      if (mat.reflection != Reflection::fresnel) continue;
      const auto& w = mat.optical_constants.wavelength_nm;
      const double lo = s.center_nm - 3 * s.fwhm_nm, hi = s.center_nm + 3 * s.fwhm_nm;
      if (w.empty() || lo < w.front() || hi > w.back())
        throw InputError("optical constants '" + mat.optical_constants.name + "' of material '" + mat.name +
                         "' do not cover source '" + s.name + "' (" + std::to_string(lo) + " to " + std::to_string(hi) + " nm)");
    }
  }
}

namespace {
long long chunk_size(const TraceOptions& o) {
  return std::max<long long>(1, std::min<long long>(o.chunk_photons, (o.photons_per_source + 7) / 8));
}

[[noreturn]] void bad(const std::string& where, const std::string& what) { throw InputError(where + ": " + what); }

void check_values(const std::vector<double>& v, std::size_t n, const std::string& where) {
  if (v.size() != n) bad(where, "has " + std::to_string(v.size()) + " values, this trace has " + std::to_string(n));
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]) || v[i] < 0) bad(where + "[" + std::to_string(i) + "]", "must be a finite value >= 0");
}

/// Power tallies of `photons` photons (each carries exactly its power): every value, and their
/// sum, at most that many photons' worth (rounding allowed).
void check_power(const std::vector<double>& v, std::size_t n, double photons, const std::string& where) {
  check_values(v, n, where);
  const double cap = photons * (1 + 1e-9) + 1e-6;
  double total = 0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (v[i] > cap) bad(where + "[" + std::to_string(i) + "]", "holds more power than the photons traced");
    total += v[i];
  }
  if (total > cap) bad(where, "holds more power than the photons traced");
}

double sum(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s;
}

void check_fraction(double v, const std::string& where) {
  if (!(v >= 0 && v <= 1)) bad(where, "must be a fraction in [0, 1]");
}
}  // namespace

void validate_checkpoint(const SensorModel& m, const Pairing& pairing, const TraceOptions& o, const TraceCheckpoint& c) {
  const std::size_t ns = m.surfaces.size(), np = pairing.pairs.size(), nt = m.triangles.size();
  const std::size_t nb = wavelength_bins(m.sources, o.bin_width_nm).size();
  const long long chunk = chunk_size(o);
  const long long cap = o.target_stderr > 0 ? std::max(o.max_photons_per_source, o.photons_per_source) : o.photons_per_source;
  if (c.source < 0 || static_cast<std::size_t>(c.source) >= m.sources.size())
    bad("source", "must be a source index in 0.." + std::to_string(m.sources.size() - 1));
  const auto src = static_cast<std::size_t>(c.source);
  if (c.finished.size() != src) bad("finished", "must hold the " + std::to_string(src) + " sources traced before source " + std::to_string(src));
  if (o.triangle_tallies && c.finished_triangles.size() != src) bad("finished_triangles", "must hold one map per finished source");
  for (std::size_t k = 0; k < c.finished_triangles.size(); ++k) check_power(c.finished_triangles[k], nt, 1.0, "finished_triangles[" + std::to_string(k) + "]");
  for (std::size_t k = 0; k < c.finished.size(); ++k) {
    const SourceAbsorption& f = c.finished[k];
    const std::string w = "finished[" + std::to_string(k) + "]";
    if (f.name != m.sources[k].name) bad(w + ".name", "is '" + f.name + "', the sensor's source " + std::to_string(k) + " is '" + m.sources[k].name + "'");
    if (f.photons < 1 || f.photons > cap) bad(w + ".photons", "must be in 1.." + std::to_string(cap));
    for (double v : {f.escaped, f.terminated, f.test_mass_absorbed, f.housing_absorbed, f.escaped_stderr, f.test_mass_stderr, f.housing_stderr})
      check_fraction(v, w);
    if (f.surfaces.size() != ns || f.pairs.size() != np) bad(w, "does not match this sensor's surfaces and pairs");
    double total = f.escaped + f.terminated;
    for (const auto& a : f.surfaces) {
      check_fraction(a.absorbed, w + ".surfaces");
      check_fraction(a.stderr_, w + ".surfaces");
      total += a.absorbed;
    }
    if (total > 1.01) bad(w, "absorbs, loses and lets escape more than the emitted power");
    for (const auto& p : f.pairs) {
      check_fraction(p.tm_absorbed, w + ".pairs");
      check_fraction(p.housing_absorbed, w + ".pairs");
      if (p.tm_spectrum.size() != nb || p.housing_spectrum.size() != nb) bad(w + ".pairs", "spectra do not match the wavelength bins");
      for (double v : p.tm_spectrum) check_fraction(v, w + ".pairs.tm_spectrum");
      for (double v : p.housing_spectrum) check_fraction(v, w + ".pairs.h_spectrum");
    }
  }
  if (c.finished_rays < 0) bad("finished_rays", "must be >= 0");
  if (c.rays < 0) bad("rays", "must be >= 0");
  if (c.done < 0 || c.done > cap) bad("done", "must be in 0.." + std::to_string(cap));
  check_values(c.surface, ns, "surface");
  check_values(c.pair_tm, np * nb, "pair_tm");
  check_values(c.pair_h, np * nb, "pair_h");
  check_power(c.triangle, nt, static_cast<double>(std::max(0LL, c.done)), "triangle");
  for (double v : {c.escaped, c.terminated})
    if (!std::isfinite(v) || v < 0) bad("escaped", "escaped and terminated must be finite values >= 0");
  const std::size_t K = c.chunk_n.size();
  if (c.chunk_surface.size() != ns) bad("chunk_surface", "must hold one list per surface");
  if (c.chunk_pair_tm.size() != np || c.chunk_pair_h.size() != np) bad("chunk_pair_tm", "must hold one list per pair");
  check_values(c.chunk_escaped, K, "chunk_escaped");
  for (std::size_t s = 0; s < ns; ++s) check_values(c.chunk_surface[s], K, "chunk_surface[" + std::to_string(s) + "]");
  for (std::size_t p = 0; p < np; ++p) {
    check_values(c.chunk_pair_tm[p], K, "chunk_pair_tm[" + std::to_string(p) + "]");
    check_values(c.chunk_pair_h[p], K, "chunk_pair_h[" + std::to_string(p) + "]");
  }
  long long n = 0;
  for (std::size_t i = 0; i < K; ++i) {
    if (c.chunk_n[i] < 1 || c.chunk_n[i] > chunk) bad("chunk_n[" + std::to_string(i) + "]", "must be in 1.." + std::to_string(chunk));
    n += c.chunk_n[i];
  }
  if (n != c.done) bad("chunk_n", "sums to " + std::to_string(n) + " photons, not to done = " + std::to_string(c.done));
  // The running sums are the chunk sums, added in order: they agree to rounding.
  auto agree = [](double a, double b) { return std::abs(a - b) <= 1e-9 * std::max(std::abs(a), std::abs(b)) + 1e-300; };
  for (std::size_t s = 0; s < ns; ++s)
    if (!agree(sum(c.chunk_surface[s]), c.surface[s])) bad("surface[" + std::to_string(s) + "]", "does not equal the sum of its chunks");
  if (!agree(sum(c.chunk_escaped), c.escaped)) bad("escaped", "does not equal the sum of its chunks");
  // Each photon starts with weight 1; what it deposits, loses or takes out cannot exceed that
  // beyond the Russian roulette's fluctuation (a few weights of roulette_weight).
  const double deposited = sum(c.surface) + c.escaped + c.terminated;
  if (deposited > static_cast<double>(c.done) * 1.01 + 1) bad("surface", "the tallies hold more power than the photons emitted");
}

namespace {
/// A finished source's fractions of its emitted power and their batch-means standard errors,
/// from its reduced state.
/// A tally as a fraction of N photons' power. Each photon carries exactly its power (see
/// run_photon), so a sum exceeds N only by floating-point rounding: such a fraction is 1. A larger
/// excess is left for the table's own check to refuse (it would be a defect).
double fraction_of(double sum, double N) {
  const double f = sum / N;
  return f > 1 && f <= 1 + 1e-12 ? 1.0 : f;
}

SourceAbsorption source_absorption(const SensorModel& m, const Pairing& pairing, const Source& src, const TraceCheckpoint& st,
                                   std::size_t nb) {
  const std::size_t ns = m.surfaces.size(), np = pairing.pairs.size();
  const TraceCheckpoint& total = st;
  const auto& chunk_n = st.chunk_n;
  const double N = static_cast<double>(st.done);
  SourceAbsorption sa;
  sa.name = src.name;
  sa.center_nm = src.center_nm;
  sa.fwhm_nm = src.fwhm_nm;
  sa.photons = st.done;
  sa.escaped = fraction_of(total.escaped, N);
  sa.escaped_stderr = batch_stderr(st.chunk_escaped, chunk_n);
  sa.terminated = fraction_of(total.terminated, N);
  for (Body body : {Body::test_mass, Body::housing}) {
    std::vector<double> sums(chunk_n.size(), 0.0);
    double sum = 0;
    for (std::size_t s = 0; s < ns; ++s) {
      if (m.surfaces[s].body != body) continue;
      sum += total.surface[s];
      for (std::size_t c = 0; c < sums.size(); ++c) sums[c] += st.chunk_surface[s][c];
    }
    (body == Body::test_mass ? sa.test_mass_absorbed : sa.housing_absorbed) = fraction_of(sum, N);
    (body == Body::test_mass ? sa.test_mass_stderr : sa.housing_stderr) = batch_stderr(sums, chunk_n);
  }
  for (std::size_t s = 0; s < ns; ++s) sa.surfaces.push_back({m.surfaces[s].name, fraction_of(total.surface[s], N), batch_stderr(st.chunk_surface[s], chunk_n)});
  for (std::size_t p = 0; p < np; ++p) {
    PairAbsorption pa;
    pa.housing = pairing.pairs[p].housing;
    pa.tm_spectrum.resize(nb);
    pa.housing_spectrum.resize(nb);
    for (std::size_t k = 0; k < nb; ++k) {
      pa.tm_spectrum[k] = fraction_of(total.pair_tm[p * nb + k], N);
      pa.housing_spectrum[k] = fraction_of(total.pair_h[p * nb + k], N);
      pa.tm_absorbed += pa.tm_spectrum[k];
      pa.housing_absorbed += pa.housing_spectrum[k];
    }
    pa.tm_absorbed = fraction_of(pa.tm_absorbed, 1.0);
    pa.housing_absorbed = fraction_of(pa.housing_absorbed, 1.0);
    pa.tm_stderr = batch_stderr(st.chunk_pair_tm[p], chunk_n);
    pa.housing_stderr = batch_stderr(st.chunk_pair_h[p], chunk_n);
    sa.pairs.push_back(std::move(pa));
  }
  // Sums over several surfaces or pairs, each with the batch-means error of its own per-chunk
  // sums (the parts are correlated within a chunk).
  const std::size_t C = chunk_n.size();
  auto group = [&](std::string name, const std::vector<double>& sums) {
    double sum = 0;
    for (double v : sums) sum += v;
    sa.groups.push_back({std::move(name), std::max(0.0, fraction_of(sum, N)), batch_stderr(sums, chunk_n)});
  };
  std::vector<double> paired(C, 0.0), housing(C, 0.0);
  for (std::size_t p = 0; p < np; ++p)
    for (std::size_t c = 0; c < C; ++c) paired[c] += st.chunk_pair_h[p][c];
  for (std::size_t s = 0; s < ns; ++s)
    if (m.surfaces[s].body == Body::housing)
      for (std::size_t c = 0; c < C; ++c) housing[c] += st.chunk_surface[s][c];
  std::vector<double> unpaired(C);
  for (std::size_t c = 0; c < C; ++c) unpaired[c] = housing[c] - paired[c];
  group("housing_paired", paired);
  group("housing_unpaired", unpaired);
  for (Electrode e : {Electrode::bias_pos, Electrode::bias_neg, Electrode::injection, Electrode::sensing, Electrode::ground}) {
    std::vector<double> sums(C, 0.0);
    bool any = false;
    for (std::size_t s = 0; s < ns; ++s)
      if (m.surfaces[s].body == Body::housing && m.surfaces[s].electrode == e) {
        any = true;
        for (std::size_t c = 0; c < C; ++c) sums[c] += st.chunk_surface[s][c];
      }
    if (any) group("electrode." + std::string(to_string(e)), sums);
  }
  return sa;
}

/// A source's running state before its first photon.
TraceCheckpoint fresh_state(std::size_t ns, std::size_t np, std::size_t nb, std::size_t nt) {
  TraceCheckpoint st;
  st.surface.assign(ns, 0);
  st.pair_tm.assign(np * nb, 0);
  st.pair_h.assign(np * nb, 0);
  st.triangle.assign(nt, 0);
  st.chunk_surface.resize(ns);
  st.chunk_pair_tm.resize(np);
  st.chunk_pair_h.resize(np);
  return st;
}

/// Adds one chunk's tally (n photons) to the running state: the totals and the per-chunk sums
/// the batch-means errors come from. Called in chunk order, so the sums do not depend on threads.
void reduce_chunk(const Tally& t, long long n, TraceCheckpoint& st) {
  const std::size_t ns = st.surface.size(), np = st.chunk_pair_tm.size(), nb = np ? st.pair_tm.size() / np : 0;
  for (std::size_t s = 0; s < ns; ++s) {
    st.surface[s] += t.surface[s];
    st.chunk_surface[s].push_back(t.surface[s]);
  }
  for (std::size_t p = 0; p < np; ++p) {
    double a = 0, b = 0;
    for (std::size_t k = 0; k < nb; ++k) {
      st.pair_tm[p * nb + k] += t.pair_tm[p * nb + k];
      st.pair_h[p * nb + k] += t.pair_h[p * nb + k];
      a += t.pair_tm[p * nb + k];
      b += t.pair_h[p * nb + k];
    }
    st.chunk_pair_tm[p].push_back(a);
    st.chunk_pair_h[p].push_back(b);
  }
  st.escaped += t.escaped;
  st.terminated += t.terminated;
  st.rays += t.rays;
  st.chunk_escaped.push_back(t.escaped);
  st.chunk_n.push_back(n);
}

/// Per-cell sums of one source for the map tallies: sum_c S_c, sum_c S_c^2, sum_c S_c n_c over
/// chunks c (S_c a chunk's power in the cell, n_c its photons) and sum_c n_c^2: the batch-means
/// variance of each cell without keeping per-chunk values.
struct CellState {
  std::vector<double> sum, sum_sq, sum_sn;
  double n2 = 0;
  std::size_t chunks = 0;
  std::vector<double> chunk_sum;  ///< this chunk's power per cell (zero outside `touched`)
  std::vector<std::size_t> touched;
  explicit CellState(std::size_t n) : sum(n, 0), sum_sq(n, 0), sum_sn(n, 0), chunk_sum(n, 0) {}
  /// Adds one chunk (called in chunk order; within the chunk, hits in the order of the photons).
  void add(const Tally& t, long long n) {
    for (const auto& [c, a] : t.cell_hits) {
      const std::size_t k = static_cast<std::size_t>(c);
      if (chunk_sum[k] == 0) touched.push_back(k);
      chunk_sum[k] += a;
    }
    for (std::size_t k : touched) {
      const double S = chunk_sum[k];
      sum[k] += S;
      sum_sq[k] += S * S;
      sum_sn[k] += S * static_cast<double>(n);
      chunk_sum[k] = 0;
    }
    touched.clear();
    n2 += static_cast<double>(n) * static_cast<double>(n);
    ++chunks;
  }
  /// Fractions of the N photons emitted and their batch-means standard errors.
  void finish(double N, std::vector<double>& absorbed, std::vector<double>& err) const {
    absorbed.assign(sum.size(), 0);
    err.assign(sum.size(), 0);
    const double C = static_cast<double>(chunks);
    for (std::size_t k = 0; k < sum.size(); ++k) {
      const double mu = sum[k] / N;
      absorbed[k] = mu;
      if (chunks < 2) continue;
      const double var = sum_sq[k] / (N * N) - 2 * mu * sum_sn[k] / (N * N) + mu * mu * n2 / (N * N);
      err[k] = std::sqrt(std::max(0.0, var) * C / (C - 1));
    }
  }
};

/// Running sums of the per-chunk surface tallies for the --target-stderr check: per surface
/// sum_c S_c, sum_c S_c^2, sum_c S_c n_c and sum_c n_c, n_c^2, so the batch-means error of
/// batch_stderr() costs O(surfaces) a wave instead of O(surfaces x chunks).
struct BatchSums {
  std::vector<double> s, s2, sn;
  double n = 0, n2 = 0;
  std::size_t chunks = 0;
  explicit BatchSums(const TraceCheckpoint& st) : s(st.surface.size(), 0), s2(st.surface.size(), 0), sn(st.surface.size(), 0) {
    for (std::size_t c = 0; c < st.chunk_n.size(); ++c) add_chunk(st, c);
  }
  void add_chunk(const TraceCheckpoint& st, std::size_t c) {
    const double nc = static_cast<double>(st.chunk_n[c]);
    for (std::size_t k = 0; k < s.size(); ++k) {
      const double S = st.chunk_surface[k][c];
      s[k] += S;
      s2[k] += S * S;
      sn[k] += S * nc;
    }
    n += nc;
    n2 += nc * nc;
    ++chunks;
  }
  /// The newest chunk of st.
  void add(const TraceCheckpoint& st) { add_chunk(st, st.chunk_n.size() - 1); }
  /// batch_stderr() of surface k from the sums: sum_c (n_c/N)^2 (S_c/n_c - mu)^2 C/(C-1).
  double stderr_of(std::size_t k) const {
    if (chunks < 2) return 0;
    const double mu = s[k] / n, C = static_cast<double>(chunks);
    const double var = (s2[k] - 2 * mu * sn[k] + mu * mu * n2) / (n * n);
    return std::sqrt(std::max(0.0, var) * C / (C - 1));
  }
  /// Done with a source: its minimum photons traced and, with a target, every surface above 1 %
  /// of the power known to the target standard error.
  bool converged(const TraceCheckpoint& st, const TraceOptions& o) const {
    if (st.done < o.photons_per_source) return false;
    if (o.target_stderr <= 0) return true;
    for (std::size_t k = 0; k < s.size(); ++k) {
      const double f = st.surface[k] / static_cast<double>(st.done);
      if (f > 0.01 && stderr_of(k) > o.target_stderr) return false;
    }
    return true;
  }
};

/// The wave's chunk tallies of every process: each packs its own chunks (zeros elsewhere), the
/// split's sum adds the buffers, and every chunk is unpacked (x + 0 = x: exact).
void exchange_wave(const ChunkSplit& split, std::vector<Tally>& tallies, std::size_t nchunks, std::size_t ns, std::size_t npb, bool cells) {
  const std::size_t L = ns + 2 * npb + 3;
  std::vector<double> buf(nchunks * L, 0.0);
  for (std::size_t c = 0; c < nchunks; ++c) {
    if (static_cast<int>(c % static_cast<std::size_t>(split.parts)) != split.part) continue;
    const Tally& t = tallies[c];
    double* b = &buf[c * L];
    std::copy(t.surface.begin(), t.surface.end(), b);
    std::copy(t.pair_tm.begin(), t.pair_tm.end(), b + ns);
    std::copy(t.pair_h.begin(), t.pair_h.end(), b + ns + npb);
    b[ns + 2 * npb] = t.escaped;
    b[ns + 2 * npb + 1] = t.terminated;
    b[ns + 2 * npb + 2] = static_cast<double>(t.rays);  // exact below 2^53 rays a chunk
  }
  split.sum(buf);
  for (std::size_t c = 0; c < nchunks; ++c) {
    Tally& t = tallies[c];
    const double* b = &buf[c * L];
    std::copy(b, b + ns, t.surface.begin());
    std::copy(b + ns, b + ns + npb, t.pair_tm.begin());
    std::copy(b + ns + npb, b + ns + 2 * npb, t.pair_h.begin());
    t.escaped = b[ns + 2 * npb];
    t.terminated = b[ns + 2 * npb + 1];
    t.rays = static_cast<long long>(b[ns + 2 * npb + 2]);
  }
  if (!cells) return;
  // The hit cells of every chunk, in the order of its absorptions: [chunk, n, (cell, power) x n]
  // for each of this process's chunks (cell indices below 2^53: exact as doubles).
  std::vector<double> mine;
  for (std::size_t c = 0; c < nchunks; ++c) {
    if (static_cast<int>(c % static_cast<std::size_t>(split.parts)) != split.part) continue;
    const auto& hits = tallies[c].cell_hits;
    mine.push_back(static_cast<double>(c));
    mine.push_back(static_cast<double>(hits.size()));
    for (const auto& [cell, power] : hits) {
      mine.push_back(static_cast<double>(cell));
      mine.push_back(power);
    }
  }
  const std::vector<double> all = split.gather_all(mine);
  for (std::size_t i = 0; i + 1 < all.size();) {
    const std::size_t c = static_cast<std::size_t>(all[i]), n = static_cast<std::size_t>(all[i + 1]);
    i += 2;
    if (c >= nchunks || i + 2 * n > all.size()) throw std::runtime_error("trace: a malformed hit-cell exchange");
    auto& hits = tallies[c].cell_hits;
    if (static_cast<int>(c % static_cast<std::size_t>(split.parts)) != split.part) {
      hits.clear();
      for (std::size_t k = 0; k < n; ++k) hits.emplace_back(static_cast<long>(all[i + 2 * k]), all[i + 2 * k + 1]);
    }
    i += 2 * n;
  }
}

/// Traces photons [first, last) of one source in chunks of `chunk`, chunk c into tallies[c], on
/// the arena's threads; false when stopped.
bool run_wave(tbb::task_arena& arena, const Transport& transport, std::vector<Tally>& tallies, int source, long long first,
              long long last, long long chunk, const TraceOptions& o, std::size_t ns, std::size_t np, std::size_t nb, int64_t* triangles,
              std::size_t nt) {
  const std::size_t nchunks = static_cast<std::size_t>((last - first + chunk - 1) / chunk);
  std::atomic<bool> stopped{false};
  arena.execute([&] {
    // One chunk per task (simple partitioner, grain 1): idle threads steal single chunks, so
    // the wave ends with at most one chunk of imbalance.
    tbb::parallel_for(
        tbb::blocked_range<std::size_t>(0, nchunks, 1),
        [&](const tbb::blocked_range<std::size_t>& range) {
          for (std::size_t c = range.begin(); c < range.end(); ++c) {
            if (o.stop && o.stop->load()) {
              stopped = true;
              return;
            }
            Tally& t = tallies[c];
            if (o.split && static_cast<int>(c % static_cast<std::size_t>(o.split->parts)) != o.split->part) {
              t.init(ns, np, nb, nullptr);  // another process's chunk: filled in by the exchange
              continue;
            }
            const int worker = tbb::this_task_arena::current_thread_index();
            if (triangles && (worker < 0 || worker >= arena.max_concurrency()))
              throw std::logic_error("tracer: a worker outside the arena's slots");  // each slot owns one array
            t.init(ns, np, nb, triangles ? triangles + static_cast<std::size_t>(worker) * nt : nullptr);
            const long long begin = first + static_cast<long long>(c) * chunk, end = std::min(begin + chunk, last);
            for (long long ph = begin; ph < end; ++ph) {
              if ((ph & 63) == 0 && o.stop && o.stop->load(std::memory_order_relaxed)) {
                stopped = true;
                return;
              }
              if (o.record_rays) transport.run_photon<true>(source, ph, t);
              else transport.run_photon<false>(source, ph, t);
            }
          }
        },
        tbb::simple_partitioner());
  });
  return !stopped && !(o.stop && o.stop->load());
}
}  // namespace

TraceResult trace(const SensorModel& m, const Pairing& pairing, const TraceOptions& o) {
  validate_for_trace(m, o);
  if (o.hit_cells && (o.resume || o.checkpoint)) throw InputError("hit_cells cannot be combined with a checkpoint or a resume");
  if (o.resume) validate_checkpoint(m, pairing, o, *o.resume);
  const int threads = o.threads > 0 ? o.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  tbb::task_arena arena(threads);
  const std::vector<double> bins = wavelength_bins(m.sources, o.bin_width_nm);
  const std::size_t ns = m.surfaces.size(), np = pairing.pairs.size(), nb = bins.size(), nt = m.triangles.size();
  const long long chunk = chunk_size(o);

  std::unique_ptr<Transport> transport;
  arena.execute([&] { transport = std::make_unique<Transport>(m, pairing, o, bins); });

  TraceResult result;
  AbsorptionTable& table = result.table;
  table.wavelength_bins_nm = bins;
  const auto areas = m.surface_areas_m2();
  for (std::size_t s = 0; s < ns; ++s) table.surfaces.push_back({m.surfaces[s].name, m.surfaces[s].body, m.surfaces[s].electrode, areas[s]});
  table.pairs = pairing.pairs;
  table.seed = o.seed;
  table.threads = threads;

  const auto t0 = std::chrono::steady_clock::now();
  if (o.split && (o.record_rays || o.checkpoint || o.resume || (o.hit_cells && !o.split->gather_all) || o.split->parts < 1 || o.split->part < 0 || o.split->part >= o.split->parts ||
                  o.split->wave_chunks == 0 || !o.split->sum || !o.split->sum_int))
    throw std::invalid_argument("trace: a ChunkSplit needs 0 <= part < parts, wave_chunks > 0 and both sums, gather_all with hit_cells, and no record_rays, checkpoint or resume");
  const std::size_t wave = o.split ? o.split->wave_chunks : static_cast<std::size_t>(threads) * 32;
  const double planned = static_cast<double>(o.photons_per_source) * static_cast<double>(m.sources.size());
  double done_total = 0;
  long long max_photons = 0;
  auto last_checkpoint = std::chrono::steady_clock::now();
  std::size_t first_source = 0;
  if (o.resume) {
    const TraceCheckpoint& r = *o.resume;  // checked by validate_checkpoint above
    for (std::size_t k = 0; k < r.finished.size(); ++k) {
      table.sources.push_back(r.finished[k]);
      if (o.triangle_tallies) {
        if (k >= r.finished_triangles.size()) throw InputError("the checkpoint has no per-triangle tallies");
        result.triangle_absorbed.push_back(r.finished_triangles[k]);
      }
      max_photons = std::max(max_photons, r.finished[k].photons);
      done_total += static_cast<double>(r.finished[k].photons);
    }
    result.rays = r.finished_rays;
    first_source = static_cast<std::size_t>(r.source);
  }
  for (std::size_t si = first_source; si < m.sources.size(); ++si) {
    // The running state of this source is itself the checkpoint: a resume starts from it and a
    // save hands it out as it is.
    TraceCheckpoint st;
    if (o.resume && si == first_source) {
      st = *o.resume;
      st.finished.clear();
      st.finished_triangles.clear();
      done_total += static_cast<double>(st.done);
    } else {
      st = fresh_state(ns, np, nb, nt);
    }
    st.source = static_cast<int>(si);
    auto save = [&](bool force) {
      if (!o.checkpoint) return;
      const auto now = std::chrono::steady_clock::now();
      if (!force && std::chrono::duration<double>(now - last_checkpoint).count() < o.checkpoint_interval_s) return;
      last_checkpoint = now;
      st.finished = table.sources;
      st.finished_triangles = result.triangle_absorbed;
      st.finished_rays = result.rays;
      o.checkpoint(st);
    };
    const long long cap = o.target_stderr > 0 ? std::max(o.max_photons_per_source, o.photons_per_source) : o.photons_per_source;
    std::vector<Tally> tallies(wave);
    CellState cells(o.hit_cells ? o.hit_cells->cell_count() : 0);
    // The per-triangle sums in fixed point, one array per worker (a resumed state's doubles are
    // such sums already: they start worker 0's).
    const std::size_t workers = static_cast<std::size_t>(arena.max_concurrency());
    std::vector<int64_t> tri_fixed(o.triangle_tallies ? workers * nt : 0);
    if (!tri_fixed.empty())
      for (std::size_t k = 0; k < nt; ++k) tri_fixed[k] = std::llround(st.triangle[k] * kFixedScale);
    auto sync_triangles = [&] {
      if (tri_fixed.empty()) return;
      if (o.split) {
        // Every process's integer sums, exactly; the result is kept in the first worker's array.
        std::vector<int64_t> mine(nt, 0);
        for (std::size_t k = 0; k < nt; ++k)
          for (std::size_t w = 0; w < workers; ++w) mine[k] += tri_fixed[w * nt + k];
        o.split->sum_int(mine);
        std::fill(tri_fixed.begin(), tri_fixed.end(), 0);
        std::copy(mine.begin(), mine.end(), tri_fixed.begin());
      }
      for (std::size_t k = 0; k < nt; ++k) {
        int64_t sum = 0;
        for (std::size_t w = 0; w < workers; ++w) sum += tri_fixed[w * nt + k];
        st.triangle[k] = static_cast<double>(sum) / kFixedScale;
      }
    };
    int64_t* triangles = tri_fixed.empty() ? nullptr : tri_fixed.data();
    BatchSums batch(st);
    while (!batch.converged(st, o) && st.done < cap) {
      const long long goal = st.done < o.photons_per_source ? o.photons_per_source : cap;
      const long long last = std::min(goal, st.done + static_cast<long long>(wave) * chunk);
      if (!run_wave(arena, *transport, tallies, static_cast<int>(si), st.done, last, chunk, o, ns, np, nb, triangles, nt)) throw Interrupted();
      if (o.split) exchange_wave(*o.split, tallies, static_cast<std::size_t>((last - st.done + chunk - 1) / chunk), ns, np * nb, o.hit_cells != nullptr);
      // Reduce in chunk order.
      for (long long first = st.done, c = 0; first < last; first += chunk, ++c) {
        const Tally& t = tallies[static_cast<std::size_t>(c)];
        reduce_chunk(t, std::min(first + chunk, last) - first, st);
        batch.add(st);
        if (o.hit_cells) cells.add(t, std::min(first + chunk, last) - first);
        if (o.record_rays && static_cast<long long>(result.recorded_rays.size()) < 6 * o.record_rays_limit)
          result.recorded_rays.insert(result.recorded_rays.end(), t.rays_recorded.begin(), t.rays_recorded.end());
      }
      done_total += static_cast<double>(last - st.done);
      st.done = last;
      if (o.progress) o.progress(std::min(1.0, done_total / planned));
      if (o.checkpoint) sync_triangles();
      save(false);
    }
    sync_triangles();
    if (o.triangle_tallies) {
      std::vector<double> tri(nt);
      for (std::size_t k = 0; k < nt; ++k) tri[k] = st.triangle[k] / static_cast<double>(st.done);
      result.triangle_absorbed.push_back(std::move(tri));
    }
    if (o.hit_cells) {
      result.cell_absorbed.emplace_back();
      result.cell_stderr.emplace_back();
      cells.finish(static_cast<double>(st.done), result.cell_absorbed.back(), result.cell_stderr.back());
    }
    result.rays += st.rays;
    table.sources.push_back(source_absorption(m, pairing, m.sources[si], st, nb));
    max_photons = std::max(max_photons, st.done);
  }
  table.photons_per_source = max_photons;
  result.trace_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

double raw_traversal_rays_per_s(const SensorModel& m, const std::vector<float>& rays, int threads, int repeats) {
  const std::size_t n = rays.size() / 6;
  if (n == 0) return 0;
  tbb::task_arena arena(std::max(1, threads));
  std::unique_ptr<EmbreeScene> scene;
  arena.execute([&] { scene = std::make_unique<EmbreeScene>(m.vertices_m, m.triangles); });
  double best = 0;
  for (int r = 0; r < repeats; ++r) {
    std::atomic<long long> hits{0};
    const auto t0 = std::chrono::steady_clock::now();
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& range) {
        long long h = 0;
        for (std::size_t i = range.begin(); i < range.end(); ++i) {
          const float* q = &rays[6 * i];
          EmbreeScene::Hit hit;
          h += scene->intersect(Eigen::Vector3d(q[0], q[1], q[2]), Eigen::Vector3d(q[3], q[4], q[5]), hit);
        }
        hits += h;
      });
    });
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = std::max(best, static_cast<double>(n) / dt);
  }
  return best;
}

}  // namespace photocharge::raytrace
