#pragma once
#include <functional>
// The study runner's internals, shared by its three parts: configuration (study_config.cpp:
// STUDY.toml, the built-in default, sweep points, scenario texts), pipeline (study_pipeline.cpp:
// geometry -> trace -> emission -> scenarios into a folder) and report (study_report.cpp).
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <toml++/toml.h>
#include <vector>

#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/systematics.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "photocharge/exploration/sampling.hpp"

namespace photocharge::study {

namespace fs = std::filesystem;
using nlohmann::json;
// The study is a sequence of operations over the services and products below it.
using namespace photocharge::operations;
using namespace photocharge::products;
using namespace photocharge::services;

/// [systematics] port_position_mm: the generator's sensor with its ports moved by +d / -d along
/// u and then along v in their walls, in kPortDirections' order. InputError (naming the study
/// and the direction) when a moved port leaves its wall.
inline constexpr const char* kPortDirections[4] = {"+u", "-u", "+v", "-v"};
std::vector<SensorModel> moved_port_sensors(const GrsConfig& g0, double port_position_mm, const std::string& study_path);

struct ScenarioSource {
  std::string name, text;  // text may hold @absorption, @emission, @plant
  std::string path;        // the user's file ("" = built in): its relative paths are against its folder
};

/// The built-in scenarios: the paper's on its linear plant, or the paper's conditions on the
/// study's photoemission plant (their texts name @absorption, @emission, @plant, @capacitance).
std::vector<ScenarioSource> builtin_scenarios(bool photoemission);

/// One [[sweep]] block: a parameter (geometry.*, sensor.*, emission.* or scenario.*) and its values.
struct Sweep {
  std::string parameter;
  std::vector<std::unique_ptr<toml::node>> values;
  long long photons = 200000;
  std::string scenario;  // photoemission scenario to run per point ("" = none)
  double duration_s = 0; // > 0: override
  std::string head() const { return parameter.substr(0, parameter.find('.')); }
  std::string rest() const { return parameter.substr(parameter.find('.') + 1); }
};

/// Where a key stands in STUDY.toml (to report an unknown quantity there once it is known).
struct TomlPlace {
  std::string file;
  int line = 0, column = 0;
};

/// [uncertainty]: each input an emission.* number with its distribution, sampled by a shifted
/// Sobol sequence; the plants' verdict numbers get medians and central intervals.
struct UncertainInput {
  std::string parameter;  ///< "emission.<dotted path>", or a geometry.* / sensor.* number (each sample then retraces)
  exploration::Distribution dist;
};
struct Uncertainty {
  long long samples = 64;
  std::uint64_t seed = 1;
  double level = 0.9;  ///< the central interval's probability
  bool indices = false;  ///< also the Sobol indices of the outputs (a Saltelli design of `samples` rows)
  std::string scenario;  ///< a photoemission scenario run per sample on each plant ("" : none)
  double requirement_mV = 0.1;  ///< the steady max error a controller must not exceed
  long long photons = 200000;   ///< per source, for a sample that retraces (a geometry or sensor input)
  std::vector<UncertainInput> inputs;
  /// An input sets a geometry or sensor key: every sample is a sweep point of its own (its trace,
  /// its photoelectrons through the study's field).
  bool retrace() const {
    for (const auto& in : inputs)
      if (in.parameter.rfind("emission.", 0) != 0) return true;
    return false;
  }
  TomlPlace table_place, samples_place;  ///< where [uncertainty] and its samples stand (a bad point is reported there)
};

/// [optimize]: derivative-free optimisation (NLopt) of one quantity of a point's sweep.csv row
/// over bounded numeric parameters, every evaluation a sweep point of the study.
struct OptimizeParameter {
  std::string parameter;  ///< as a sweep names it (geometry.*, sensor.*, emission.*, scenario.*)
  double lower = 0, upper = 0, start = 0;
  double tolerance = 0;   ///< stop when a step changes it by less than this (its own units)
};
struct OptimizeConstraint {
  std::string quantity;
  std::optional<double> min, max;
  TomlPlace place;
};
struct Optimize {
  std::string algorithm;                 ///< "bobyqa" | "cobyla"
  std::string objective;                 ///< as written: a quantity, or min(a, b, ...) / max(a, b, ...)
  std::string combine;                   ///< "" (one quantity), "min" or "max"
  std::vector<std::string> terms;        ///< the quantities it combines
  bool maximise = true;
  int max_evaluations = 40;
  double initial_step = 0.25;            ///< the first steps, a fraction of each range
  double objective_tolerance = 0;        ///< stop when a step changes the objective by less (0: unused)
  long long photons = 200000;
  std::string scenario;                  ///< a photoemission scenario per evaluation ("" : none)
  double duration_s = 0;
  std::vector<OptimizeParameter> parameters;
  std::vector<OptimizeConstraint> constraints;
  TomlPlace objective_place;
  /// Robust: the objective taken over the study's [uncertainty] samples at every evaluation
  /// ("none", "worst": the worst sample, "quantile": the robust_quantile-th worst share).
  std::string robust = "none";
  double robust_quantile = 0.1;
};

/// How several [[sweep]] blocks combine into points.
enum class SweepCombine { grid, zip, separate };

/// One sweep point: a value for each of its parameters.
struct SweepPoint {
  std::vector<std::pair<const Sweep*, const toml::node*>> set;
  long long photons = 0;
  std::string scenario;
  double duration_s = 0;
  /// A geometry or sensor parameter: the point needs its own trace; otherwise the study's is reused.
  bool retrace() const {
    for (const auto& [sw, v] : set)
      if (sw->head() == "geometry" || sw->head() == "sensor") return true;
    return false;
  }
};

/// Edits to the sensor's SENSOR.toml (sensor.* sweep parameters), applied before it is read.
using SensorEdits = std::vector<std::pair<std::string, const toml::node*>>;

/// A sweep value as text ("0.5", "cone", "true", "[0, 0, 1]").
std::string value_text(const toml::node& v);

struct StudyConfig {
  std::string path;
  std::string grs_text;       // GRS.toml text (built-in default when neither config nor sensor)
  std::string sensor_path;    // an existing sensor instead of the generator
  long long photons = 1000000;
  unsigned long long seed = 1;
  int threads = 0;
  std::string emission_text;
  std::string emission_path;  // the user's EMISSION.toml ("" = built in)
  std::vector<double> biases{-4, -3, -2, -1, 0, 1, 2, 3, 4};
  double vmin = -5, vstep = 0.01, vmax = 5, v0 = 0;
  std::vector<ScenarioSource> linear, photo;
  double duration_override_s = 0, hold_override_s = 0;
  std::vector<Sweep> sweeps;
  SweepCombine sweep_combine = SweepCombine::grid;
  double sweep_requirement_mV = 0.1;  ///< [sweeps] requirement_mV: a point meets it when a controller's steady max error is at most this
  std::optional<io::SystematicsSpec> systematics;  ///< [systematics]: perturbed traces of the study's sensor
  std::optional<Uncertainty> uncertainty;          ///< [uncertainty]: distributions on emission.* numbers
  std::optional<Optimize> optimize;                ///< [optimize]: what `photocharge optimize` searches
  double capacitance_stderr = 3e-3;  ///< [capacitance] target_stderr: relative error of C_T (sweep points: at least 1e-2)
  int ensemble_seeds = 1;  ///< [ensemble] seeds: realisations of every noisy scenario (and sweep point)
  /// [field]: the study's own pass (not the sweep points) also computes the finite-element field,
  /// flies photoelectrons through it and runs the noise-free photoemission scenarios on the plant
  /// built from them, beside the planar one.
  struct Field {
    bool transport = true;       ///< [field] transport = "planar and field" (true) or "planar" (false)
    int order = 1;               ///< finite-element order
    long long electrons = 50000; ///< per source
    double max_edge_mm = 0;      ///< the mesh size (0: half the smallest TM-housing gap, as photocharge field)
    double vmin = -2, vstep = 0.1, vmax = 2;  ///< the traced V_TM grid
  } field;
};


/// [uncertainty] ([[uncertainty.input]] parameter, distribution and its parameters; samples, seed,
/// level): read and every sample's emission config checked (InputError at the table otherwise).
void read_uncertainty_table(const io::TomlReader& root, StudyConfig& c);
/// [optimize] and its [[optimize.parameter]] / [[optimize.constraint]] tables; returns the
/// parameter tables (their positions name a bad bound or start).
std::vector<io::TomlReader> read_optimize_table(const io::TomlReader& root, StudyConfig& c);
/// Every sample's (and with `indices` every Saltelli point's) emission config checked; InputError
/// at the table naming the first invalid one.
void check_uncertainty_points(const Uncertainty& u, const StudyConfig& c);
/// The samples' input values, [sample][input]: the shifted Sobol points through each quantile.
std::vector<std::vector<double>> uncertainty_samples(const Uncertainty& u);
/// With `indices`: the Saltelli design's points through each quantile, [evaluation][input].
std::vector<std::vector<double>> sensitivity_points(const Uncertainty& u);

/// The traced V_TM grid of [field].
std::vector<double> field_grid(const StudyConfig::Field& f);
/// The built-in default study (the default sensor, the paper's scenarios and the photoemission ones).
StudyConfig default_study();
/// The emission config of a study without [emission] config: the paper's photoemission values,
/// with C_T and the couplings of the study's own sensor (tm_coupling = "capacitive").
std::string sensor_emission_text();
/// The study runs on the built-in default (LPF-like) sensor: the paper's published numbers are a
/// fair comparison only then.
bool on_default_sensor(const StudyConfig& c);
/// Reads STUDY.toml over the default; validates every input (the geometry and emission files,
/// every scenario, every sweep point) before anything runs. Throws InputError.
StudyConfig read_study(const std::string& path);
/// The sweep's points: the product of the blocks' values (grid, the first block slowest), their
/// element-wise combination (zip) or each block on its own (separate).
std::vector<SweepPoint> sweep_points(const StudyConfig& c);
/// One sweep point: the study's GRS, emission and scenario texts with its values set, and the
/// sensor edits it makes.
void apply_sweep_point(const StudyConfig& c, const SweepPoint& p, std::string& grs, SensorEdits& sensor, std::string& em,
                       std::vector<ScenarioSource>& scen);
/// `text` (a TOML document) with the edits applied.
std::string edited_toml(const std::string& text, const SensorEdits& edits);
/// A scenario's text for this run: its relative paths made absolute (a user's file), the
/// placeholders replaced, the study's duration / hold overrides applied.
std::string scenario_text(const ScenarioSource& s, const StudyConfig& c, const std::string& abs, const std::string& em,
                          const std::string& plant, double duration_override);

struct Stage {
  std::string name;
  double seconds;
};

/// A stage's line on stderr (under mpirun: rank 0's).
void progress(int i, int n, const std::string& what, double s);

class Timer {
 public:
  Timer() : t0_(std::chrono::steady_clock::now()) {}
  double s() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }

