#include "photocharge/control/simulator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <type_traits>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::control {

namespace {
long whole_ratio(double a, double b, const std::string& what) {
  const double r = a / b;
  const long n = std::lround(r);
  if (n < 1 || std::abs(r - static_cast<double>(n)) > 1e-6 * r) throw InputError(what);
  return n;
}
/// One controller's closed loop during a run: its state and the running sums of its metrics.
struct Loop {
  explicit Loop(const ControllerConfig& c, double period_s) : ctrl(c, period_s), x(ctrl.initial_state()) {}
  Controller ctrl;
  ControllerState x;
  std::optional<AssumedModel> model;  // dosmc, mrac: the disturbance estimate is recorded
  ControllerSeries s;
  ControllerMetrics m;
  double v = 0, u = 0;
  int last_sign = 0;  // sign of the last non-zero command (0: none yet)
  Actuation act;
  bool diverged = false;
  long switches = 0, steady_n = 0, obs_n = 0, samples = 0, saturated = 0;
  double steady_sum = 0, steady_sum2 = 0, obs_sum2 = 0;
  std::vector<double> last_out;  // last local time |e| > band in each hold
  std::vector<double> t10, t90, over;  // per hold: first local times at 10 % and 90 % of the step, peak overshoot fraction
};

/// The loop's metrics from its running sums (DESIGN.md: steady = second half of every hold,
/// settling = entry for good into the band, 10-90 % rise, overshoot); all null for a diverged loop.
void finish_metrics(Loop& L, const SimulationConfig& c, double hold, double h, const std::vector<double>& step_inv) {
  ControllerMetrics& m = L.m;
  if (L.steady_n > 0) {
    m.steady_error_mean_mV = L.steady_sum / static_cast<double>(L.steady_n);
    m.steady_error_rms_mV = std::sqrt(L.steady_sum2 / static_cast<double>(L.steady_n));
  } else {
    // No steady window (the run ends before the second half of the first hold): no numbers.
    m.steady_error_max_mV = m.steady_error_mean_mV = m.steady_error_rms_mV = std::numeric_limits<double>::quiet_NaN();
  }
  if (L.obs_n > 0) m.observer_error_rms_mV_per_s = std::sqrt(L.obs_sum2 / static_cast<double>(L.obs_n));
  double settle_sum = 0;
  for (std::size_t q = 0; q < L.last_out.size(); ++q) {
    const double hold_len = std::min(hold, c.duration_s - static_cast<double>(q) * hold);
    ++m.steps;
    if (L.last_out[q] < hold_len - 2 * h) {  // back in the band before the hold ends, for good
      ++m.settled_steps;
      settle_sum += L.last_out[q] < 0 ? 0.0 : L.last_out[q] + h;
    }
  }
  if (m.settled_steps > 0) m.settling_time_s = settle_sum / m.settled_steps;
  double rise_sum = 0, over_sum = 0;
  int rises = 0, step_holds = 0;
  for (std::size_t q = 0; q < L.t10.size(); ++q) {
    if (step_inv[q] == 0) continue;
    ++step_holds;
    over_sum += L.over[q];
    m.overshoot_max_percent = std::max(m.overshoot_max_percent, 100 * L.over[q]);
    if (L.t10[q] >= 0 && L.t90[q] >= 0) {
      rise_sum += L.t90[q] - L.t10[q];
      ++rises;
    }
  }
  if (step_holds > 0) m.overshoot_percent = 100 * over_sum / step_holds;
  else m.overshoot_max_percent = std::numeric_limits<double>::quiet_NaN();
  if (rises > 0) m.rise_time_s = rise_sum / rises;
  m.switches_per_s = static_cast<double>(L.switches) / c.duration_s;
  m.saturated_fraction = L.samples > 0 ? static_cast<double>(L.saturated) / static_cast<double>(L.samples) : 0.0;
  if (L.diverged) {
    // Numbers accumulated before the blow-up would read as a result: none are reported.
    const double nan = std::numeric_limits<double>::quiet_NaN();
    m.steady_error_max_mV = m.steady_error_rms_mV = m.steady_error_mean_mV = nan;
    m.iae_mV_s = m.ise_mV2_s = m.control_effort_mV = m.switches_per_s = nan;
    m.settling_time_s = m.observer_error_rms_mV_per_s = nan;
    m.rise_time_s = m.overshoot_percent = m.overshoot_max_percent = nan;
    m.settled_steps = 0;
  }
}

void validate(const SimulationConfig& c, const std::vector<ControllerConfig>& controllers) {
  if (!(c.step_s > 0)) throw InputError("step_s must be positive");
  if (!(c.duration_s > 0)) throw InputError("duration_s must be positive");
  if (!(c.control_period_s >= c.step_s * (1 - 1e-9)))
    throw InputError("control_period_s must not be smaller than step_s");
  if (!(c.record_period_s > 0)) throw InputError("record_period_s must be positive");
  if (c.reference.levels_mV.empty()) throw InputError("the reference has no levels");
  if (!(c.reference.hold_s > 0) || c.reference.repeat < 1) throw InputError("the reference needs hold_s > 0 and repeat >= 1");
  if (controllers.empty()) throw InputError("a scenario needs at least one [[controllers]] entry");
}

/// Where one step sits in the reference schedule and what happens in it, shared by every loop.
struct StepContext {
  double t = 0, h = 0, r = 0;  // start time, step, reference
  const TimeTerms *tt0 = nullptr, *tt_half = nullptr, *tt1 = nullptr;
  bool sample = false, record = false, steady = false;  // steady: second half of a hold
  long hold = -1;                                        // index of the hold (< 0: past the reference)
  double step_from = 0, step_inv = 0;                    // the hold's step (step_from / step_inv [hold])
  double local_s = 0;                                    // time since the hold began
  double measurement_noise_mV = 0;
  const PlantNoise* noise = nullptr;
  const AffineStep* affine = nullptr;  // non-null: the plant is affine in V and u this step
};

/// The three parts of one step of one loop, run for every loop in turn before the next part
/// (the loops are independent: interleaving them leaves each loop's arithmetic as it is, and lets
/// the processor overlap their dependency chains). P is the plant's final type when the
/// simulator knows it, so that its calls are direct and inlined.
/// 1. At a control sample: the controller, the actuation, the observer-error metric.
template <class P>
inline void sample_loop(Loop& L, const P& plant, const StepContext& x) {
  const double y = L.v + x.measurement_noise_mV;
  L.u = L.ctrl.update(L.x, x.r, y);
  plant.actuate_into(x.t, L.u, y, L.act);
  L.ctrl.applied(L.x, L.u, L.act.applied_mV_per_s);
  ++L.samples;
  if (L.act.saturated || std::abs(L.u) >= L.ctrl.config().u_max_mV_per_s) ++L.saturated;
  // A switch: the command's sign against the last non-zero command's, in integers and without
  // branches (a chattering command changes sign nearly every sample).
  const int sign = static_cast<int>(L.u > 0) - static_cast<int>(L.u < 0);
  L.switches += static_cast<long>(sign * L.last_sign < 0);
  L.last_sign = sign != 0 ? sign : L.last_sign;
  if (L.model && x.steady) {
    // The lumped disturbance the observer estimates: dV/dt - A_m V - B_m u.
    const double f_true = plant.derivative(*x.tt0, L.v, L.act, *x.noise) - L.model->A_per_s * L.v - L.model->B * L.act.applied_mV_per_s;
    const double d = f_true - L.ctrl.disturbance_estimate(L.x);
    L.obs_sum2 += d * d;
    ++L.obs_n;
  }
}

/// 2. Record and accumulate the metrics at the step's start.
inline void account_loop(Loop& L, const SimulationConfig& c, const StepContext& x) {
  const double e = x.r - L.v, h = x.h;
  if (x.record) {
    L.s.vtm_mV.push_back(L.v);
    L.s.u_mV_per_s.push_back(L.u);
    L.s.error_mV.push_back(e);
    if (L.model) L.s.fhat_mV_per_s.push_back(L.ctrl.disturbance_estimate(L.x));
  }
  L.m.iae_mV_s += std::abs(e) * h;
  L.m.ise_mV2_s += e * e * h;
  L.m.control_effort_mV += std::abs(L.u) * h;
  if (x.steady) {
    L.steady_sum += e;
    L.steady_sum2 += e * e;
    ++L.steady_n;
    L.m.steady_error_max_mV = std::max(L.m.steady_error_max_mV, std::abs(e));
  }
  if (x.hold >= 0) {  // every loop's per-hold vectors have n_holds entries, and x.hold < n_holds
    const std::size_t q = static_cast<std::size_t>(x.hold);
    if (std::abs(e) > c.settle_band_mV) L.last_out[q] = x.local_s;
    if (x.step_inv != 0) {
      const double p = (L.v - x.step_from) * x.step_inv;  // fraction of the step done
      if (L.t10[q] < 0 && p >= 0.1) L.t10[q] = x.local_s;
      if (L.t90[q] < 0 && p >= 0.9) L.t90[q] = x.local_s;
      if (p - 1 > L.over[q]) L.over[q] = p - 1;
    }
  }
}

/// 3. Advance the plant state by RK4 with the actuation and noise held.
template <class P>
inline void advance_loop(Loop& L, const P& plant, const SimulationConfig& c, const StepContext& x) {
  const double h = x.h;
  L.v = x.affine ? x.affine->apply(L.v, L.act.u_mV_per_s) : plant.rk4_step(*x.tt0, *x.tt_half, *x.tt1, L.v, h, L.act, *x.noise);
  if (!(std::abs(L.v) <= c.divergence_limit_mV) || !std::isfinite(L.u)) {
    L.diverged = true;
    L.m.diverged_at_s = x.t + h;
  }
}

void record_nan(Loop& L) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  L.s.vtm_mV.push_back(nan);
  L.s.u_mV_per_s.push_back(nan);
  L.s.error_mV.push_back(nan);
  if (L.model) L.s.fhat_mV_per_s.push_back(nan);
}

