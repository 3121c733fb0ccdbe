// ABSORPTION.json reader, then the emission model on what it read.
#include "fuzz_support.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/emission/model.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  const std::string path = fuzz::write("absorption.json", data, size);
  fuzz::expect_input_errors_only([&] {
    const AbsorptionTable t = io::read_absorption(path);
    emission::EmissionConfig c;
    for (const auto& s : t.sources) c.source_power_W[s.name] = 1e-8;
    const emission::PhotoemissionModel m(t, c);
    for (int s = 0; s < m.source_count(); ++s) (void)m.rate_e_per_s(s, 1e-8, 1.0, 0.1);
  });
  return 0;
}
