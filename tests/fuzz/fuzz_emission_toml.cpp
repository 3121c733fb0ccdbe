// EMISSION.toml reader against a fixed absorption table, then the model and a few evaluations.
#include "fuzz_support.hpp"
#include "photocharge/io/emission_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  static const AbsorptionTable table = [] {
    AbsorptionTable t;
    t.wavelength_bins_nm = {248, 250, 252};
    t.surfaces = {{"tm", Body::test_mass, Electrode::ground, 0.0127}, {"zb", Body::housing, Electrode::bias_pos, 2e-4},
                  {"inj", Body::housing, Electrode::injection, 3e-4}};
    t.pairs = {{"zb", 2e-4, 2e-4, 3.5e-3}, {"inj", 3e-4, 3e-4, 2.9e-3}};
    SourceAbsorption s;
    s.name = "led";
    s.center_nm = 250;
    s.fwhm_nm = 2;
    for (const char* p : {"zb", "inj"}) s.pairs.push_back({p, 0.1, 0.05, 0, 0, {0.025, 0.05, 0.025}, {0.0125, 0.025, 0.0125}});
    t.sources = {s};
    return t;
  }();
  const std::string path = fuzz::write("emission.toml", data, size);
  fuzz::expect_input_errors_only([&] {
    const emission::EmissionConfig c = io::read_emission_config(path, table);
    if (c.injection_amplitude_V > 1e3) return;  // the phase-average table grows with the amplitude
    const emission::PhotoemissionModel m(table, c);
    for (double v : {-1.0, 0.0, 0.5}) (void)m.rate_e_per_s(0, 1e-8, c.bias_V, v);
    (void)emission::summarize_actuator(m, c, 0.0);
  });
  return 0;
}
