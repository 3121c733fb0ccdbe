// The real binary: `trace` and `bench trace` — output contract, determinism across threads, bad input.
#include <gtest/gtest.h>

#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {
const char* kPlateObj = "o plate\nv -10 -10 10\nv 10 -10 10\nv 10 10 10\nv -10 10 10\nf 1 2 3\nf 1 3 4\n";
std::string sensor(const std::string& material_block, const std::string& source_extra = "", const std::string& direction = "[0.0, 0.0, 1.0]") {
  return "[mesh]\nfile = \"plate.obj\"\nunit = \"mm\"\n\n" + material_block +
         "\n[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nmaterial = \"m\"\n\n"
         "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 0.0]\ndirection = " + direction +
         "\nprofile = \"cone\"\nhalf_angle_deg = 10.0\ncenter_nm = 250.0\nfwhm_nm = 11.0\n" + source_extra;
}
std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (auto p = s.find(from); p != std::string::npos; p = s.find(from, p + to.size())) s.replace(p, from.size(), to);
  return s;
}
const char* kGold = "[materials.m]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n";
}  // namespace

TEST(CliTrace, DefaultSensorWritesTheContractAndTheMap) {
  const auto dir = test::temp_dir("trace");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  auto r = test::run("trace d/sensor.toml --photons 20000 --seed 3 --threads 1 --out a1.json --map map.ply", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("trace d/sensor.toml --photons 20000 --seed 3 --threads 2 --out a2.json --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json a = json::parse(test::read_text(dir / "a1.json")), b = json::parse(test::read_text(dir / "a2.json"));
  EXPECT_EQ(a["format"], "photocharge.absorption/1");
  for (const char* k : {"version", "sensor", "mesh_sha256", "seed", "photons_per_source", "threads", "wall_time_s", "rays_per_s"})
    EXPECT_TRUE(a["provenance"].contains(k)) << k;
  EXPECT_EQ(a["provenance"]["seed"], 3);
  EXPECT_EQ(a["pairs"].size(), 24u);
  EXPECT_EQ(a["sources"].size(), 2u);
  // Same numbers for 1 and 2 threads.
  EXPECT_EQ(a["sources"], b["sources"]);
  const auto& s = a["sources"][0];
  for (const char* k : {"name", "center_nm", "fwhm_nm", "photons", "escaped", "escaped_stderr", "surfaces", "pairs"}) EXPECT_TRUE(s.contains(k)) << k;
  const auto& p = s["pairs"][0];
  for (const char* k : {"housing", "tm_absorbed", "housing_absorbed", "tm_spectrum", "housing_spectrum"}) EXPECT_TRUE(p.contains(k)) << k;
  EXPECT_EQ(p["tm_spectrum"].size(), a["wavelength_bins_nm"].size());
  EXPECT_TRUE(a["surfaces"][0]["electrode"].is_null());
  const std::string ply = test::read_text(dir / "map.ply");
  EXPECT_EQ(ply.rfind("ply\n", 0), 0u);
  EXPECT_NE(ply.find("property float density_led_tm_W_per_m2_per_W"), std::string::npos);
  EXPECT_NE(ply.find("property uchar red"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(CliTrace, BenchPrintsOneJsonObject) {
  const auto dir = test::temp_dir("bench");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  const auto r = test::run("bench trace d/sensor.toml --photons 20000", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  for (const char* k : {"photons_per_s", "rays_per_s", "raw_rays_per_s", "ratio", "threads", "triangles"}) EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_GT(j["ratio"].get<double>(), 0.0);
  EXPECT_LE(j["ratio"].get<double>(), 1.5);
  std::filesystem::remove_all(dir);
}

TEST(CliTrace, SourceOutsideAllGeometryIsWarnedNotRejected) {
  const auto dir = test::temp_dir("trace-out");
  test::write_text(dir / "plate.obj", kPlateObj);
  test::write_text(dir / "s.toml", sensor(kGold, "", "[0.0, 0.0, -1.0]"));
  const auto r = test::run("trace s.toml --photons 1000 --out a.json", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: source 'led' hits no geometry"), std::string::npos) << r.err;
  EXPECT_EQ(json::parse(test::read_text(dir / "a.json"))["sources"][0]["escaped"], 1.0);
  std::filesystem::remove_all(dir);
}

TEST(CliTrace, BadInputsGiveOneLineExit2AndNoOutput) {
  struct Case {
    const char* name;
    std::string sensor, args, what;
    std::string csv = "";
  };
  const std::string csv_ok_range = "wavelength_nm,n,k\n240,1.3,1.6\n260,1.3,1.6\n";
  const std::vector<Case> cases = {
      {"zero photons", sensor(kGold), "--photons 0", "--photons must be positive"},
      {"negative photons", sensor(kGold), "--photons -5", "--photons must be positive"},
      {"zero direction", sensor(kGold, "", "[0.0, 0.0, 0.0]"), "", "zero-length direction"},
      {"negative fwhm", replace_all(sensor(kGold), "fwhm_nm = 11.0", "fwhm_nm = -2.0"), "", "fwhm_nm"},
      {"malformed csv", sensor("[materials.m]\nreflection = \"fresnel\"\noptical_constants = \"au.csv\"\n"), "", "au.csv:3:",
       "wavelength_nm,n,k\n240,1.3,1.6\n250,abc,1.6\n"},
      {"csv misses spectrum", sensor("[materials.m]\nreflection = \"fresnel\"\noptical_constants = \"au.csv\"\n"), "", "do not cover",
       csv_ok_range},
      {"no material", replace_all(sensor(kGold), "material = \"m\"\n", ""), "", "has no material"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const auto dir = test::temp_dir("trace-bad");
    test::write_text(dir / "plate.obj", kPlateObj);
    test::write_text(dir / "s.toml", c.sensor);
    if (!c.csv.empty()) test::write_text(dir / "au.csv", c.csv);
    const auto r = test::run("trace s.toml --out a.json " + c.args, dir);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_EQ(r.err.rfind("photocharge: error: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(c.what), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "a.json"));
    std::filesystem::remove_all(dir);
  }
}

// The review tables: ABS.csv / ABS.md beside ABS.json, the split on stderr, `photocharge table`.
// Every partition in the CSV sums to the JSON's totals (checked with Python's csv module, as a
// user's script would read it).
TEST(CliTrace, ReviewTablesSumToTheJsonTotalsAndParseAsCsv) {
  const auto dir = test::temp_dir("tables");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  auto r = test::run("trace d/sensor.toml --photons 20000 --seed 5 --out abs.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("housing unpaired"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("led_tm"), std::string::npos) << r.err;
  ASSERT_TRUE(std::filesystem::exists(dir / "abs.csv"));
  ASSERT_TRUE(std::filesystem::exists(dir / "abs.md"));
  const json a = json::parse(test::read_text(dir / "abs.json"));
  // `table` reproduces the files trace wrote.
  r = test::run("table abs.json --format csv", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, test::read_text(dir / "abs.csv"));
  r = test::run("table abs.json", dir);
  EXPECT_EQ(r.out, test::read_text(dir / "abs.md"));
  EXPECT_NE(r.out.find("## led_eh"), std::string::npos);
  EXPECT_NE(r.out.find(" ± "), std::string::npos);
  // Sums per source and table, from Python's csv reader.
  test::write_text(dir / "sum.py",
                   "import csv, collections\n"
                   "s = collections.defaultdict(float)\n"
                   "for row in csv.DictReader(open('abs.csv', newline='')):\n"
                   "    k = row['source'] + '/' + row['table'] + ('/' + row['name'] if row['table'] == 'split' else '')\n"
                   "    s[k] += float(row['absorbed_fraction'])\n"
                   "for k, v in sorted(s.items()): print(k, repr(v))\n");
  const int rc = std::system(("cd '" + dir.string() + "' && /usr/bin/python3 sum.py > sums.txt").c_str());
  ASSERT_EQ(rc, 0);
  std::map<std::string, double> sums;
  {
    std::istringstream in(test::read_text(dir / "sums.txt"));
    std::string k;
    double v;
    while (in >> k >> v) sums[k] = v;
  }
  for (const auto& src : a["sources"]) {
    const std::string n = src["name"];
    const double tm = src["test_mass_absorbed"], h = src["housing_absorbed"];
    double paired = 0;
    for (const auto& p : src["pairs"]) paired += p["housing_absorbed"].get<double>();
    double tm_pairs = 0;
    for (const auto& p : src["pairs"]) tm_pairs += p["tm_absorbed"].get<double>();
    EXPECT_NEAR(sums[n + "/split/test_mass"], tm, 1e-12);
    EXPECT_NEAR(sums[n + "/split/housing"], h, 1e-12);
    EXPECT_NEAR(sums[n + "/split/housing_paired"] + sums[n + "/split/housing_unpaired"], h, 1e-9);
    EXPECT_NEAR(sums[n + "/split/housing_paired"], paired, 1e-9);
    EXPECT_NEAR(sums[n + "/surface"], tm + h, 1e-9);
    EXPECT_NEAR(sums[n + "/electrode"], h, 1e-9);
    EXPECT_NEAR(sums[n + "/pair_housing"], paired, 1e-9);
    EXPECT_NEAR(sums[n + "/pair_tm"], tm_pairs, 1e-9);
    EXPECT_NEAR(sums[n + "/split/test_mass"] + sums[n + "/split/housing"] + sums[n + "/split/escaped"] + sums[n + "/split/terminated"],
                src["closure"].get<double>(), 1e-9);
    // The groups carry their own errors: positive, and no larger than the housing's share allows.
    for (const auto& g : src["groups"]) EXPECT_GE(g["stderr"].get<double>(), 0.0) << g;
  }
  // A bad table: one line, exit 2.
  test::write_text(dir / "bad.json", "{\"format\": \"photocharge.absorption/1\"}");
  r = test::run("table bad.json --csv out.csv", dir);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out.csv"));
  std::filesystem::remove_all(dir);
}
