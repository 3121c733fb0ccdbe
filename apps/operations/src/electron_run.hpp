#pragma once
// The flight ensemble of `photocharge electrons` (private to apps/operations): per source its
// launches, per mode the flights at every V_TM of the grid, the fates, reflection and the changing
// field's twins, a sample of trajectories and the tallies for the summary. electrons.cpp runs the
// sources and modes and writes the result; electron_outputs.cpp makes the fates, the twins, the
// trajectories and the summary's blocks.
#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "electron_inputs.hpp"
#include "photocharge/emission/model.hpp"
#include "photocharge/operations/electrons.hpp"
#include "photocharge/photoelectrons/ensemble.hpp"

namespace photocharge::operations::electron_run {

using namespace electron_inputs;

/// A source's launches: its emission sites (weighted by yield), their escape laws and the
/// electrons drawn once from them (common random numbers for both its modes and every V_TM).
struct SourceLaunches {
  std::vector<pe::EmissionSite> sites;
  std::vector<emission::EscapeSpec> specs;
  pe::Launches launches;
  pe::Launches coarse_launches;  ///< the same electrons on the coarse resolution's mesh (empty without one)
  emission::PhaseWindow window;
  int phases = 1;
  double power_W = 0, duty = 1;
};

/// One mode's curves over the V_TM grid, and its fates at the potential nearest 0 V.
struct ModeCurves {
  std::vector<double> rate, err, planar, plain, plain_err, discretisation;
  std::vector<std::array<double, 2>> beta;
  nlohmann::json fate_rows = nlohmann::json::array();
  nlohmann::json reflection;  ///< with reflection: what it moves at the grid point nearest 0 V
  nlohmann::json in_time;     ///< with field_in_time = "changing": the quasi-static flights beside the changing ones there
};

/// The flight ensemble of a request: per source its launches, per mode the flights at every V_TM
/// of the grid, the fates, a sample of trajectories, and the tallies of the flights (time, energy
/// error, walk lengths) for the summary.
class ElectronRun {
 public:
  /// `coarse`: the field's coarse resolution (nullptr: none), through which the same electrons fly
  /// again for the rates' discretisation error.
  ElectronRun(const ElectronsRequest& rq, const ElectronInputs& in, const raytrace::TraceResult& tr, bool prefix, const VertexField& vf,
              const VertexField* coarse);
  /// The source's launches and both its modes (the ones asked for).
  void run_source(std::size_t s);
  /// The result with electrons.json's summary and the text files.
  ElectronsResult finish(double trace_s, double setup_s, double tracing_s, Clock::time_point t0);

 private:
  SourceLaunches launch(std::size_t s);
  ModeCurves fly_mode(const SourceLaunches& sl, const ElectronMode& mode);
  /// The phases' nodal potentials of a mode at one V_TM (and the planar control's barriers).
  std::vector<Eigen::VectorXd> potentials(const VertexField& vf, const SourceLaunches& sl, const ElectronMode& mode, double vtm_V,
                                          pe::PlanarControl& control) const;
  /// With the changing field: the static part (one potential for every phase) and, in `drive`,
  /// the injection's sinusoid on its electrodes and, through its coupling, on the TM.
  std::vector<Eigen::VectorXd> changing_potentials(const VertexField& vf, const SourceLaunches& sl, const ElectronMode& mode, double vtm_V,
                                                   pe::FlightDrive& drive) const;
  /// The static electrodes' potential and the injection electrodes' (per volt), and the TM's
  /// share of each (its coupling).
  struct ElectrodeSums {
    Eigen::VectorXd stat, inj;
    double tm_static = 0, tm_inj = 0;
  };
  ElectrodeSums electrode_sums(const VertexField& vf, const ElectronMode& mode) const;
  /// The drive phase j's angle (rad): evenly over the period, or over a pulsed source's window.
  static double phase_rad(const SourceLaunches& sl, int j);
  /// The injection's waveform samples per drive period.
  static constexpr int kDriveSamples = 128;
  nlohmann::json fates_at_v0(const SourceLaunches& sl, const ElectronMode& mode, const pe::Landings& land);
  /// With the changing field, at the grid point nearest 0 V: the same electrons' quasi-static
  /// flights, the change (paired) and both rates against the light's phase.
  nlohmann::json in_time_at_v0(const SourceLaunches& sl, const ElectronMode& mode, const pe::Landings& land, const std::vector<Eigen::VectorXd>& quasi_static,
                               const pe::ReflectionOptions& ro, const pe::PlanarControl& control, double scale);
  void sample_paths(const SourceLaunches& sl, const std::vector<Eigen::VectorXd>& u, const pe::FlightDrive* drive);
  nlohmann::json sign_rule() const;
  /// electrons.json "reflection": each surface's law, the cap and the tallies over every flight.
  nlohmann::json reflection_summary() const;

  const ElectronsRequest& rq_;
  const ElectronInputs& in_;
  const raytrace::TraceResult& tr_;
  const bool prefix_;
  const VertexField& vf_;
  const VertexField* coarse_;
  const SensorModel& m_;
  const emission::EmissionConfig& cfg_;
  int markers_ = 0;
  std::vector<char> tm_marker_, paired_;
  bool oscillates_ = false;
  bool changing_ = false;  ///< the flights follow the drive's changing field
  double max_in_time_sigma_ = 0, max_in_time_relative_ = 0;
  std::size_t v0_ = 0;
  ElectronsResult res_;
  std::ostringstream rates_, fates_, md_;
  nlohmann::json modes_json_ = nlohmann::json::array(), sources_json_ = nlohmann::json::array();
  double max_time_ = 0, max_error_ = 0, flight_s_ = 0, cells_ = 0, sites_s_ = 0, launch_s_ = 0, potential_s_ = 0;
  long long stuck_ = 0, flights_ = 0, coarse_stuck_ = 0;
  double max_relative_discretisation_ = 0;
  /// The surfaces' reflection laws (per boundary marker; the stream is set per source).
  pe::ReflectionOptions reflection_;
  long long reflected_ = 0, reflection_events_ = 0, capped_ = 0, secondaries_ = 0, secondaries_stuck_ = 0;
  std::vector<std::vector<Eigen::Vector3d>> paths_;
  std::vector<int> path_fate_, path_from_;
  std::vector<double> path_energy_;
  static constexpr long long kMaxCells = 100000;
};

}  // namespace photocharge::operations::electron_run
