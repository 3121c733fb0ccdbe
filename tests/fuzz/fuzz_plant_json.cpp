// PLANT.json reader.
#include "fuzz_support.hpp"
#include "photocharge/io/emission_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  const std::string path = fuzz::write("plant.json", data, size);
  fuzz::expect_input_errors_only([&] { (void)io::read_plant(path); });
  return 0;
}
