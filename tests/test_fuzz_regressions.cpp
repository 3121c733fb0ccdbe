// Every input the fuzzers found a problem with (tests/fuzz/regressions/<reader>/) must now be
// answered with an InputError or a result, nothing else.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/scenario_io.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/study/study.hpp"
#include "fuzz/checkpoint_case.hpp"

using namespace photocharge;
namespace fs = std::filesystem;

namespace {
/// Replays every file of tests/fuzz/regressions/<reader>/ and returns how many it replayed; the
/// folder must exist (a missing folder is a failure, not a pass).
template <class F>
int each(const std::string& reader, F&& f) {
  const fs::path d = fs::path(PHOTOCHARGE_SOURCE_DIR) / "tests/fuzz/regressions" / reader;
  EXPECT_TRUE(fs::is_directory(d)) << d;
  if (!fs::is_directory(d)) return 0;
  int n = 0;
  for (const auto& e : fs::directory_iterator(d)) {
    SCOPED_TRACE(e.path().string());
    ++n;
    try {
      f(e.path().string());
    } catch (const InputError&) {
    }
  }
  return n;
}
}  // namespace

TEST(FuzzRegressions, ReadersAnswerWithInputErrors) {
  // assimp out of process, as in the binary: the hanging files are stopped by its timeout.
  set_mesh_import_helper(PHOTOCHARGE_BIN);
  std::map<std::string, int> replayed;
  replayed["plant_json"] = each("plant_json", [](const std::string& p) { (void)io::read_plant(p); });
  replayed["absorption_json"] = each("absorption_json", [](const std::string& p) { (void)io::read_absorption(p); });
  replayed["grs_toml"] = each("grs_toml", [](const std::string& p) { (void)io::read_grs_config(p); });
  replayed["emission_toml"] = each("emission_toml", [](const std::string& p) { io::validate_emission_config_file(p); });
  replayed["scenario_toml"] = each("scenario_toml", [](const std::string& p) {
    const io::Scenario s = io::read_scenario(p);
    if (s.simulation.duration_s / s.simulation.step_s <= 2e4) (void)control::simulate(*s.plant, s.simulation, s.controllers);
  });
  replayed["study_toml"] = each("study_toml", [](const std::string& p) { study::validate_study_file(p); });
  replayed["sensor_toml"] = each("sensor_toml", [](const std::string& p) { (void)io::read_sensor(p); });
  // assimp-gltf-hang.gltf makes assimp 5.2 loop: the child process is stopped after 5 s here.
  replayed["mesh"] = each("mesh", [](const std::string& p) { (void)import_mesh(p, 1e-3, 5.0); });
  const fuzz::CheckpointRig rig(fs::temp_directory_path() / ("photocharge-cp-rig-" + std::to_string(::getpid())));
  replayed["checkpoint"] = each("checkpoint", [&](const std::string& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    rig.replay(ss.str(), fs::temp_directory_path() / ("photocharge-cp-" + std::to_string(::getpid()) + ".json"));
  });
  for (const auto& [reader, n] : replayed) EXPECT_GT(n, 0) << reader << ": no regression inputs replayed";
}

TEST(FuzzRegressions, TamperedCheckpointsAreRefusedAndTheSeedIsAccepted) {
  const fuzz::CheckpointRig rig(fs::temp_directory_path() / ("photocharge-cp-rig2-" + std::to_string(::getpid())));
  const fs::path f = fs::temp_directory_path() / ("photocharge-cp2-" + std::to_string(::getpid()) + ".json");
  EXPECT_NO_THROW(rig.replay(rig.seed(), f));
  const fs::path d = fs::path(PHOTOCHARGE_SOURCE_DIR) / "tests/fuzz/regressions/checkpoint";
  int refused = 0;
  for (const auto& e : fs::directory_iterator(d)) {
    SCOPED_TRACE(e.path().string());
    std::ifstream in(e.path(), std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    EXPECT_THROW(rig.replay(ss.str(), f), InputError);
    ++refused;
  }
  EXPECT_GE(refused, 5);
}
