// The operations the command line and the Python module share (apps/src/commands.hpp), where a
// case cannot be produced through the binary on purpose.
#include <gtest/gtest.h>

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "photocharge/control/simulator.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/io/scenario_io.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/common/units.hpp"

using namespace photocharge;

// Reliability, third round: `capacitance` exited 0 with a negative C_T (-9.9 +- 40 pF) or an
// error as large as the value. A walk-on-spheres result its own error does not resolve is refused
// (the walk's statistics cannot be steered into that state from a valid mesh, so the check is
// exercised here on the result it receives).
TEST(Operations, AnUnresolvedCapacitanceIsRefusedAndAMissedTargetIsSaid) {
  electrostatics::CapacitanceResult r;
  r.walks = 1000;
  r.C_T_F = -9.9 * units::pF;
  r.C_T_stderr_F = 40 * units::pF;
  EXPECT_THROW(operations::check_capacitance_result(r, "s.toml"), std::runtime_error);
  r.C_T_F = 90 * units::pF;  // positive but within 3 sigma of 0
  EXPECT_THROW(operations::check_capacitance_result(r, "s.toml"), std::runtime_error);
  try {
    operations::check_capacitance_result(r, "s.toml");
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("s.toml: the walk on spheres did not resolve C_T"), std::string::npos) << e.what();
  }
  r.C_T_F = 35.7 * units::pF;
  r.C_T_stderr_F = 0.07 * units::pF;
  EXPECT_NO_THROW(operations::check_capacitance_result(r, "s.toml"));
  EXPECT_EQ(operations::capacitance_target_warning(r, 2e-3), "");                                  // 0.2 %: reached
  EXPECT_NE(operations::capacitance_target_warning(r, 1e-3).find("was not reached"), std::string::npos);  // 0.1 %: missed
}

// The figures' python runs as a ChildProgram: lines reach its stdin, wait() ends the input and
// returns the exit status, sending to one that has ended is false (no SIGPIPE), and a program
// that was not waited for is killed by the destructor (with its process group) at once.
TEST(ChildProgram, TakesLinesEndsItsInputAndIsKilledIfNotWaitedFor) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("photocharge-child-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  {
    services::ChildProgram cat({"cat"}, (dir / "cat.log").string());
    ASSERT_TRUE(cat.running());
    EXPECT_TRUE(cat.send("go"));
    EXPECT_TRUE(cat.send("second line"));
    EXPECT_EQ(cat.wait(), 0);  // cat ends when its input does
    EXPECT_FALSE(cat.running());
    std::ifstream in(dir / "cat.log");
    std::stringstream text;
    text << in.rdbuf();
    EXPECT_EQ(text.str(), "go\nsecond line\n");
  }
  {
    services::ChildProgram gone({"sh", "-c", "exit 7"}, "");
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    bool sent = true;
    for (int i = 0; i < 50 && sent; ++i) sent = gone.send(std::string(4096, 'x'));  // its reader has gone
    EXPECT_FALSE(sent);
    EXPECT_EQ(gone.wait(), 7);
  }
  const auto t0 = std::chrono::steady_clock::now();
  { services::ChildProgram sleeper({"sleep", "100"}, ""); }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  services::ChildProgram missing({"/nonexistent/program"}, "");
  EXPECT_FALSE(missing.running());
  EXPECT_FALSE(missing.send("go"));
  EXPECT_EQ(missing.wait(), -1);
  fs::remove_all(dir);
}

