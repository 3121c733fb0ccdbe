// GRS.toml reader and the generator (bounded: coarse meshes only).
#include "fuzz_support.hpp"
#include "photocharge/io/sensor_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  const std::string path = fuzz::write("grs.toml", data, size);
  fuzz::expect_input_errors_only([&] { (void)io::read_grs_config(path); });
  return 0;
}
