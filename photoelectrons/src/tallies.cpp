// The tallies of a flight ensemble (ensemble.hpp): the planar control variate, the TM's net
// rate and its changes, the rate by generation and by drive phase, the fate matrix.
#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <tuple>

#include "photocharge/common/error.hpp"
#include "photocharge/photoelectrons/ensemble.hpp"

namespace photocharge::photoelectrons {

PlanarControl::PlanarControl(const std::vector<EmissionSite>& sites, const std::vector<emission::EscapeSpec>& specs, const std::vector<char>& tm,
                             int channels, int phases)
    : specs_(specs), channels_(channels), phases_(phases) {
  if (channels < 0 || phases < 1) throw InputError("a planar control needs channels >= 0 and phases >= 1");
  double total = 0;
  std::map<std::tuple<int, int, int, double>, double> weight;  // (channel, sign, law, E_max) -> the sites' weight
  for (const EmissionSite& s : sites) {
    total += s.electrons_per_J;
    if (s.channel < 0) continue;
    if (s.channel >= channels) throw InputError("an emission site's pair channel is out of range");
    if (s.spec < 0 || static_cast<std::size_t>(s.spec) >= specs.size()) throw InputError("an emission site's energy law is out of range");
    const bool from_tm = s.surface >= 0 && static_cast<std::size_t>(s.surface) < tm.size() && tm[static_cast<std::size_t>(s.surface)];
    weight[{s.channel, from_tm ? 1 : -1, s.spec, s.e_max_eV}] += s.electrons_per_J;
  }
  for (const auto& [k, w] : weight)
    cells_.push_back({std::get<0>(k), std::get<2>(k), static_cast<double>(std::get<1>(k)), std::get<3>(k), total > 0 ? w / total : 0.0});
  tm_barrier_eV.assign(static_cast<std::size_t>(channels) * static_cast<std::size_t>(phases), 0.0);
}

std::array<double, 2> PlanarControl::mean(int phase) const {
  std::array<double, 2> m{0, 0};
  for (const Cell& c : cells_) {
    const double B = barrier_eV(c.channel, phase);
    m[c.sign > 0 ? 0 : 1] += c.sign * c.fraction * emission::escape_fraction(c.sign > 0 ? B : -B, c.e_max_eV, specs_[static_cast<std::size_t>(c.spec)]);
  }
  return m;
}

RateEstimate net_rate(const Launches& L, const std::vector<EmissionSite>& sites, const Landings& land, const std::vector<char>& tm, int batches,
                      const PlanarControl* control) {
  const std::size_t n = L.cell.size();
  if (land.marker.size() != n) throw InputError("net_rate: one landing per launch is needed");
  if (control && control->tm_barrier_eV.size() != static_cast<std::size_t>(control->channels()) * static_cast<std::size_t>(control->phases()))
    throw InputError("net_rate: the control's barriers are not set");
  batches = std::max(2, std::min<int>(batches, static_cast<int>(std::max<std::size_t>(2, n))));
  auto on_tm = [&](int marker) { return marker >= 0 && static_cast<std::size_t>(marker) < tm.size() && tm[static_cast<std::size_t>(marker)]; };
  // The controls' means per phase, once.
  std::vector<std::array<double, 2>> mu;
  if (control)
    for (int j = 0; j < control->phases(); ++j) mu.push_back(control->mean(j));
  RateEstimate r;
  const std::size_t nb = static_cast<std::size_t>(batches);
  std::vector<long long> net(nb, 0), size(nb, 0);
  std::vector<std::array<long long, 2>> cnet(nb, {0, 0});
  std::vector<std::array<double, 2>> cmean(nb, {0.0, 0.0});
  // Integer sums over the electrons: f, c_k, c_k c_l, f c_k (exact for any order).
  long long sf = 0;
  std::array<long long, 2> sc{0, 0}, sfc{0, 0};
  std::array<long long, 3> scc{0, 0, 0};  // (0,0), (0,1), (1,1)
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t b = std::min<std::size_t>(nb - 1, i * nb / n);
    ++size[b];
    const EmissionSite& site = sites[static_cast<std::size_t>(L.site[i])];
    const bool from_tm = on_tm(site.surface);
    std::array<int, 2> c{0, 0};
    if (control) {
      // Every electron's expected scores are its phase's means (its site is drawn by weight).
      const int ph = L.phase[i];
      if (ph < 0 || ph >= control->phases()) throw InputError("net_rate: a launch's phase is outside the control's");
      cmean[b][0] += mu[static_cast<std::size_t>(ph)][0];
      cmean[b][1] += mu[static_cast<std::size_t>(ph)][1];
      if (site.channel >= 0) {
        const double B = control->barrier_eV(site.channel, ph);
        if (from_tm) c[0] = L.normal_energy_eV[i] > B ? 1 : 0;
        else c[1] = L.normal_energy_eV[i] > -B ? -1 : 0;
      }
    }
    int f = 0;
    const int m = land.marker[i];
    if (m >= 0) {  // stuck: neither
      if (from_tm && !on_tm(m)) {
        f = 1;
        ++r.out_of_tm;
      } else if (!from_tm && on_tm(m)) {
        f = -1;
        ++r.into_tm;
      }
    }
    if (!land.secondary_score.empty()) f += land.secondary_score[i];  // its true secondaries' net score
    net[b] += f;
    sf += f;
    for (int k = 0; k < 2; ++k) {
      cnet[b][static_cast<std::size_t>(k)] += c[static_cast<std::size_t>(k)];
      sc[static_cast<std::size_t>(k)] += c[static_cast<std::size_t>(k)];
      sfc[static_cast<std::size_t>(k)] += f * c[static_cast<std::size_t>(k)];
    }
    scc[0] += c[0] * c[0];
    scc[1] += c[0] * c[1];
    scc[2] += c[1] * c[1];
  }
  const double w = L.electrons_per_J, nd = static_cast<double>(n);
  r.plain_e_per_J = n ? w * static_cast<double>(sf) / nd : 0.0;
  std::array<double, 2> mtotal{0, 0};
  for (const auto& x : cmean) {
    mtotal[0] += x[0];
    mtotal[1] += x[1];
  }
  if (control && n > 1) {
    // beta = S^-1 g: the controls' covariance S and their covariance with f (centred sums). A
    // control that never varies (or varies with the other) drops out.
    const double a = static_cast<double>(scc[0]) - static_cast<double>(sc[0]) * static_cast<double>(sc[0]) / nd;
    const double o = static_cast<double>(scc[1]) - static_cast<double>(sc[0]) * static_cast<double>(sc[1]) / nd;
    const double d = static_cast<double>(scc[2]) - static_cast<double>(sc[1]) * static_cast<double>(sc[1]) / nd;
    const double g0 = static_cast<double>(sfc[0]) - static_cast<double>(sf) * static_cast<double>(sc[0]) / nd;
    const double g1 = static_cast<double>(sfc[1]) - static_cast<double>(sf) * static_cast<double>(sc[1]) / nd;
    const double det = a * d - o * o;
    if (det > 1e-12 * std::max(1.0, a * d)) r.beta = {(d * g0 - o * g1) / det, (a * g1 - o * g0) / det};
    else if (a > 0) r.beta = {g0 / a, 0.0};
    else if (d > 0) r.beta = {0.0, g1 / d};
  }
  auto corrected = [&](long long f, const std::array<long long, 2>& c, const std::array<double, 2>& mean) {
    return static_cast<double>(f) - r.beta[0] * (static_cast<double>(c[0]) - mean[0]) - r.beta[1] * (static_cast<double>(c[1]) - mean[1]);
  };
  r.e_per_J = n ? w * corrected(sf, sc, mtotal) / nd : 0.0;
  double ss = 0, ssp = 0;
  int used = 0;
  for (std::size_t b = 0; b < nb; ++b) {
    if (size[b] == 0) continue;
    const double nbd = static_cast<double>(size[b]);
    const double pb = w * static_cast<double>(net[b]) / nbd, rb = w * corrected(net[b], cnet[b], cmean[b]) / nbd;
    ssp += (pb - r.plain_e_per_J) * (pb - r.plain_e_per_J);
    ss += (rb - r.e_per_J) * (rb - r.e_per_J);
    ++used;
  }
  const double dof = used > 1 ? static_cast<double>(used) * (used - 1) : 0.0;
  r.plain_stderr_e_per_J = dof > 0 ? std::sqrt(ssp / dof) : 0.0;
  r.stderr_e_per_J = dof > 0 ? std::sqrt(ss / dof) : 0.0;
  return r;
}

