// What the flights of `photocharge electrons` are made into (electron_run.hpp): the fates at the
// potential nearest 0 V, the changing field's quasi-static twins and the rate per drive phase, a
// sample of trajectories, the reflection laws' summary and the sign rule.
#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <sstream>

#include "electron_run.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::operations::electron_run {

namespace pe = photoelectrons;

nlohmann::json ElectronRun::fates_at_v0(const SourceLaunches& sl, const ElectronMode& mode, const pe::Landings& land) {
  // Rows by emitting surface and, for the housing, by whether the site's triangle faces the TM (a
  // pair of the planar model) or not (beyond the TM's footprint, grooves, port walls): the latter
  // as surface + surfaces.
  const std::size_t ns = m_.surfaces.size();
  const int surface_count = in_.field.space.surface_count;
  std::vector<pe::EmissionSite> by_pairing = sl.sites;
  for (auto& site : by_pairing)
    if (!tm_marker_[static_cast<std::size_t>(site.surface)] && site.channel < 0) site.surface += static_cast<int>(ns);
  const pe::FateMatrix fm = pe::fate_matrix(sl.launches, by_pairing, land, static_cast<int>(2 * ns), markers_);
  // Groups: the TM; housing triangles that face the TM, by role; housing triangles that face none.
  std::map<std::string, std::vector<double>> groups;  // name -> counts
  for (std::size_t e = 0; e < 2 * ns; ++e) {
    const Surface& es = m_.surfaces[e % ns];
    const std::string g = es.body == Body::test_mass ? "test_mass"
                          : e < ns                   ? "housing " + std::string(to_string(es.electrode)) + " facing the TM"
                                                     : std::string("housing facing no TM");
    auto& row = groups[g];
    row.resize(11, 0.0);
    for (int mk = 0; mk <= markers_; ++mk) {
      const double n = static_cast<double>(fm.at(static_cast<int>(e), mk));
      if (n == 0) continue;
      row[0] += n;
      if (mk == markers_) row[10] += n;                                   // stuck
      else if (mk >= surface_count) row[9] += n;                          // through a port cap
      else if (mk == static_cast<int>(e % ns)) row[2] += n;               // the same surface
      else if (tm_marker_[static_cast<std::size_t>(mk)]) row[1] += n;     // another TM surface
      else if (!paired_[static_cast<std::size_t>(mk)]) row[8] += n;       // a housing surface with no pair at all
      else {
        const Electrode r = m_.surfaces[static_cast<std::size_t>(mk)].electrode;
        const int ri = r == Electrode::bias_pos ? 0 : r == Electrode::bias_neg ? 1 : r == Electrode::injection ? 2 : r == Electrode::sensing ? 3 : 4;
        row[static_cast<std::size_t>(3 + ri)] += n;
      }
    }
  }
  const std::string& source = m_.sources[static_cast<std::size_t>(mode.source)].name;
  const double vtm = rq_.vtm_V[v0_];
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& [g, row] : groups) {
    if (row[0] == 0) continue;
    fates_ << source << ',' << mode.name << ',' << mode.bias_V << ',' << vtm << ',' << g << ',' << static_cast<long long>(row[0]);
    md_ << "| " << mode.name << " | " << vtm << " | " << g << " | " << static_cast<long long>(row[0]);
    nlohmann::json fr = {{"emitted_from", g}, {"electrons", static_cast<long long>(row[0])}};
    const char* names[] = {"to_test_mass", "to_same_surface", "to_bias_pos", "to_bias_neg", "to_injection", "to_sensing", "to_ground",
                           "to_unpaired_surfaces", "lost_port", "stuck"};
    for (int c = 1; c < 11; ++c) {
      const double f = row[static_cast<std::size_t>(c)] / row[0];
      fates_ << ',' << fmt("%.6g", f);
      md_ << " | " << fmt("%.2f %%", 100 * f);
      fr[names[c - 1]] = f;
    }
    fates_ << '\n';
    md_ << " |\n";
    rows.push_back(fr);
  }
  return rows;
}

