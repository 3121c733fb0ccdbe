// The field plant's discretisation error against an independent reference: the default sensor's
// photoelectron rates through the P1 field at the default mesh size, with the error photocharge
// states from the field's two resolutions (h and 2h), against the same electrons through the P2
// field on the same mesh (a different, more accurate solution of the same problem): their distance
// at every mode and V_TM is within the stated discretisation error plus 3 combined standard errors.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;
namespace fs = std::filesystem;

TEST(CliDiscretisation, TheP1FieldsStatedMeshErrorCoversItsDistanceFromTheP2Field) {
  const auto dir = test::temp_dir("discretisation");
  auto r = test::run("geometry --out sensor", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("trace sensor/sensor.toml --out abs.json --photons 40000 --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* order : {"1", "2"}) {
    r = test::run(std::string("field sensor/sensor.toml --order ") + order + " --out f" + order, dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    r = test::run(std::string("electrons abs.json --field f") + order + ".json --config " PHOTOCHARGE_SOURCE_DIR
                      "/examples/emission-paper.toml --electrons 20000 --seed 3 --vtm -1:0.5:1 --trajectories 0 --out e" + order,
                  dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  const auto p1 = test::lines(test::read_text(dir / "e1" / "rates.csv")), p2 = test::lines(test::read_text(dir / "e2" / "rates.csv"));
  ASSERT_EQ(p1.size(), p2.size());
  ASSERT_EQ(p1.size(), 1u + 4 * 5);
  int beyond_mc = 0;
  for (std::size_t i = 1; i < p1.size(); ++i) {
    const auto a = test::split(p1[i], ','), b = test::split(p2[i], ',');
    ASSERT_EQ(a.size(), 8u) << p1[i];
    ASSERT_EQ(a[0] + a[3], b[0] + b[3]);
    const double d = std::abs(std::stod(a[4]) - std::stod(b[4])), mc = std::hypot(std::stod(a[5]), std::stod(b[5])), mesh = std::stod(a[7]);
    EXPECT_GT(mesh, 0) << p1[i];
    EXPECT_LE(d, mesh + 3 * mc) << p1[i] << " | P2: " << p2[i];
    beyond_mc += d > 3 * mc;
  }
  // The comparison is of the discretisation: the two fields differ beyond the Monte Carlo errors somewhere.
  EXPECT_GE(beyond_mc, 1);
  fs::remove_all(dir);
}