RateChange net_rate_change(const Launches& L, const std::vector<EmissionSite>& sites, const std::vector<int>& from, const std::vector<int>& to,
                           const std::vector<char>& tm, int batches, const std::vector<int>* to_secondary_score,
                           const std::vector<int>* from_secondary_score) {
  const std::size_t n = L.cell.size();
  if (from.size() != n || to.size() != n) throw InputError("net_rate_change: one landing per launch is needed");
  if (to_secondary_score && !to_secondary_score->empty() && to_secondary_score->size() != n) throw InputError("net_rate_change: one score per launch is needed");
  if (from_secondary_score && !from_secondary_score->empty() && from_secondary_score->size() != n)
    throw InputError("net_rate_change: one score per launch is needed");
  const bool extra = to_secondary_score && !to_secondary_score->empty();
  const bool extra_from = from_secondary_score && !from_secondary_score->empty();
  batches = std::max(2, std::min<int>(batches, static_cast<int>(std::max<std::size_t>(2, n))));
  auto on_tm = [&](int marker) { return marker >= 0 && static_cast<std::size_t>(marker) < tm.size() && tm[static_cast<std::size_t>(marker)]; };
  // An electron's score, as net_rate counts it: +1 out of the TM, -1 into it, 0 otherwise (stuck too).
  auto score = [&](bool from_tm, int m) { return m < 0 ? 0 : from_tm && !on_tm(m) ? 1 : !from_tm && on_tm(m) ? -1 : 0; };
  const std::size_t nb = static_cast<std::size_t>(batches);
  std::vector<long long> sum(nb, 0), size(nb, 0);
  long long total = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t b = std::min<std::size_t>(nb - 1, i * nb / n);
    const bool from_tm = on_tm(sites[static_cast<std::size_t>(L.site[i])].surface);
    const int d = score(from_tm, to[i]) + (extra ? (*to_secondary_score)[i] : 0) - score(from_tm, from[i]) - (extra_from ? (*from_secondary_score)[i] : 0);
    sum[b] += d;
    ++size[b];
    total += d;
  }
  RateChange r;
  const double w = L.electrons_per_J;
  r.e_per_J = n ? w * static_cast<double>(total) / static_cast<double>(n) : 0.0;
  double ss = 0;
  int used = 0;
  for (std::size_t b = 0; b < nb; ++b) {
    if (size[b] == 0) continue;
    const double x = w * static_cast<double>(sum[b]) / static_cast<double>(size[b]) - r.e_per_J;
    ss += x * x;
    ++used;
  }
  r.stderr_e_per_J = used > 1 ? std::sqrt(ss / (static_cast<double>(used) * (used - 1))) : 0.0;
  return r;
}

