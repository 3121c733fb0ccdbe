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

#include "photocharge/study/operations.hpp"
#include "photocharge/study/runtime.hpp"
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
  EXPECT_THROW(study::check_capacitance_result(r, "s.toml"), std::runtime_error);
  r.C_T_F = 90 * units::pF;  // positive but within 3 sigma of 0
  EXPECT_THROW(study::check_capacitance_result(r, "s.toml"), std::runtime_error);
  try {
    study::check_capacitance_result(r, "s.toml");
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("s.toml: the walk on spheres did not resolve C_T"), std::string::npos) << e.what();
  }
  r.C_T_F = 35.7 * units::pF;
  r.C_T_stderr_F = 0.07 * units::pF;
  EXPECT_NO_THROW(study::check_capacitance_result(r, "s.toml"));
  EXPECT_EQ(study::capacitance_target_warning(r, 2e-3), "");                                  // 0.2 %: reached
  EXPECT_NE(study::capacitance_target_warning(r, 1e-3).find("was not reached"), std::string::npos);  // 0.1 %: missed
}

// The figures' python runs as a ChildProgram: lines reach its stdin, wait() ends the input and
// returns the exit status, sending to one that has ended is false (no SIGPIPE), and a program
// that was not waited for is killed by the destructor (with its process group) at once.
TEST(ChildProgram, TakesLinesEndsItsInputAndIsKilledIfNotWaitedFor) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("photocharge-child-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  {
    study::ChildProgram cat({"cat"}, (dir / "cat.log").string());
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
    study::ChildProgram gone({"sh", "-c", "exit 7"}, "");
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    bool sent = true;
    for (int i = 0; i < 50 && sent; ++i) sent = gone.send(std::string(4096, 'x'));  // its reader has gone
    EXPECT_FALSE(sent);
    EXPECT_EQ(gone.wait(), 7);
  }
  const auto t0 = std::chrono::steady_clock::now();
  { study::ChildProgram sleeper({"sleep", "100"}, ""); }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  study::ChildProgram missing({"/nonexistent/program"}, "");
  EXPECT_FALSE(missing.running());
  EXPECT_FALSE(missing.send("go"));
  EXPECT_EQ(missing.wait(), -1);
  fs::remove_all(dir);
}