 private:
  std::chrono::steady_clock::time_point t0_;
};


struct PipelineOut {
  io::LoadedSensor sensor;
  Pairing pairing;
  AbsorptionTable table;
  io::Plant plant;            ///< with the emission config's coupling (the scenarios' plant)
  io::Plant plant_decoupled;  ///< the same C_T, the TM decoupled from the electrodes (seed eq. 12)
  io::Plant plant_coupled;    ///< the field solution's C_T and couplings, capacitive
  io::SensorCapacitance capacitance;
  electrostatics::CapacitanceResult capacitance_result;
  json equilibria;
  json systematics;  ///< absorption.json's "systematics" (null without [systematics])
  std::map<std::string, json> metrics;  // per scenario
  std::vector<Stage> stages;
  double trace_photons_per_s = 0;
  bool traced = false;  ///< this pass ran its own trace (a reused one: false)
  std::string scenario_error;  ///< with PipelineRequest::scenario_errors_are_results: why the closed loop did not run
  bool field_reused = false;  ///< the capacitance is field_from's (the same mesh)
  std::vector<std::string> skipped_scenarios;  ///< photoemission scenarios not run: the actuator lacks a mode (missing_modes)
  json view;  ///< the 3-D view's data (view_data) of the study's own trace; null without one
  /// The study's trace with its emission sites' absorptions recorded, until the electrons stage.
  std::shared_ptr<raytrace::TraceResult> recorded_trace;
  /// [systematics]: each perturbed trace (with the field transport its emission sites recorded)
  /// until the plants' systematics have used it; a nominal retraced at [systematics] photons is
  /// named "nominal".
  struct PerturbedTrace {
    std::string name, variant;
    double value = 0;
    bool mesh_changed = false;  ///< the perturbation regenerated the mesh (port_position_mm)
    std::shared_ptr<raytrace::TraceResult> trace;
    std::shared_ptr<const SensorModel> model;  ///< the perturbed sensor model
    std::string sensor_file;  ///< a regenerated mesh's sensor.toml (systematics/<run>/sensor/; its trace ran on that file's model)
  };
  std::vector<PerturbedTrace> perturbed;
  json plant_systematics;  ///< plant-systematics.json (null without [systematics])
  json uncertainty;        ///< uncertainty.json (null without [uncertainty])
  /// The field transport beside the planar one ([field]; the study's own pass only).
  struct FieldTransport {
    bool ran = false;
    std::string not_run;         ///< why it did not run ("" when it ran or was not asked for)
    json field;                  ///< field/field.json
    std::string field_shown;     ///< its path as it will be once the study is in place
    json electrons;              ///< electrons/electrons.json
    std::vector<double> vtm_V;   ///< the traced grid
    std::vector<std::string> mode_source;  ///< per traced mode (source, bias)
    std::vector<double> mode_bias_V;
    std::vector<std::vector<double>> rate_e_per_s, stderr_e_per_s;  ///< [mode][V_TM]
    /// |rate(h) - rate(2h)| through the field's two resolutions ([mode][V_TM]; empty: no coarse field).
    std::vector<std::vector<double>> discretisation_e_per_s;
    io::Plant plant;             ///< plant-field.json
    json equilibria;             ///< emission-field/equilibria.json
    std::vector<std::string> scenarios;    ///< the scenarios run on the field plant (sim-field/)
    std::map<std::string, json> metrics;   ///< theirs, by name
    std::string closed_loop_note;          ///< why no scenario ran on the field plant ("" when they did)
    std::string scenario_error;            ///< a sweep point: why its closed loop on the field plant did not run
    double field_s = 0, electrons_s = 0;
    bool field_reused = false;             ///< a sweep point: the field is its base run's (the same mesh)
    bool electrons_reused = false;         ///< a sweep point: the rates are its base run's (the same table, field and emission settings)
    std::string rates_key;                 ///< what the rates depend on (absorption table, field, emission settings, electrons)
    /// The plant's Monte Carlo errors (the traced rates' batch-means errors): rho+- and, per
    /// plant mode, its equilibrium's (NaN where it has none).
    double rho_pos_stderr_mV_per_s = 0, rho_neg_stderr_mV_per_s = 0;
    double k_p_stderr_per_s = 0;  ///< k_p's Monte Carlo error: its modes' slope errors (PhotoemissionModel::rate_slope_vtm_stderr)
    double k_p_grid_per_s = 0;    ///< k_p's V_TM-grid error: the mean of its modes' (PhotoemissionModel::rate_slope_vtm_grid_error)
    std::vector<double> equilibrium_stderr_V;
    /// The same from the discretisation errors (the field's two resolutions); `discretised` when
    /// the rates carry them.
    bool discretised = false;
    double rho_pos_discretisation_mV_per_s = 0, rho_neg_discretisation_mV_per_s = 0;
    std::vector<double> equilibrium_discretisation_V;
    /// The switching principle's choices that are ties: another mode within 3 combined standard
    /// errors of the chosen one's rate (one sentence each, "" where the choice is clear).
    std::string charging_tie, discharging_tie;
    /// The same ties as sweep.csv names them: the modes tied with the choice, "<source> <bias> V"
    /// each, ';'-separated ("" where the choice is clear).
    std::string charging_tied_modes, discharging_tied_modes;
  } field;
};