GenerationRates net_rate_by_generation(const Launches& L, const std::vector<EmissionSite>& sites, const Landings& land, const std::vector<char>& tm) {
  const std::size_t n = L.cell.size();
  if (land.marker.size() != n || land.reflections.size() != n) throw InputError("net_rate_by_generation: the landings of a reflecting flight are needed");
  const bool extra = land.secondary_score.size() == n;
  auto on_tm = [&](int marker) { return marker >= 0 && static_cast<std::size_t>(marker) < tm.size() && tm[static_cast<std::size_t>(marker)]; };
  // Per part: the sum of the launches' scores and of their squares (each launch scores in one of
  // the first two parts, and its secondaries in the third).
  std::array<long long, 3> s1{0, 0, 0}, s2{0, 0, 0};
  for (std::size_t i = 0; i < n; ++i) {
    const bool from_tm = on_tm(sites[static_cast<std::size_t>(L.site[i])].surface);
    const int m = land.marker[i];
    const long long sc = m < 0 ? 0 : from_tm && !on_tm(m) ? 1 : !from_tm && on_tm(m) ? -1 : 0;
    const std::size_t part = land.reflections[i] > 0 ? 1 : 0;
    s1[part] += sc;
    s2[part] += sc * sc;
    if (extra) {
      s1[2] += land.secondary_score[i];
      s2[2] += static_cast<long long>(land.secondary_score[i]) * land.secondary_score[i];
    }
  }
  GenerationRates r;
  if (n == 0) return r;
  const double w = L.electrons_per_J, k = static_cast<double>(n);
  auto part = [&](std::size_t p, double& mean, double& err) {
    const double m = static_cast<double>(s1[p]) / k;
    mean = w * m;
    err = k > 1 ? w * std::sqrt(std::max(0.0, (static_cast<double>(s2[p]) - k * m * m) / (k - 1)) / k) : 0.0;
  };
  part(0, r.primary_e_per_J, r.primary_stderr_e_per_J);
  part(1, r.reflected_e_per_J, r.reflected_stderr_e_per_J);
  part(2, r.secondaries_e_per_J, r.secondaries_stderr_e_per_J);
  return r;
}

