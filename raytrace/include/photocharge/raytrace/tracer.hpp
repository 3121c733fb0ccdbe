#pragma once
// Monte Carlo UV photon transport: weighted photons from each source, Fresnel/constant
// reflectance, specular / Lambertian / mixed / GGX scattering, optional polarisation along
// specular paths, Russian roulette, per-surface and per-pair absorbed fractions with batch-means
// standard errors. Reproducible: Philox counter-based randomness, counter = (photon index,
// event), key = (seed, source); photons in fixed chunks reduced in chunk order, so the same seed
// gives bit-identical numbers for any thread count.
#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <functional>
#include <vector>

#include "photocharge/geometry/absorption_table.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge::raytrace {

/// The reduced state of a trace between waves of chunks: enough to resume bit-identically.
struct TraceCheckpoint {
  int source = 0;        ///< the source being traced
  long long done = 0;    ///< its photons reduced so far (whole chunks)
  std::vector<double> surface, pair_tm, pair_h, triangle;  ///< its running sums
  double escaped = 0, terminated = 0;
  long long rays = 0;
  std::vector<std::vector<double>> chunk_surface, chunk_pair_tm, chunk_pair_h;  ///< per-chunk sums (batch means)
  std::vector<double> chunk_escaped;
  std::vector<long long> chunk_n;
  std::vector<SourceAbsorption> finished;               ///< sources done before it
  std::vector<std::vector<double>> finished_triangles;
  long long finished_rays = 0;
};

/// Tallies absorbed power below triangle resolution (illumination maps): each absorption at a
/// point of a triangle goes to one cell. Implementations are read-only and thread-safe.
class HitCells {
 public:
  virtual ~HitCells() = default;
  virtual std::size_t cell_count() const = 0;
  /// The cell of an absorption at p (m) on `triangle`; -1: none.
  virtual long cell(std::size_t triangle, const Eigen::Vector3d& p) const = 0;
};

/// A trace split over several processes (MPI ranks): each traces the chunks c of a wave with
/// c % parts == part, and `sum` adds the processes' buffers element-wise (an all-reduce) so that
/// every process holds every chunk's tally; each slot of the buffer is written by one process
/// only (the others hold 0), so the sum is exact and the reduction in chunk order is the one of
/// a single process. Per-triangle tallies are fixed-point integers (sum_int: an exact all-reduce).
/// Every process must call trace() with the same inputs and the same wave_chunks.
struct ChunkSplit {
  int part = 0, parts = 1;
  std::size_t wave_chunks = 0;  ///< chunks a wave (the same on every process)
  std::function<void(std::vector<double>&)> sum;
  std::function<void(std::vector<int64_t>&)> sum_int;
  /// Every process's vector, concatenated in process order, on every process (an all-gather):
  /// the hit-cell lists of a wave's chunks (maps).
  std::function<std::vector<double>(const std::vector<double>&)> gather_all;
};

