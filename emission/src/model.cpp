#include "photocharge/emission/model.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <map>

#include "photocharge/emission/escape.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::emission {

bool ElectronSettings::reflects() const {
  auto on = [](const ElectronReflection& r) { return r.model != "none" && !(r.model == "constant" && r.elastic == 0 && r.rediffused == 0 && r.secondary_yield == 0); };
  return on(reflection) || std::any_of(reflection_surfaces.begin(), reflection_surfaces.end(), [&](const auto& s) { return on(s.second); });
}

namespace {
constexpr double kJ_per_eV = units::elementary_charge_C;

void check(const SurfaceEmission& s, const std::string& who) {
  if (!(s.quantum_yield >= 0) || !std::isfinite(s.quantum_yield)) throw InputError(who + ": quantum_yield must be >= 0");
  if (!(s.work_function_eV > 0) || !std::isfinite(s.work_function_eV)) throw InputError(who + ": work_function_eV must be positive");
  if (s.peak_fraction && !(*s.peak_fraction > 0 && *s.peak_fraction < 1)) throw InputError(who + ": peak_fraction must be in (0, 1)");
  if (!(s.temperature_K >= 1 && s.temperature_K <= 5000)) throw InputError(who + ": temperature_K must be in [1, 5000] K");
}
/// A number for a message: "%g".
std::string g(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

/// Linear interpolation in a strictly increasing table; nullopt outside it.
std::optional<double> interpolate(const std::vector<double>& x, const std::vector<double>& y, double v) {
  if (x.empty() || v < x.front() || v > x.back()) return std::nullopt;
  const auto it = std::upper_bound(x.begin(), x.end(), v);
  if (it == x.end()) return y.back();
  const std::size_t i = static_cast<std::size_t>(it - x.begin());
  if (i == 0) return y.front();
  const double f = (v - x[i - 1]) / (x[i] - x[i - 1]);
  return y[i - 1] + f * (y[i] - y[i - 1]);
}
}  // namespace

double SurfaceEmission::yield_at(double lambda_nm, double center_nm) const {
  const double y = yield_unbounded(lambda_nm, center_nm);
  // One photon frees at most one photoelectron (gold's yields are ~1e-5 in the UV): a table or
  // Fowler law that scales past that describes no surface.
  if (!(y <= 1))
    throw InputError(std::string("yield_model = \"") + (yield_model == YieldModel::table ? "table" : yield_model == YieldModel::fowler ? "fowler" : "constant") +
                     "\"" + (yield_model == YieldModel::table ? " (" + yield_table_name + ")" : std::string()) + ": the quantum yield at " + g(lambda_nm) +
                     " nm is " + g(y) + " electrons per photon; at most 1 is physical");
  return y;
}

double SurfaceEmission::yield_unbounded(double lambda_nm, double center_nm) const {
  const double ref = yield_reference_nm ? *yield_reference_nm : center_nm;
  switch (yield_model) {
    case YieldModel::constant: return quantum_yield;
    case YieldModel::fowler: {
      const double e = units::photon_energy_J(lambda_nm) / kJ_per_eV, e0 = units::photon_energy_J(ref) / kJ_per_eV;
      if (!(e0 > work_function_eV))
        throw InputError("yield_model = \"fowler\": the reference photon energy " + g(e0) + " eV (" + g(ref) +
                         " nm) is not above the work function " + g(work_function_eV) + " eV");
      if (e <= work_function_eV) return 0.0;
      const double r = (e - work_function_eV) / (e0 - work_function_eV);
      return quantum_yield * r * r;
    }
    case YieldModel::table: {
      const auto r0 = interpolate(yield_table_nm, yield_table_relative, ref);
      const auto r = interpolate(yield_table_nm, yield_table_relative, lambda_nm);
      const std::string range = yield_table_nm.empty() ? "(empty)" : g(yield_table_nm.front()) + " to " + g(yield_table_nm.back()) + " nm";
      if (!r0) throw InputError("yield_table " + yield_table_name + ": the reference wavelength " + g(ref) + " nm lies outside the table (" + range + ")");
      if (!r) throw InputError("yield_table " + yield_table_name + ": the spectrum reaches " + g(lambda_nm) + " nm, outside the table (" + range + ")");
      if (!(*r0 > 0)) throw InputError("yield_table " + yield_table_name + ": the relative yield at the reference wavelength " + g(ref) + " nm is 0");
      return quantum_yield * *r / *r0;
    }
  }
  return quantum_yield;
}

bool SurfaceEmission::same_yield(const SurfaceEmission& o) const {
  return quantum_yield == o.quantum_yield && work_function_eV == o.work_function_eV && yield_model == o.yield_model &&
         yield_reference_nm == o.yield_reference_nm && yield_table_nm == o.yield_table_nm && yield_table_relative == o.yield_table_relative;
}

EscapeSpec SurfaceEmission::escape(double m) const {
  return {energy_distribution, angular_distribution, peak_fraction ? *peak_fraction : m, temperature_K};
}

PhotoemissionModel::PhotoemissionModel(const AbsorptionTable& t, const EmissionConfig& c) {
  if (!(c.peak_fraction > 0 && c.peak_fraction < 1)) throw InputError("photoemission.peak_fraction must be in (0, 1)");
  check(c.test_mass, "photoemission (test mass)");
  check(c.housing, "photoemission (housing)");
  for (const auto& [name, s] : c.surfaces) check(s, "photoemission.surfaces." + name);
  for (const auto& [name, p] : c.source_pulse)
    if (!(p.duty > 0 && p.duty <= 1) || !std::isfinite(p.phase_deg)) throw InputError("sources." + name + ".pulse: duty must be in (0, 1] and phase_deg finite");
  if (!std::isfinite(c.bias_V) || !std::isfinite(c.injection_amplitude_V) || !std::isfinite(c.injection_dc_V))
    throw InputError("electrode potentials must be finite");
  if (c.injection_amplitude_V < 0) throw InputError("electrodes.injection_amplitude_V must be >= 0");
  if (t.pairs.empty()) throw InputError("the absorption table has no TM-housing pairs (emission needs a test mass)");

  set_couplings(t, c);
  if (c.traced_field && !c.traced)
    throw InputError("transport = \"field\" with field = \"" + *c.traced_field +
                     "\": this plant's photoelectrons are flown by photocharge emission and linearize (a study flies its own: [field] transport = \"both\"); a scenario's plant needs rates = "
                     "\"DIR/rates.csv\" (photocharge electrons)");
  if (c.traced) {
    traced_ = c.traced;
    for (const auto& src : t.sources) {
      const auto it = c.traced->rate_per_W.find(src.name);
      if (it == c.traced->rate_per_W.end()) throw InputError(c.traced->path + ": no traced rates for source '" + src.name + "'");
      std::array<TracedCurve, 2> curves;
      for (int k = 0; k < 2; ++k) {
        TracedCurve& tc = curves[static_cast<std::size_t>(k)];
        tc.x = c.traced->vtm_V;
        tc.y = it->second[static_cast<std::size_t>(k)];
        if (const auto e = c.traced->stderr_per_W.find(src.name); e != c.traced->stderr_per_W.end()) tc.e = e->second[static_cast<std::size_t>(k)];
        if (const auto h = c.traced->discretisation_per_W.find(src.name); h != c.traced->discretisation_per_W.end())
          tc.h = h->second[static_cast<std::size_t>(k)];
        const std::size_t n = tc.x.size();
        if (tc.e.empty()) tc.e.assign(n, 0.0);
        if (tc.h.empty()) tc.h.assign(n, 0.0);
        if (n < 2 || tc.y.size() != n || tc.e.size() != n || tc.h.size() != n) throw InputError(c.traced->path + ": source '" + src.name + "': one rate per V_TM of at least two");
        tc.set_slopes();
      }
      traced_curves_.push_back(curves);
    }
  }
  const double kappa = c.tm_coupling == TmCoupling::capacitive ? coupling_.kappa_injection : 0.0;

  // TM surface properties (a per-surface entry naming a TM surface overrides the body's).
  SurfaceEmission tm = c.test_mass;
  for (const auto& s : t.surfaces)
    if (s.body == Body::test_mass && c.surfaces.count(s.name)) tm = c.surfaces.at(s.name);

  // Sources and bins.
  for (const auto& s : t.sources) {
    SourceData d;
    d.name = s.name;
    d.center_nm = s.center_nm;
    if (c.source_pulse.count(s.name)) d.pulse = c.source_pulse.at(s.name);
    d.wavelength_nm = c.spectral ? t.wavelength_bins_nm : std::vector<double>{s.center_nm};
    for (double w : d.wavelength_nm) d.photon_energy_eV.push_back(units::photon_energy_J(w) / kJ_per_eV);
    sources_.push_back(std::move(d));
  }
  // Modes of several sources: one more source each, of its sources' wavelength bins and pulse
  // (which they must share), its photons per joule their shares' sum (below).
  std::vector<std::vector<std::pair<std::size_t, double>>> combined;  // per combination: (source, fraction)
  for (const SourceCombination& sc : c.combinations) {
    if (source_index(sc.name) >= 0) throw InputError("combinations." + sc.name + ": a source of the absorption table has that name");
    if (sc.fractions.size() < 2) throw InputError("combinations." + sc.name + ": a combination lights at least two sources");
    std::vector<std::pair<std::size_t, double>> parts;
    for (const auto& [name, f] : sc.fractions) {
      const int k = source_index(name);
      if (k < 0 || static_cast<std::size_t>(k) >= t.sources.size()) throw InputError("combinations." + sc.name + ": '" + name + "' is no source of the absorption table");
      if (!(f > 0 && f <= 1)) throw InputError("combinations." + sc.name + ": a share of the power must be in (0, 1]");
      parts.push_back({static_cast<std::size_t>(k), f});
    }
    const SourceData& first = sources_[parts.front().first];
    for (const auto& [k, f] : parts) {
      const SourceData& o = sources_[k];
      if (o.center_nm != first.center_nm || o.wavelength_nm != first.wavelength_nm)
        throw InputError("combinations." + sc.name + ": '" + o.name + "' and '" + first.name + "' emit at other wavelengths; a combination's sources share their spectrum's bins and centre");
      if (!(o.pulse == first.pulse)) throw InputError("combinations." + sc.name + ": '" + o.name + "' and '" + first.name + "' are pulsed differently; a combination's sources share one pulse");
    }
    SourceData d = first;
    d.name = sc.name;
    sources_.push_back(std::move(d));
    combined.push_back(std::move(parts));
  }
  if (traced_) {
    // A combination's traced rate: its sources' at their shares; its error theirs in quadrature
    // (each source flies its own electrons).
    for (std::size_t j = 0; j < combined.size(); ++j) {
      std::array<TracedCurve, 2> curves;
      for (std::size_t k = 0; k < 2; ++k) {
        TracedCurve& tc = curves[k];
        tc.x = traced_->vtm_V;
        tc.y.assign(tc.x.size(), 0.0);
        tc.e.assign(tc.x.size(), 0.0);
        tc.h.assign(tc.x.size(), 0.0);
        // The discretisation errors add (one field under every source: they need not cancel).
        for (const auto& [s, f] : combined[j]) {
          const TracedCurve& part = traced_curves_[s][k];
          for (std::size_t i = 0; i < tc.x.size(); ++i) {
            tc.y[i] += f * part.y[i];
            tc.e[i] += f * f * part.e[i] * part.e[i];
            tc.h[i] += f * part.h[i];
          }
        }
        for (double& e : tc.e) e = std::sqrt(e);
        tc.set_slopes();
      }
      traced_curves_.push_back(curves);
      const std::string& name = c.combinations[j].name;
      double tm = 0, housing = 0;
      for (const auto& [s, f] : combined[j]) {
        tm += f * traced_->tm_emission_per_W.at(sources_[s].name);
        housing += f * traced_->housing_emission_per_W.at(sources_[s].name);
      }
      traced_->tm_emission_per_W[name] = tm;
      traced_->housing_emission_per_W[name] = housing;
    }
  }

  // Channels: pairs grouped by electrode potential and surface properties (sums are linear).
  for (const auto& p : t.pairs) {
    const AbsorptionSurface* hs = t.find_surface(p.housing);
    if (!hs) throw InputError("pair housing '" + p.housing + "' is not a surface of the table");
    Channel ch;
    ch.bias_sign = hs->electrode == Electrode::bias_pos ? 1 : hs->electrode == Electrode::bias_neg ? -1 : 0;
    const bool inj = hs->electrode == Electrode::injection;
    ch.dc_V = inj ? c.injection_dc_V : 0.0;
    ch.amplitude_V = (kappa - (inj ? 1.0 : 0.0)) * c.injection_amplitude_V;
    if (ch.amplitude_V == 0) ch.amplitude_V = 0;  // no -0
    ch.tm = tm;
    ch.housing = c.surfaces.count(p.housing) ? c.surfaces.at(p.housing) : c.housing;
    ch.tm_spec = ch.tm.escape(c.peak_fraction);
    ch.housing_spec = ch.housing.escape(c.peak_fraction);
    Channel* target = nullptr;
    for (auto& e : channels_)
      if (e.bias_sign == ch.bias_sign && e.dc_V == ch.dc_V && e.amplitude_V == ch.amplitude_V && e.tm.same_yield(ch.tm) &&
          e.housing.same_yield(ch.housing) && e.tm_spec == ch.tm_spec && e.housing_spec == ch.housing_spec)
        target = &e;
    if (!target) {
      ch.tm_photons_per_J.resize(sources_.size());
      ch.housing_photons_per_J.resize(sources_.size());
      for (std::size_t s = 0; s < sources_.size(); ++s) {
        ch.tm_photons_per_J[s].assign(sources_[s].photon_energy_eV.size(), 0.0);
        ch.housing_photons_per_J[s].assign(sources_[s].photon_energy_eV.size(), 0.0);
      }
      channels_.push_back(std::move(ch));
      target = &channels_.back();
    }
    for (std::size_t s = 0; s < t.sources.size(); ++s) {
      const auto& src = t.sources[s];
      for (const auto& pa : src.pairs) {
        if (pa.housing != p.housing) continue;
        if (c.spectral) {
          for (std::size_t b = 0; b < t.wavelength_bins_nm.size(); ++b) {
            const double E = sources_[s].photon_energy_eV[b] * kJ_per_eV;
            target->tm_photons_per_J[s][b] += pa.tm_spectrum.at(b) / E;
            target->housing_photons_per_J[s][b] += pa.housing_spectrum.at(b) / E;
          }
        } else {
          const double E = sources_[s].photon_energy_eV[0] * kJ_per_eV;
          target->tm_photons_per_J[s][0] += pa.tm_absorbed / E;
          target->housing_photons_per_J[s][0] += pa.housing_absorbed / E;
        }
      }
    }
  }
  for (Channel& ch : channels_)
    for (std::size_t j = 0; j < combined.size(); ++j) {
      const std::size_t sc = t.sources.size() + j;
      for (const auto& [s, f] : combined[j])
        for (std::size_t b = 0; b < ch.tm_photons_per_J[sc].size(); ++b) {
          ch.tm_photons_per_J[sc][b] += f * ch.tm_photons_per_J[s][b];
          ch.housing_photons_per_J[sc][b] += f * ch.housing_photons_per_J[s][b];
        }
    }
  // Escape sums per channel and source: weights = photons/J x QY, E_max = E_ph - phi (the bins'
  // phase averages computed once for the sums that share them).
  PhaseAverageNodes nodes;
  for (Channel& ch : channels_) {
    for (std::size_t s = 0; s < sources_.size(); ++s) {
      const auto& E = sources_[s].photon_energy_eV;
      std::vector<double> wt(E.size()), wh(E.size()), et(E.size()), eh(E.size());
      const auto& L = sources_[s].wavelength_nm;
      const double l0 = sources_[s].center_nm;
      for (std::size_t b = 0; b < E.size(); ++b) {
        // Only bins that hold light need the yield (a table need not cover empty bins).
        wt[b] = ch.tm_photons_per_J[s][b] > 0 ? ch.tm_photons_per_J[s][b] * ch.tm.yield_at(L[b], l0) : 0.0;
        wh[b] = ch.housing_photons_per_J[s][b] > 0 ? ch.housing_photons_per_J[s][b] * ch.housing.yield_at(L[b], l0) : 0.0;
        et[b] = E[b] - ch.tm.work_function_eV;
        eh[b] = E[b] - ch.housing.work_function_eV;
      }
      // TM -> k sees B = dv + a sin(phase), k -> TM sees B = -dv - a sin(phase).
      ch.tm_escape.emplace_back(wt, et, ch.tm_spec, ch.amplitude_V, sources_[s].pulse, &nodes);
      ch.housing_escape.emplace_back(wh, eh, ch.housing_spec, -ch.amplitude_V, sources_[s].pulse, &nodes);
    }
  }
}

void PhotoemissionModel::set_couplings(const AbsorptionTable& t, const EmissionConfig& c) {
  // Capacitances: C_T configured, else the field solution's, else the pairs' parallel plates;
  // the couplings C_k from the field solution, else each pair's eps0 A / d.
  double c_sum = 0;
  std::map<std::string, double> ck;
  for (const auto& p : t.pairs) {
    const double cp = units::epsilon0_F_per_m * p.tm_area_m2 / p.gap_m;
    c_sum += cp;
    ck[p.housing] += cp;
  }
  CouplingSummary& cs = coupling_;
  cs.mode = c.tm_coupling;
  cs.coupling_source = "parallel plates";
  if (!c.surface_capacitance_F.empty()) {
    ck.clear();
    for (const auto& [name, C] : c.surface_capacitance_F) {
      if (!std::isfinite(C)) throw InputError("surface_capacitance_F: the coupling of '" + name + "' is not finite");
      if (t.find_surface(name)) ck[name] = C;
    }
    cs.coupling_source = "field solution";
  }
  capacitance_F_ = c.tm_capacitance_F ? *c.tm_capacitance_F : c.sensor_capacitance_F ? *c.sensor_capacitance_F : c_sum;
  cs.capacitance_source = c.tm_capacitance_F ? "configured" : c.sensor_capacitance_F ? "field solution" : "parallel plates";
  if (!(capacitance_F_ > 0) || !std::isfinite(capacitance_F_)) throw InputError("tm_capacitance_F: the TM capacitance must be positive");
  cs.C_T_F = capacitance_F_;
  // The coupling fractions C_k / C_T belong to one field solution: its own C_T (or the parallel
  // plates' sum for their C_k), whatever C_T is pinned for the charge-to-potential conversion.
  // An enclosed conductor's fractions are >= 0 and sum to at most 1; a field solution's may
  // miss that within its statistics, so each is taken >= 0 and the sum at most 1.
  double coupled_sum = 0;
  for (auto& [name, C] : ck) {
    C = std::max(0.0, C);
    if (const AbsorptionSurface* s = t.find_surface(name); s && s->body == Body::housing) coupled_sum += C;
  }
  const double solution_C_T = !c.surface_capacitance_F.empty() && c.sensor_capacitance_F ? *c.sensor_capacitance_F : c_sum;
  const double fraction_base = std::max(solution_C_T, coupled_sum);
  for (const auto& s : t.surfaces) {
    if (s.body != Body::housing || !ck.count(s.name) || ck.at(s.name) == 0) continue;
    const double C = ck.at(s.name), f = C / fraction_base;
    if (s.electrode == Electrode::bias_pos) cs.kappa_pos += f;
    if (s.electrode == Electrode::bias_neg) cs.kappa_neg += f;
    if (s.electrode == Electrode::injection) cs.kappa_injection += f;
    cs.electrodes.push_back({s.name, s.electrode, C, f, s.electrode == Electrode::injection ? f * c.injection_amplitude_V : 0.0});
  }
  const bool coupled = c.tm_coupling == TmCoupling::capacitive;
  const double kappa = coupled ? cs.kappa_injection : 0.0;
  offset_per_bias_ = coupled ? cs.kappa_pos - cs.kappa_neg : 0.0;
  dc_offset_ = kappa * c.injection_dc_V;
  cs.offset_V_per_bias_V = offset_per_bias_;
  cs.dc_offset_V = dc_offset_;
  cs.ac_amplitude_V = kappa * c.injection_amplitude_V;
  if (!coupled)
    for (auto& e : cs.electrodes) e.ac_amplitude_V = 0;
}

int PhotoemissionModel::source_index(const std::string& name) const {
  for (std::size_t i = 0; i < sources_.size(); ++i)
    if (sources_[i].name == name) return static_cast<int>(i);
  return -1;
}

double PhotoemissionModel::TracedCurve::value(double v) const {
  if (v <= x.front()) return y.front();
  if (v >= x.back()) return y.back();
  const std::size_t i = static_cast<std::size_t>(std::upper_bound(x.begin(), x.end(), v) - x.begin()) - 1;
  const double h = x[i + 1] - x[i], t = (v - x[i]) / h, t2 = t * t, t3 = t2 * t;
  return (2 * t3 - 3 * t2 + 1) * y[i] + (t3 - 2 * t2 + t) * h * d[i] + (-2 * t3 + 3 * t2) * y[i + 1] + (t3 - t2) * h * d[i + 1];
}

double PhotoemissionModel::TracedCurve::slope(double v) const {
  if (v <= x.front() || v >= x.back()) return 0.0;
  const std::size_t i = static_cast<std::size_t>(std::upper_bound(x.begin(), x.end(), v) - x.begin()) - 1;
  const double h = x[i + 1] - x[i], t = (v - x[i]) / h, t2 = t * t;
  return ((6 * t2 - 6 * t) * y[i] + (3 * t2 - 4 * t + 1) * h * d[i] + (-6 * t2 + 6 * t) * y[i + 1] + (3 * t2 - 2 * t) * h * d[i + 1]) / h;
}

void PhotoemissionModel::TracedCurve::set_slopes() {
  // Fritsch-Carlson: secants, harmonic-mean slopes where neighbours agree in sign, 0 at extrema.
  const std::size_t n = x.size();
  std::vector<double> sec(n - 1);
  for (std::size_t i = 0; i + 1 < n; ++i) sec[i] = (y[i + 1] - y[i]) / (x[i + 1] - x[i]);
  d.assign(n, 0.0);
  d[0] = sec[0];
  d[n - 1] = sec[n - 2];
  for (std::size_t i = 1; i + 1 < n; ++i)
    if (sec[i - 1] * sec[i] > 0) {
      const double h0 = x[i] - x[i - 1], h1 = x[i + 1] - x[i];
      const double w1 = 2 * h1 + h0, w2 = h1 + 2 * h0;
      d[i] = (w1 + w2) / (w1 / sec[i - 1] + w2 / sec[i]);
    }
}

double PhotoemissionModel::TracedCurve::linear(const std::vector<double>& at, double v) const {
  if (v <= x.front()) return at.front();
  if (v >= x.back()) return at.back();
  const std::size_t i = static_cast<std::size_t>(std::upper_bound(x.begin(), x.end(), v) - x.begin()) - 1;
  const double t = (v - x[i]) / (x[i + 1] - x[i]);
  return (1 - t) * at[i] + t * at[i + 1];
}

double PhotoemissionModel::TracedCurve::error(double v) const { return linear(e, v); }

double PhotoemissionModel::TracedCurve::slope_error(double v) const {
  if (v <= x.front() || v >= x.back() || e.size() != y.size()) return 0.0;
  // The slope on v's interval depends on the points i - 1 .. i + 2 (the interval's ends and their
  // slopes' neighbours).
  const std::size_t i = static_cast<std::size_t>(std::upper_bound(x.begin(), x.end(), v) - x.begin()) - 1;
  const double s0 = slope(v);
  double sum = 0;
  TracedCurve moved = *this;
  for (std::size_t j = i > 0 ? i - 1 : 0; j <= std::min(i + 2, y.size() - 1); ++j) {
    if (e[j] == 0) continue;
    moved.y = y;
    moved.y[j] += e[j];
    moved.set_slopes();
    const double ds = moved.slope(v) - s0;
    sum += ds * ds;
  }
  return std::sqrt(sum);
}

double PhotoemissionModel::TracedCurve::slope_grid_error(double v) const {
  if (x.size() < 5 || v <= x.front() || v >= x.back()) return 0.0;
  // Both halves of the grid (the even and the odd points): where one half's slope happens to
  // agree with the whole grid's, the other's need not.
  double worst = 0;
  for (std::size_t parity = 0; parity < 2; ++parity) {
    TracedCurve coarse;
    for (std::size_t j = parity; j < x.size(); j += 2) {
      coarse.x.push_back(x[j]);
      coarse.y.push_back(y[j]);
    }
    if (coarse.x.size() < 3 || v <= coarse.x.front() || v >= coarse.x.back()) continue;
    coarse.set_slopes();
    worst = std::max(worst, std::abs(slope(v) - coarse.slope(v)));
  }
  return worst;
}

double PhotoemissionModel::TracedCurve::discretisation(double v) const { return linear(h, v); }

double PhotoemissionModel::rate_stderr_e_per_s(int s, double P, double bias, double vtm0) const {
  return traced_ ? std::abs(P) * traced_curve(s, bias).error(vtm0) : 0.0;
}

double PhotoemissionModel::rate_slope_vtm_stderr(int s, double P, double bias, double vtm0) const {
  return traced_ ? std::abs(P) * traced_curve(s, bias).slope_error(vtm0) : 0.0;
}

double PhotoemissionModel::rate_slope_vtm_grid_error(int s, double P, double bias, double vtm0) const {
  return traced_ ? std::abs(P) * traced_curve(s, bias).slope_grid_error(vtm0) : 0.0;
}

double PhotoemissionModel::rate_discretisation_e_per_s(int s, double P, double bias, double vtm0) const {
  return traced_ ? std::abs(P) * traced_curve(s, bias).discretisation(vtm0) : 0.0;
}

const PhotoemissionModel::TracedCurve& PhotoemissionModel::traced_curve(int s, double bias) const {
  const double b = traced_->bias_V;
  if (!(std::abs(std::abs(bias) - b) <= 1e-9 * std::max(1.0, b)))
    throw InputError("transport = \"field\": the rates of " + traced_->path + " were traced at bias +-" + g(b) + " V, not " + g(bias) + " V");
  return traced_curves_[static_cast<std::size_t>(s)][bias > 0 ? 0 : 1];
}

double PhotoemissionModel::rate_e_per_s(int s, double P, double bias, double vtm0) const {
  if (traced_) return P * traced_curve(s, bias).value(vtm0);
  double total = 0;
  const double vtm = vtm0 + tm_offset(bias);
  for (const Channel& ch : channels_) {
    // TM -> k sees B = e (V_TM - V_k); k -> TM sees B = e (V_k - V_TM).
    const double dv = vtm - ch.bias_sign * bias - ch.dc_V;
    total += ch.tm_escape[s].value(dv) - ch.housing_escape[s].value(-dv);
  }
  return P * total;
}

double PhotoemissionModel::dvdt_V_per_s(int s, double P, double bias, double vtm) const {
  return units::elementary_charge_C * rate_e_per_s(s, P, bias, vtm) / capacitance_F_;
}

double PhotoemissionModel::rate_slope_vtm(int s, double P, double bias, double vtm0) const {
  if (traced_) return P * traced_curve(s, bias).slope(vtm0);
  double total = 0;
  const double vtm = vtm0 + tm_offset(bias);
  for (const Channel& ch : channels_) {
    const double dv = vtm - ch.bias_sign * bias - ch.dc_V;
    total += ch.tm_escape[s].slope(dv) + ch.housing_escape[s].slope(-dv);
  }
  return P * total;
}

double PhotoemissionModel::rate_slope_bias(int s, double P, double bias, double vtm0) const {
  // Traced at +-b only: the secant between the two bias settings.
  if (traced_) return P * (traced_curve(s, traced_->bias_V).value(vtm0) - traced_curve(s, -traced_->bias_V).value(vtm0)) / (2 * traced_->bias_V);
  double total = 0;
  const double vtm = vtm0 + tm_offset(bias);
  for (const Channel& ch : channels_) {
    const double ddv = offset_per_bias_ - ch.bias_sign;  // d dv / d bias: the TM follows the bias electrodes
    if (ddv == 0) continue;
    const double dv = vtm - ch.bias_sign * bias - ch.dc_V;
    const double d = ch.tm_escape[s].slope(dv) + ch.housing_escape[s].slope(-dv);
    total += ddv * d;
  }
  return P * total;
}

PhotoemissionModel::RateAndSlopes PhotoemissionModel::rate_and_slopes(int s, double P, double bias, double vtm0, bool with_bias) const {
  if (traced_)
    return {rate_e_per_s(s, P, bias, vtm0), rate_slope_vtm(s, P, bias, vtm0), with_bias ? rate_slope_bias(s, P, bias, vtm0) : 0.0};
  // The three members' sums, each in its own order, from one evaluation per channel.
  double rate = 0, slope = 0, bias_slope = 0;
  const double vtm = vtm0 + tm_offset(bias);
  for (const Channel& ch : channels_) {
    const double dv = vtm - ch.bias_sign * bias - ch.dc_V;
    double tv, ts, hv, hs;
    ch.tm_escape[s].value_and_slope(dv, tv, ts);
    ch.housing_escape[s].value_and_slope(-dv, hv, hs);
    rate += tv - hv;
    const double d = ts + hs;
    slope += d;
    if (with_bias) {
      const double ddv = offset_per_bias_ - ch.bias_sign;
      if (ddv != 0) bias_slope += ddv * d;
    }
  }
  return {P * rate, P * slope, with_bias ? P * bias_slope : 0.0};
}

Linearization PhotoemissionModel::linearize(int s, double P, double bias, double v0) const {
  Linearization L;
  const double k = units::elementary_charge_C / capacitance_F_;
  L.rate_e_per_s = rate_e_per_s(s, P, bias, v0);
  L.dvdt_V_per_s = k * L.rate_e_per_s;
  L.A_TM_per_s = k * rate_slope_vtm(s, P, bias, v0);
  L.k_bias_per_s = k * rate_slope_bias(s, P, bias, v0);
  if (traced_) {
    // No per-pair quadratics: the seed's slopes are the exact ones, and C closes eq. 13.
    L.A_TM_seed_per_s = L.A_TM_per_s;
    L.A_bias_per_s = L.k_bias_per_s;
    L.B_bias_per_V_s = 0;
    L.C_V_per_s = L.dvdt_V_per_s - L.A_TM_per_s * v0 - L.A_bias_per_s * bias;
    return L;
  }
  // Seed eqs. 8-16: the net flow of each pair as the quadratic Delta a dV + Delta b dV^2 + Delta c
  // of the pieces active at the operating point (dc potentials; injection taken at its dc value).
  double sum_a = 0, a_bias = 0, b_bias = 0;
  for (const Channel& ch : channels_) {
    const double dv = v0 + tm_offset(bias) - ch.bias_sign * bias - ch.dc_V;
    const Quadratic qt = ch.tm_escape[s].piece(dv);        // in B = dv
    const Quadratic qh = ch.housing_escape[s].piece(-dv);  // in B = -dv
    const double da = P * (qt.c1 + qh.c1), db = P * (qt.c2 - qh.c2);
    sum_a += da;
    if (ch.bias_sign != 0) {
      a_bias += -ch.bias_sign * da;
      b_bias += db;
    }
  }
  L.A_TM_seed_per_s = k * sum_a;
  L.A_bias_per_s = k * a_bias;
  L.B_bias_per_V_s = k * b_bias;
  L.C_V_per_s = L.dvdt_V_per_s - L.A_TM_per_s * v0 - L.A_bias_per_s * bias - L.B_bias_per_V_s * bias * bias;
  return L;
}

std::vector<double> PhotoemissionModel::rate_corners_V(int s, double bias) const {
  if (traced_) {
    (void)traced_curve(s, bias);
    return traced_->vtm_V;  // the interpolant's knots
  }
  // Where F of one bin (E = E_max) changes piece besides B = 0, in units of E: the triangular
  // normal law's peak and end (curvature jumps), the uniform laws' end (a corner, a curvature jump).
  auto breaks = [](const EscapeSpec& e) -> std::vector<double> {
    if (e.energy == EnergyDistribution::triangular && e.angle == AngularDistribution::normal) return {e.peak_fraction, 1.0};
    if (e.energy == EnergyDistribution::uniform) return {1.0};
    return {};
  };
  std::vector<double> out;
  for (const Channel& ch : channels_) {
    if (ch.amplitude_V != 0) continue;  // averaged over the drive: smooth
    // dv = vtm + offset - bias_sign bias - dc; the TM side's F at B = dv, the housing side's at B = -dv.
    const double v0 = -tm_offset(bias) + ch.bias_sign * bias + ch.dc_V;
    // At B = 0 every bin's F changes its piece at once: a corner for the laws with one, a jump of
    // the curvature summed over all bins for the others.
    out.push_back(v0);
    const auto& E = sources_[static_cast<std::size_t>(s)].photon_energy_eV;
    for (std::size_t b = 0; b < E.size(); ++b) {
      if (ch.tm_photons_per_J[s][b] > 0 && E[b] > ch.tm.work_function_eV)
        for (double f : breaks(ch.tm_spec)) out.push_back(v0 + f * (E[b] - ch.tm.work_function_eV));
      if (ch.housing_photons_per_J[s][b] > 0 && E[b] > ch.housing.work_function_eV)
        for (double f : breaks(ch.housing_spec)) out.push_back(v0 - f * (E[b] - ch.housing.work_function_eV));
    }
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

double PhotoemissionModel::emission_e_per_s(int s, double P, bool housing) const {
  if (traced_) {
    const auto& m = housing ? traced_->housing_emission_per_W : traced_->tm_emission_per_W;
    const auto it = m.find(sources_[static_cast<std::size_t>(s)].name);
    const double e = it == m.end() ? 0.0 : P * it->second;
    return sources_[s].pulse.continuous() ? e : sources_[s].pulse.duty * e;
  }
  double total = 0;
  const auto& E = sources_[s].photon_energy_eV;
  for (const Channel& ch : channels_) {
    const SurfaceEmission& side = housing ? ch.housing : ch.tm;
    const auto& n = housing ? ch.housing_photons_per_J[s] : ch.tm_photons_per_J[s];
    for (std::size_t b = 0; b < E.size(); ++b)
      if (E[b] > side.work_function_eV && n[b] > 0) total += P * n[b] * side.yield_at(sources_[s].wavelength_nm[b], sources_[s].center_nm);
  }
  return sources_[s].pulse.continuous() ? total : sources_[s].pulse.duty * total;
}

double PhotoemissionModel::tm_emission_e_per_s(int s, double P) const { return emission_e_per_s(s, P, false); }
double PhotoemissionModel::housing_emission_e_per_s(int s, double P) const { return emission_e_per_s(s, P, true); }

}  // namespace photocharge::emission
