#pragma once
// libFuzzer helpers: every reader takes a path, so each input is written to a private temporary
// folder first. An InputError is the expected answer to bad input; anything else escapes and is
// reported by the fuzzer (as are crashes, hangs and sanitizer findings).
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "photocharge/common/error.hpp"
#include "photocharge/geometry/mesh_io.hpp"

namespace photocharge::fuzz {

inline const std::filesystem::path& dir() {
  static const std::filesystem::path d = [] {
    set_mesh_import_helper(PHOTOCHARGE_BIN);  // meshes read as the binary reads them
    auto p = std::filesystem::temp_directory_path() / ("photocharge-fuzz-" + std::to_string(::getpid()));
    std::filesystem::create_directories(p);
    return p;
  }();
  return d;
}

inline std::string write(const std::string& name, const uint8_t* data, size_t size) {
  const auto p = dir() / name;
  std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return p.string();
}

inline void write_text(const std::string& name, const std::string& text) { std::ofstream(dir() / name) << text; }

template <class F>
void expect_input_errors_only(F&& f) {
  try {
    f();
  } catch (const InputError&) {
  }
}

}  // namespace photocharge::fuzz