nlohmann::json ElectronRun::in_time_at_v0(const SourceLaunches& sl, const ElectronMode& mode, const pe::Landings& land,
                                          const std::vector<Eigen::VectorXd>& quasi_static, const pe::ReflectionOptions& ro, const pe::PlanarControl& control,
                                          double scale) {
  // The same electrons through the static field of their phase (the quasi-static flights): the
  // change is each electron's, paired; the rate against the light's phase, both ways.
  const pe::Launches& L = sl.launches;
  const auto tf = Clock::now();
  const pe::Landings qs = pe::fly_launches(vf_.mesh, L, quasi_static, rq_.threads, kMaxCells, &ro);
  flight_s_ += seconds_since(tf);
  flights_ += L.size();
  stuck_ += qs.stuck;
  const pe::RateEstimate r = pe::net_rate(L, sl.sites, qs, tm_marker_, 32, cfg_.electrons.planar_control ? &control : nullptr);
  const pe::RateChange change = pe::net_rate_change(L, sl.sites, qs.marker, land.marker, tm_marker_, 32, &land.secondary_score, &qs.secondary_score);
  const pe::PhaseRates by_changing = pe::net_rate_by_phase(L, sl.sites, land, tm_marker_, sl.phases);
  const pe::PhaseRates by_static = pe::net_rate_by_phase(L, sl.sites, qs, tm_marker_, sl.phases);
  nlohmann::json phases = nlohmann::json::array();
  for (int j = 0; j < sl.phases; ++j) {
    const auto k = static_cast<std::size_t>(j);
    phases.push_back({{"phase_deg", phase_rad(sl, j) * 180 / units::pi},
                      {"electrons", by_changing.electrons[k]},
                      {"changing_e_per_s", scale * by_changing.e_per_J[k]},
                      {"changing_stderr_e_per_s", scale * by_changing.stderr_e_per_J[k]},
                      {"quasi_static_e_per_s", scale * by_static.e_per_J[k]},
                      {"quasi_static_stderr_e_per_s", scale * by_static.stderr_e_per_J[k]}});
  }
  if (change.stderr_e_per_J > 0) max_in_time_sigma_ = std::max(max_in_time_sigma_, std::abs(change.e_per_J) / change.stderr_e_per_J);
  const double rate = std::abs(scale * r.e_per_J);
  if (rate > 0) max_in_time_relative_ = std::max(max_in_time_relative_, std::abs(scale * change.e_per_J) / rate);
  (void)mode;
  return {{"vtm_V", rq_.vtm_V[v0_]},
          {"quasi_static_rate_e_per_s", scale * r.e_per_J},
          {"quasi_static_stderr_e_per_s", scale * r.stderr_e_per_J},
          {"change_e_per_s", scale * change.e_per_J},
          {"change_stderr_e_per_s", scale * change.stderr_e_per_J},
          {"by_phase", phases}};
}

void ElectronRun::sample_paths(const SourceLaunches& sl, const std::vector<Eigen::VectorXd>& u, const pe::FlightDrive* drive) {
  const pe::Launches& L = sl.launches;
  photoelectrons::FlightOptions fo;
  fo.max_cells = kMaxCells;
  std::optional<pe::PreparedDrive> prepared;
  if (drive) prepared.emplace(drive->drive, vf_.mesh.space().nodes_m.size());
  for (long long i = 0; i < std::min<long long>(rq_.trajectories, L.size()); ++i) {
    const auto k = static_cast<std::size_t>(i);
    std::vector<Eigen::Vector3d> path;
    fo.path = &path;
    const Eigen::VectorXd& uk = u[u.size() == 1 ? 0 : static_cast<std::size_t>(L.phase[k])];
    const auto f = drive ? photoelectrons::fly(vf_.mesh, uk, *prepared, drive->phase_time_s[static_cast<std::size_t>(L.phase[k])], L.cell[k],
                                               L.position_m[k], L.velocity_m_per_s[k], fo)
                         : photoelectrons::fly(vf_.mesh, uk, L.cell[k], L.position_m[k], L.velocity_m_per_s[k], fo);
    paths_.push_back(std::move(path));
    path_fate_.push_back(f.landed ? f.marker : -1);
    path_from_.push_back(sl.sites[static_cast<std::size_t>(L.site[k])].surface);
    path_energy_.push_back(L.energy_eV[k]);
  }
}