/// One step of every loop (a diverged loop records nan and stays where it is). Flattened: the
/// plant's and the controllers' calls are inlined into it (the unity build makes their
/// definitions visible here).
template <class P>
[[gnu::flatten]] void step_loops(std::vector<Loop>& loops, const P& plant, const SimulationConfig& c, const StepContext& x) {
  if (x.sample)
    for (Loop& L : loops)
      if (!L.diverged) sample_loop(L, plant, x);
  for (Loop& L : loops) {
    if (!L.diverged) account_loop(L, c, x);
    else if (x.record) record_nan(L);
  }
  for (Loop& L : loops)
    if (!L.diverged) advance_loop(L, plant, c, x);
}

/// The environment's series on the record grid (every rr-th of the N steps, and t = 0).
SimulationResult recorded_environment(const Plant& plant, const SimulationConfig& c, long N, long rr) {
  const double h = c.step_s;
  SimulationResult res;
  for (long k = 0; k <= N; k += rr) {
    const double t = static_cast<double>(k) * h;
    res.t_s.push_back(t);
    res.reference_mV.push_back(c.reference(t));
    res.charging_e_per_s.push_back(plant.environment().charging_e_per_s(t));
    res.uv_power.push_back(plant.environment().uv_power(t));
    res.quantum_yield.push_back(plant.environment().quantum_yield(t));
  }
  return res;
}

