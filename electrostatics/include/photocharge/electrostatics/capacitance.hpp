#pragma once
// The test mass's capacitances from the mesh, by walk on spheres (floating random walk; the
// method of ZENO and of commercial capacitance extractors; docs/physics.md "Electrostatics").
//
// Every surface of the sensor is a conductor at its own potential. The TM's charge for unit
// potentials follows from Gauss's law over a closed surface S around the TM:
//   Q = -eps0 * integral_S grad(phi) . n dA,
// and at a point r of S, with R the distance to the nearest conductor, the gradient is the mean
// over the sphere |x - r| = R: grad(phi)(r) . n = (3 / R) <phi(x) (x - r) / R . n>. A point of
// S drawn uniformly by area, a direction drawn cosine-weighted on either side of n (sign s), and
// a walk on spheres from x to the first conductor it reaches within the absorbing shell give
// one sample of the charge with weight eps0 |S| (3 / 2R) s. Walks that leave the cavity through
// an opening end on the outer side of the housing or at infinity, both at 0 V ("outside").
//
// Results are deterministic for a seed and independent of the thread count: walk i uses the
// Philox counter (i, step) and walks are reduced in chunk order.
#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge::electrostatics {

struct CapacitanceOptions {
  unsigned long long seed = 1;
  int threads = 0;                 ///< 0: all cores
  double target_rel_stderr = 2e-3; ///< walk on until the relative standard error of C_T is below this
  long long min_walks = 20000;
  long long max_walks = 100000000;
  double shell_rel = 1e-4;         ///< absorbing shell thickness / smallest TM-housing distance
  double gauss_rel = 0.5;          ///< Gaussian surface offset / smallest TM-housing distance
  /// true: each TM face's part of the Gaussian surface at gauss_rel of its own gap to the housing
  /// (the middle of a wider gap: larger first spheres), with the parallel plates' linear potential
  /// at that gap as a control variate: a smaller per-walk variance (docs/physics.md)
  bool gauss_mid_gap = false;
  const std::atomic<bool>* stop = nullptr;     ///< set: throws Interrupted
  std::function<void(double)> progress;        ///< fraction done (estimated), after each wave
};

/// The TM's coupling to one housing surface: C_k = -C_TM,k (Maxwell matrix), the charge on the
/// TM (at 0 V) per volt on surface k with every other conductor at 0 V.
struct SurfaceCoupling {
  int surface = -1;  ///< index into SensorModel::surfaces
  double C_F = 0, stderr_F = 0;
};

struct CapacitanceResult {
  double C_T_F = 0, C_T_stderr_F = 0;              ///< TM to everything: the Maxwell diagonal C_TM,TM
  std::vector<SurfaceCoupling> housing;             ///< every housing surface, in surface order
  double housing_sum_F = 0, housing_sum_stderr_F = 0;  ///< sum of the housing couplings
  double outside_F = 0, outside_stderr_F = 0;       ///< through openings to the outside (0 V)
  long long walks = 0, steps = 0;
  long long escaped_walks = 0;    ///< walks that ended outside (outer skin of the housing, infinity)
  long long truncated_walks = 0;  ///< walks stopped after 1e5 steps (counted as outside)
  double min_gap_m = 0;           ///< smallest TM-housing distance (inf with no housing)
  double gauss_offset_m = 0, shell_m = 0, gauss_area_m2 = 0;
  bool gauss_mid_gap = false;  ///< the Gaussian surface of CapacitanceOptions::gauss_mid_gap
  double wall_s = 0;
  unsigned long long seed = 0;
  int threads = 0;
};

/// Throws InputError for a missing, open or inconsistently oriented TM, a TM touching the
/// housing, or options out of range (naming the option); Interrupted when *stop is set.
/// The model's TM normals must point outward and the housing's into the cavity (check_mesh).
CapacitanceResult tm_capacitance(const SensorModel& model, const CapacitanceOptions& options);

}  // namespace photocharge::electrostatics
