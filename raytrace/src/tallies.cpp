// The tracer's tallies, their reduction and the checks of a resumed state (see tallies.hpp).
#include "tallies.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "photocharge/common/error.hpp"

namespace photocharge::raytrace {

namespace detail {

long long chunk_size(const TraceOptions& o) {
  return std::max<long long>(1, std::min<long long>(o.chunk_photons, (o.photons_per_source + 7) / 8));
}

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

TriangleSums::TriangleSums(bool enabled, std::size_t workers, const std::vector<double>& start)
    : workers_(workers), nt_(start.size()), fixed_(enabled ? workers * start.size() : 0) {
  if (!fixed_.empty())
    for (std::size_t k = 0; k < nt_; ++k) fixed_[k] = std::llround(start[k] * kFixedScale);
}

void TriangleSums::sync(const ChunkSplit* split, std::vector<double>& out) {
  if (fixed_.empty()) return;
  if (split) {
    // Every process's integer sums, exactly; the result is kept in the first worker's array.
    std::vector<int64_t> mine(nt_, 0);
    for (std::size_t k = 0; k < nt_; ++k)
      for (std::size_t w = 0; w < workers_; ++w) mine[k] += fixed_[w * nt_ + k];
    split->sum_int(mine);
    std::fill(fixed_.begin(), fixed_.end(), 0);
    std::copy(mine.begin(), mine.end(), fixed_.begin());
  }
  for (std::size_t k = 0; k < nt_; ++k) {
    int64_t sum = 0;
    for (std::size_t w = 0; w < workers_; ++w) sum += fixed_[w * nt_ + k];
    out[k] = static_cast<double>(sum) / kFixedScale;
  }
}

}  // namespace detail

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

namespace {
using detail::chunk_size;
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

/// Per-triangle tallies against the per-surface ones they refine: each surface's triangles sum to
/// its tally (both add the same deposits; the triangles' are rounded to 2^-32 of a photon's
/// power, `deposits_bound` of them at most), and, when `fixed_point`, every value is a whole
/// number of that unit.
void check_triangles_refine_surfaces(const SensorModel& m, const std::vector<double>& tri, const std::vector<double>& surface, double deposits_bound,
                                     bool fixed_point, const std::string& where) {
  std::vector<double> by_surface(surface.size(), 0.0);
  for (std::size_t t = 0; t < tri.size(); ++t) {
    if (fixed_point && tri[t] * detail::kFixedScale < 0x1p53 && std::floor(tri[t] * detail::kFixedScale) != tri[t] * detail::kFixedScale)
      bad(where + "[" + std::to_string(t) + "]", "is not a whole number of the tally's unit (2^-32 of a photon's power)");
    by_surface[static_cast<std::size_t>(m.triangle_surface[t])] += tri[t];
  }
  for (std::size_t s = 0; s < surface.size(); ++s)
    if (std::abs(by_surface[s] - surface[s]) > 1e-9 * std::max(surface[s], by_surface[s]) + deposits_bound / detail::kFixedScale)
      bad(where, "surface '" + m.surfaces[s].name + "''s triangles hold " + std::to_string(by_surface[s]) + " where the surface holds " +
                     std::to_string(surface[s]) + ": the tallies do not belong together");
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
    if (k < c.finished_triangles.size()) {
      std::vector<double> absorbed;
      for (const auto& a : f.surfaces) absorbed.push_back(a.absorbed);
      check_triangles_refine_surfaces(m, c.finished_triangles[k], absorbed, o.max_bounces + 1.0, false, "finished_triangles[" + std::to_string(k) + "]");
    }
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
  // Each photon deposits at most once per bounce.
  const double deposits = static_cast<double>(std::max(0LL, c.done)) * (o.max_bounces + 1);
  if (o.triangle_tallies) check_triangles_refine_surfaces(m, c.triangle, c.surface, deposits, true, "triangle");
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

}  // namespace photocharge::raytrace