PhaseRates net_rate_by_phase(const Launches& L, const std::vector<EmissionSite>& sites, const Landings& land, const std::vector<char>& tm, int phases) {
  const std::size_t n = L.cell.size();
  if (phases < 1) throw InputError("net_rate_by_phase: at least one phase is needed");
  if (land.marker.size() != n) throw InputError("net_rate_by_phase: one landing per launch is needed");
  const bool extra = land.secondary_score.size() == n;
  auto on_tm = [&](int marker) { return marker >= 0 && static_cast<std::size_t>(marker) < tm.size() && tm[static_cast<std::size_t>(marker)]; };
  const std::size_t np = static_cast<std::size_t>(phases);
  std::vector<long long> s1(np, 0), s2(np, 0), count(np, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const int p = L.phase[i];
    if (p < 0 || p >= phases) throw InputError("net_rate_by_phase: a launch's phase is outside the phases");
    const bool from_tm = on_tm(sites[static_cast<std::size_t>(L.site[i])].surface);
    const int m = land.marker[i];
    const long long sc = (m < 0 ? 0 : from_tm && !on_tm(m) ? 1 : !from_tm && on_tm(m) ? -1 : 0) + (extra ? land.secondary_score[i] : 0);
    s1[static_cast<std::size_t>(p)] += sc;
    s2[static_cast<std::size_t>(p)] += sc * sc;
    ++count[static_cast<std::size_t>(p)];
  }
  PhaseRates r;
  r.e_per_J.assign(np, 0.0);
  r.stderr_e_per_J.assign(np, 0.0);
  r.electrons = count;
  const double w = L.electrons_per_J;
  for (std::size_t p = 0; p < np; ++p) {
    if (count[p] == 0) continue;
    const double k = static_cast<double>(count[p]), mean = static_cast<double>(s1[p]) / k;
    r.e_per_J[p] = w * mean;
    const double var = k > 1 ? std::max(0.0, (static_cast<double>(s2[p]) - k * mean * mean) / (k - 1)) : 0.0;
    r.stderr_e_per_J[p] = w * std::sqrt(var / k);
  }
  return r;
}

FateMatrix fate_matrix(const Launches& L, const std::vector<EmissionSite>& sites, const Landings& land, int surfaces, int markers) {
  FateMatrix f;
  f.surfaces = surfaces;
  f.markers = markers;
  f.n.assign(static_cast<std::size_t>(surfaces) * static_cast<std::size_t>(markers + 1), 0);
  for (std::size_t i = 0; i < L.cell.size(); ++i) {
    const int s = sites[static_cast<std::size_t>(L.site[i])].surface;
    const int m = land.marker[i] < 0 || land.marker[i] >= markers ? markers : land.marker[i];
    if (s < 0 || s >= surfaces) throw InputError("fate_matrix: an emitting surface out of range");
    ++f.n[static_cast<std::size_t>(s) * static_cast<std::size_t>(markers + 1) + static_cast<std::size_t>(m)];
  }
  return f;
}

}  // namespace photocharge::photoelectrons
