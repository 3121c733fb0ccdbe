#pragma once
// The tracer's tallies and their reduction (private to raytrace): chunk sums added in chunk
// order into a source's running state, the batch-means errors, the fractions of a finished
// source, the map's per-cell sums, the --target-stderr convergence sums, the exchange of a
// wave's chunk tallies between processes, and the checks of a resumed state.
#include <cstddef>
#include <string>
#include <vector>

#include "transport.hpp"

namespace photocharge::raytrace::detail {

/// Photons per chunk (the unit of the batch means and of the order of the sums).
long long chunk_size(const TraceOptions& o);
/// Batch-means standard error of sum(S_c)/N from per-chunk sums S_c over n_c photons.
double batch_stderr(const std::vector<double>& sums, const std::vector<long long>& n);
/// A finished source's fractions of its emitted power and their batch-means standard errors,
/// from its reduced state.
SourceAbsorption source_absorption(const SensorModel& m, const Pairing& pairing, const Source& src, const TraceCheckpoint& st,
                                   std::size_t nb);
/// A source's running state before its first photon.
TraceCheckpoint fresh_state(std::size_t ns, std::size_t np, std::size_t nb, std::size_t nt);
/// Adds one chunk's tally (n photons) to the running state: the totals and the per-chunk sums
/// the batch-means errors come from. Called in chunk order, so the sums do not depend on threads.
void reduce_chunk(const Tally& t, long long n, TraceCheckpoint& st);
/// The wave's chunk tallies of every process: each packs its own chunks (zeros elsewhere), the
/// split's sum adds the buffers, and every chunk is unpacked (x + 0 = x: exact).
void exchange_wave(const ChunkSplit& split, std::vector<Tally>& tallies, std::size_t nchunks, std::size_t ns, std::size_t npb, bool cells);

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

/// A source's per-triangle power in fixed point (2^-32 of one photon's), one array per worker
/// slot of the arena: integer sums are the same in any order, so the totals do not depend on
/// which thread ran which chunk. A resumed state's doubles are such sums already: they start
/// the first slot's array.
class TriangleSums {
 public:
  TriangleSums(bool enabled, std::size_t workers, const std::vector<double>& start);
  /// The first slot's array (slot w at data() + w * triangles), or null when disabled.
  int64_t* data() { return fixed_.empty() ? nullptr : fixed_.data(); }
  /// Every slot's (and with a split every process's) sums, exactly, as doubles into `out`.
  void sync(const ChunkSplit* split, std::vector<double>& out);

 private:
  std::size_t workers_, nt_;
  std::vector<int64_t> fixed_;
};

}  // namespace photocharge::raytrace::detail
