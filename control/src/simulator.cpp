#include "photocharge/control/simulator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <type_traits>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

// Four-lane values (lanes::vd) are passed between functions that the lane kernels inline.
#pragma GCC diagnostic ignored "-Wpsabi"

namespace photocharge::control {

namespace {
long whole_ratio(double a, double b, const std::string& what) {
  const double r = a / b;
  const long n = std::lround(r);
  if (n < 1 || std::abs(r - static_cast<double>(n)) > 1e-6 * r) throw InputError(what);
  return n;
}
/// The running sums of a loop's metrics that four realisations keep lane by lane.
struct LaneMetrics {
  lanes::vd steady_error_max_mV{}, iae_mV_s{}, ise_mV2_s{}, control_effort_mV{};
};
struct LaneSeries {
  lanes::vector<lanes::vd> vtm_mV, u_mV_per_s, error_mV, fhat_mV_per_s;
};

/// One controller's closed loop during a run: its state and the running sums of its metrics.
/// T = double: one realisation; lanes::vd: four realisations (seeds) of the same controller.
template <class T>
struct alignas(lanes::is_lanes<T> ? lanes::kAlign : alignof(double)) LoopT {
  static constexpr bool kLanes = lanes::is_lanes<T>;
  explicit LoopT(const ControllerConfig& c, double period_s) : ctrl(c, period_s), x(ctrl.initial_state<T>()) {}
  Controller ctrl;
  ControllerStateT<T> x;
  std::optional<AssumedModel> model;  // dosmc, mrac: the disturbance estimate is recorded
  std::conditional_t<kLanes, LaneSeries, ControllerSeries> s;
  std::conditional_t<kLanes, LaneMetrics, ControllerMetrics> m;
  T v{}, u{};
  typename lanes::Traits<T>::sign last_sign{};  // sign of the last non-zero command (0: none yet)
  std::conditional_t<kLanes, LaneActuation, Actuation> act;
  lanes::mask_t<T> diverged{};
  lanes::count_t<T> switches{}, saturated{};
  long steady_n = 0, obs_n = 0, samples = 0;
  T steady_sum{}, steady_sum2{}, obs_sum2{};
  lanes::vector<T> last_out;  // last local time |e| > band in each hold
  lanes::vector<T> t10, t90, over;  // per hold: first local times at 10 % and 90 % of the step, peak overshoot fraction
};
using Loop = LoopT<double>;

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

/// The noise entering the plant during one step, per realisation.
template <class T>
struct PlantNoiseT {
  T charging_e_per_s{}, bias_V{};
};
/// A plant affine in V and u this step: V' = P V + G_u u + G_0, G_0 per realisation.
struct LaneAffine {
  double P = 1, G_u = 0;
  lanes::vd G_0{};
  lanes::vd apply(lanes::vd v, lanes::vd u) const { return P * v + G_u * u + G_0; }
};

/// Where one step sits in the reference schedule and what happens in it, shared by every loop.
template <class T>
struct StepContextT {
  double t = 0, h = 0, r = 0;  // start time, step, reference
  const TimeTerms *tt0 = nullptr, *tt_half = nullptr, *tt1 = nullptr;
  bool sample = false, record = false, steady = false;  // steady: second half of a hold
  long hold = -1;                                        // index of the hold (< 0: past the reference)
  double step_from = 0, step_inv = 0;                    // the hold's step (step_from / step_inv [hold])
  double local_s = 0;                                    // time since the hold began
  T measurement_noise_mV{};
  const std::conditional_t<lanes::is_lanes<T>, PlantNoiseT<T>, PlantNoise>* noise = nullptr;
  const std::conditional_t<lanes::is_lanes<T>, LaneAffine, AffineStep>* affine = nullptr;  // non-null: the plant is affine this step
};
using StepContext = StepContextT<double>;

/// The three parts of one step of one loop, run for every loop in turn before the next part
/// (the loops are independent: interleaving them leaves each loop's arithmetic as it is, and lets
/// the processor overlap their dependency chains). P is the plant's final type when the
/// simulator knows it, so that its calls are direct and inlined. T: one realisation (double) or
/// four (lanes::vd), the same expressions either way.
/// 1. At a control sample: the controller, the actuation, the observer-error metric.
template <class P, class T>
inline void sample_loop(LoopT<T>& L, const P& plant, const StepContextT<T>& x) {
  const T y = L.v + x.measurement_noise_mV;
  L.u = L.ctrl.update(L.x, lanes::broadcast<T>(x.r), y);
  if constexpr (std::is_same_v<P, PhotoemissionPlant> && lanes::is_lanes<T>) {
    plant.actuate_lanes(L.u, y, L.act);
  } else if constexpr (lanes::is_lanes<T>) {
    // The linear plant: the delivered command, clipped.
    L.act.u_mV_per_s = plant.delivered(L.u);
    L.act.applied_mV_per_s = L.act.u_mV_per_s;
    L.act.saturated = L.act.u_mV_per_s != L.u;
  } else {
    plant.actuate_into(x.t, L.u, y, L.act);
  }
  L.ctrl.applied(L.x, L.u, L.act.applied_mV_per_s);
  ++L.samples;
  L.saturated = lanes::add_if(L.saturated, L.act.saturated | (lanes::abs(L.u) >= L.ctrl.config().u_max_mV_per_s));
  // A switch: the command's sign against the last non-zero command's, in integers and without
  // branches (a chattering command changes sign nearly every sample).
  const auto sign = lanes::sign_int(L.u);
  L.switches = lanes::add_if(L.switches, lanes::opposes(sign, L.last_sign));
  L.last_sign = lanes::keep_nonzero(sign, L.last_sign);
  if (L.model && x.steady) {
    // The lumped disturbance the observer estimates: dV/dt - A_m V - B_m u.
    T f;
    if constexpr (std::is_same_v<P, PhotoemissionPlant> && lanes::is_lanes<T>)
      f = plant.derivative_lanes(*x.tt0, L.v, L.act, x.noise->charging_e_per_s, x.noise->bias_V);
    else if constexpr (lanes::is_lanes<T>) f = plant.derivative_of(*x.tt0, L.v, L.act.u_mV_per_s, x.noise->charging_e_per_s, x.noise->bias_V);
    else f = plant.derivative(*x.tt0, L.v, L.act, *x.noise);
    const T f_true = f - L.model->A_per_s * L.v - L.model->B * L.act.applied_mV_per_s;
    const T d = f_true - L.ctrl.disturbance_estimate(L.x);
    L.obs_sum2 += d * d;
    ++L.obs_n;
  }
}

/// 2. Record and accumulate the metrics at the step's start.
template <class T>
inline void account_loop(LoopT<T>& L, const SimulationConfig& c, const StepContextT<T>& x) {
  const T e = x.r - L.v;
  const double h = x.h;
  if (x.record) {
    L.s.vtm_mV.push_back(L.v);
    L.s.u_mV_per_s.push_back(L.u);
    L.s.error_mV.push_back(e);
    if (L.model) L.s.fhat_mV_per_s.push_back(L.ctrl.disturbance_estimate(L.x));
  }
  L.m.iae_mV_s += lanes::abs(e) * h;
  L.m.ise_mV2_s += e * e * h;
  L.m.control_effort_mV += lanes::abs(L.u) * h;
  if (x.steady) {
    L.steady_sum += e;
    L.steady_sum2 += e * e;
    ++L.steady_n;
    L.m.steady_error_max_mV = lanes::max(L.m.steady_error_max_mV, lanes::abs(e));
  }
  if (x.hold >= 0) {  // every loop's per-hold vectors have n_holds entries, and x.hold < n_holds
    const std::size_t q = static_cast<std::size_t>(x.hold);
    const T local = lanes::broadcast<T>(x.local_s);
    L.last_out[q] = lanes::select(lanes::abs(e) > c.settle_band_mV, local, L.last_out[q]);
    if (x.step_inv != 0) {
      const T p = (L.v - x.step_from) * x.step_inv;  // fraction of the step done
      L.t10[q] = lanes::select((L.t10[q] < 0) & (p >= 0.1), local, L.t10[q]);
      L.t90[q] = lanes::select((L.t90[q] < 0) & (p >= 0.9), local, L.t90[q]);
      L.over[q] = lanes::select(p - 1 > L.over[q], p - 1, L.over[q]);
    }
  }
}

/// 3. Advance the plant state by RK4 with the actuation and noise held.
template <class P, class T>
inline void advance_loop(LoopT<T>& L, const P& plant, const SimulationConfig& c, const StepContextT<T>& x) {
  const double h = x.h;
  if constexpr (lanes::is_lanes<T>) {
    if constexpr (std::is_same_v<P, PhotoemissionPlant>)
      L.v = plant.rk4_lanes(*x.tt0, *x.tt_half, *x.tt1, L.v, h, L.act, x.noise->charging_e_per_s, x.noise->bias_V);
    else L.v = x.affine->apply(L.v, L.act.u_mV_per_s);  // the linear plant: affine every step
    // A lane that diverges is run again alone (simulate_lanes): here it is only flagged.
    L.diverged |= ~((lanes::abs(L.v) <= c.divergence_limit_mV) & lanes::is_finite(L.u));
  } else {
    L.v = x.affine ? x.affine->apply(L.v, L.act.u_mV_per_s) : plant.rk4_step(*x.tt0, *x.tt_half, *x.tt1, L.v, h, L.act, *x.noise);
    if (!(std::abs(L.v) <= c.divergence_limit_mV) || !std::isfinite(L.u)) {
      L.diverged = true;
      L.m.diverged_at_s = x.t + h;
    }
  }
}

void record_nan(Loop& L) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  L.s.vtm_mV.push_back(nan);
  L.s.u_mV_per_s.push_back(nan);
  L.s.error_mV.push_back(nan);
  if (L.model) L.s.fhat_mV_per_s.push_back(nan);
}

/// One step of every loop (a diverged loop records nan and stays where it is; lanes run on and
/// are flagged). Flattened: the plant's and the controllers' calls are inlined into it (the unity
/// build makes their definitions visible here).
template <class P, class T>
[[gnu::flatten]] void step_loops(std::vector<LoopT<T>>& loops, const P& plant, const SimulationConfig& c, const StepContextT<T>& x) {
  if constexpr (lanes::is_lanes<T>) {
    if (x.sample)
      for (auto& L : loops) sample_loop(L, plant, x);
    for (auto& L : loops) account_loop(L, c, x);
    for (auto& L : loops) advance_loop(L, plant, c, x);
  } else {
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
template <class T>
std::vector<LoopT<T>> make_loops(const std::vector<ControllerConfig>& controllers, const SimulationConfig& c, long n_holds) {
  std::vector<LoopT<T>> loops;
  loops.reserve(controllers.size());
  for (const auto& cc : controllers) loops.emplace_back(cc, c.control_period_s);
  const std::size_t n = static_cast<std::size_t>(std::max(0L, n_holds));
  for (std::size_t i = 0; i < controllers.size(); ++i) {
    LoopT<T>& L = loops[i];
    if constexpr (!lanes::is_lanes<T>) {
      L.m.name = controllers[i].name;
      L.m.type = std::string(type_name(controllers[i].law));
    }
    L.model = assumed_model(controllers[i].law);
    L.v = lanes::broadcast<T>(c.reference.initial_mV);
    L.last_out.assign(n, lanes::broadcast<T>(-1.0));
    L.t10.assign(n, lanes::broadcast<T>(-1.0));
    L.t90.assign(n, lanes::broadcast<T>(-1.0));
    L.over.assign(n, lanes::broadcast<T>(0.0));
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

/// Lane i of four realisations' controller state, as a scalar state.
ControllerState lane_state(const ControllerStateT<lanes::vd>& x, int i) {
  return std::visit(
      [&](const auto& s) -> ControllerState {
        using S = std::decay_t<decltype(s)>;
        if constexpr (std::is_same_v<S, PidStateT<lanes::vd>>) return PidState{s.integral_mV_s[i], s.derivative_mV_per_s[i], s.e_prev_mV[i], s.started};
        else if constexpr (std::is_same_v<S, DosmcStateT<lanes::vd>>) return DosmcState{s.fhat_mV_per_s[i], s.vhat_mV[i], s.u_f_mV_per_s[i], s.started};
        else if constexpr (std::is_same_v<S, SuperTwistingStateT<lanes::vd>>) return SuperTwistingState{s.w_mV_per_s[i]};
        else if constexpr (std::is_same_v<S, MracStateT<lanes::vd>>)
          return MracState{s.theta_v_per_s[i], s.theta_r_per_s[i], s.theta_f_mV_per_s[i], s.vm_mV[i], s.r_prev_mV[i], s.started, s.clipped[i] != 0};
        else return StatelessState{};
      },
      x);
}

/// Lane i of four realisations' loop, as the loop of a scalar run at the same point.
Loop lane_loop(const LoopT<lanes::vd>& L, const ControllerConfig& cc, double period_s, int i) {
  Loop out(cc, period_s);
  out.x = lane_state(L.x, i);
  out.model = L.model;
  out.m.name = cc.name;
  out.m.type = std::string(type_name(cc.law));
  auto column = [i](const lanes::vector<lanes::vd>& from, std::vector<double>& to) {
    to.resize(from.size());
    for (std::size_t k = 0; k < from.size(); ++k) to[k] = from[k][i];
  };
  column(L.s.vtm_mV, out.s.vtm_mV);
  column(L.s.u_mV_per_s, out.s.u_mV_per_s);
  column(L.s.error_mV, out.s.error_mV);
  column(L.s.fhat_mV_per_s, out.s.fhat_mV_per_s);
  out.m.steady_error_max_mV = L.m.steady_error_max_mV[i];
  out.m.iae_mV_s = L.m.iae_mV_s[i];
  out.m.ise_mV2_s = L.m.ise_mV2_s[i];
  out.m.control_effort_mV = L.m.control_effort_mV[i];
  out.v = L.v[i];
  out.u = L.u[i];
  out.last_sign = static_cast<int>(L.last_sign[i]);
  out.switches = static_cast<long>(L.switches[i]);
  out.saturated = static_cast<long>(L.saturated[i]);
  out.steady_n = L.steady_n;
  out.obs_n = L.obs_n;
  out.samples = L.samples;
  out.steady_sum = L.steady_sum[i];
  out.steady_sum2 = L.steady_sum2[i];
  out.obs_sum2 = L.obs_sum2[i];
  column(L.last_out, out.last_out);
  column(L.t10, out.t10);
  column(L.t90, out.t90);
  column(L.over, out.over);
  return out;
}

/// The run's fixed quantities: steps, control and record ratios, the holds' steps.
struct RunShape {
  long cr = 1, rr = 1, N = 0, n_holds = 0;
  double h = 0, hold = 0, ref_end = 0;
  std::vector<double> step_from, step_inv;
};
RunShape run_shape(const SimulationConfig& c, const std::vector<ControllerConfig>& controllers) {
  validate(c, controllers);
  RunShape r;
  r.cr = whole_ratio(c.control_period_s, c.step_s, "control_period_s must be a whole number of steps");
  r.rr = std::max(1L, std::lround(c.record_period_s / c.step_s));
  r.N = std::lround(c.duration_s / c.step_s);
  if (r.N > 2000000000L) throw InputError("more than 2e9 steps");
  r.h = c.step_s;
  r.hold = c.reference.hold_s;
  r.ref_end = c.reference.end_s();
  r.n_holds = static_cast<long>(std::ceil(std::min(c.duration_s, r.ref_end) / r.hold - 1e-9));
  hold_steps(c, r.n_holds, r.step_from, r.step_inv);
  return r;
}

/// The noise of one realisation: streams 1 (charging, per step), 2 (measurement, per sample),
/// 3 (bias voltage, per sample).
struct NoiseSources {
  NoiseSources(const SimulationConfig& c, double C_F, uint64_t seed)
      : shot(c.shot_noise_e_per_s_rtHz, c.step_s, seed, 1),
        meas(c.charge_noise_fC_rtHz * 1e-15 / C_F * 1e3, c.control_period_s, seed, 2),  // fC -> mV
        volt(c.voltage_noise_uV_rtHz * 1e-6, c.control_period_s, seed, 3) {}            // V
  WhiteNoise shot, meas, volt;
};

/// The stepping loop of one realisation (T = double, one seed) or four (lanes::vd, four seeds)
/// with the plant's own type P (direct, inlined calls).
template <class T, class P>
void run_steps(const P& plant, const SimulationConfig& c, const RunShape& rs, const std::vector<uint64_t>& seeds, std::vector<LoopT<T>>& loops,
               const std::atomic<bool>* stop, bool avx2 = false) {
  constexpr int W = lanes::is_lanes<T> ? lanes::kWidth : 1;
  const long cr = rs.cr, N = rs.N;
  const double h = rs.h, hold = rs.hold, ref_end = rs.ref_end;
  std::vector<NoiseSources> noise_of;
  for (int i = 0; i < W; ++i) noise_of.emplace_back(c, plant.capacitance_F(), seeds[static_cast<std::size_t>(i)]);
  // Time terms on the half-step grid, a block of steps at a time (exponential schedules by
  // multiplication instead of four exp() a step).
  constexpr long kBlock = 512;
  std::vector<TimeTerms> grid(2 * kBlock + 1);
  // Noise of the block: shot noise per step, measurement and voltage noise per sample (lane by
  // lane: the realisations' numbers side by side).
  std::vector<double> scratch(lanes::is_lanes<T> ? W * (kBlock + 1) : 0);  // the lanes' noise, interleaved
  lanes::vector<T> shot_b(kBlock), meas_b(kBlock + 1), volt_b(kBlock + 1);
  auto fill = [&](const WhiteNoise NoiseSources::*which, uint64_t k0, std::size_t n, lanes::vector<T>& out) {
    if constexpr (lanes::is_lanes<T>) {
      for (int i0 = 0; i0 < W; i0 += 4) {  // four generators a call
        const WhiteNoise* four[4];
        for (int i = 0; i < 4; ++i) four[i] = &(noise_of[static_cast<std::size_t>(i0 + i)].*which);
        WhiteNoise::fill_four(four, k0, n, scratch.data() + i0, W, avx2);
      }
      for (std::size_t q = 0; q < n; ++q) __builtin_memcpy(&out[q], &scratch[W * q], sizeof(T));
    } else {
      (noise_of[0].*which).fill(k0, n, out.data());
    }
  };
  uint64_t j_first = 0;
  const std::size_t n_levels = c.reference.levels_mV.size();
  std::conditional_t<lanes::is_lanes<T>, PlantNoiseT<T>, PlantNoise> noise;  // one noise realisation per lane
  std::conditional_t<lanes::is_lanes<T>, LaneAffine, AffineStep> affine;
  AffineStep affine1;  // lanes: the noise-free part of the linear plant's step
  const auto* linear = dynamic_cast<const LinearPlant*>(&plant);
  const LinearPlant::Rk4Coefficients lin_k = linear ? linear->rk4_coefficients(h) : LinearPlant::Rk4Coefficients{};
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
      plant.time_terms_grid(t, 0.5 * h, static_cast<std::size_t>(2 * n + 1), grid.data());
      fill(&NoiseSources::shot, static_cast<uint64_t>(k), static_cast<std::size_t>(n), shot_b);
      j_first = static_cast<uint64_t>((k + cr - 1) / cr);  // first sample index in the block
      const long j_end = (k + n - 1) / cr + 1;
      const std::size_t nj = static_cast<std::size_t>(std::max(0L, j_end - static_cast<long>(j_first)));
      fill(&NoiseSources::meas, j_first, nj, meas_b);
      fill(&NoiseSources::volt, j_first, nj, volt_b);
    }
    const std::size_t g = static_cast<std::size_t>(2 * (k % kBlock));
    // The step's end point takes the left limit: a charging stair that starts at t + h does not
    // leak into this step (docs/physics.md, "Discretisation").
    const TimeTerms &tt0 = grid[g], &tt_half = grid[g + 1], tt1 = grid[g + 2].as_step_end();
    const bool sample = k_mod_cr == 0, record = k_mod_rr == 0;
    if (sample && stop && stop->load()) throw Interrupted();
    const T meas_noise = sample ? meas_b[j - j_first] : T{};
    const T volt_noise = sample ? volt_b[j - j_first] : T{};
    noise.charging_e_per_s = shot_b[static_cast<std::size_t>(k % kBlock)];
    if (sample) noise.bias_V = volt_noise;
    // Plants affine in V and u: one map for all loops this step.
    bool is_affine = true;
    if constexpr (lanes::is_lanes<T> && std::is_same_v<P, PhotoemissionPlant>) {
      is_affine = false;
    } else if constexpr (lanes::is_lanes<T>) {
      static_assert(std::is_same_v<P, LinearPlant>, "lanes run the linear and the photoemission plant");
      plant.affine_rk4(lin_k, tt0, tt_half, tt1, PlantNoise{}, affine1);  // P, G_u: the same for every noise
      affine.P = affine1.P;
      affine.G_u = affine1.G_u;
      affine.G_0 = plant.affine_G0(lin_k, tt0, tt_half, tt1, noise.charging_e_per_s, noise.bias_V);
    } else if constexpr (std::is_same_v<P, LinearPlant>) {
      plant.affine_rk4(lin_k, tt0, tt_half, tt1, noise, affine);
    } else {
      is_affine = plant.affine_rk4(tt0, tt_half, tt1, h, noise, affine);
    }
    const bool in_ref = block_idx >= 0 || t < ref_end;
    const long idx = block_idx >= 0 ? block_idx : in_ref ? static_cast<long>(std::floor(t / hold)) : 0;
    StepContextT<T> x;
    x.t = t;
    x.h = h;
    x.tt0 = &tt0;
    x.tt_half = &tt_half;
    x.tt1 = &tt1;
    x.sample = sample;
    x.record = record;
    x.hold = in_ref && idx < rs.n_holds ? idx : -1;
    if (x.hold >= 0) {
      x.step_from = rs.step_from[static_cast<std::size_t>(x.hold)];
      x.step_inv = rs.step_inv[static_cast<std::size_t>(x.hold)];
    }
    x.local_s = in_ref ? t - static_cast<double>(idx) * hold : 0.0;
    x.steady = in_ref && x.local_s >= 0.5 * hold;
    x.r = block_idx >= 0 ? block_r : in_ref ? c.reference.levels_mV[static_cast<std::size_t>(idx) % n_levels] : c.reference.levels_mV.back();
    x.measurement_noise_mV = meas_noise;
    x.noise = &noise;
    x.affine = is_affine ? &affine : nullptr;
    step_loops(loops, plant, c, x);
    if (++k_mod_cr == cr) {
      k_mod_cr = 0;
      ++j;
    }
    if (++k_mod_rr == rs.rr) k_mod_rr = 0;
  }
}

/// Four realisations at once on the AVX2 registers or on SSE2 pairs: the same operations lane by
/// lane either way (no FMA contraction: -mfma is not enabled), so the two differ in instructions,
/// not in results.
template <class P>
[[gnu::target("avx2"), gnu::flatten]] void run_lanes_avx2(const P& plant, const SimulationConfig& c, const RunShape& rs,
                                                          const std::vector<uint64_t>& seeds, std::vector<LoopT<lanes::vd>>& loops,
                                                          const std::atomic<bool>* stop) {
  run_steps<lanes::vd>(plant, c, rs, seeds, loops, stop, true);
}
template <class P>
[[gnu::flatten]] void run_lanes_sse2(const P& plant, const SimulationConfig& c, const RunShape& rs, const std::vector<uint64_t>& seeds,
                                     std::vector<LoopT<lanes::vd>>& loops, const std::atomic<bool>* stop) {
  run_steps<lanes::vd>(plant, c, rs, seeds, loops, stop);
}
bool cpu_has_avx2() { return __builtin_cpu_supports("avx2"); }

}  // namespace

SimulationResult simulate(const Plant& plant, const SimulationConfig& c, const std::vector<ControllerConfig>& controllers,
                          const std::atomic<bool>* stop) {
  const RunShape rs = run_shape(c, controllers);
  SimulationResult res = recorded_environment(plant, c, rs.N, rs.rr);
  std::vector<Loop> loops = make_loops<double>(controllers, c, rs.n_holds);
  const std::vector<uint64_t> seeds{c.seed};
  // The stepping loop with the plant's own type (direct, inlined calls) for the two plants of
  // the library, through the virtual interface for any other.
  if (const auto* pe = dynamic_cast<const PhotoemissionPlant*>(&plant)) run_steps<double>(*pe, c, rs, seeds, loops, stop);
  else if (const auto* linear = dynamic_cast<const LinearPlant*>(&plant)) run_steps<double>(*linear, c, rs, seeds, loops, stop);
  else run_steps<double>(plant, c, rs, seeds, loops, stop);
  finish_loops(loops, c, rs.N, rs.step_inv, res);
  return res;
}

const char* lanes_instruction_set(LaneInstructions which) {
  return which == LaneInstructions::automatic && cpu_has_avx2() ? "avx2" : "sse2";
}

std::vector<SimulationResult> simulate_lanes(const Plant& plant, const SimulationConfig& c, const std::vector<ControllerConfig>& controllers,
                                             const std::vector<uint64_t>& seeds, const std::atomic<bool>* stop, LaneInstructions which) {
  const RunShape rs = run_shape(c, controllers);
  const bool avx2 = which == LaneInstructions::automatic && cpu_has_avx2();
  std::vector<SimulationResult> out;
  out.reserve(seeds.size());
  const auto* linear = dynamic_cast<const LinearPlant*>(&plant);
  const auto* photoemission = dynamic_cast<const PhotoemissionPlant*>(&plant);
  auto one = [&](uint64_t seed) {
    SimulationConfig ci = c;
    ci.seed = seed;
    return simulate(plant, ci, controllers, stop);
  };
  if (!linear && !photoemission) {
    // A plant of the caller's own: one seed at a time.
    for (uint64_t s : seeds) out.push_back(one(s));
    return out;
  }
  const SimulationResult environment = recorded_environment(plant, c, rs.N, rs.rr);
  for (std::size_t g = 0; g < seeds.size(); g += lanes::kWidth) {
    // Four seeds a pass; a short last group repeats its last seed in the unused lanes.
    std::vector<uint64_t> group(lanes::kWidth);
    for (std::size_t i = 0; i < group.size(); ++i) group[i] = seeds[std::min(g + i, seeds.size() - 1)];
    std::vector<LoopT<lanes::vd>> loops = make_loops<lanes::vd>(controllers, c, rs.n_holds);
    if (linear) (avx2 ? run_lanes_avx2<LinearPlant> : run_lanes_sse2<LinearPlant>)(*linear, c, rs, group, loops, stop);
    else (avx2 ? run_lanes_avx2<PhotoemissionPlant> : run_lanes_sse2<PhotoemissionPlant>)(*photoemission, c, rs, group, loops, stop);
    for (std::size_t i = 0; i < group.size() && g + i < seeds.size(); ++i) {
      bool diverged = false;
      for (const auto& L : loops) diverged = diverged || L.diverged[i] != 0;
      if (diverged) {  // a loop that diverged stops there in a scalar run: run this seed alone
        out.push_back(one(group[i]));
        continue;
      }
      SimulationResult res = environment;
      std::vector<Loop> scalar;
      for (std::size_t q = 0; q < loops.size(); ++q) scalar.push_back(lane_loop(loops[q], controllers[q], c.control_period_s, static_cast<int>(i)));
      finish_loops(scalar, c, rs.N, rs.step_inv, res);
      out.push_back(std::move(res));
    }
  }
  return out;
}

}  // namespace photocharge::control
