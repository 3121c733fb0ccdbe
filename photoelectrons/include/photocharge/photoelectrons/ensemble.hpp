#pragma once
// Photoelectrons through the sensor's field (docs/physics.md "Photoelectrons through the field"):
// emission sites on the gap's boundary (where the UV is absorbed, weighted by the yield), the
// electrons' launches (site, energy, direction) drawn once from counter-based random numbers so
// that every electrode setting flies the same electrons (common random numbers), their flights in
// a superposition of the field basis, and the tallies: where they land and the TM's net charging
// rate with batch-means standard errors. Every result is bit-identical for any thread count.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

#include "photocharge/photoelectrons/flight.hpp"
#include "photocharge/photoelectrons/surface.hpp"
#include "photocharge/emission/escape.hpp"

namespace photocharge::photoelectrons {

/// Finds the boundary face of a field mesh that holds a point of a sensor surface (a uniform grid
/// over the faces' bounding boxes; built once, read-only afterwards).
class FaceLocator {
 public:
  explicit FaceLocator(const electrostatics::FieldSpace& space);
  /// The face with this marker nearest to p (m) within `tolerance_m`; -1 when there is none.
  int locate(const Eigen::Vector3d& p, int marker, double tolerance_m) const;
  /// The point of face f nearest to p.
  Eigen::Vector3d closest_point(int f, const Eigen::Vector3d& p) const;

