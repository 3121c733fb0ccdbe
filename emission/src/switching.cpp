#include "photocharge/emission/switching.hpp"

#include <stdexcept>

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

}  // namespace photocharge::emission
