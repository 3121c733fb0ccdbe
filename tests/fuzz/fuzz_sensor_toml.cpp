// SENSOR.toml reader (with a fixed small mesh beside it) and the mesh checks and pairing.
#include "fuzz_support.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/geometry/analysis.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  static const bool once = [] {
    fuzz::write_text("scene.obj",
                     "o tm\nv -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n"
                     "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"
                     "o plate\nv -3 -3 3\nv 3 -3 3\nv 3 3 3\nv -3 3 3\nf 9 11 10\nf 9 12 11\n");
    return true;
  }();
  (void)once;
  const std::string path = fuzz::write("sensor.toml", data, size);
  fuzz::expect_input_errors_only([&] {
    io::LoadedSensor s = io::read_sensor(path);
    (void)check_mesh(s.model, true);
    (void)compute_pairs(s.model);
  });
  return 0;
}