 private:
  const electrostatics::FieldSpace& space_;
  Eigen::Vector3d lo_;
  double cell_m_ = 1;
  Eigen::Vector3i n_;
  std::vector<std::uint32_t> start_, faces_;  // CSR: grid cell -> faces
  long cell_index(const Eigen::Vector3i& c) const { return (static_cast<long>(c.z()) * n_.y() + c.y()) * n_.x() + c.x(); }
};

/// A point of the gap's boundary that emits photoelectrons.
struct EmissionSite {
  int surface = -1;                 ///< the emitting sensor surface (a boundary marker)
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
  double electrons_per_J = 0;       ///< electrons emitted per joule of the source's light (the site's weight)
  double e_max_eV = 0;              ///< the largest energy, photon energy minus the work function (> 0)
  int spec = 0;                     ///< index of the site's energy and angular law in the spec list
  int channel = -1;                 ///< the planar model's pair of the site's triangle (the control variate's); -1: none
};

struct LaunchOptions {
  long long electrons = 1000000;
  unsigned long long seed = 1;
  std::uint32_t stream = 0;         ///< separates independent sets under one seed (a source's index)
  int phases = 1;                   ///< electron i flies at drive phase i mod phases
  int threads = 0;                  ///< 0: all cores
  double locate_tolerance_m = 1e-9; ///< how far a site may lie from the mesh's boundary faces
};

/// The electrons, drawn once: electron i takes its site (by weight), energy (the site's law,
/// on [0, E_max] or Fowler-DuBridge's tail), direction (along the face's normal into the gap, or
/// Lambertian about it) and phase from the Philox4x32-10 counter (i, stream).
struct Launches {
  std::vector<int> cell, site, phase;
  std::vector<Eigen::Vector3d> position_m, velocity_m_per_s;
  std::vector<double> energy_eV;
  std::vector<double> normal_energy_eV;  ///< energy x cos^2 of the angle to the face's normal (the energy for `normal`)
  std::vector<int> flight_order;    ///< the launches by start cell (neighbouring flights share the cache; results go by index)
  double electrons_per_J = 0;       ///< the sites' total weight: each electron stands for electrons_per_J / N
  long long size() const { return static_cast<long long>(cell.size()); }
};

/// Throws InputError when there are no sites, a weight or E_max is not positive and finite, a spec
/// index is out of range, or a site lies on no boundary face of its surface.
Launches sample_launches(const photoelectrons::FlightMesh& mesh, const FaceLocator& locator, const std::vector<EmissionSite>& sites,
                         const std::vector<emission::EscapeSpec>& specs, const LaunchOptions& options);

/// Where the electrons were absorbed: the boundary marker per electron, -1 when a flight stopped
/// after max_cells tetrahedra (counted as `stuck`). With reflection, also where each first landed
/// (the fate without reflection, on the same electrons) and how often it was reflected.
struct Landings {
  std::vector<int> marker;
  std::vector<int> first_marker;    ///< with reflection: the first landing's marker (-1: stuck before it)
  std::vector<int> reflections;     ///< with reflection: the reflections (elastic or rediffused) of the launch's cascade
  /// With a law that releases true secondaries: per launch the net score of its secondaries (each
  /// leaving the TM +1, each absorbed on it -1, as net_rate scores the launch itself).
  std::vector<int> secondary_score;
  long long stuck = 0;
  long long capped = 0;             ///< launches whose cascade reached the cap on events (absorbed there)
  long long reflected = 0;          ///< launches with at least one reflection
  long long reflection_events = 0;  ///< every reflection of every cascade
  long long secondaries = 0;        ///< true secondaries released
  long long secondaries_stuck = 0;  ///< of them, the ones that found no exit (score nothing)
  double max_time_s = 0;            ///< the longest flight (with its reflections)
  double max_energy_error_eV = 0;   ///< the largest |kinetic + potential energy change| over a flight segment
  double mean_cells = 0;            ///< tetrahedra crossed per electron
};

/// A changing field for a set of launches: the drive (its basis and waveforms) and the time at
/// which an electron of each phase is emitted.
struct FlightDrive {
  Drive drive;
  std::vector<double> phase_time_s;
};

/// Flies every launch through the nodal potential phase_potential_V[launch.phase[i]] (one
/// potential: the same for every phase); with an
/// active `reflection`, a landing electron is reflected or absorbed by its surface's law and a
/// reflected one flies on from where it landed, until it is absorbed, leaves through a port, or
/// reaches the cap (counted). With a `drive`, through that potential plus the drive's, each
/// launch emitted at phase_time_s[launch.phase[i]] and its reflections and secondaries leaving at
/// the times they are born.
Landings fly_launches(const photoelectrons::FlightMesh& mesh, const Launches& launches, const std::vector<Eigen::VectorXd>& phase_potential_V,
                      int threads, long long max_cells = 100000, const ReflectionOptions* reflection = nullptr, const FlightDrive* drive = nullptr);

/// The planar model as two control variates of the net rate (docs/physics.md "Photoelectrons
/// through the field", variance): electron i of a site in pair channel k scores c_TM = 1 when it
/// leaves a TM site with a normal energy above the barrier B_k(phase) that the TM's electrons meet
/// in that pair's parallel gap, c_H = -1 when it leaves a housing site with a normal energy above
/// -B_k, 0 otherwise. Their means are known in closed form (the escape fractions of the sites'
/// laws), so rate = mean(f) - beta . (mean(c) - E[c]) is unbiased for any beta; beta is the
/// least-squares regression of f on c over the electrons.
class PlanarControl {
 public:
  PlanarControl() = default;
  /// Aggregates the sites by (channel, body, law, E_max) once; sites[i].channel < channels.
  PlanarControl(const std::vector<EmissionSite>& sites, const std::vector<emission::EscapeSpec>& specs, const std::vector<char>& tm_marker,
                int channels, int phases);
  int channels() const { return channels_; }
  int phases() const { return phases_; }
  /// e(V_TM - V_k) at each phase for this setting: [channel * phases + phase], eV.
  std::vector<double> tm_barrier_eV;
  double& barrier_eV(int channel, int phase) { return tm_barrier_eV[index(channel, phase)]; }
  double barrier_eV(int channel, int phase) const { return tm_barrier_eV[index(channel, phase)]; }
  /// E[c_TM], E[c_H] for an electron at a phase (the barriers set).
  std::array<double, 2> mean(int phase) const;