nlohmann::json ElectronRun::reflection_summary() const {
  if (!reflection_.active())
    return {{"model", "none"}, {"statement", "every electron is absorbed where it lands (no reflection, no secondary emission)"}};
  nlohmann::json laws = nlohmann::json::object();
  for (std::size_t s = 0; s < m_.surfaces.size(); ++s) {
    const pe::SurfaceInteraction& l = reflection_.per_marker[s];
    nlohmann::json j = {{"model", pe::to_string(l.law)}};
    if (l.law == pe::ReflectionLaw::constant) j["elastic"] = l.elastic, j["rediffused"] = l.rediffused, j["secondary_yield"] = l.secondary_yield;
    if (l.law != pe::ReflectionLaw::none) j["work_function_eV"] = l.work_function_eV;
    if (l.law != pe::ReflectionLaw::none) j["elastic_direction"] = l.elastic_specular ? "specular" : "lambertian";
    laws[m_.surfaces[s].name] = j;
  }
  return {{"model", "per surface"},
          {"surfaces", laws},
          {"max_reflections", reflection_.max_reflections},
          {"reflected_flights", reflected_},
          {"reflections", reflection_events_},
          {"capped", capped_},
          {"secondaries", secondaries_},
          {"secondaries_stuck", secondaries_stuck_},
          {"statement", "a landing electron is reflected elastically (its energy kept) or rediffused (energy E u^(2/3), Lambertian) "
                        "with its surface's probabilities at its landing energy and angle, else absorbed; an absorbed one above the "
                        "surface's work function releases true secondaries (the law's yield, Chung-Everhart energies within the "
                        "landing energy, Lambertian); a reflected or secondary electron flies on from where it was born; capped: "
                        "launches whose cascade reached max_reflections events (reflections and secondaries), absorbed there"}};
}

nlohmann::json ElectronRun::sign_rule() const {
  // The sign rule of the LPF ground tests: lighting the housing charges the TM negative for any
  // bias. Per source that lights mostly the housing (more of its light absorbed there than on the
  // TM: the light decides, not the yields' share of its photoelectrons): both modes' rates below
  // zero by more than 3 standard errors.
  const std::size_t v0 = v0_;
  nlohmann::json rule = nlohmann::json::array();
  for (const nlohmann::json& sj : sources_json_) {
    const auto* ts = in_.table.find_source(sj["source"].get<std::string>());
    if (!ts || !(ts->housing_absorbed > ts->test_mass_absorbed)) continue;
    // Both bias signs of the source (a source of which one mode was asked for gives no verdict).
    std::size_t a = res_.modes.size(), b = res_.modes.size(), s = 0;
    for (std::size_t k = 0; k < res_.modes.size(); ++k) {
      if (m_.sources[static_cast<std::size_t>(res_.modes[k].source)].name != sj["source"].get<std::string>()) continue;
      s = static_cast<std::size_t>(res_.modes[k].source);
      (res_.modes[k].bias_sign > 0 ? a : b) = k;
    }
    if (a == res_.modes.size() || b == res_.modes.size()) continue;
    auto negative = [&](std::size_t k) { return res_.rate_e_per_s[k][v0] < -3 * res_.stderr_e_per_s[k][v0]; };
    auto planar_negative = [&](std::size_t k) { return res_.planar_e_per_s[k][v0] < 0; };
    rule.push_back({{"source", m_.sources[s].name},
                    {"tm_emission_fraction", sj["tm_emission_fraction"]},
                    {"tm_absorbed", ts->test_mass_absorbed},
                    {"housing_absorbed", ts->housing_absorbed},
                    {"quantum_yield", {{"test_mass", cfg_.test_mass.quantum_yield}, {"housing", cfg_.housing.quantum_yield}}},
                    {"vtm_V", rq_.vtm_V[v0]},
                    {"bias_V", {res_.modes[a].bias_V, res_.modes[b].bias_V}},
                    {"field_holds", negative(a) && negative(b)},
                    {"planar_holds", planar_negative(a) && planar_negative(b)}});
  }
  return rule;
}

}  // namespace photocharge::operations::electron_run