/// Each hold's step: from the previous level (the initial potential for the first) to its own;
/// 1 / size, 0 where the level does not change (no step response to measure there).
void hold_steps(const SimulationConfig& c, long n_holds, std::vector<double>& step_from, std::vector<double>& step_inv) {
  step_from.assign(static_cast<std::size_t>(std::max(0L, n_holds)), 0.0);
  step_inv.assign(step_from.size(), 0.0);
  for (std::size_t q = 0; q < step_from.size(); ++q) {
    const auto& lv = c.reference.levels_mV;
    step_from[q] = q == 0 ? c.reference.initial_mV : lv[(q - 1) % lv.size()];
    const double d = lv[q % lv.size()] - step_from[q];
    step_inv[q] = d != 0 ? 1.0 / d : 0.0;
  }
}

/// One loop per controller, at the initial potential, with room for every hold's step metrics.
std::vector<Loop> make_loops(const std::vector<ControllerConfig>& controllers, const SimulationConfig& c, long n_holds) {
  std::vector<Loop> loops;
  loops.reserve(controllers.size());
  for (const auto& cc : controllers) loops.emplace_back(cc, c.control_period_s);
  for (std::size_t i = 0; i < controllers.size(); ++i) {
    Loop& L = loops[i];
    L.m.name = controllers[i].name;
    L.m.type = std::string(type_name(controllers[i].law));
    L.model = assumed_model(controllers[i].law);
    L.v = c.reference.initial_mV;
    L.last_out.assign(static_cast<std::size_t>(std::max(0L, n_holds)), -1.0);
    L.t10.assign(L.last_out.size(), -1.0);
    L.t90.assign(L.last_out.size(), -1.0);
    L.over.assign(L.last_out.size(), 0.0);
  }
  return loops;
}

