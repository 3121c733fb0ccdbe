#pragma once
// The operations the subcommands, the study, the Python module and C++ users share: a trace's
// options and ABSORPTION.json, a sensor's description and capacitance, the emission model on a
// table and PLANT.json, a scenario's run and its files. Each is what one subcommand does, without
// its command line, so that every caller writes the same files for the same inputs.
#include <atomic>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "photocharge/electrostatics/capacitance.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/scenario_io.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::operations {

// What `photocharge trace` and the Python module's trace() share, so that both write the same
// ABSORPTION.json for the same inputs.
struct TraceRequest {
  long long photons = 1000000;
  unsigned long long seed = 1;
  long long threads = 0;
  double target_stderr = 0;
  long long max_photons = 100000000;
  bool triangle_tallies = false;
};
/// This process's share of a trace over the MPI ranks (mpi.hpp): chunk c of a wave on
/// rank c % ranks, the wave of one process at the largest rank's thread count.
raytrace::ChunkSplit chunk_split_over_ranks(int threads);
/// Range checks of `--photons`, `--target-stderr`, `--max-photons` (InputError).
void check_trace_request(long long photons, double target_stderr, long long max_photons);
/// The trace options of a request on a loaded sensor (its [trace] keys), validated for tracing.
raytrace::TraceOptions trace_options(const io::LoadedSensor& sensor, const TraceRequest& request);
/// Sets the table's provenance and returns ABSORPTION.json's content (without systematics).
nlohmann::json absorption_output_json(raytrace::TraceResult& result, const raytrace::TraceOptions& options, const std::string& sensor_path,
                                      const std::string& mesh_sha256, double wall_s, long long photons_requested, long long max_photons);

/// The options that rerun the trace of an ABSORPTION.json (its seed, photons and stopping rule,
/// the sensor's [trace] keys), with range checks of what the file claims (InputError naming it).
/// Per-triangle tallies off; the caller adds hit cells or absorption records.
raytrace::TraceOptions rerun_options(const std::string& abs_name, const AbsorptionTable& table, const nlohmann::json& abs_json, const io::LoadedSensor& sensor,
                                     int threads);
/// Reruns that trace and checks that it gives the table's numbers bit for bit (rays, every
/// surface, body and pair fraction); InputError naming the file and the sensor otherwise.
raytrace::TraceResult rerun_trace(const std::string& abs_name, const AbsorptionTable& table, const nlohmann::json& abs_json, const io::LoadedSensor& sensor,
                                  const std::string& sensor_name, const Pairing& pairing, const raytrace::TraceOptions& options);
/// A sensor's geometry as every subcommand checks it: the mesh checks (an inward TM or a housing
/// surface facing away fixed in place), the pairs, and their warnings said (warn). A test mass that
/// crosses or touches the housing (closer than 1 um) or holds the housing inside its bounding box,
/// or that faces no housing surface (0 pairs), is an InputError on the
/// sensor's file with the measured numbers.
struct CheckedGeometry {
  MeshChecks checks;
  Pairing pairing;
};
CheckedGeometry checked_geometry(io::LoadedSensor& sensor);
/// Its two parts: how the TM sits in the housing (crossing, housing inside, touching), and a TM
/// that faces no housing surface.
void check_tm_in_housing(const io::LoadedSensor& sensor);
void check_pairs_found(const io::LoadedSensor& sensor, const Pairing& pairing);

/// What `photocharge field` computes: the gap meshed by TetGen with edges up to max_edge_m (the
/// result) and up to twice it (the coarse resolution), the basis solved on each; the difference of
/// the two capacitance matrices is the discretisation estimate.
struct FieldRequest {
  double max_edge_m = 0;         ///< 0: the smallest TM-housing gap
  double rim_edge_m = 0;         ///< the edge at the rims (electrode edges); 0: max_edge_m / 4
  int order = 2;
  int threads = 0;
  double max_memory_bytes = 0;   ///< 0: the memory the machine has available
};
struct FieldRun {
  electrostatics::FieldResult result;        ///< the fine resolution
  electrostatics::FieldResult coarse;        ///< the coarse resolution (twice the mesh size)
  Eigen::MatrixXd coarse_maxwell_F;
  std::vector<double> coarse_coupling_F;
  double coarse_outside_F = 0;
  long long coarse_nodes = 0, coarse_cells = 0;
  electrostatics::GapBoundary boundary;
  double max_edge_m = 0, rim_edge_m = 0, min_gap_m = 0;
  double meshing_s = 0, coarse_s = 0, total_s = 0;
  double memory_estimate_bytes = 0;
  int threads = 0;
};
/// TetGen on a gap's boundary: edges up to edge_m, graded to rim_edge_m at the rims (its sizing
/// function), the tetrahedra of the gap with their boundary faces' markers.
electrostatics::TetMesh mesh_gap(const electrostatics::GapBoundary& boundary, double edge_m, double rim_edge_m);
/// Range checks, the geometry checks of checked_geometry, the gap's boundary and the memory
/// estimate (refused with the number when above the limit) come before any work. Throws
/// InputError (bad input), std::runtime_error (a failed mesher or factorisation), Interrupted.
FieldRun compute_field(io::LoadedSensor& sensor, const FieldRequest& request);
/// FIELD.json (photocharge.field/1) for a run whose VTU is written as `vtu_name` beside it.
nlohmann::json field_output_json(const io::LoadedSensor& sensor, const FieldRun& run, const std::string& vtu_name);
/// A plane through the gap for a figure: `axis` (0 x, 1 y, 2 z) = value_m.
struct SlicePlane {
  int axis = 2;
  double value_m = 0;
  std::string label() const;  ///< "z0mm", "x-12.5mm"
};
/// Parses "z=0" (mm) into a plane; InputError naming `--slice` otherwise.
SlicePlane parse_slice(const std::string& text);
/// One mode of the sensor for the slice figures: the TM at vtm_V, bias_pos electrodes at +bias_V,
/// bias_neg at -bias_V, every other conductor at 0 V.
struct SliceMode {
  double bias_V = 1.0, vtm_V = 0.0;
};
/// Writes STEM.vtu and STEM.json together (an OutputSet), with a figure STEM.slice-PLANE.png
/// per plane (the potential and |E| of the mode on the plane, the surfaces' traces outlined) when
/// python3 with matplotlib is there. Returns FIELD.json's content.
nlohmann::json write_field(const std::string& stem, const io::LoadedSensor& sensor, const FieldRun& run, const std::vector<SlicePlane>& slices = {},
                           const SliceMode& mode = {});

