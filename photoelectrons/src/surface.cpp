#include "photocharge/photoelectrons/surface.hpp"

#include <algorithm>
#include <cmath>

namespace photocharge::photoelectrons {

const char* to_string(ReflectionLaw law) {
  switch (law) {
    case ReflectionLaw::none: return "none";
    case ReflectionLaw::constant: return "constant";
    case ReflectionLaw::furman_pivi: return "furman_pivi";
    case ReflectionLaw::clean: return "clean";
    case ReflectionLaw::step: return "step";
  }
  return "none";
}

bool reflection_law_from_string(const std::string& name, ReflectionLaw& law) {
  for (ReflectionLaw l : {ReflectionLaw::none, ReflectionLaw::constant, ReflectionLaw::furman_pivi, ReflectionLaw::clean, ReflectionLaw::step})
    if (name == to_string(l)) {
      law = l;
      return true;
    }
  return false;
}

namespace {
/// Furman and Pivi's angular factor of both backscattered parts, 1 + e1 (1 - cos^e2 theta) with
/// e1 = 0.26, e2 = 2 (their copper and stainless-steel fits).
double furman_pivi_angle(double cos_theta) { return 1 + 0.26 * (1 - cos_theta * cos_theta); }
/// Their elastic part, P_inf + (P_hat - P_inf) exp(-(E / W)^p / p): P_inf 0.02, P_hat 0.496,
/// W 60.86 eV, p 1 (copper), at normal incidence.
double furman_pivi_elastic(double e) { return 0.02 + 0.476 * std::exp(-e / 60.86); }
/// Their rediffused part, P_inf_r (1 - exp(-(E / E_r)^r)): P_inf_r 0.2, E_r 0.041 eV, r 0.104.
double furman_pivi_rediffused(double e) { return e > 0 ? 0.2 * (1 - std::exp(-std::pow(e / 0.041, 0.104))) : 0.0; }
}  // namespace

double gold_secondary_yield(double energy_eV, double cos_theta, double work_function_eV) {
  if (!(energy_eV >= work_function_eV) || energy_eV <= 0) return 0.0;
  const double c = std::clamp(cos_theta, 0.0, 1.0), s = 1.35;
  const double x = energy_eV / (800.0 * (1 + 0.7 * (1 - c)));
  return 1.4 * std::exp(0.5 * (1 - c)) * s * x / (s - 1 + std::pow(x, s));
}

double chung_everhart_cdf(double energy_eV, double phi_eV) {
  if (energy_eV <= 0) return 0.0;
  const double y = phi_eV / (energy_eV + phi_eV);
  return 1 - 3 * y * y + 2 * y * y * y;
}

double chung_everhart_sample(double u, double phi_eV, double cap_eV) {
  // C(E) = 1 - g(y), g(y) = 3 y^2 - 2 y^3 increasing on [0, 1], y = phi / (E + phi): solve
  // g(y) = 1 - u C(cap) by bisection on [y(cap), 1] (60 halvings: to rounding).
  const double target = 1 - u * chung_everhart_cdf(cap_eV, phi_eV);
  double lo = phi_eV / (cap_eV + phi_eV), hi = 1;
  for (int k = 0; k < 60; ++k) {
    const double mid = 0.5 * (lo + hi);
    ((3 * mid * mid - 2 * mid * mid * mid) < target ? lo : hi) = mid;
  }
  const double y = 0.5 * (lo + hi);
  return std::clamp(phi_eV / y - phi_eV, 0.0, cap_eV);
}

ImpactProbabilities impact_probabilities(const SurfaceInteraction& s, double energy_eV, double cos_theta) {
  const double e = std::max(0.0, energy_eV);
  const double c = std::clamp(cos_theta, 0.0, 1.0);
  ImpactProbabilities p;
  switch (s.law) {
    case ReflectionLaw::none: break;
    case ReflectionLaw::constant:
      p.elastic = s.elastic;
      p.rediffused = s.rediffused;
      break;
    case ReflectionLaw::furman_pivi:
      p.elastic = furman_pivi_elastic(e) * furman_pivi_angle(c);
      p.rediffused = furman_pivi_rediffused(e) * furman_pivi_angle(c);
      break;
    case ReflectionLaw::clean: p.elastic = 0.07; break;
    case ReflectionLaw::step: {
      // The quantum-mechanical reflection at a potential step E0 = 150 eV (the ECLOUD form with
      // R0 = 1): 1 at zero energy, independent of the angle.
      const double a = std::sqrt(e), b = std::sqrt(e + 150.0);
      p.elastic = ((a - b) / (a + b)) * ((a - b) / (a + b));
      p.rediffused = furman_pivi_rediffused(e) * furman_pivi_angle(c);
      break;
    }
  }
  // The events exclude each other: their sum at most 1 (the rediffused part gives way).
  p.elastic = std::clamp(p.elastic, 0.0, 1.0);
  p.rediffused = std::clamp(p.rediffused, 0.0, 1.0 - p.elastic);
  // True secondaries above the work function: the constant law's yield, or gold's for the
  // published laws.
  if (e >= s.work_function_eV && e > 0) {
    if (s.law == ReflectionLaw::constant) p.secondary_yield = s.secondary_yield;
    else if (s.law != ReflectionLaw::none) p.secondary_yield = gold_secondary_yield(e, c, s.work_function_eV);
  }
  return p;
}

bool ReflectionOptions::active() const {
  return std::any_of(per_marker.begin(), per_marker.end(), [](const SurfaceInteraction& s) {
    return s.law != ReflectionLaw::none && !(s.law == ReflectionLaw::constant && s.elastic == 0 && s.rediffused == 0 && s.secondary_yield == 0);
  });
}

bool ReflectionOptions::secondaries() const {
  return std::any_of(per_marker.begin(), per_marker.end(), [](const SurfaceInteraction& s) {
    return s.law != ReflectionLaw::none && (s.law != ReflectionLaw::constant || s.secondary_yield > 0);
  });
}

}  // namespace photocharge::photoelectrons
