#pragma once
// Number lists of the command line: "1,2,3" and MIN:STEP:MAX ranges (InputError naming the option).
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include "photocharge/common/error.hpp"

namespace photocharge::cli {

inline std::vector<double> parse_list(const std::string& text, const std::string& what) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    std::size_t used = 0;
    double v = 0;
    try {
      v = std::stod(item, &used);
    } catch (...) {
      used = 0;
    }
    if (used == 0 || item.find_first_not_of(" \t", used) != std::string::npos || !std::isfinite(v))
      throw InputError(what + ": '" + item + "' is not a number");
    out.push_back(v);
  }
  if (out.empty()) throw InputError(what + ": empty list");
  return out;
}

struct Range {
  double min, step, max;
};
inline Range parse_range(const std::string& text, const std::string& what = "--vtm") {
  std::string t = text;
  for (char& ch : t)
    if (ch == ':') ch = ',';
  const auto v = parse_list(t, what);
  if (v.size() != 3) throw InputError(what + ": expected MIN:STEP:MAX");
  if (!(v[1] > 0)) throw InputError(what + ": STEP must be positive");
  if (v[2] < v[0]) throw InputError(what + ": MAX must not be below MIN");
  if (std::abs(v[0]) > 1e4 || std::abs(v[2]) > 1e4) throw InputError(what + ": potentials must be within +-1e4 V");
  if ((v[2] - v[0]) / v[1] > 1e6) throw InputError(what + ": more than 1e6 points (the limit of one curve)");
  return {v[0], v[1], v[2]};
}


}  // namespace photocharge::cli