/// What one pass of the pipeline runs: the study itself or one sweep point.
struct PipelineRequest {
  std::string grs_text, emission_text;
  SensorEdits sensor_edits;
  fs::path dir, display_dir;  ///< where it writes; where that will be once in place
  long long photons = 0;
  std::vector<const ScenarioSource*> scenarios;
  double duration_override = 0;
  bool full = false;                  ///< the study itself: the map, the capacitance at full precision
  const PipelineOut* reuse = nullptr;  ///< skip geometry, trace and capacitance: take them from this run
  const PipelineOut* field_from = nullptr;  ///< a run whose capacitance holds where the mesh is its own (hash)
  fs::path reuse_dir;                 ///< its folder (absorption.json, capacitance.json are copied; field/, electrons/ reused)
  /// A sweep point: a scenario this design cannot run (no discharging mode, ...) is recorded in
  /// PipelineOut::scenario_error instead of ending the study.
  bool scenario_errors_are_results = false;
  /// Called once the emission stage's files are written, before the field and the scenarios
  /// (the study starts its figures there: the ones of the trace and the emission need nothing more).
  std::function<void()> after_emission;
  /// Called (from a worker thread) once a scenario's sim/NAME files are written.
  std::function<void(const std::string&)> after_scenario;
  /// The same for the scenarios run on the field plant (sim-field/).
  std::function<void(const std::string&)> after_field_scenario;
};