/// The two independent methods side by side: a CAP.json (walk on spheres, standard errors) and a
/// FIELD.json (finite elements, discretisation estimates) of the same mesh. Per quantity (C_T and
/// every housing surface's coupling): both values, both uncertainties and the difference in
/// combined standard uncertainties (`difference_sigma`); `agree` when it is at most 3. Throws
/// InputError naming `field_name` when the FIELD.json was computed for another mesh. `warnings`
/// gets one line per disagreement.
nlohmann::json methods_side_by_side(const nlohmann::json& cap, const nlohmann::json& field, const std::string& mesh_sha256, const std::string& field_name,
                                    std::vector<std::string>& warnings);
/// The table of methods_side_by_side for a terminal.
std::string methods_table(const nlohmann::json& side_by_side);

/// The sensor's description as `photocharge inspect --json` prints it (without a CAP.json).
nlohmann::json inspect_json(const io::LoadedSensor& sensor, const MeshChecks& checks, const Pairing& pairing);
/// The walk-on-spheres options of `photocharge capacitance` (range checks; the TM must be present
/// and closed) and CAP.json's content (the result in `result`).
electrostatics::CapacitanceOptions capacitance_options(const io::LoadedSensor& sensor, const MeshChecks& checks, double target_rel_stderr,
                                                       unsigned long long seed, long long threads, long long max_walks);
/// Refuses (exit 1, std::runtime_error) a walk-on-spheres C_T that its own error does not resolve
/// (C_T <= 3 standard errors, negative included).
void check_capacitance_result(const electrostatics::CapacitanceResult& r, const std::string& sensor);
/// A warning when the walk cap stopped the walks before the target error; empty otherwise.
std::string capacitance_target_warning(const electrostatics::CapacitanceResult& r, double target_rel_stderr);
nlohmann::json capacitance_output_json(const io::LoadedSensor& sensor, const Pairing& pairing, const electrostatics::CapacitanceOptions& options,
                                       electrostatics::CapacitanceResult& result);

/// An emission model on an absorption table, as `photocharge emission` and `linearize` build it
/// (a CAP.json's C_T and couplings applied; every source of the table must have a power). With
/// transport = "field" and field = "FIELD.json" (no rates), the photoelectrons of this table are
/// flown through that field first and their rates are the plant's.
struct EmissionSetup {
  AbsorptionTable table;
  emission::EmissionConfig config;
  std::unique_ptr<emission::PhotoemissionModel> model;
  std::vector<int> sources;  ///< the sources a command works on (all unless `--source`)
  std::string absorption_name, config_name, capacitance_name;
  std::vector<std::string> warnings;
  /// transport = "field" with field = "FIELD.json": electrons.json of the photoelectrons the
  /// setup flew through it (null otherwise).
  nlohmann::json electrons;
  /// The provenance block of equilibria.json and PLANT.json.
  nlohmann::json provenance() const;
};
EmissionSetup emission_setup(AbsorptionTable table, emission::EmissionConfig config, const std::string& absorption_name,
                             const std::string& config_name, const std::string& capacitance_name, const io::SensorCapacitance* capacitance);
/// PLANT.json's content at the operating point v0 (V), with the authority at a power cap when
/// max_power_nW > 0 (0 = none).
/// What the actuator lacks at its operating point ("no discharging mode at V_TM = 0 V (...)"),
/// or "" when it has both a charging and a discharging mode.
std::string missing_modes(const io::Plant& plant);
nlohmann::json plant_output_json(const EmissionSetup& setup, double v0_V, double max_power_nW);

/// A scenario run as `photocharge simulate` runs it: the realisation of its seed (time series and
/// metrics.json's "controllers") and, with [ensemble] seeds = N > 1, the N realisations' statistics
/// (metrics.json's "ensemble"), the realisations on `threads` workers (0 = all cores).
struct ScenarioRun {
  control::SimulationResult first;
  nlohmann::json metrics;
  double wall_s = 0;
};
/// over_ranks: under mpirun, realisation i on rank i % ranks and rank 0 alone gets the result
/// (`photocharge simulate`); false: this process runs them all (a study's scenario, Python).
ScenarioRun run_scenario(const io::Scenario& scenario, int threads, const std::atomic<bool>* stop, bool over_ranks = false);
/// sensor.FORMAT (mm) and its sensor.toml into `dir` as one set (`geometry --out`, Sensor.save).
void write_sensor_files(const std::string& dir, const SensorModel& model, const std::string& format);
/// timeseries.csv and metrics.json into `out` as one set (the folder created if missing, and
/// removed again if the set is not written).
void write_simulation(const std::string& out, const control::SimulationResult& r, const std::vector<control::ControllerConfig>& controllers,
                      const nlohmann::json& metrics);

}  // namespace photocharge::operations
