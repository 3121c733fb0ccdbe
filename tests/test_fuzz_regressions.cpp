// Every input the fuzzers found a problem with (tests/fuzz/regressions/<reader>/) must now be
// answered with an InputError or a result, nothing else.
#include <gtest/gtest.h>

#include <filesystem>

#include "photocharge/apps/absorption_io.hpp"
#include "photocharge/apps/emission_io.hpp"
#include "photocharge/apps/scenario_io.hpp"
#include "photocharge/apps/sensor_io.hpp"
#include "photocharge/geometry/error.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "study.hpp"

using namespace photocharge;
namespace fs = std::filesystem;

namespace {
template <class F>
void each(const std::string& reader, F&& f) {
  const fs::path d = fs::path(PHOTOCHARGE_SOURCE_DIR) / "tests/fuzz/regressions" / reader;
  if (!fs::exists(d)) return;
  for (const auto& e : fs::directory_iterator(d)) {
    SCOPED_TRACE(e.path().string());
    try {
      f(e.path().string());
    } catch (const InputError&) {
    }
  }
}
}  // namespace

TEST(FuzzRegressions, ReadersAnswerWithInputErrors) {
  each("plant_json", [](const std::string& p) { (void)io::read_plant(p); });
  each("absorption_json", [](const std::string& p) { (void)io::read_absorption(p); });
  each("grs_toml", [](const std::string& p) { (void)io::read_grs_config(p); });
  each("scenario_toml", [](const std::string& p) {
    const io::Scenario s = io::read_scenario(p);
    if (s.simulation.duration_s / s.simulation.step_s <= 2e4) (void)control::simulate(*s.plant, s.simulation, s.controllers);
  });
  each("study_toml", [](const std::string& p) { cli::validate_study_file(p); });
  each("sensor_toml", [](const std::string& p) { (void)io::read_sensor(p); });
  // assimp-gltf-hang.gltf makes assimp 5.2 loop: the child process is stopped after 5 s here.
  each("mesh", [](const std::string& p) { (void)import_mesh(p, 1e-3, 5.0); });
}
