#pragma once
// What a slow electron does where it lands on a gold surface (docs/physics.md "Electrons at gold
// surfaces"): per impact, at the landing energy E (from the struck surface's vacuum level) and
// the angle theta from its normal, it is reflected elastically (its energy kept, specular or
// Lambertian), backscattered inelastically ("rediffused": energy E u^(2/3), Lambertian), or
// absorbed; an absorbed one above the surface's work function releases true secondaries (their
// mean the law's yield delta over the absorbed share, Chung-Everhart energies that sum to at most
// E, Lambertian). The events exclude each other; their probabilities are a stated law per surface.
#include <string>
#include <vector>

namespace photocharge::photoelectrons {

enum class ReflectionLaw {
  none,         ///< absorbed where it lands (every probability 0)
  constant,     ///< elastic and rediffused probabilities as given, at every energy and angle
  furman_pivi,  ///< the Furman-Pivi fit of technical copper (PRST-AB 5, 124404, 2002), the reference note's central default for gold
  clean,        ///< the low-reflection bound: elastic 0.07 (silver at zero energy, Heil and Hollweg 1967), no rediffusion
  step,         ///< the high-reflection bound: elastic R0 ((sqrt E - sqrt(E + E0)) / (sqrt E + sqrt(E + E0)))^2, R0 = 1, E0 = 150 eV, with Furman-Pivi's rediffusion, their sum at most 1
};

/// The law's name in a config ("none", "constant", "furman_pivi", "clean", "step"); the reverse
/// returns false for an unknown name.
const char* to_string(ReflectionLaw law);
bool reflection_law_from_string(const std::string& name, ReflectionLaw& law);

struct SurfaceInteraction {
  ReflectionLaw law = ReflectionLaw::none;
  double elastic = 0;            ///< constant: the elastic probability per impact, [0, 1]
  double rediffused = 0;         ///< constant: the inelastic backscatter probability, [0, 1 - elastic]
  bool elastic_specular = true;  ///< the elastic direction: specular (true) or Lambertian about the normal
  double secondary_yield = 0;    ///< constant: true secondaries per impact above the work function, [0, 10]
  double work_function_eV = 4.2; ///< the surface's: the true secondaries' threshold and their Chung-Everhart energy scale
  bool operator==(const SurfaceInteraction&) const = default;
};

/// The probabilities of an impact at landing energy `energy_eV` (>= 0) and cos theta (theta from
/// the surface normal, [0, 1]); elastic + rediffused <= 1, the rest is absorbed; an impact
/// releases `secondary_yield` true secondaries on average (0 below the work function).
struct ImpactProbabilities {
  double elastic = 0, rediffused = 0, secondary_yield = 0;
};
ImpactProbabilities impact_probabilities(const SurfaceInteraction& s, double energy_eV, double cos_theta);

/// Gold's true secondary yield after Furman and Pivi's form with the handbook's gold values:
/// delta_max e^(0.5 (1 - cos theta)) D(E / E_max(theta)), D(x) = s x / (s - 1 + x^s), delta_max 1.4,
/// E_max(theta) = 800 eV (1 + 0.7 (1 - cos theta)), s = 1.35; 0 below the work function.
double gold_secondary_yield(double energy_eV, double cos_theta, double work_function_eV);

/// Chung and Everhart's secondary energy law f(E) ~ E / (E + phi)^4: its CDF
/// C(E) = 1 - 3 phi^2 / (E + phi)^2 + 2 phi^3 / (E + phi)^3, and the energy at which C(E) = u C(E_cap)
/// (the law truncated to [0, E_cap]).
double chung_everhart_cdf(double energy_eV, double phi_eV);
double chung_everhart_sample(double u, double phi_eV, double cap_eV);

/// The surface laws of a flight: one per boundary marker (a sensor surface; markers past the end,
/// the port caps, absorb), which markers are the TM's (for the secondaries' score), the cap on
/// events (reflections and secondaries) per launched electron, and the random numbers' seed and
/// stream (draw g of electron i from the Philox counter (i, stream, g): the same at every electrode
/// setting and for any thread count).
struct ReflectionOptions {
  std::vector<SurfaceInteraction> per_marker;
  std::vector<char> test_mass;  ///< per marker: the TM's (needed where a law has secondaries)
  int max_reflections = 100;
  unsigned long long seed = 1;
  unsigned stream = 0;
  /// Whether any marker reflects or releases secondaries (false: every flight ends where it first lands).
  bool active() const;
  /// Whether any marker's law can release true secondaries.
  bool secondaries() const;
};

}  // namespace photocharge::photoelectrons