struct TraceOptions {
  long long photons_per_source = 1000000;
  unsigned long long seed = 1;
  int threads = 0;                 ///< 0 = all cores
  int chunk_photons = 4096;        ///< photons per chunk (the unit of reduction and of batch means)
  int max_bounces = 1000;
  double roulette_weight = 1e-4;   ///< below it a photon survives with probability 1/2 at twice the weight
  bool polarization = false;       ///< Stokes tracking along specular paths
  double target_stderr = 0;        ///< > 0: trace on until every surface > 1 % has stderr below it
  long long max_photons_per_source = 100000000;  ///< cap for target_stderr
  double bin_width_nm = 2.0;
  bool triangle_tallies = true;    ///< per-triangle absorbed power (for maps); off saves a write per hit
  const HitCells* hit_cells = nullptr;  ///< per-cell tallies (maps); not with checkpoint / resume
  bool record_rays = false;        ///< keep every traced ray (for bench: raw Embree traversal)
  /// Keep every absorption (triangle, point, wavelength bin, power) in photon order: the emission
  /// sites of photoelectrons. Not with a ChunkSplit, checkpoint or resume.
  bool record_absorptions = false;
  long long record_absorptions_limit = 50000000;  ///< per source; more throws InputError
  /// With record_absorptions: only the absorptions of each source's photons 0..N-1 (0: every
  /// photon), their power per photon of that prefix. The trace and its table are unchanged.
  long long record_absorptions_photons = 0;
  /// Per source of the model, 1: not traced (its table entry has only its name and 0 photons, its
  /// absorptions are empty); the other sources' numbers are those of the whole trace. Not with a
  /// ChunkSplit, checkpoint or resume. Empty: every source.
  std::vector<char> skip_sources;
  long long record_rays_limit = 4000000;
  std::function<void(double)> progress;  ///< fraction done, called from the reducing thread
  const std::atomic<bool>* stop = nullptr;  ///< set: throws Interrupted at the next chunk
  /// Called with the reduced state after a wave when checkpoint_interval_s has passed since the
  /// last call.
  std::function<void(const TraceCheckpoint&)> checkpoint;
  double checkpoint_interval_s = 10.0;
  const TraceCheckpoint* resume = nullptr;  ///< continue from this state (same inputs and options)
  const ChunkSplit* split = nullptr;         ///< several processes trace one table (no record_rays, checkpoint, resume)
};

/// One absorption: at v0 + u e1 + v e2 of the sensor's triangle (its first vertex and the edges
/// from it), light of wavelength bin `bin`, `power` the fraction of the source's emitted power
/// divided by the photons traced (the events of a source sum to its absorbed fraction).
struct AbsorptionEvent {
  uint32_t triangle = 0;
  uint16_t bin = 0;
  float u = 0, v = 0;
  double power = 0;
};

struct TraceResult {
  AbsorptionTable table;
  /// Per source, per triangle absorbed fraction (of that source's power); empty without
  /// triangle_tallies.
  std::vector<std::vector<double>> triangle_absorbed;
  /// Per source, per cell of options.hit_cells: absorbed fraction and its batch-means standard
  /// error; empty without hit_cells.
  std::vector<std::vector<double>> cell_absorbed, cell_stderr;
  long long rays = 0;            ///< Embree queries
  double trace_time_s = 0;       ///< transport only
  std::vector<float> recorded_rays;  ///< 6 floats a ray (origin, direction), if record_rays
  std::vector<std::vector<AbsorptionEvent>> absorptions;  ///< per source, if record_absorptions
  long long absorptions_photons = 0;  ///< the options' record_absorptions_photons they were recorded with
  /// Per source, with record_absorptions: every photon's absorbed power per (surface, wavelength
  /// bin), [surface * bins + bin], as a fraction of the source's power.
  std::vector<std::vector<double>> surface_bin_absorbed;
};

/// Validates the model for tracing (materials cover the source spectra etc.), throws InputError.
void validate_for_trace(const SensorModel& model, const TraceOptions& options);

/// Wavelength bin centres: 2 nm (bin_width_nm) bins on a grid through the first source's centre,
/// covering every source's centre +- 3 FWHM.
std::vector<double> wavelength_bins(const std::vector<Source>& sources, double bin_width_nm);

/// Checks a checkpoint against the trace it would resume: every length, range and sum (chunk
/// counts summing to `done`, running sums equal to their chunks, no more power than emitted).
/// Throws InputError "<field>: <what>".
void validate_checkpoint(const SensorModel& model, const Pairing& pairing, const TraceOptions& options, const TraceCheckpoint& checkpoint);

TraceResult trace(const SensorModel& model, const Pairing& pairing, const TraceOptions& options);

/// Raw Embree traversal rate (closest-hit queries per second) of recorded rays, same threads.
double raw_traversal_rays_per_s(const SensorModel& model, const std::vector<float>& rays, int threads, int repeats = 3);

}  // namespace photocharge::raytrace
