// The real binary: `photocharge map` — a known spot lands at its unfolded coordinates, the map
// integrates to the absorbed fraction, the rerun trace is checked against the table, the PLY
// names every face's surface.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>
#include <vector>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {

// A closed 20 mm black box (two triangles a face, so every spot is far below triangle size) and
// two narrow LEDs inside: `a` aimed at the -z wall, `b` at the +x wall.
const char* kBoxObj =
    "o box\nv -10 -10 -10\nv 10 -10 -10\nv 10 10 -10\nv -10 10 -10\nv -10 -10 10\nv 10 -10 10\nv 10 10 10\nv -10 10 10\n"
    "f 1 2 3\nf 1 3 4\nf 5 7 6\nf 5 8 7\nf 1 6 2\nf 1 5 6\nf 2 7 3\nf 2 6 7\nf 3 8 4\nf 3 7 8\nf 4 5 1\nf 4 8 5\n";
const char* kBoxSensor =
    "[mesh]\nfile = \"box.obj\"\nunit = \"mm\"\n\n"
    "[materials.black]\nreflection = \"constant\"\nreflectance = 0.0\nscattering = \"lambertian\"\n\n"
    "[[surfaces]]\nname = \"box\"\nbody = \"housing\"\nmaterial = \"black\"\n\n"
    "[[sources]]\nname = \"a\"\nposition_mm = [3.0, -4.0, 0.0]\ndirection = [0.3, 0.2, -1.0]\nprofile = \"cone\"\n"
    "half_angle_deg = 0.3\ncenter_nm = 250.0\nfwhm_nm = 0.0\n\n"
    "[[sources]]\nname = \"b\"\nposition_mm = [0.0, 0.0, 0.0]\ndirection = [1.0, 0.25, -0.5]\nprofile = \"cone\"\n"
    "half_angle_deg = 0.3\ncenter_nm = 250.0\nfwhm_nm = 0.0\n";

std::vector<std::vector<double>> read_npy(const std::string& bytes) {
  EXPECT_EQ(bytes.compare(0, 6, "\x93NUMPY"), 0);
  const std::size_t hl = static_cast<unsigned char>(bytes[8]) | (static_cast<std::size_t>(static_cast<unsigned char>(bytes[9])) << 8);
  const std::string header = bytes.substr(10, hl);
  EXPECT_NE(header.find("'descr': '<f8'"), std::string::npos) << header;
  const auto sp = header.find("'shape': (");
  const std::size_t rows = std::stoul(header.substr(sp + 10)), cols = std::stoul(header.substr(header.find(", ", sp) + 2));
  EXPECT_EQ((10 + hl) % 64, 0u);
  EXPECT_EQ(bytes.size(), 10 + hl + rows * cols * 8);
  std::vector<std::vector<double>> out(rows, std::vector<double>(cols));
  for (std::size_t r = 0; r < rows; ++r) std::memcpy(out[r].data(), bytes.data() + 10 + hl + r * cols * 8, cols * 8);
  return out;
}

}  // namespace

