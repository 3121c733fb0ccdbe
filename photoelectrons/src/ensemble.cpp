// Photoelectron launches and flights (ensemble.hpp); their tallies are in tallies.cpp.
#include "photocharge/photoelectrons/ensemble.hpp"

#include <Random123/philox.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <tuple>
#include <thread>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/triangle.hpp"

namespace photocharge::photoelectrons {

namespace {
constexpr double kElectronMass_kg = 9.1093837015e-31;

int thread_count(int threads) { return threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency())); }

/// Eight 32-bit words per electron from Philox4x32-10: counter (i lo, i hi, stream, block), key
/// (seed lo, seed hi ^ a tag that keeps these numbers apart from the photon trace's).
std::array<uint32_t, 8> electron_words(unsigned long long seed, std::uint32_t stream, long long i) {
  r123::Philox4x32 rng;
  const r123::Philox4x32::key_type key = {{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32) ^ 0x656c6563u}};
  r123::Philox4x32::ctr_type ctr = {{static_cast<uint32_t>(i), static_cast<uint32_t>(static_cast<unsigned long long>(i) >> 32), stream, 0u}};
  const auto a = rng(ctr, key);
  ctr[3] = 1u;
  const auto b = rng(ctr, key);
  return {a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]};
}
double u01(uint32_t x) { return (static_cast<double>(x) + 0.5) * (1.0 / 4294967296.0); }
/// Eight words for reflection g of electron i: counters (i lo, i hi, stream, 2g) and (..., 2g + 1),
/// the key tagged apart from the launches' and the photon trace's.
std::array<uint32_t, 8> reflection_words(unsigned long long seed, std::uint32_t stream, std::size_t i, int g) {
  r123::Philox4x32 rng;
  const r123::Philox4x32::key_type key = {{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32) ^ 0x7265666cu}};
  r123::Philox4x32::ctr_type ctr = {{static_cast<uint32_t>(i), static_cast<uint32_t>(static_cast<unsigned long long>(i) >> 32), stream,
                                     2u * static_cast<uint32_t>(g)}};
  const auto a = rng(ctr, key);
  ctr[3] += 1u;
  const auto b = rng(ctr, key);
  return {a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]};
}
/// A direction about the unit normal n by Lambert's law (the flux's: cos^2 theta uniform on
/// [0, 1]), from two uniforms; cos2 = cos^2 theta.
Eigen::Vector3d lambertian(const Eigen::Vector3d& n, double cos2, double u_phi) {
  const double c = std::sqrt(cos2), sn = std::sqrt(std::max(0.0, 1 - c * c)), ph = 2 * units::pi * u_phi;
  const Eigen::Vector3d t1 = (std::abs(n.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY()).cross(n).normalized();
  const Eigen::Vector3d t2 = n.cross(t1);
  return (c * n + sn * std::cos(ph) * t1 + sn * std::sin(ph) * t2).normalized();
}
/// A uniform on (0, 1) with 53 random bits.
double u53(uint32_t hi, uint32_t lo) { return (static_cast<double>(hi >> 5) * 67108864.0 + static_cast<double>(lo >> 6) + 0.5) / 9007199254740992.0; }

/// Inverse CDF of the energy law on tables of quantiles (the laws without a closed form): uniform
/// in u up to u = 1 - 1/64, then uniform in log(1 - u) down to 1 - u = 1e-15, where the
/// Fowler-DuBridge tail is exponential and the quantile is linear in log(1 - u).
struct QuantileTable {
  static constexpr int kBody = 4097, kTail = 1025;
  static constexpr double kSplit = 1.0 / 64, kLogMin = -34.538776394910684;  // log(1e-15)
  std::vector<double> body, tail;  // body[j]: u = j (1 - kSplit) / (kBody - 1); tail[j]: log(1 - u) = log(kSplit) + j (kLogMin - log kSplit) / (kTail - 1)
  static double lerp(const std::vector<double>& q, double x) {
    const std::size_t j = std::min(q.size() - 2, static_cast<std::size_t>(std::max(0.0, x)));
    return q[j] + (x - static_cast<double>(j)) * (q[j + 1] - q[j]);
  }
  double sample(double u) const {
    if (u <= 1 - kSplit) return lerp(body, u / (1 - kSplit) * (kBody - 1));
    const double l0 = std::log(kSplit);
    return lerp(tail, std::min(1.0, (std::log1p(-u) - l0) / (kLogMin - l0)) * (kTail - 1));
  }
};
QuantileTable quantiles(double e_max, const emission::EscapeSpec& spec) {
  emission::EscapeSpec normal = spec;
  normal.angle = emission::AngularDistribution::normal;
  const double kT = 8.617333262e-5 * spec.temperature_K;  // eV
  const double top = e_max + 80 * kT;
  // The energy at which the survival F(B) = P(eps > B) equals `survive`, by bisection.
  auto energy = [&](double survive, double lo) {
    double hi = top;
    for (int it = 0; it < 100 && hi - lo > 1e-15 * top; ++it) {
      const double mid = 0.5 * (lo + hi);
      (emission::escape_fraction(mid, e_max, normal) > survive ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
  };
  QuantileTable t;
  t.body.resize(QuantileTable::kBody);
  t.tail.resize(QuantileTable::kTail);
  t.body[0] = 0;
  for (int j = 1; j < QuantileTable::kBody; ++j)
    t.body[static_cast<std::size_t>(j)] = energy(1 - j * (1 - QuantileTable::kSplit) / (QuantileTable::kBody - 1), t.body[static_cast<std::size_t>(j - 1)]);
  const double l0 = std::log(QuantileTable::kSplit);
  t.tail[0] = t.body.back();
  for (int j = 1; j < QuantileTable::kTail; ++j)
    t.tail[static_cast<std::size_t>(j)] = energy(std::exp(l0 + j * (QuantileTable::kLogMin - l0) / (QuantileTable::kTail - 1)), t.tail[static_cast<std::size_t>(j - 1)]);
  return t;
}

double sample_energy(double u, double e_max, const emission::EscapeSpec& spec, const QuantileTable* table) {
  switch (spec.energy) {
    case emission::EnergyDistribution::triangular: {
      const double m = spec.peak_fraction;
      return u <= m ? e_max * std::sqrt(u * m) : e_max * (1 - std::sqrt((1 - u) * (1 - m)));
    }
    case emission::EnergyDistribution::uniform: return u * e_max;
    case emission::EnergyDistribution::fowler_dubridge: return table->sample(u);
  }
  return 0;
}

}  // namespace

FaceLocator::FaceLocator(const electrostatics::FieldSpace& s) : space_(s) {
  if (s.faces.empty()) throw InputError("the field's mesh has no boundary faces");
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  std::vector<double> size;
  size.reserve(s.faces.size());
  for (const auto& f : s.faces) {
    Eigen::Vector3d a = s.nodes_m[static_cast<std::size_t>(f[0])], flo = a, fhi = a;
    for (int k = 1; k < 3; ++k) {
      flo = flo.cwiseMin(s.nodes_m[static_cast<std::size_t>(f[static_cast<std::size_t>(k)])]);
      fhi = fhi.cwiseMax(s.nodes_m[static_cast<std::size_t>(f[static_cast<std::size_t>(k)])]);
    }
    lo = lo.cwiseMin(flo);
    hi = hi.cwiseMax(fhi);
    size.push_back((fhi - flo).maxCoeff());
  }
  std::nth_element(size.begin(), size.begin() + static_cast<long>(size.size() / 2), size.end());
  const double extent = std::max((hi - lo).maxCoeff(), 1e-12);
  // Cells about twice the median face, at most ~4e6 of them.
  cell_m_ = std::max({2 * size[size.size() / 2], extent / 160, 1e-12});
  const double pad = 1e-6 * extent;
  lo_ = lo - Eigen::Vector3d::Constant(pad);
  for (int k = 0; k < 3; ++k) n_[k] = std::max(1, static_cast<int>(std::ceil((hi[k] - lo_[k] + pad) / cell_m_)));
  auto cell_of = [&](const Eigen::Vector3d& p) {
    Eigen::Vector3i c;
    for (int k = 0; k < 3; ++k) c[k] = std::clamp(static_cast<int>(std::floor((p[k] - lo_[k]) / cell_m_)), 0, n_[k] - 1);
    return c;
  };
  const std::size_t cells = static_cast<std::size_t>(n_.x()) * static_cast<std::size_t>(n_.y()) * static_cast<std::size_t>(n_.z());
  std::vector<std::uint32_t> count(cells + 1, 0);
  std::vector<std::pair<Eigen::Vector3i, Eigen::Vector3i>> box(s.faces.size());
  for (std::size_t f = 0; f < s.faces.size(); ++f) {
    Eigen::Vector3d flo = s.nodes_m[static_cast<std::size_t>(s.faces[f][0])], fhi = flo;
    for (int k = 1; k < 3; ++k) {
      flo = flo.cwiseMin(s.nodes_m[static_cast<std::size_t>(s.faces[f][static_cast<std::size_t>(k)])]);
      fhi = fhi.cwiseMax(s.nodes_m[static_cast<std::size_t>(s.faces[f][static_cast<std::size_t>(k)])]);
    }
    box[f] = {cell_of(flo - Eigen::Vector3d::Constant(pad)), cell_of(fhi + Eigen::Vector3d::Constant(pad))};
    for (int z = box[f].first.z(); z <= box[f].second.z(); ++z)
      for (int y = box[f].first.y(); y <= box[f].second.y(); ++y)
        for (int x = box[f].first.x(); x <= box[f].second.x(); ++x) ++count[static_cast<std::size_t>(cell_index({x, y, z})) + 1];
  }
  for (std::size_t c = 0; c < cells; ++c) count[c + 1] += count[c];
  start_ = count;
  faces_.resize(count.back());
  for (std::size_t f = 0; f < s.faces.size(); ++f)
    for (int z = box[f].first.z(); z <= box[f].second.z(); ++z)
      for (int y = box[f].first.y(); y <= box[f].second.y(); ++y)
        for (int x = box[f].first.x(); x <= box[f].second.x(); ++x) faces_[count[static_cast<std::size_t>(cell_index({x, y, z}))]++] = static_cast<std::uint32_t>(f);
}

Eigen::Vector3d FaceLocator::closest_point(int f, const Eigen::Vector3d& p) const {
  const auto& t = space_.faces[static_cast<std::size_t>(f)];
  return closest_on_triangle(p, space_.nodes_m[static_cast<std::size_t>(t[0])], space_.nodes_m[static_cast<std::size_t>(t[1])],
                             space_.nodes_m[static_cast<std::size_t>(t[2])]);
}

int FaceLocator::locate(const Eigen::Vector3d& p, int marker, double tolerance_m) const {
  Eigen::Vector3i c;
  for (int k = 0; k < 3; ++k) {
    const double x = std::floor((p[k] - lo_[k]) / cell_m_);
    if (!(x >= 0 && x < n_[k])) return -1;
    c[k] = static_cast<int>(x);
  }
  const long ci = cell_index(c);
  int best = -1;
  double best_d = tolerance_m;
  for (std::uint32_t j = start_[static_cast<std::size_t>(ci)]; j < start_[static_cast<std::size_t>(ci) + 1]; ++j) {
    const int f = static_cast<int>(faces_[j]);
    if (space_.face_marker[static_cast<std::size_t>(f)] != marker) continue;
    const double d = (closest_point(f, p) - p).norm();
    if (d <= best_d && (best < 0 || d < best_d || f < best)) {
      best_d = d;
      best = f;
    }
  }
  return best;
}

Launches sample_launches(const photoelectrons::FlightMesh& mesh, const FaceLocator& locator, const std::vector<EmissionSite>& sites,
                         const std::vector<emission::EscapeSpec>& specs, const LaunchOptions& o) {
  if (sites.empty()) throw InputError("no emission sites: no light is absorbed where electrons can leave");
  if (o.electrons < 1 || o.electrons > 2000000000LL) throw InputError("the number of electrons must be in [1, 2e9]");
  if (o.phases < 1) throw InputError("at least one drive phase is needed");
  std::vector<double> cdf(sites.size());
  double total = 0;
  for (std::size_t i = 0; i < sites.size(); ++i) {
    const EmissionSite& s = sites[i];
    if (!(s.electrons_per_J > 0) || !std::isfinite(s.electrons_per_J) || !(s.e_max_eV > 0) || !std::isfinite(s.e_max_eV) || !s.position_m.allFinite())
      throw InputError("emission site " + std::to_string(i) + ": its weight, E_max and position must be positive (weight, E_max) and finite");
    if (s.spec < 0 || static_cast<std::size_t>(s.spec) >= specs.size()) throw InputError("emission site " + std::to_string(i) + ": no such energy law");
    total += s.electrons_per_J;
    cdf[i] = total;
  }
  // The laws without a closed-form inverse: one quantile table per (law, E_max).
  std::map<std::pair<int, double>, QuantileTable> tables;
  for (const auto& s : sites)
    if (specs[static_cast<std::size_t>(s.spec)].energy == emission::EnergyDistribution::fowler_dubridge && !tables.count({s.spec, s.e_max_eV}))
      tables[{s.spec, s.e_max_eV}] = quantiles(s.e_max_eV, specs[static_cast<std::size_t>(s.spec)]);

  const std::size_t n = static_cast<std::size_t>(o.electrons);
  Launches L;
  L.electrons_per_J = total;
  L.cell.resize(n);
  L.site.resize(n);
  L.phase.resize(n);
  L.position_m.resize(n);
  L.velocity_m_per_s.resize(n);
  L.energy_eV.resize(n);
  L.normal_energy_eV.resize(n);
  tbb::task_arena arena(thread_count(o.threads));
  // The sites first (their faces are located once each), then everything else.
  std::vector<std::array<uint32_t, 8>> words;
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const auto w = electron_words(o.seed, o.stream, static_cast<long long>(i));
        const double x = u53(w[0], w[1]) * total;
        const std::size_t s = std::min(sites.size() - 1, static_cast<std::size_t>(std::upper_bound(cdf.begin(), cdf.end(), x) - cdf.begin()));
        L.site[i] = static_cast<int>(s);
      }
    });
  });
  std::vector<int> used(L.site);
  std::sort(used.begin(), used.end());
  used.erase(std::unique(used.begin(), used.end()), used.end());
  std::vector<int> face_of(sites.size(), -1);
  std::vector<Eigen::Vector3d> snapped(sites.size());
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, used.size(), 256), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t j = r.begin(); j < r.end(); ++j) {
        const std::size_t s = static_cast<std::size_t>(used[j]);
        const int f = locator.locate(sites[s].position_m, sites[s].surface, o.locate_tolerance_m);
        face_of[s] = f;
        if (f >= 0) snapped[s] = locator.closest_point(f, sites[s].position_m);
      }
    });
  });
  for (int s : used)
    if (face_of[static_cast<std::size_t>(s)] < 0) {
      const auto& p = sites[static_cast<std::size_t>(s)].position_m;
      throw InputError("emission site at (" + std::to_string(p.x() * 1e3) + ", " + std::to_string(p.y() * 1e3) + ", " + std::to_string(p.z() * 1e3) +
                       ") mm lies on no boundary face of its surface in the field's mesh: was the field computed for this sensor?");
    }
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const auto w = electron_words(o.seed, o.stream, static_cast<long long>(i));
        const EmissionSite& s = sites[static_cast<std::size_t>(L.site[i])];
        const emission::EscapeSpec& spec = specs[static_cast<std::size_t>(s.spec)];
        const auto t = tables.find({s.spec, s.e_max_eV});
        const double eps = sample_energy(u01(w[2]), s.e_max_eV, spec, t == tables.end() ? nullptr : &t->second);
        const int f = face_of[static_cast<std::size_t>(L.site[i])];
        const Eigen::Vector3d nrm = mesh.face_normal_into_gap(f);
        Eigen::Vector3d dir = nrm;
        double cos2 = 1;
        if (spec.angle == emission::AngularDistribution::cosine) {
          // Lambertian: cos^2(theta) uniform, azimuth uniform, about the normal.
          cos2 = u01(w[3]);
          dir = lambertian(nrm, cos2, u01(w[4]));
        }
        L.cell[i] = mesh.face_cell(f);
        L.position_m[i] = snapped[static_cast<std::size_t>(L.site[i])];
        L.energy_eV[i] = eps;
        L.normal_energy_eV[i] = eps * cos2;
        L.velocity_m_per_s[i] = std::sqrt(2 * eps * units::elementary_charge_C / kElectronMass_kg) * dir;
        L.phase[i] = static_cast<int>(i % static_cast<std::size_t>(o.phases));
      }
    });
  });
  L.flight_order.resize(n);
  for (std::size_t i = 0; i < n; ++i) L.flight_order[i] = static_cast<int>(i);
  std::stable_sort(L.flight_order.begin(), L.flight_order.end(), [&](int a, int b) { return L.cell[static_cast<std::size_t>(a)] < L.cell[static_cast<std::size_t>(b)]; });
  return L;
}

