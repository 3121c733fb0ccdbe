// STUDY.toml reader (validation only).
#include "fuzz_support.hpp"
#include "photocharge/study/study.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  const std::string path = fuzz::write("study.toml", data, size);
  fuzz::expect_input_errors_only([&] { study::validate_study_file(path); });
  return 0;
}