TEST(CliMap, AKnownSpotLandsAtItsUnfoldedCoordinatesAndTheMapIntegratesToTheAbsorbedFraction) {
  const auto dir = test::temp_dir("map");
  test::write_text(dir / "box.obj", kBoxObj);
  test::write_text(dir / "s.toml", kBoxSensor);
  auto r = test::run("trace s.toml --photons 20000 --seed 4 --out abs.json --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("map abs.json --sensor s.toml --out m --threads 1", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json meta = json::parse(test::read_text(dir / "m/map.json"));
  const json abs = json::parse(test::read_text(dir / "abs.json"));
  EXPECT_EQ(meta["layout"], "cube_net");
  const double h = meta["cell_mm"];
  EXPECT_EQ(h, 0.5);
  const auto density = read_npy(test::read_text(dir / "m/density.npy"));
  const auto err = read_npy(test::read_text(dir / "m/stderr.npy"));
  ASSERT_EQ(density.size(), 3u);  // a, b, total
  // Where each axis meets the walls, unfolded: a on the -z wall at (x, y) = (6, -2); b on the +x
  // wall at (u, v) = (x_max + z - z_min, y) = (10 + 5, 2.5).
  const double expect[2][2] = {{6.0, -2.0}, {15.0, 2.5}};
  const char* panel[2] = {"-z wall", "+x wall"};
  for (int s = 0; s < 2; ++s) {
    SCOPED_TRACE(s);
    const json& sp = meta["spots"][s];
    EXPECT_EQ(meta["panels"][sp["panel"].get<int>()]["name"], panel[s]);
    EXPECT_NEAR(sp["u_mm"].get<double>(), expect[s][0], 1e-9);  // the exact point on the wall's plane
    EXPECT_NEAR(sp["v_mm"].get<double>(), expect[s][1], 1e-9);
    // The brightest cell of the tallied map: its centre within 1 mm of the spot.
    std::size_t best = 0;
    for (std::size_t k = 0; k < density[s].size(); ++k)
      if (density[s][k] > density[s][best]) best = k;
    double cu = 0, cv = 0;
    for (const auto& p : meta["panels"]) {
      const std::size_t first = p["first_cell"], n = p["nu"].get<std::size_t>() * p["nv"].get<std::size_t>();
      if (best < first || best >= first + n) continue;
      const std::size_t iu = (best - first) / p["nv"].get<std::size_t>(), iv = (best - first) % p["nv"].get<std::size_t>();
      cu = p["u0_mm"].get<double>() + (iu + 0.5) * h;
      cv = p["v0_mm"].get<double>() + (iv + 0.5) * h;
    }
    EXPECT_LT(std::hypot(cu - expect[s][0], cv - expect[s][1]), 1.0) << cu << " " << cv;
    // The map's integral (density x cell area, in W per W emitted) is the absorbed fraction.
    double integral = 0;
    for (std::size_t k = 0; k < density[s].size(); ++k) {
      integral += density[s][k] * (h * 1e-3) * (h * 1e-3);
      ASSERT_GE(err[s][k], 0.0);
    }
    const json& src = abs["sources"][s];
    EXPECT_NEAR(integral, src["test_mass_absorbed"].get<double>() + src["housing_absorbed"].get<double>(), 1e-12);
    EXPECT_GT(integral, 0.999);  // black walls, closed box: everything is absorbed at the first hit
  }
  // The PLY: per-face colours and each face's surface name.
  const std::string ply = test::read_text(dir / "m/map.ply");
  EXPECT_NE(ply.find("property list uchar uchar surface_name"), std::string::npos);
  EXPECT_LT(ply.find("element face"), ply.find("property uchar red"));
  EXPECT_NE(ply.find("3 98 111 120"), std::string::npos);  // "box"
  // A table from another sensor: one line, exit 2, no map.
  test::write_text(dir / "s2.toml", std::string(kBoxSensor).replace(std::string(kBoxSensor).find("reflectance = 0.0"), 17, "reflectance = 0.5"));
  r = test::run("map abs.json --sensor s2.toml --out m2", dir);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("does not give its numbers"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "m2/map.json"));
  r = test::run("map abs.json --sensor s.toml --out m3 --cell-mm 2", dir);
  EXPECT_EQ(r.exit_code, 2);
  std::filesystem::remove_all(dir);
}

// A sensor that is not box-like (a plate tilted by 30 degrees): one panel per surface in its own
// plane; the spot and the integral hold there too.
TEST(CliMap, ANonBoxSensorGetsOnePanelPerSurface) {
  const auto dir = test::temp_dir("map-tilt");
  // The plate z = 10 + 0.577 x (30 degrees), 20 mm wide; the LED at the origin shines up.
  const double k = std::tan(30.0 * 3.14159265358979323846 / 180);
  char obj[512];
  std::snprintf(obj, sizeof obj, "o plate\nv -10 -10 %.9f\nv 10 -10 %.9f\nv 10 10 %.9f\nv -10 10 %.9f\nf 1 2 3\nf 1 3 4\n", 10 - 10 * k, 10 + 10 * k,
                10 + 10 * k, 10 - 10 * k);
  test::write_text(dir / "plate.obj", obj);
  test::write_text(dir / "s.toml",
                   "[mesh]\nfile = \"plate.obj\"\nunit = \"mm\"\n\n[materials.black]\nreflection = \"constant\"\nreflectance = 0.0\n\n"
                   "[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nmaterial = \"black\"\n\n"
                   "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\nprofile = \"cone\"\n"
                   "half_angle_deg = 0.3\ncenter_nm = 250.0\nfwhm_nm = 0.0\n");
  ASSERT_EQ(test::run("trace s.toml --photons 20000 --out abs.json --quiet", dir).exit_code, 0);
  const auto r = test::run("map abs.json --sensor s.toml --out m", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json meta = json::parse(test::read_text(dir / "m/map.json"));
  EXPECT_EQ(meta["layout"], "per_surface");
  ASSERT_EQ(meta["panels"].size(), 1u);
  // The axis meets the plate at (0, 0, 10): in the panel's plane, 10 mm from either x edge along
  // the slope, i.e. at u = 10 / cos 30 deg from the panel's low edge (the panel's u axis runs along x or y).
  const json& p = meta["panels"][0];
  const json& sp = meta["spots"][0];
  const double du = sp["u_mm"].get<double>() - p["u0_mm"].get<double>(), dv = sp["v_mm"].get<double>() - p["v0_mm"].get<double>();
  const double along_slope = 10 / std::cos(30.0 * 3.14159265358979323846 / 180);
  EXPECT_TRUE((std::abs(du - along_slope) < 0.51 && std::abs(dv - 10) < 0.51) || (std::abs(dv - along_slope) < 0.51 && std::abs(du - 10) < 0.51))
      << du << " " << dv;
  const auto density = read_npy(test::read_text(dir / "m/density.npy"));
  double integral = 0;
  for (double v : density[0]) integral += v * 0.5e-3 * 0.5e-3;
  const json abs = json::parse(test::read_text(dir / "abs.json"));
  EXPECT_NEAR(integral, abs["sources"][0]["housing_absorbed"].get<double>(), 1e-12);
  EXPECT_GT(integral, 0.999);
  std::filesystem::remove_all(dir);
}
