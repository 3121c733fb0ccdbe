#pragma once
// A table worked by hand in several tests: one pair whose housing side is a bias_pos electrode,
// monochromatic 250 nm, two LEDs: a (TM 0.3, housing 0.1 of its power) and b (TM 0.05,
// housing 0.4).
#include "photocharge/geometry/absorption_table.hpp"

namespace photocharge::test {

inline AbsorptionTable one_pair_two_leds() {
  AbsorptionTable t;
  t.wavelength_bins_nm = {250};
  t.surfaces = {{"tm", Body::test_mass, Electrode::ground, 1e-2}, {"el", Body::housing, Electrode::bias_pos, 1e-3}};
  t.pairs = {{"el", 1e-3, 1e-3, 3e-3}};
  auto source = [&](const std::string& name, double f_tm, double f_h) {
    SourceAbsorption s;
    s.name = name;
    s.center_nm = 250;
    s.photons = 1000;
    PairAbsorption pa;
    pa.housing = "el";
    pa.tm_spectrum = {f_tm};
    pa.housing_spectrum = {f_h};
    pa.tm_absorbed = f_tm;
    pa.housing_absorbed = f_h;
    s.pairs = {pa};
    return s;
  };
  t.sources = {source("a", 0.3, 0.1), source("b", 0.05, 0.4)};
  return t;
}

}  // namespace photocharge::test
