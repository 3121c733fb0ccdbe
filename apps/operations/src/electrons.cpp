// photocharge electrons: photoelectrons from the traced absorption sites through the sensor's
// field (operations/electrons.hpp): the inputs read and checked together, the sites' trace, the
// flight ensemble per source and mode, and the files' text.
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <sstream>

#include "photocharge/common/error.hpp"
#include "photocharge/common/names.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/field_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/operations/electrons.hpp"
#include "electron_inputs.hpp"
#include "electron_run.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"

namespace photocharge::operations {

// Every operation runs under the process services and writes the products of its results.
using namespace photocharge::services;
using namespace photocharge::products;
using namespace electron_inputs;

namespace fs = std::filesystem;
namespace pe = photoelectrons;

namespace electron_run {

ElectronRun::ElectronRun(const ElectronsRequest& rq, const ElectronInputs& in, const raytrace::TraceResult& tr, bool prefix, const VertexField& vf,
                         const VertexField* coarse)
    : rq_(rq), in_(in), tr_(tr), prefix_(prefix), vf_(vf), coarse_(coarse), m_(in.sensor.model), cfg_(in.planar.config) {
  markers_ = in.field.space.surface_count + in.field.caps;
  tm_marker_.assign(static_cast<std::size_t>(markers_), 0);
  for (std::size_t s = 0; s < m_.surfaces.size(); ++s) tm_marker_[s] = m_.surfaces[s].body == Body::test_mass;
  paired_.assign(m_.surfaces.size(), 0);
  for (const auto& p : in.table.pairs) {
    for (std::size_t h = 0; h < m_.surfaces.size(); ++h)
      if (m_.surfaces[h].name == p.housing) paired_[h] = 1;
  }
  // Drive phases: the injection electrodes carry dc + A sin(phase).
  bool has_injection = false;
  for (const auto& c : in.field.conductors) has_injection |= c.role == "injection";
  oscillates_ = has_injection && cfg_.injection_amplitude_V != 0;
  changing_ = oscillates_ && cfg_.electrons.changing_field;
  if (cfg_.electrons.changing_field && !oscillates_)
    warn("electrons: field_in_time = \"changing\" has nothing to follow: " +
         std::string(has_injection ? "the injection amplitude is 0" : "the field has no injection electrode") + "; the flights are static");
  res_.vtm_V = rq.vtm_V;
  for (std::size_t i = 0; i < rq.vtm_V.size(); ++i)
    if (std::abs(rq.vtm_V[i]) < std::abs(rq.vtm_V[v0_])) v0_ = i;
  rates_ << "mode,source,bias_V,vtm_V,rate_e_per_s,stderr_e_per_s,planar_field_couplings_rate_e_per_s" << (coarse_ ? ",discretisation_e_per_s" : "")
         << "\n";
  fates_ << "source,mode,bias_V,vtm_V,emitted_from,electrons,to_test_mass,to_same_surface";
  for (const char* r : kRoles) fates_ << ",to_" << r;
  fates_ << ",to_unpaired_surfaces,lost_port,stuck\n";
  md_ << "| mode | V_TM (V) | emitted from | electrons | to TM | same surface | bias+ | bias- | injection | sensing | ground | unpaired surfaces | port | stuck |\n"
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  // What landing electrons do at each sensor surface ([electrons.reflection]); the port caps absorb.
  const emission::ElectronSettings& es = cfg_.electrons;
  auto law_of = [](const emission::ElectronReflection& r) {
    pe::SurfaceInteraction si;
    if (!pe::reflection_law_from_string(r.model, si.law)) throw InputError("[electrons.reflection] model \"" + r.model + "\" is not a law");
    si.elastic = r.elastic;
    si.rediffused = r.rediffused;
    si.elastic_specular = r.specular;
    si.secondary_yield = r.secondary_yield;
    return si;
  };
  reflection_.per_marker.assign(m_.surfaces.size(), law_of(es.reflection));
  for (const auto& [name, r] : es.reflection_surfaces) {
    const auto it = std::find_if(m_.surfaces.begin(), m_.surfaces.end(), [&](const Surface& x) { return x.name == name; });
    if (it == m_.surfaces.end()) throw InputError("[electrons.reflection.surfaces] " + printable(name) + " is no surface of the sensor");
    reflection_.per_marker[static_cast<std::size_t>(it - m_.surfaces.begin())] = law_of(r);
  }
  // The true secondaries' threshold and energy scale: each surface's work function.
  for (std::size_t k = 0; k < m_.surfaces.size(); ++k) {
    const Surface& sf = m_.surfaces[k];
    const auto own = cfg_.surfaces.find(sf.name);
    reflection_.per_marker[k].work_function_eV =
        own != cfg_.surfaces.end() ? own->second.work_function_eV : (sf.body == Body::test_mass ? cfg_.test_mass : cfg_.housing).work_function_eV;
  }
  reflection_.test_mass = tm_marker_;
  reflection_.max_reflections = es.max_reflections;
  reflection_.seed = in.seed;
}

SourceLaunches ElectronRun::launch(std::size_t s) {
  const Source& src = m_.sources[s];
  SourceLaunches sl;
  const auto ts = Clock::now();
  double unsampled = 0;
  const SourceAbsorption* sa = tr_.table.find_source(src.name);
  const long long site_photons = prefix_ ? std::min(in_.site_photons_asked, sa->photons) : sa->photons;
  sl.sites = source_sites(m_, tr_.absorptions[s], tr_.table, src, cfg_, in_.pairing, sl.specs, prefix_ ? &tr_.surface_bin_absorbed[s] : nullptr, unsampled);
  sites_s_ += seconds_since(ts);
  sl.power_W = cfg_.source_power_W.at(src.name);
  sl.window = cfg_.source_pulse.count(src.name) ? cfg_.source_pulse.at(src.name) : emission::PhaseWindow{};
  sl.phases = oscillates_ || !sl.window.continuous() ? cfg_.electrons.phases : 1;
  nlohmann::json sj = {{"source", src.name}, {"power_nW", sl.power_W / units::nW}, {"sites", sl.sites.size()}, {"absorptions", tr_.absorptions[s].size()},
                       {"phases", sl.phases}, {"emission_e_per_s", 0.0}, {"tm_emission_fraction", 0.0},
                       {"site_photons", site_photons}};
  if (prefix_) sj["unsampled_emission_fraction"] = unsampled;
  if (unsampled > 1e-3)
    warn("electrons: the first " + std::to_string(in_.site_photons_asked) + " photons of source '" + src.name + "' reach no absorption on surfaces giving " +
         std::to_string(100 * unsampled) + " % of its photoelectrons: those surfaces emit none (more site photons)");
  if (sl.sites.empty()) {
    sj["note"] = "no site emits (yield 0 or photons below the work function): rates 0";
    sj["tm_emission_fraction"] = 1.0;  // nothing from the housing either
    sources_json_.push_back(sj);
  } else {
    pe::LaunchOptions lo;
    lo.electrons = in_.electrons;
    lo.seed = in_.seed;
    lo.stream = static_cast<std::uint32_t>(s);
    lo.phases = sl.phases;
    lo.threads = rq_.threads;
    lo.locate_tolerance_m = 1e-7;  // the recorded points are float barycentrics: ~1e-10 m off their triangle
    const auto tl = Clock::now();
    sl.launches = pe::sample_launches(vf_.mesh, vf_.locator, sl.sites, sl.specs, lo);
    if (coarse_) sl.coarse_launches = pe::sample_launches(coarse_->mesh, coarse_->locator, sl.sites, sl.specs, lo);
    launch_s_ += seconds_since(tl);
    double weight_tm = 0;
    for (const auto& site : sl.sites) weight_tm += tm_marker_[static_cast<std::size_t>(site.surface)] ? site.electrons_per_J : 0.0;
    sj["emission_e_per_s"] = sl.launches.electrons_per_J * sl.power_W;
    sj["tm_emission_fraction"] = weight_tm / sl.launches.electrons_per_J;
    sources_json_.push_back(sj);
  }
  // The lit window's duty scales the rate (the light is on that fraction of the cycle).
  sl.duty = sl.window.continuous() ? 1.0 : sl.window.duty;
  return sl;
}

void ElectronRun::run_source(std::size_t s) {
  const Source& src = m_.sources[s];
  if (!wanted(rq_, src.name + " +") && !wanted(rq_, src.name + " -")) return;
  const int ms = in_.planar.model->source_index(src.name);
  const SourceLaunches sl = launch(s);
  for (int sign : {1, -1}) {
    ElectronMode mode{static_cast<int>(s), sign, src.name + (sign > 0 ? " +" : " -"), sign * cfg_.bias_V};
    if (!wanted(rq_, mode.name)) continue;
    ModeCurves c = fly_mode(sl, mode);
    for (std::size_t iv = 0; iv < rq_.vtm_V.size(); ++iv) {
      c.planar[iv] = in_.planar.model->rate_e_per_s(ms, sl.power_W, mode.bias_V, rq_.vtm_V[iv]);
      rates_ << mode.name << ',' << src.name << ',' << mode.bias_V << ',' << rq_.vtm_V[iv] << ',' << fmt("%.10g", c.rate[iv]) << ',' << fmt("%.6g", c.err[iv])
             << ',' << fmt("%.10g", c.planar[iv]);
      if (coarse_) rates_ << ',' << fmt("%.6g", c.discretisation[iv]);
      rates_ << '\n';
    }
    const std::size_t v0 = v0_;
    modes_json_.push_back({{"mode", mode.name},
                           {"source", src.name},
                           {"bias_V", mode.bias_V},
                           {"vtm_V", rq_.vtm_V[v0]},
                           {"rate_e_per_s", c.rate[v0]},
                           {"stderr_e_per_s", c.err[v0]},
                           {"planar_field_couplings_rate_e_per_s", c.planar[v0]},
                           {"discretisation_e_per_s", coarse_ ? nlohmann::json(c.discretisation[v0]) : nlohmann::json()},
                           {"counts_rate_e_per_s", c.plain[v0]},
                           {"counts_stderr_e_per_s", c.plain_err[v0]},
                           {"control_beta", {{"test_mass", c.beta[v0][0]}, {"housing", c.beta[v0][1]}}},
                           {"variance_reduction", c.err[v0] > 0 ? (c.plain_err[v0] / c.err[v0]) * (c.plain_err[v0] / c.err[v0]) : 1.0},
                           {"equilibria_V", zero_crossings(rq_.vtm_V, c.rate)},
                           {"planar_equilibria_V", zero_crossings(rq_.vtm_V, c.planar)},
                           {"fates", c.fate_rows}});
    if (!c.reflection.is_null()) modes_json_.back()["reflection"] = c.reflection;
    if (!c.in_time.is_null()) modes_json_.back()["field_in_time"] = c.in_time;
    res_.modes.push_back(mode);
    res_.rate_e_per_s.push_back(std::move(c.rate));
    res_.stderr_e_per_s.push_back(std::move(c.err));
    res_.planar_e_per_s.push_back(std::move(c.planar));
    res_.discretisation_e_per_s.push_back(std::move(c.discretisation));
  }
}

std::vector<Eigen::VectorXd> ElectronRun::potentials(const VertexField& vf, const SourceLaunches& sl, const ElectronMode& mode, double vtm_V,
                                                     pe::PlanarControl& control) const {
  // The static electrodes, the injection sum and the TM's share of each.
  const ElectrodeSums e = electrode_sums(vf, mode);
  const Eigen::VectorXd &stat = e.stat, &inj = e.inj;
  const double tm_static = e.tm_static, tm_inj = e.tm_inj;
  auto electrode_V = [&](Electrode role, double a) {
    return role == Electrode::bias_pos ? mode.bias_V : role == Electrode::bias_neg ? -mode.bias_V : role == Electrode::injection ? cfg_.injection_dc_V + a : 0.0;
  };
  const int channels = static_cast<int>(in_.pairing.pairs.size());
  std::vector<Eigen::VectorXd> u(static_cast<std::size_t>(sl.phases));
  for (int j = 0; j < sl.phases; ++j) {
    const double ph = phase_rad(sl, j);
    const double a = oscillates_ ? cfg_.injection_amplitude_V * std::sin(ph) : 0.0;
    const double tm_V = vtm_V + tm_static + tm_inj * a;
    u[static_cast<std::size_t>(j)] = tm_V * vf.basis[0] + stat + a * inj;
    if (cfg_.electrons.planar_control)
      for (int k = 0; k < channels; ++k)
        control.barrier_eV(k, j) = tm_V - electrode_V(m_.surfaces[static_cast<std::size_t>(in_.pairing.pair_surface[static_cast<std::size_t>(k)])].electrode, a);
  }
  return u;
}

ElectronRun::ElectrodeSums ElectronRun::electrode_sums(const VertexField& vf, const ElectronMode& mode) const {
  ElectrodeSums e;
  e.stat = Eigen::VectorXd::Zero(vf.size());
  e.inj = e.stat;
  for (std::size_t k = 1; k < in_.field.conductors.size(); ++k) {
    const std::string& role = in_.field.conductors[k].role;
    const double V = role == "bias_pos" ? mode.bias_V : role == "bias_neg" ? -mode.bias_V : role == "injection" ? cfg_.injection_dc_V : 0.0;
    if (V != 0) {
      e.stat += V * vf.basis[k];
      e.tm_static += in_.kappa[k] * V;
    }
    if (role == "injection") {
      e.inj += vf.basis[k];
      e.tm_inj += in_.kappa[k];
    }
  }
  return e;
}

double ElectronRun::phase_rad(const SourceLaunches& sl, int j) {
  return sl.window.continuous() ? 2 * units::pi * (j + 0.5) / sl.phases
                                : sl.window.phase_deg * units::pi / 180 + 2 * units::pi * sl.window.duty * (j + 0.5) / sl.phases;
}

std::vector<Eigen::VectorXd> ElectronRun::changing_potentials(const VertexField& vf, const SourceLaunches& sl, const ElectronMode& mode, double vtm_V,
                                                              pe::FlightDrive& drive) const {
  // The TM at V_TM plus its share of the static electrodes; the injection electrodes and the TM's
  // share of them carry A sin(2 pi f t) (sampled kDriveSamples times a period, linear between).
  const ElectrodeSums e = electrode_sums(vf, mode);
  const double f = cfg_.electrons.drive_frequency_Hz;
  drive.drive.basis_V_per_V = {e.tm_inj * vf.basis[0] + e.inj};
  drive.drive.waveform_V.assign(1, std::vector<double>(kDriveSamples));
  for (int k = 0; k < kDriveSamples; ++k)
    drive.drive.waveform_V[0][static_cast<std::size_t>(k)] = cfg_.injection_amplitude_V * std::sin(2 * units::pi * k / kDriveSamples);
  drive.drive.step_s = 1 / (f * kDriveSamples);
  drive.drive.periodic = true;
  drive.phase_time_s.resize(static_cast<std::size_t>(sl.phases));
  for (int j = 0; j < sl.phases; ++j) drive.phase_time_s[static_cast<std::size_t>(j)] = phase_rad(sl, j) / (2 * units::pi * f);
  return {Eigen::VectorXd((vtm_V + e.tm_static) * vf.basis[0] + e.stat)};
}

ModeCurves ElectronRun::fly_mode(const SourceLaunches& sl, const ElectronMode& mode) {
  const std::size_t nv = rq_.vtm_V.size();
  ModeCurves c;
  c.rate.assign(nv, 0.0), c.err.assign(nv, 0.0), c.planar.assign(nv, 0.0), c.plain.assign(nv, 0.0), c.plain_err.assign(nv, 0.0);
  c.discretisation.assign(nv, 0.0);
  c.beta.assign(nv, {0.0, 0.0});
  // The planar model's escape per electron, the control variate (photoelectrons/ensemble.hpp): each pair's
  // housing surface at its electrode's potential.
  pe::PlanarControl control;
  if (cfg_.electrons.planar_control && !sl.sites.empty())
    control = pe::PlanarControl(sl.sites, sl.specs, tm_marker_, static_cast<int>(in_.pairing.pairs.size()), sl.phases);
  const pe::Launches& L = sl.launches;
  for (std::size_t iv = 0; iv < nv && !sl.sites.empty(); ++iv) {
    throw_if_stopped();
    const auto tp = Clock::now();
    const std::vector<Eigen::VectorXd> quasi_static = potentials(vf_, sl, mode, rq_.vtm_V[iv], control);
    pe::FlightDrive drive;
    const std::vector<Eigen::VectorXd> u = changing_ ? changing_potentials(vf_, sl, mode, rq_.vtm_V[iv], drive) : quasi_static;
    potential_s_ += seconds_since(tp);
    const auto tf0 = Clock::now();
    pe::ReflectionOptions ro = reflection_;
    ro.stream = static_cast<unsigned>(mode.source);  // the source's electrons: the same draws at either bias sign
    const pe::Landings land = pe::fly_launches(vf_.mesh, L, u, rq_.threads, kMaxCells, &ro, changing_ ? &drive : nullptr);
    flight_s_ += seconds_since(tf0);
    flights_ += L.size();
    stuck_ += land.stuck;
    cells_ += land.mean_cells * static_cast<double>(L.size());
    max_time_ = std::max(max_time_, land.max_time_s);
    max_error_ = std::max(max_error_, land.max_energy_error_eV);
    const pe::RateEstimate r = pe::net_rate(L, sl.sites, land, tm_marker_, 32, cfg_.electrons.planar_control ? &control : nullptr);
    const double scale = sl.duty * sl.power_W;
    c.rate[iv] = scale * r.e_per_J;
    c.err[iv] = scale * r.stderr_e_per_J;
    c.plain[iv] = scale * r.plain_e_per_J;
    c.plain_err[iv] = scale * r.plain_stderr_e_per_J;
    c.beta[iv] = r.beta;
    if (coarse_) {
      // The same electrons through the coarse resolution, by the same estimator: |rate(h) - rate(2h)|.
      pe::FlightDrive coarse_drive;
      const pe::Landings lc =
          changing_ ? pe::fly_launches(coarse_->mesh, sl.coarse_launches, changing_potentials(*coarse_, sl, mode, rq_.vtm_V[iv], coarse_drive), rq_.threads,
                                       kMaxCells, &ro, &coarse_drive)
                    : pe::fly_launches(coarse_->mesh, sl.coarse_launches, potentials(*coarse_, sl, mode, rq_.vtm_V[iv], control), rq_.threads, kMaxCells, &ro);
      coarse_stuck_ += lc.stuck;
      const pe::RateEstimate rc = pe::net_rate(sl.coarse_launches, sl.sites, lc, tm_marker_, 32, cfg_.electrons.planar_control ? &control : nullptr);
      c.discretisation[iv] = scale * std::abs(r.e_per_J - rc.e_per_J);
    }
    reflected_ += land.reflected;
    reflection_events_ += land.reflection_events;
    capped_ += land.capped;
    secondaries_ += land.secondaries;
    secondaries_stuck_ += land.secondaries_stuck;
    if (iv == v0_) {
      c.fate_rows = fates_at_v0(sl, mode, land);
      if (ro.active()) {
        // What reflection moves: the same electrons' rate where each first landed (no
        // reflection) against where it was absorbed, and the change with its paired error.
        pe::Landings first = land;
        first.marker = land.first_marker;
        const pe::RateEstimate without = pe::net_rate(L, sl.sites, first, tm_marker_, 32);
        const pe::RateChange change = pe::net_rate_change(L, sl.sites, land.first_marker, land.marker, tm_marker_, 32, &land.secondary_score);
        c.reflection = {{"vtm_V", rq_.vtm_V[iv]},
                        {"reflected_fraction", L.size() ? static_cast<double>(land.reflected) / static_cast<double>(L.size()) : 0.0},
                        {"reflections_per_electron", L.size() ? static_cast<double>(land.reflection_events) / static_cast<double>(L.size()) : 0.0},
                        {"capped", land.capped},
                        {"secondaries_per_electron", L.size() ? static_cast<double>(land.secondaries) / static_cast<double>(L.size()) : 0.0},
                        {"rate_without_reflection_e_per_s", scale * without.plain_e_per_J},
                        {"rate_without_reflection_stderr_e_per_s", scale * without.plain_stderr_e_per_J},
                        {"change_e_per_s", scale * change.e_per_J},
                        {"change_stderr_e_per_s", scale * change.stderr_e_per_J}};
        const pe::GenerationRates gen = pe::net_rate_by_generation(L, sl.sites, land, tm_marker_);
        c.reflection["by_generation"] = {{"primary_e_per_s", scale * gen.primary_e_per_J},
                                         {"primary_stderr_e_per_s", scale * gen.primary_stderr_e_per_J},
                                         {"reflected_e_per_s", scale * gen.reflected_e_per_J},
                                         {"reflected_stderr_e_per_s", scale * gen.reflected_stderr_e_per_J},
                                         {"secondaries_e_per_s", scale * gen.secondaries_e_per_J},
                                         {"secondaries_stderr_e_per_s", scale * gen.secondaries_stderr_e_per_J}};
      }
      if (changing_) c.in_time = in_time_at_v0(sl, mode, land, quasi_static, ro, control, scale);
      // A sample of trajectories of the first mode, at this potential.
      if (res_.modes.empty() && rq_.trajectories > 0) sample_paths(sl, u, changing_ ? &drive : nullptr);
    }
  }
  if (coarse_ && !sl.sites.empty()) {
    // Where the two resolutions' curves cross, their difference vanishes however far both are from
    // the exact curve: every point of the mode gets the largest difference over its grid.
    double worst = 0, largest = 0;
    for (std::size_t iv = 0; iv < nv; ++iv) worst = std::max(worst, c.discretisation[iv]), largest = std::max(largest, std::abs(c.rate[iv]));
    c.discretisation.assign(nv, worst);
    if (largest > 0) max_relative_discretisation_ = std::max(max_relative_discretisation_, worst / largest);
  }
  return c;
}

ElectronsResult ElectronRun::finish(double trace_s, double setup_s, double tracing_s, Clock::time_point t0) {
  const double period = 1.0 / cfg_.electrons.drive_frequency_Hz;
  res_.summary = {
      {"schema", "photocharge.electrons/1"},
      {"electrons_per_source", in_.electrons},
      {"seed", in_.seed},
      {"control", cfg_.electrons.planar_control ? "planar" : "none"},
      {"vtm_V", rq_.vtm_V},
      {"modes", modes_json_},
      {"sources", sources_json_},
      {"sign_rule", {{"statement", "lighting the housing charges the TM negative for any bias (LPF ground tests)"}, {"sources", sign_rule()}}},
      {"transit",
       {{"longest_flight_s", max_time_},
        {"drive_period_s", period},
        {"ratio", max_time_ / period},
        {"field_in_time", changing_ ? "changing" : "quasi-static"},
        {"static_field_assumption",
         changing_ ? "is not made: every electron flies through the drive's changing field (field_in_time = \"changing\"); against the quasi-static "
                     "flights of the same electrons the largest change of a mode's rate is " + fmt("%.3g", max_in_time_relative_) +
                         " of its rate and the largest in standard errors " + fmt("%.2g", max_in_time_sigma_) + " (each the largest over the modes)"
         : max_time_ < 0.01 * period ? std::string("holds (the longest flight is under 1 % of the drive period)")
                                     : std::string("questionable (a flight lasts 1 % of the drive period or more)")}}},
      {"energy", {{"max_error_eV", max_error_}, {"bound", changing_ ? "kinetic plus potential energy at landing minus at emission minus the changing field's work, largest over every flight"
                                                               : "kinetic plus potential energy at landing minus at emission, largest over every flight"}}},
      {"stuck", stuck_},
      {"reflection", reflection_summary()},
      {"discretisation",
       coarse_ ? nlohmann::json{{"method", "the same electrons (the same random numbers) flown through the field's coarse resolution (twice the mesh size) "
                                           "by the same estimator: |rate(h) - rate(2h)|, its largest over the V_TM grid given at every "
                                           "point of the mode (where the two curves cross their difference vanishes however far both are "
                                           "from the exact one); max_relative: its largest share of the mode's largest |rate|"},
                                {"coarse_mesh_file", in_.field.json["mesh"]["coarse"].value("mesh_file", std::string())},
                                {"coarse_stuck", coarse_stuck_},
                                {"max_relative", max_relative_discretisation_}}
               : nlohmann::json{{"method", "none: FIELD.json names no coarse resolution"}}},
      {"flights", flights_},
      {"timings_s",
       {{"trace", trace_s},
        {"mesh_walk_setup", setup_s},
        {"sites", sites_s_},
        {"launches", launch_s_},
        {"potentials", potential_s_},
        {"flights", flight_s_},
        {"electrons_total", tracing_s},
        {"total", seconds_since(t0)}}},
      {"mean_tetrahedra_per_flight", flights_ ? cells_ / static_cast<double>(flights_) : 0.0},
      {"electrons_per_s", flight_s_ > 0 ? static_cast<double>(flights_) / flight_s_ : 0.0},
      {"method",
       "sites: every absorption of the rerun trace, weighted by power x yield / photon energy; launches once per source (Philox, counter = electron, "
       "stream = source): site by weight, energy from energy_distribution on [0, E_max], direction from angular_distribution; flights exact in the "
       "P1 field of the vertex potentials, tetrahedron to tetrahedron; the TM at V_TM plus its capacitive share of the electrodes; electron i at drive "
       "phase i mod phases; rate = emission x (TM electrons leaving - housing electrons arriving) / N, with the planar model's escape per electron as a "
       "control variate ([electrons] control; its mean in closed form; counts_rate_e_per_s is the counts alone), batch means over 32 batches"},
      {"provenance",
       {{"version", photocharge::version},
        {"absorption", rq_.absorption},
        {"field", rq_.field},
        {"emission", rq_.config},
        {"sensor", in_.sensor_path},
        {"mesh_sha256", in_.sensor.mesh_sha256},
        {"absorption_sha256", io::absorption_fingerprint(in_.table)},
        {"emission_sha256", io::emission_fingerprint(in_.config)},
        {"field_sha256", io::field_fingerprint(rq_.field)},
        {"threads", rq_.threads}}}};
  io::require_finite(res_.summary, "the electrons' summary");
  for (const auto& row : res_.rate_e_per_s)
    for (double v : row)
      if (!std::isfinite(v)) throw std::runtime_error("a traced rate is not finite");
  res_.rates_csv = rates_.str();
  res_.fates_csv = fates_.str();
  res_.fates_md = "# Photoelectron fates at V_TM = " + fmt("%g", rq_.vtm_V[v0_]) + " V\n\nFractions of the electrons emitted by each group (" +
                  std::to_string(in_.electrons) + " per source, seed " + std::to_string(in_.seed) + ").\n\n" + md_.str();
  res_.trajectories_vtp = vtp(paths_, path_fate_, path_from_, path_energy_);
  return std::move(res_);
}

}  // namespace electron_run

using electron_run::ElectronRun;

ElectronsResult trace_electrons(const ElectronsRequest& rq) {
  const auto t0 = Clock::now();
  check_request(rq);
  const ElectronInputs in = read_inputs(rq);
  const auto tt = Clock::now();
  const SiteTrace st = site_trace(rq, in);
  const double trace_s = seconds_since(tt);
  throw_if_stopped();
  const auto tf = Clock::now();
  const VertexField vf(in.field);
  const double setup_s = seconds_since(tf);
  // The field's coarse resolution, when FIELD.json names one: the rates' discretisation error.
  const std::optional<io::LoadedField> coarse_field = io::read_coarse_field(in.field);
  const std::unique_ptr<const VertexField> coarse = coarse_field ? std::make_unique<const VertexField>(*coarse_field) : nullptr;
  ElectronRun run(rq, in, st.result(), st.prefix, vf, coarse.get());
  for (std::size_t s = 0; s < in.sensor.model.sources.size(); ++s) run.run_source(s);
  return run.finish(trace_s, setup_s, seconds_since(tf), t0);
}

void write_electrons(const std::string& dir, const ElectronsResult& r, bool figure) {
  const fs::path out(dir);
  io::OutputSet outs;
  outs.folder(dir);
  const std::string scratch = outs.scratch_folder(dir);
  io::write_atomic((fs::path(scratch) / "electrons.json").string(), r.summary.dump(2) + "\n");
  io::write_atomic((fs::path(scratch) / "rates.csv").string(), r.rates_csv);
  io::write_atomic((fs::path(scratch) / "fates.csv").string(), r.fates_csv);
  io::write_atomic((fs::path(scratch) / "fates.md").string(), r.fates_md);
  io::write_atomic((fs::path(scratch) / "trajectories.vtp").string(), r.trajectories_vtp);
  switch (figure ? run_plots(scratch, {"--electrons", scratch, scratch}) : PlotOutcome::drawn) {
    case PlotOutcome::drawn: break;
    case PlotOutcome::no_matplotlib: warn("figures skipped: python3 with matplotlib is not available"); break;
    case PlotOutcome::failed: throw io::IoError("the electrons' figure failed: " + last_log_line((fs::path(scratch) / "plots.log").string()));
  }
  outs.adopt_all(scratch, dir);
  throw_if_stopped();
  outs.commit();
}

}  // namespace photocharge::operations