/// Whether a controller (`cm`, one of a scenario's metrics.json `mj` controllers) meets the
/// requirement: its steady maximum error (an ensemble's mean) within it, the loop not diverged.
bool meets_requirement(const json& mj, const json& cm, double requirement_mV);
/// Where the planar and the field plant's verdicts differ (empty: they agree, or no field plant):
/// a charging or discharging mode one has and the other lacks, another discharging source, and a
/// controller of a scenario run on both that meets the requirement on one only (named
/// "SCENARIO CONTROLLER", or the controller alone without scenario_names).
std::vector<std::string> plant_verdicts_differ(const PipelineOut& po, double requirement_mV, bool scenario_names = true);

/// [systematics] carried to the plants: per perturbed trace the planar plant and, where the
/// field transport ran and the mesh is the nominal's, the field plant from that trace's
/// photoelectrons flown through the study's field (systematics/<run>/: absorption.json,
/// electrons/); rho+-, the chosen modes and their equilibria beside the nominal plants'
/// (plant-systematics.json, plant-systematics.csv). `line` reports progress.
json plant_systematics(PipelineOut& o, const StudyConfig& c, const fs::path& dir, const fs::path& display_dir, const std::string& sensor_file,
                       const fs::path& field_json, const std::function<void(const std::string&, double)>& line);