/// The end of the run: each loop's last record (the state at t = N h when the grid ends there),
/// its metrics, and its series moved into the result.
void finish_loops(std::vector<Loop>& loops, const SimulationConfig& c, long N, const std::vector<double>& step_inv, SimulationResult& res) {
  const double h = c.step_s, hold = c.reference.hold_s;
  for (Loop& L : loops) {
    if (res.t_s.size() > L.s.vtm_mV.size() && L.diverged) record_nan(L);
    if (res.t_s.size() > L.s.vtm_mV.size()) {
      L.s.vtm_mV.push_back(L.v);
      L.s.u_mV_per_s.push_back(L.u);
      L.s.error_mV.push_back(c.reference(static_cast<double>(N) * h) - L.v);
      if (L.model) L.s.fhat_mV_per_s.push_back(L.ctrl.disturbance_estimate(L.x));
    }
    finish_metrics(L, c, hold, h, step_inv);
    res.series.push_back(std::move(L.s));
    res.metrics.push_back(L.m);
  }
}

}  // namespace

SimulationResult simulate(const Plant& plant, const SimulationConfig& c, const std::vector<ControllerConfig>& controllers,
                          const std::atomic<bool>* stop) {
  validate(c, controllers);
  const long cr = whole_ratio(c.control_period_s, c.step_s, "control_period_s must be a whole number of steps");
  const long rr = std::max(1L, std::lround(c.record_period_s / c.step_s));
  const long N = std::lround(c.duration_s / c.step_s);
  if (N > 2000000000L) throw InputError("more than 2e9 steps");
  const double h = c.step_s, Tc = c.control_period_s;
  const double C = plant.capacitance_F();

  // One noise realisation: streams 1 (charging, per step), 2 (measurement, per sample), 3 (bias voltage, per sample).
  const WhiteNoise shot(c.shot_noise_e_per_s_rtHz, h, c.seed, 1);
  const WhiteNoise meas(c.charge_noise_fC_rtHz * 1e-15 / C * 1e3, Tc, c.seed, 2);  // fC -> mV
  const WhiteNoise volt(c.voltage_noise_uV_rtHz * 1e-6, Tc, c.seed, 3);             // V

  SimulationResult res = recorded_environment(plant, c, N, rr);
  const double hold = c.reference.hold_s, ref_end = c.reference.end_s();
  const long n_holds = static_cast<long>(std::ceil(std::min(c.duration_s, ref_end) / hold - 1e-9));
  std::vector<double> step_from, step_inv;
  hold_steps(c, n_holds, step_from, step_inv);
  std::vector<Loop> loops = make_loops(controllers, c, n_holds);
  // Time terms on the half-step grid, a block of steps at a time (exponential schedules by
  // multiplication instead of four exp() a step).
  constexpr long kBlock = 512;
  std::vector<TimeTerms> grid(2 * kBlock + 1);
  // Noise of the block: shot noise per step, measurement and voltage noise per sample.
  std::vector<double> shot_b(kBlock), meas_b(kBlock + 1), volt_b(kBlock + 1);
  uint64_t j_first = 0;
  const std::size_t n_levels = c.reference.levels_mV.size();
  PlantNoise noise;  // the same for every loop: one noise realisation
  AffineStep affine;
  // The stepping loop with the plant's own type (direct, inlined calls) for the two plants of
  // the library, through the virtual interface for any other.
  const auto* linear = dynamic_cast<const LinearPlant*>(&plant);
  const LinearPlant::Rk4Coefficients lin_k = linear ? linear->rk4_coefficients(h) : LinearPlant::Rk4Coefficients{};
  auto run = [&](const auto& P) {
    // k mod cr, k mod rr and k / cr as counters, and the hold index once a block when the block
    // lies in one hold (floor(t / hold) is monotone in t): no divisions a step.
    long k_mod_cr = 0, k_mod_rr = 0;
    uint64_t j = 0;
    long block_idx = -1;
    double block_r = 0;
    for (long k = 0; k < N; ++k) {
      const double t = static_cast<double>(k) * h;
      if (k % kBlock == 0) {
        const long n = std::min(kBlock, N - k);
        const double t_last = static_cast<double>(k + n - 1) * h;
        block_idx = -1;
        if (t_last < ref_end) {
          const long i0 = static_cast<long>(std::floor(t / hold)), i1 = static_cast<long>(std::floor(t_last / hold));
          if (i0 == i1) {
            block_idx = i0;
            block_r = c.reference.levels_mV[static_cast<std::size_t>(i0) % n_levels];
          }
        }
        P.time_terms_grid(t, 0.5 * h, static_cast<std::size_t>(2 * n + 1), grid.data());
        shot.fill(static_cast<uint64_t>(k), static_cast<std::size_t>(n), shot_b.data());
        j_first = static_cast<uint64_t>((k + cr - 1) / cr);  // first sample index in the block
        const long j_end = (k + n - 1) / cr + 1;
        const std::size_t nj = static_cast<std::size_t>(std::max(0L, j_end - static_cast<long>(j_first)));
        meas.fill(j_first, nj, meas_b.data());
        volt.fill(j_first, nj, volt_b.data());
      }
      const std::size_t g = static_cast<std::size_t>(2 * (k % kBlock));
      // The step's end point takes the left limit: a charging stair that starts at t + h does not
      // leak into this step (docs/physics.md, "Discretisation").
      const TimeTerms &tt0 = grid[g], &tt_half = grid[g + 1], tt1 = grid[g + 2].as_step_end();
      const bool sample = k_mod_cr == 0, record = k_mod_rr == 0;
      if (sample && stop && stop->load()) throw Interrupted();
      const double meas_noise = sample ? meas_b[j - j_first] : 0.0;
      const double volt_noise = sample ? volt_b[j - j_first] : 0.0;
      noise.charging_e_per_s = shot_b[static_cast<std::size_t>(k % kBlock)];
      if (sample) noise.bias_V = volt_noise;
      // Plants affine in V and u: one map for all loops this step.
      bool is_affine = true;
      if constexpr (std::is_same_v<std::decay_t<decltype(P)>, LinearPlant>) P.affine_rk4(lin_k, tt0, tt_half, tt1, noise, affine);
      else is_affine = P.affine_rk4(tt0, tt_half, tt1, h, noise, affine);
      const bool in_ref = block_idx >= 0 || t < ref_end;
      const long idx = block_idx >= 0 ? block_idx : in_ref ? static_cast<long>(std::floor(t / hold)) : 0;
      StepContext x;
      x.t = t;
      x.h = h;
      x.tt0 = &tt0;
      x.tt_half = &tt_half;
      x.tt1 = &tt1;
      x.sample = sample;
      x.record = record;
      x.hold = in_ref && idx < n_holds ? idx : -1;
      if (x.hold >= 0) {
        x.step_from = step_from[static_cast<std::size_t>(x.hold)];
        x.step_inv = step_inv[static_cast<std::size_t>(x.hold)];
      }
      x.local_s = in_ref ? t - static_cast<double>(idx) * hold : 0.0;
      x.steady = in_ref && x.local_s >= 0.5 * hold;
      x.r = block_idx >= 0 ? block_r : in_ref ? c.reference.levels_mV[static_cast<std::size_t>(idx) % n_levels] : c.reference.levels_mV.back();
      x.measurement_noise_mV = meas_noise;
      x.noise = &noise;
      x.affine = is_affine ? &affine : nullptr;
      step_loops(loops, P, c, x);
      if (++k_mod_cr == cr) {
        k_mod_cr = 0;
        ++j;
      }
      if (++k_mod_rr == rr) k_mod_rr = 0;
    }
  };
  if (const auto* pe = dynamic_cast<const PhotoemissionPlant*>(&plant)) run(*pe);
  else if (linear) run(*linear);
  else run(plant);
  finish_loops(loops, c, N, step_inv, res);
  return res;
}

}  // namespace photocharge::control
