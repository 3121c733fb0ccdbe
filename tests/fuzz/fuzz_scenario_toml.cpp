// SCENARIO.toml reader; short scenarios are simulated too.
#include "fuzz_support.hpp"
#include "photocharge/io/scenario_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  const std::string path = fuzz::write("scenario.toml", data, size);
  fuzz::expect_input_errors_only([&] {
    const io::Scenario s = io::read_scenario(path);
    if (s.simulation.duration_s / s.simulation.step_s > 2e4) return;
    try {
      (void)control::simulate(*s.plant, s.simulation, s.controllers);
    } catch (const std::runtime_error& e) {
      if (std::string(e.what()).find("non-finite") == std::string::npos) throw;  // divergence is reported, not a bug
    }
  });
  return 0;
}
