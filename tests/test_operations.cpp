// The operations the command line and the Python module share (apps/src/commands.hpp), where a
// case cannot be produced through the binary on purpose.
#include <gtest/gtest.h>

#include <stdexcept>

#include "photocharge/study/operations.hpp"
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
