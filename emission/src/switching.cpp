#include "photocharge/emission/switching.hpp"

#include <cmath>
#include <stdexcept>

#include "photocharge/common/units.hpp"
#include "photocharge/emission/roots_impl.hpp"

namespace photocharge::emission {

SwitchingModes choose_switching_modes(const PhotoemissionModel& model, const std::vector<double>& power_W, double bias_V, double vtm_V) {
  if (power_W.size() != static_cast<std::size_t>(model.source_count()))
    throw std::invalid_argument("choose_switching_modes: one power per source");
  SwitchingModes m;
  for (int s = 0; s < model.source_count(); ++s) {
    if (power_W[static_cast<std::size_t>(s)] < 0) continue;
    for (double b : {bias_V, -bias_V}) {
      const double d = model.dvdt_V_per_s(s, power_W[static_cast<std::size_t>(s)], b, vtm_V);
      if (d > 0 && (m.charging.source < 0 || d > m.charging.dvdt_V_per_s)) m.charging = {s, b, d};
      if (d < 0 && (m.discharging.source < 0 || d < m.discharging.dvdt_V_per_s)) m.discharging = {s, b, d};
    }
  }
  return m;
}

ActuatorSummary summarize_actuator(const PhotoemissionModel& model, const EmissionConfig& c, double v0) {
  ActuatorSummary p;
  p.coupling = model.coupling();
  p.capacitance_pF = model.capacitance_F() / units::pF;
  p.operating_point_V = v0;
  for (int s = 0; s < model.source_count(); ++s) {
    const std::string& name = model.source_name(s);
    auto it = c.source_power_W.find(name);
    if (it == c.source_power_W.end()) continue;
    const double P = it->second;
    for (double bias : {c.bias_V, -c.bias_V}) {
      ActuatorMode m;
      m.source = name;
      m.bias_V = bias;
      m.power_nW = P / units::nW;
      m.lin = model.linearize(s, P, bias, v0);
      m.rate_e_per_s_per_nW = m.power_nW > 0 ? m.lin.rate_e_per_s / m.power_nW : model.rate_e_per_s(s, units::nW, bias, v0);
      // The stable equilibrium nearest the operating point within +-20 V.
      const auto roots = find_roots([&](double v) { return model.rate_e_per_s(s, P, bias, v); },
                                              [&](double v) { return model.rate_slope_vtm(s, P, bias, v); }, -20.0, 0.01, 20.0);
      for (const auto& r : roots)
        if (r.stable && (!m.equilibrium_V || std::abs(r.v_V - v0) < std::abs(*m.equilibrium_V - v0))) m.equilibrium_V = r.v_V;
      p.modes.push_back(m);
    }
  }
  // The switching principle at the configured powers and the operating point (emission/switching.hpp).
  std::vector<double> powers(static_cast<std::size_t>(model.source_count()), -1.0);
  for (int s = 0; s < model.source_count(); ++s)
    if (auto it = c.source_power_W.find(model.source_name(s)); it != c.source_power_W.end()) powers[static_cast<std::size_t>(s)] = it->second;
  const SwitchingModes sw = choose_switching_modes(model, powers, c.bias_V, v0);
  for (std::size_t i = 0; i < p.modes.size(); ++i) {
    auto same_source = [&](const ModeChoice& mc) {
      return mc.source >= 0 && model.source_name(mc.source) == p.modes[i].source && mc.bias_V == p.modes[i].bias_V;
    };
    if (same_source(sw.charging)) p.positive_mode = static_cast<int>(i);
    if (same_source(sw.discharging)) p.negative_mode = static_cast<int>(i);
  }
  double kp = 0;
  int n = 0;
  for (int i : {p.positive_mode, p.negative_mode}) {
    if (i < 0) continue;
    kp += -p.modes[i].lin.A_TM_per_s;
    ++n;
  }
  p.k_p_per_s = n ? kp / n : 0.0;
  if (p.positive_mode >= 0) p.rho_pos_mV_per_s = p.modes[p.positive_mode].lin.dvdt_V_per_s / units::mV;
  if (p.negative_mode >= 0) p.rho_neg_mV_per_s = -p.modes[p.negative_mode].lin.dvdt_V_per_s / units::mV;
  return p;
}

}  // namespace photocharge::emission