 private:
  struct Cell {
    int channel = 0, spec = 0;
    double sign = 0, e_max_eV = 0, fraction = 0;  ///< +1 TM, -1 housing; the cell's share of the sites' weight
  };
  std::size_t index(int channel, int phase) const {
    return static_cast<std::size_t>(channel) * static_cast<std::size_t>(phases_) + static_cast<std::size_t>(phase);
  }
  std::vector<Cell> cells_;
  std::vector<emission::EscapeSpec> specs_;
  int channels_ = 0, phases_ = 1;
};

/// The TM's net charging rate per joule of light: electrons leaving a TM surface for anything
/// else (the housing or a port) minus housing electrons landing on the TM, with the batch-means
/// standard error over `batches` contiguous batches of electrons. Integer counts: exact. With a
/// control (its barriers set for this setting), the control-variate estimate and its batch-means
/// error; the plain ones are kept beside it.
struct RateEstimate {
  double e_per_J = 0, stderr_e_per_J = 0;
  double plain_e_per_J = 0, plain_stderr_e_per_J = 0;  ///< the counts alone
  std::array<double, 2> beta{0, 0};                    ///< the controls' coefficients (TM, housing; 0 without a control)
  long long out_of_tm = 0, into_tm = 0;
};
RateEstimate net_rate(const Launches& launches, const std::vector<EmissionSite>& sites, const Landings& landings,
                      const std::vector<char>& tm_marker, int batches = 32, const PlanarControl* control = nullptr);

/// The change of the net rate (the counts alone) between two fates of the same launches, e.g.
/// without reflection (Landings::first_marker) and with it (Landings::marker): the mean of each
/// electron's change of score and its batch-means standard error (the pairs share their electrons,
/// so the error is the change's own, not two rates' in quadrature).
struct RateChange {
  double e_per_J = 0, stderr_e_per_J = 0;
};
RateChange net_rate_change(const Launches& launches, const std::vector<EmissionSite>& sites, const std::vector<int>& from, const std::vector<int>& to,
                           const std::vector<char>& tm_marker, int batches = 32, const std::vector<int>* to_secondary_score = nullptr,
                           const std::vector<int>* from_secondary_score = nullptr);

/// With reflection: the counts' net rate split by generation — launches absorbed (or lost) where
/// they first landed, launches reflected at least once before they were, and the true
/// secondaries' net score; the three add up to the counts' rate. Each part per joule with the
/// standard error of its mean over the launches (independent electrons).
struct GenerationRates {
  double primary_e_per_J = 0, primary_stderr_e_per_J = 0;
  double reflected_e_per_J = 0, reflected_stderr_e_per_J = 0;
  double secondaries_e_per_J = 0, secondaries_stderr_e_per_J = 0;
};
GenerationRates net_rate_by_generation(const Launches& launches, const std::vector<EmissionSite>& sites, const Landings& landings,
                                       const std::vector<char>& tm_marker);

/// The net rate (the counts alone, secondaries included) of the electrons of each drive phase:
/// per phase its electrons' mean score times the launches' weight (the rate if all the light came
/// at that phase), with the standard error of that mean (the electrons are independent).
struct PhaseRates {
  std::vector<double> e_per_J, stderr_e_per_J;
  std::vector<long long> electrons;
};
PhaseRates net_rate_by_phase(const Launches& launches, const std::vector<EmissionSite>& sites, const Landings& landings, const std::vector<char>& tm_marker,
                             int phases);

/// Electrons per (emitting surface, landing marker): n[s * (markers + 1) + m], the last column
/// the stuck ones.
struct FateMatrix {
  int surfaces = 0, markers = 0;
  std::vector<long long> n;
  long long at(int s, int m) const { return n[static_cast<std::size_t>(s) * static_cast<std::size_t>(markers + 1) + static_cast<std::size_t>(m)]; }
};
FateMatrix fate_matrix(const Launches& launches, const std::vector<EmissionSite>& sites, const Landings& landings, int surfaces, int markers);

}  // namespace photocharge::photoelectrons