/// Its section of the report ("" when there is none).
std::string plant_systematics_markdown(const json& ps);
/// [uncertainty] through the plants: per sample the study's emission config with the sampled
/// values, the planar plant and (where the traced rates hold: powers, C_T) the field plant; their
/// rho+-, equilibria and chosen modes summarised (uncertainty.json, uncertainty-samples.csv).
json plant_uncertainty(PipelineOut& o, const StudyConfig& c, const fs::path& dir, const std::function<void(const std::string&, double)>& line);
/// Its section of a report; `figure`: figures/sensitivity.png was drawn (shown beside the indices).
std::string plant_uncertainty_markdown(const json& un, bool figure = false);
/// A run's folder name under systematics/: perturbation and variant with the signs spelled
/// ("source_aim_deg_plus_u").
std::string systematics_run_folder(const std::string& name, const std::string& variant);

/// geometry -> trace -> capacitance -> emission -> linearize -> scenarios, into rq.dir.
PipelineOut pipeline(const StudyConfig& c, const PipelineRequest& rq, int& step, int& nsteps, bool quiet);

/// A CSV row as (column, value) pairs; a file's columns are the union in order of appearance.
using Row = std::vector<std::pair<std::string, std::string>>;
/// One sweep point through the pipeline into `dir` (`shown`: where it will be once in place):
/// with a base run, its trace and capacitance reused where the point sets no geometry or sensor
/// key, else its field and capacitance where the mesh is the base's (`base_dir`: the base's folder);
/// without one, everything its own. A closed loop the design cannot run is a result.
PipelineOut run_point(const StudyConfig& c, const SweepPoint& pt, const fs::path& dir, const fs::path& shown, const PipelineOut* base, const fs::path& base_dir);
/// A sweep point's row of sweep.csv (its parameters, trace, plants, closed loops, verdicts).
Row point_row(const StudyConfig& c, std::size_t k, const SweepPoint& pt, const PipelineOut& po);
/// The rows as CSV: the union of their columns in first-seen order, an empty cell where a row lacks one.
std::string rows_csv(const std::vector<Row>& rows);

