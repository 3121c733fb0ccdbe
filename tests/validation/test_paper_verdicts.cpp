// The source paper's verdicts (section "Results and Discussion", the 0.1 mV requirement) as
// regression tests, on the paper's own scenarios at full length (9000 s at 1 ms):
//  - normal condition: every controller inside 0.1 mV;
//  - parameter variation: SMC leaves 0.1 mV, DOSMC stays inside it;
//  - variation and disturbance: SMC leaves it, DOSMC stays inside it;
//  - with the paper's noise, the paper's DOSMC observer gains leave it, lower (tuned) gains stay
//    closer to the reference.
// These are the paper's statements, not this program's earlier numbers.
#include <gtest/gtest.h>

#include <map>

#include "photocharge/io/scenario_io.hpp"
#include "record.hpp"

using namespace photocharge;

namespace {
std::map<std::string, double> steady_max(const std::string& name) {
  const io::Scenario s = io::read_scenario(std::string(PHOTOCHARGE_SOURCE_DIR) + "/examples/paper/" + name + ".toml");
  EXPECT_EQ(s.simulation.duration_s, 9000.0) << name;  // full length
  const control::SimulationResult r = control::simulate(*s.plant, s.simulation, s.controllers);
  std::map<std::string, double> out;
  for (const auto& m : r.metrics) {
    EXPECT_FALSE(m.diverged()) << name << " " << m.name;
    out[m.name] = m.steady_error_max_mV;
  }
  return out;
}
constexpr double kRequirement_mV = 0.1;
constexpr const char* kInside = "the paper (Results and Discussion): inside the 0.1 mV requirement";
constexpr const char* kLeaves = "the paper (Results and Discussion): leaves the 0.1 mV requirement";
}  // namespace

TEST(PaperVerdicts, NormalConditionEveryControllerInside) {
  for (const auto& [c, e] : steady_max("normal"))
    VALIDATE_AT_MOST("normal condition, " + c + ": steady error max (mV)", e, kRequirement_mV, kInside);
}

TEST(PaperVerdicts, VariationSmcLeavesDosmcStays) {
  const auto e = steady_max("variation");
  VALIDATE_AT_LEAST("parameter variation, smc: steady error max (mV)", e.at("smc"), kRequirement_mV, kLeaves);
  VALIDATE_AT_MOST("parameter variation, dosmc: steady error max (mV)", e.at("dosmc"), kRequirement_mV, kInside);
}

TEST(PaperVerdicts, DisturbanceSmcLeavesDosmcStays) {
  const auto e = steady_max("disturbance");
  VALIDATE_AT_LEAST("variation and disturbance, smc: steady error max (mV)", e.at("smc"), kRequirement_mV, kLeaves);
  VALIDATE_AT_MOST("variation and disturbance, dosmc: steady error max (mV)", e.at("dosmc"), kRequirement_mV, kInside);
}

TEST(PaperVerdicts, UnderNoiseThePaperObserverGainsLeaveAndLowerGainsStayCloser) {
  for (const char* name : {"normal-noisy", "variation-noisy"}) {
    SCOPED_TRACE(name);
    const auto e = steady_max(name);
    VALIDATE_AT_LEAST(std::string(name) + ", dosmc with the paper's observer gains: steady error max (mV)", e.at("dosmc"), kRequirement_mV, kLeaves);
    VALIDATE_AT_MOST(std::string(name) + ", dosmc with lower gains (mV)", e.at("dosmc_tuned"), e.at("dosmc"),
                     "the paper: lower observer gains stay closer to the reference (below the paper's gains)");
  }
}
