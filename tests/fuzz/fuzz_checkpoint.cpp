// Trace-checkpoint reader and validation (trace --resume), then the resumed trace.
#include "checkpoint_case.hpp"
#include "fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  static const fuzz::CheckpointRig rig(fuzz::dir() / "rig");
  fuzz::expect_input_errors_only([&] { rig.replay(std::string(reinterpret_cast<const char*>(data), size), fuzz::dir() / "cp.json"); });
  return 0;
}