// A scenario pass shares one photoemission model and its mode tables between the scenarios that
// name the same plant files (io::PlantCache): each scenario's run must be the one its file gives
// read alone, under its own environment, bit for bit; a bad plant file gives each scenario that
// names it its own error.
TEST(Operations, ScenariosSharingPlantFilesRunAsIfReadAlone) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("photocharge-plantcache-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string ex = std::string(PHOTOCHARGE_SOURCE_DIR) + "/examples/";
  auto scenario = [&](const std::string& name, const std::string& environment, const std::string& absorption) {
    std::ofstream(dir / (name + ".toml"))
        << "[simulation]\nduration_s = 30.0\nstep_s = 0.001\ncontrol_period_s = 0.001\nrecord_period_s = 0.5\nseed = 3\n"
        << "[reference]\nlevels_mV = [-2.0, 1.0]\nhold_s = 10.0\nrepeat = 2\n"
        << "[plant]\nmodel = \"photoemission\"\nabsorption = \"" << absorption << "\"\nemission = \"" << ex
        << "emission-paper.toml\"\ncapacitance = \"" << ex << "default-sensor/capacitance.json\"\nmax_power_nW = 250.0\nbias_V = 1.0\n"
        << "[environment]\n" << environment << "\n"
        << "[measurement]\ncharge_noise_fC_rtHz = 1.0\nvoltage_noise_uV_rtHz = 30.0\n"
        << "[[controllers]]\nname = \"pid\"\ntype = \"pid\"\nkp_per_s = 5.0\nki_per_s2 = 1.0\n";
  };
  const std::string abs = ex + "default-sensor/absorption.json";
  scenario("quiet", "charging_e_per_s = [20.0]\nstair_s = 100.0", abs);
  scenario("stairs", "charging_e_per_s = [20.0, 3200.0, 80000.0]\nstair_s = 10.0\ncharging_slope_e_per_s_per_V = -35.0\nshot_noise_e_per_s_rtHz = 20.0", abs);
  io::PlantCache cache;
  for (const char* name : {"quiet", "stairs", "quiet"}) {
    SCOPED_TRACE(name);
    const std::string path = (dir / (std::string(name) + ".toml")).string();
    const io::Scenario alone = io::read_scenario(path), shared = io::read_scenario(path, true, &cache);
    EXPECT_EQ(shared.warnings, alone.warnings);
    const control::SimulationResult a = control::simulate(*alone.plant, alone.simulation, alone.controllers);
    const control::SimulationResult b = control::simulate(*shared.plant, shared.simulation, shared.controllers);
    ASSERT_EQ(a.series.size(), 1u);
    ASSERT_EQ(b.series.size(), 1u);
    EXPECT_EQ(a.series[0].vtm_mV, b.series[0].vtm_mV);
    EXPECT_EQ(a.series[0].u_mV_per_s, b.series[0].u_mV_per_s);
    EXPECT_EQ(a.charging_e_per_s, b.charging_e_per_s);
  }
  // The two environments do differ (the cache must not hand one scenario the other's).
  const io::Scenario q = io::read_scenario((dir / "quiet.toml").string(), true, &cache);
  const io::Scenario s = io::read_scenario((dir / "stairs.toml").string(), true, &cache);
  EXPECT_NE(control::simulate(*q.plant, q.simulation, q.controllers).series[0].vtm_mV,
            control::simulate(*s.plant, s.simulation, s.controllers).series[0].vtm_mV);

  std::ofstream(dir / "bad.json") << "{\"format\": 1, \"surfaces\": [";
  scenario("bad1", "charging_e_per_s = [20.0]\nstair_s = 100.0", (dir / "bad.json").string());
  scenario("bad2", "charging_e_per_s = [20.0]\nstair_s = 100.0", (dir / "bad.json").string());
  auto error_of = [](const std::string& path, io::PlantCache* c) -> std::string {
    try {
      (void)io::read_scenario(path, true, c);
    } catch (const InputError& e) {
      return e.what();
    }
    return "";
  };
  for (const char* name : {"bad1", "bad2"}) {
    const std::string path = (dir / (std::string(name) + ".toml")).string();
    const std::string alone = error_of(path, nullptr);
    EXPECT_FALSE(alone.empty()) << name << " read without an error";
    EXPECT_EQ(error_of(path, &cache), alone);
  }
  fs::remove_all(dir);
}