Landings fly_launches(const photoelectrons::FlightMesh& mesh, const Launches& L, const std::vector<Eigen::VectorXd>& u, int threads, long long max_cells,
                      const ReflectionOptions* reflection, const FlightDrive* drive) {
  for (int p : L.phase)
    if (p < 0 || (u.size() != 1 && static_cast<std::size_t>(p) >= u.size()) || (drive && static_cast<std::size_t>(p) >= drive->phase_time_s.size()))
      throw InputError("a launch's drive phase has no potential");
  std::optional<PreparedDrive> prepared;
  if (drive) {
    prepared.emplace(drive->drive, mesh.space().nodes_m.size());
    for (double t : drive->phase_time_s)
      if (!std::isfinite(t)) throw InputError("a drive phase's emission time must be finite");
  }
  const bool reflects = reflection && reflection->active();
  const bool secondaries = reflects && reflection->secondaries();
  if (secondaries && reflection->test_mass.size() < reflection->per_marker.size())
    throw InputError("fly_launches: a law with secondaries needs the TM's markers");
  Landings out;
  const std::size_t n = L.cell.size();
  out.marker.assign(n, -1);
  if (reflects) {
    out.first_marker.assign(n, -1);
    out.reflections.assign(n, 0);
  }
  if (secondaries) out.secondary_score.assign(n, 0);
  struct Sum {
    long long stuck = 0, cells = 0, capped = 0, reflected = 0, events = 0, secondaries = 0, secondaries_stuck = 0;
    double time = 0, error = 0;
  };
  photoelectrons::FlightOptions fo;
  fo.max_cells = max_cells;
  auto on_tm = [&](int m) { return m >= 0 && static_cast<std::size_t>(m) < reflection->test_mass.size() && reflection->test_mass[static_cast<std::size_t>(m)]; };
  tbb::task_arena arena(thread_count(threads));
  Sum total;
  arena.execute([&] {
    total = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, n, 1024), Sum{},
        [&](const tbb::blocked_range<std::size_t>& r, Sum s) {
          // The electrons still to fly in a launch's cascade: the secondaries released so far.
          struct Pending {
            int cell;
            Eigen::Vector3d x, v;
            int born_on;
            double t;  // the time it is born (with a drive)
          };
          std::vector<Pending> pending;
          for (std::size_t j = r.begin(); j < r.end(); ++j) {
            const std::size_t i = L.flight_order.size() == n ? static_cast<std::size_t>(L.flight_order[j]) : j;
            const Eigen::VectorXd& ui = u[u.size() == 1 ? 0 : static_cast<std::size_t>(L.phase[i])];
            double time = 0, error = 0;
            int g = 0;  // the launch's events so far (reflections and secondaries): the random draws' index
            bool capped = false;
            int reflections = 0;
            // One electron from (cell, x, v): its flight and, by its surfaces' laws, its
            // reflections; at its absorption the secondaries it releases join `pending`.
            auto follow = [&](int cell, const Eigen::Vector3d& x, const Eigen::Vector3d& v0, double born_s, int* first) {
              double now = born_s;  // with a drive: the flight's clock
              auto flight = [&](int c, const Eigen::Vector3d& p, const Eigen::Vector3d& v) {
                auto r = prepared ? photoelectrons::fly(mesh, ui, *prepared, now, c, p, v, fo) : photoelectrons::fly(mesh, ui, c, p, v, fo);
                now += r.time_s;
                return r;
              };
              auto f = flight(cell, x, v0);
              if (first && f.landed) *first = f.marker;  // where it would end without its surfaces' laws
              time += f.time_s;
              error = std::max(error, std::abs(f.energy_error_J));
              s.cells += f.cells;
              while (reflects && f.landed && f.marker < static_cast<int>(reflection->per_marker.size())) {
                const SurfaceInteraction& law = reflection->per_marker[static_cast<std::size_t>(f.marker)];
                if (law.law == ReflectionLaw::none) break;
                const Eigen::Vector3d nrm = mesh.face_normal_into_gap(f.face);
                const double speed = f.velocity_m_per_s.norm();
                const double cos_theta = speed > 0 ? std::clamp(-f.velocity_m_per_s.dot(nrm) / speed, 0.0, 1.0) : 1.0;
                const double energy_eV = f.kinetic_J / units::elementary_charge_C;
                const ImpactProbabilities p = impact_probabilities(law, energy_eV, cos_theta);
                const auto w = reflection_words(reflection->seed, reflection->stream, i, g);
                const double x = u53(w[0], w[1]);
                const bool reflect = x < p.elastic + p.rediffused;
                if (g >= reflection->max_reflections && (reflect || p.secondary_yield > 0)) {
                  capped = true;  // at the cap: absorbed here, nothing released, counted
                  break;
                }
                if (!reflect) {
                  // Absorbed; above the work function it releases true secondaries, on average
                  // the yield over the absorbed share (so that an impact gives `secondary_yield`):
                  // floor(m) + [u < frac(m)], with Chung-Everhart energies that together keep to
                  // the landing energy, Lambertian about the normal.
                  if (p.secondary_yield > 0) {
                    const double m = p.secondary_yield / std::max(1e-12, 1 - p.elastic - p.rediffused);
                    const int count = static_cast<int>(std::floor(m)) + (u01(w[2]) < m - std::floor(m) ? 1 : 0);
                    double left = energy_eV;
                    for (int k = 0; k < count && left > 0; ++k) {
                      ++g;
                      if (g > reflection->max_reflections) {
                        capped = true;
                        break;
                      }
                      const auto ws = reflection_words(reflection->seed, reflection->stream, i, g);
                      const double e = chung_everhart_sample(u53(ws[0], ws[1]), law.work_function_eV, left);
                      left -= e;
                      const Eigen::Vector3d dir = lambertian(nrm, u01(ws[2]), u01(ws[3]));
                      pending.push_back({mesh.face_cell(f.face), f.position_m, std::sqrt(2 * e * units::elementary_charge_C / fo.mass_kg) * dir, f.marker, now});
                    }
                  }
                  break;
                }
                Eigen::Vector3d v;
                if (x < p.elastic) {
                  v = law.elastic_specular ? Eigen::Vector3d(f.velocity_m_per_s - 2 * f.velocity_m_per_s.dot(nrm) * nrm)
                                           : Eigen::Vector3d(speed * lambertian(nrm, u01(w[2]), u01(w[3])));
                } else {
                  // Rediffused: Furman and Pivi's energy law E' = E u^(1 / (1 + q)), q = 0.5;
                  // Lambertian.
                  const double k = f.kinetic_J * std::pow(u01(w[2]), 2.0 / 3.0);
                  v = std::sqrt(2 * k / fo.mass_kg) * lambertian(nrm, u01(w[4]), u01(w[5]));
                }
                ++g;
                ++reflections;
                f = flight(mesh.face_cell(f.face), f.position_m, v);
                time += f.time_s;
                error = std::max(error, std::abs(f.energy_error_J));
                s.cells += f.cells;
              }
              return f;
            };
            pending.clear();
            const double emitted_s = drive ? drive->phase_time_s[static_cast<std::size_t>(L.phase[i])] : 0.0;
            const auto f = follow(L.cell[i], L.position_m[i], L.velocity_m_per_s[i], emitted_s, reflects ? &out.first_marker[i] : nullptr);
            int score = 0;
            // The secondaries (and theirs): each leaving the TM scores +1, each absorbed there -1;
            // a secondary that finds no exit scores nothing.
            while (!pending.empty()) {
              const Pending q = pending.back();
              pending.pop_back();
              ++s.secondaries;
              const auto fs = follow(q.cell, q.x, q.v, q.t, nullptr);
              if (!fs.landed) {
                ++s.secondaries_stuck;
                continue;
              }
              score += (on_tm(q.born_on) ? 1 : 0) - (on_tm(fs.marker) ? 1 : 0);
            }
            if (secondaries) out.secondary_score[i] = score;
            if (reflects) {
              out.reflections[i] = reflections;
              s.reflected += reflections > 0;
              s.events += reflections;
              s.capped += capped;
            }
            if (!f.landed) {
              ++s.stuck;
              continue;
            }
            out.marker[i] = f.marker;
            s.time = std::max(s.time, time);
            s.error = std::max(s.error, error / units::elementary_charge_C);
          }
          return s;
        },
        [](Sum a, const Sum& b) {
          a.stuck += b.stuck;
          a.cells += b.cells;
          a.capped += b.capped;
          a.reflected += b.reflected;
          a.events += b.events;
          a.secondaries += b.secondaries;
          a.secondaries_stuck += b.secondaries_stuck;
          a.time = std::max(a.time, b.time);
          a.error = std::max(a.error, b.error);
          return a;
        });
  });
  out.capped = total.capped;
  out.reflected = total.reflected;
  out.reflection_events = total.events;
  out.secondaries = total.secondaries;
  out.secondaries_stuck = total.secondaries_stuck;
  out.stuck = total.stuck;
  out.max_time_s = total.time;
  out.max_energy_error_eV = total.error;
  out.mean_cells = n ? static_cast<double>(total.cells) / static_cast<double>(n) : 0.0;
  return out;
}

}  // namespace photocharge::photoelectrons