/// The results folder a run may replace, resolved (symlinks followed). Refuses a non-folder, a
/// non-empty folder that holds no photocharge results (no study.json, optimize.json or
/// sensitivity.json), and a
/// folder that holds one of the inputs.
fs::path prepare_results_folder(const fs::path& shown);
/// pipeline() of a pass built in a staging folder (rq.dir): an InputError naming a file there
/// names it where it will be once in place (rq.display_dir).
PipelineOut staged_pipeline(const StudyConfig& c, const PipelineRequest& rq, int& step, int& nsteps, bool quiet);
/// Removes what killed runs left beside `shown` (their staging folders).
void remove_stale_beside(const fs::path& shown);
/// The hidden staging folder a run builds `final_out` in (emptied, registered as a temporary).
fs::path staging_beside(const fs::path& final_out);
/// Replaces `final_out` by the finished staging folder; the old results go only once the new
/// ones are in place.
void move_into_place(const fs::path& staging, const fs::path& final_out);

/// What the sweep produced: sweep.csv's text, the traces it ran, notes for the report.
struct SweepOutcome {
  std::string csv;
  std::size_t points = 0;
  int traces = 0;
  std::vector<std::string> notes;
};
/// Every sweep point through the pipeline into out/sweep/point_<k>/, sweep/sweep.csv.
SweepOutcome run_sweeps(const StudyConfig& c, const PipelineOut& o, const fs::path& out, const fs::path& out_shown);

/// "%.3g" of a metrics.json number, "-" where it is null.
std::string g3(double v);
std::string g3j(const json& v);
bool diverged(const json& cm);

/// report.md and study.json of a finished study, from the data it wrote.
struct ReportInputs {
  const std::string& study_path;
  const StudyConfig& config;
  const PipelineOut& main;
  const std::vector<const ScenarioSource*>& scenarios;
  const std::vector<Stage>& stages;
  bool figures;
  const std::string& figure_note;
  const std::string& sweep_csv;
  const std::vector<std::string>& sweep_notes;
  int traces = 1;  ///< ray traces the study ran (itself and its sweep points that needed one)
  std::vector<std::string> warnings;  ///< every warning the run printed
  fs::path figure_dir;                ///< where the figures are: the report shows those that exist
  /// Whether the figure `name` (e.g. "fig2_discharge_curves.png") was drawn.
  bool has(const std::string& name) const { return figures && !figure_dir.empty() && fs::exists(figure_dir / name); }
};
std::string report_markdown(const ReportInputs& in);
/// The figures report.html may embed: "figures/NAME.png" -> its file, for each regular file (not a
/// link) the study drew into `figures_dir` whose name is letters, digits and "_-+.".
using ReportFigures = std::map<std::string, fs::path>;
ReportFigures report_figures(const fs::path& figures_dir);
/// The largest figure report.html embeds (a larger one is shown as not drawn).
inline constexpr std::uintmax_t kMaxFigureBytes = 16u << 20;
/// report.html: `markdown` (report.md) as one self-contained page, the images it names embedded
/// when they are among `figures` (any other target is text), its tables sortable, with the 3-D
/// view of `view` (view_data; null: none).
std::string report_html(const std::string& markdown, const ReportFigures& figures, const json* view, const std::string& title);
/// "" when the plant has both a charging and a discharging mode at its operating point; else what it lacks.
json study_json(const ReportInputs& in, double wall_time_s);

}  // namespace photocharge::study
