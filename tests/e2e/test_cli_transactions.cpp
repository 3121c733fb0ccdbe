// Reliability, third round, through the real binary: closed cavities trace at any photon count
// (the sum of the fractions is 1 to rounding), every command's outputs are one transaction (an
// interruption at any moment leaves the previous set or the new complete set), and the inputs
// that describe no physical sensor are refused. Each test names the defect it pins.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Dense>
#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <thread>

#include "capacitance_meshes.hpp"
#include "support.hpp"

using namespace photocharge;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// An icosphere of radius r (mm) as an OBJ part `wall`, outward winding; faces whose centre is
/// within the cone cos(theta) > port_cos around +z are left out (a port).
void write_sphere(const fs::path& obj, double r_mm, int levels, double port_cos, double* port_area_fraction = nullptr,
                  double* port_solid_angle_fraction = nullptr) {
  const auto [v, f] = test::unit_icosphere(levels);
  std::ofstream o(obj);
  o.precision(17);
  o << "o wall\n";
  for (const auto& p : v) o << "v " << r_mm * p.x() << " " << r_mm * p.y() << " " << r_mm * p.z() << "\n";
  double a_all = 0, a_wall = 0, omega_wall = 0;
  for (const auto& t : f) {
    const Eigen::Vector3d a = v[t[0]], b = v[t[1]], c = v[t[2]];
    const double area = 0.5 * (b - a).cross(c - a).norm();
    a_all += area;
    if (((a + b + c) / 3.0).normalized().z() > port_cos) continue;
    a_wall += area;
    // solid angle seen from the centre (Van Oosterom and Strackee)
    const double num = a.dot(b.cross(c));
    const double den = 1 + a.dot(b) + b.dot(c) + c.dot(a);
    omega_wall += std::abs(2 * std::atan2(num, den));
    o << "f " << t[0] + 1 << " " << t[1] + 1 << " " << t[2] + 1 << "\n";
  }
  if (port_area_fraction) *port_area_fraction = 1 - a_wall / a_all;
  if (port_solid_angle_fraction) *port_solid_angle_fraction = 1 - omega_wall / (4 * kPi);
}

std::string cavity_toml(const std::string& mesh, const std::string& unit, const std::string& material, double source_mm = 0) {
  return "[mesh]\nfile = \"" + mesh + "\"\nunit = \"" + unit + "\"\n" + material +
         "[[surfaces]]\nname = \"wall\"\nbody = \"housing\"\nmaterial = \"m\"\n"
         "[[sources]]\nname = \"led\"\nposition_mm = [" + std::to_string(source_mm) + ", 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\n"
         "profile = \"isotropic\"\ncenter_nm = 254.0\nfwhm_nm = 0.0\n";
}

const char* kGold = "[materials.m]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\nscattering = \"lambertian\"\n";
const char* kGrey09 = "[materials.m]\nreflection = \"constant\"\nreflectance = 0.9\nscattering = \"lambertian\"\n";

/// absorbed + escaped + terminated of the first source, and the largest single fraction.
std::pair<double, double> closure(const fs::path& abs) {
  const json j = json::parse(test::read_text(abs));
  const json& s = j["sources"][0];
  double sum = s["escaped"].get<double>() + s.value("terminated", 0.0), largest = 0;
  for (const auto& e : s["surfaces"]) {
    sum += e["absorbed"].get<double>();
    largest = std::max(largest, e["absorbed"].get<double>());
  }
  return {sum, largest};
}

/// Starts the binary in `dir` with `args`, sends SIGINT after `delay_s`, returns the exit code.
int interrupted_run(const std::string& args, const fs::path& dir, double delay_s) {
  const std::string script = "'" PHOTOCHARGE_BIN "' " + args + " >/dev/null 2>err.txt & pid=$!; sleep " + std::to_string(delay_s) +
                             "; kill -INT $pid 2>/dev/null; wait $pid; echo $? > status.txt";
  test::write_text(dir / "go.sh", script);
  (void)std::system(("cd '" + dir.string() + "' && sh go.sh").c_str());
  return std::stoi(test::read_text(dir / "status.txt"));
}

/// Every regular file under `dir` (relative name -> bytes), hidden files included.
std::map<std::string, std::string> snapshot(const fs::path& dir) {
  std::map<std::string, std::string> m;
  if (!fs::exists(dir)) return m;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) m[fs::relative(e.path(), dir).string()] = test::read_text(e.path());
  return m;
}

double seconds_of(const std::string& args, const fs::path& dir) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = test::run(args, dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Interrupts `args_new` at `n` moments spread over its run time (and past it): after each, the
/// outputs named in `files` (under dir) are all the previous set's bytes or all replaced, and no
/// temporary of the set is left anywhere in dir.
void expect_all_or_nothing(const std::string& args_new, const fs::path& dir, const std::vector<std::string>& files, int n) {
  std::map<std::string, std::string> old;
  for (const auto& f : files) {
    ASSERT_TRUE(fs::exists(dir / f)) << f;
    old[f] = test::read_text(dir / f);
  }
  const fs::path ref = dir / "ref";
  fs::create_directories(ref);
  const double t = seconds_of(args_new, dir);  // the new set, uninterrupted (then put back)
  for (const auto& f : files) test::write_text(dir / f, old[f]);
  int replaced = 0, kept = 0;
  for (int k = 0; k < n; ++k) {
    const double delay = 0.02 + 1.1 * t * k / (n - 1);
    SCOPED_TRACE("signal after " + std::to_string(delay) + " s of " + std::to_string(t) + " s");
    (void)interrupted_run(args_new, dir, delay);
    int same = 0, differ = 0;
    for (const auto& f : files) {
      ASSERT_TRUE(fs::exists(dir / f)) << f << " is gone";
      (test::read_text(dir / f) == old[f] ? same : differ)++;
    }
    EXPECT_TRUE(same == 0 || differ == 0) << same << " files kept, " << differ << " replaced: a mixed set";
    for (const auto& [name, bytes] : snapshot(dir)) {
      EXPECT_EQ(name.find(".tmp"), std::string::npos) << name;
      EXPECT_EQ(name.find(".scratch"), std::string::npos) << name;
      EXPECT_EQ(name.find(".bak"), std::string::npos) << name;
    }
    if (differ) {
      ++replaced;
      for (const auto& f : files) test::write_text(dir / f, old[f]);  // the next round starts from the old set again
    } else {
      ++kept;
    }
  }
  EXPECT_GT(kept, 0);  // the early signals stopped it before the commit
}

}  // namespace

TEST(CliTransactions, ClosedCavitiesTraceAtAnyPhotonCountWithFractionsSummingToOne) {
  // Regression: a closed reflecting sphere refused its own table at some photon counts
  // ("surfaces[0].absorbed: must be a fraction in [0, 1]"): Russian roulette let a photon
  // deposit more than its power. Each photon now carries exactly its power.
  const auto dir = test::temp_dir("closed");
  write_sphere(dir / "sphere.obj", 50, 3, 2.0);
  for (const auto& [name, material] : {std::pair{"gold", kGold}, std::pair{"grey", kGrey09}}) {
    test::write_text(dir / (std::string(name) + ".toml"), cavity_toml("sphere.obj", "mm", material));
    for (long long photons : {1LL, 7LL, 100LL, 4096LL, 5000LL, 12345LL}) {
      SCOPED_TRACE(std::string(name) + " " + std::to_string(photons));
      const auto r = test::run("trace " + std::string(name) + ".toml --photons " + std::to_string(photons) + " --out a.json --quiet", dir);
      ASSERT_EQ(r.exit_code, 0) << r.err;
      const auto [sum, largest] = closure(dir / "a.json");
      EXPECT_NEAR(sum, 1.0, 1e-12);
      EXPECT_LE(largest, 1.0);
    }
  }
  // A 1 km closed box (unit m): the same.
  std::ofstream box(dir / "box.obj");
  box << "o wall\n";
  for (int i = 0; i < 8; ++i) box << "v " << (i & 1 ? 500 : -500) << " " << (i & 2 ? 500 : -500) << " " << (i & 4 ? 500 : -500) << "\n";
  for (const char* f : {"1 3 4 2", "5 6 8 7", "1 2 6 5", "3 7 8 4", "1 5 7 3", "2 4 8 6"}) box << "f " << f << "\n";
  box.close();
  test::write_text(dir / "box.toml", cavity_toml("box.obj", "m", kGold, 100));
  for (long long photons : {1LL, 4096LL, 20000LL}) {
    const auto r = test::run("trace box.toml --photons " + std::to_string(photons) + " --out b.json --quiet", dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NEAR(closure(dir / "b.json").first, 1.0, 1e-12);
  }
  fs::remove_all(dir);
}

TEST(CliTransactions, IntegratingSphereThroughTheCliMatchesTheClosedForm) {
  // A grey Lambertian sphere (rho = 0.8) with a 25 deg port, an isotropic source at its centre:
  // after the first wall hit every reflection lands uniformly over the sphere's area, so the wall
  // absorbs (1 - f0)(1 - rho) / (1 - rho (1 - f)), f the port's area fraction and f0 its solid
  // angle fraction from the centre (both of this tessellation, computed here).
  const auto dir = test::temp_dir("integrating");
  double f = 0, f0 = 0;
  write_sphere(dir / "sphere.obj", 50, 5, std::cos(25 * kPi / 180), &f, &f0);
  const double rho = 0.8;
  test::write_text(dir / "s.toml", cavity_toml("sphere.obj", "mm", "[materials.m]\nreflection = \"constant\"\nreflectance = 0.8\nscattering = \"lambertian\"\n"));
  const auto r = test::run("trace s.toml --photons 400000 --out a.json --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(test::read_text(dir / "a.json"));
  const json& s = j["sources"][0];
  const double wall = s["surfaces"][0]["absorbed"].get<double>(), err = s["surfaces"][0]["stderr"].get<double>();
  const double expected = (1 - f0) * (1 - rho) / (1 - rho * (1 - f));
  EXPECT_NEAR(wall, expected, 4 * err);
  EXPECT_NEAR(closure(dir / "a.json").first, 1.0, 1e-12);  // exact per photon, roulette or not
  fs::remove_all(dir);
}

TEST(CliTransactions, AnInterruptedTraceLeavesThePreviousSetOrTheNewOne) {
  // Defect: trace wrote .ply, .csv, .md and .json one by one: an interruption or a failed write
  // left a mix (a seed-2 table beside a seed-1 JSON).
  const auto dir = test::temp_dir("tx-trace");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace d/sensor.toml --photons 200000 --seed 1 --out a.json --map a.ply --quiet", dir).exit_code, 0);
  expect_all_or_nothing("trace d/sensor.toml --photons 200000 --seed 2 --out a.json --map a.ply --quiet", dir,
                        {"a.json", "a.csv", "a.md", "a.ply"}, 10);
  fs::remove_all(dir);
}

TEST(CliTransactions, AnInterruptedEmissionOrMapLeavesThePreviousSetOrTheNewOne) {
  // Defect: emission wrote curves.csv, equilibria.json, phase_scan.csv and its figure one by one
  // (new curves beside old equilibria; a 0-byte .phase_scan.png.tmp.png left); map likewise.
  const auto dir = test::temp_dir("tx-emission");
  const std::string abs = PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/absorption.json";
  const std::string cfg = PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml";
  ASSERT_EQ(test::run("emission '" + abs + "' --config '" + cfg + "' --bias 1 --out e --phase-scan 0.5 --phase-step-deg 30", dir).exit_code, 0);
  std::vector<std::string> files = {"e/curves.csv", "e/equilibria.json", "e/phase_scan.csv"};
  if (fs::exists(dir / "e/phase_scan.png")) files.push_back("e/phase_scan.png");
  expect_all_or_nothing("emission '" + abs + "' --config '" + cfg + "' --bias 2 --out e --phase-scan 0.4 --phase-step-deg 30", dir, files, 8);

  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace d/sensor.toml --photons 20000 --seed 1 --out t1.json --quiet", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace d/sensor.toml --photons 20000 --seed 2 --out t2.json --quiet", dir).exit_code, 0);
  ASSERT_EQ(test::run("map t1.json --sensor d/sensor.toml --out m --cell-mm 1", dir).exit_code, 0);
  expect_all_or_nothing("map t2.json --sensor d/sensor.toml --out m --cell-mm 1", dir, {"m/map.json", "m/density.npy", "m/stderr.npy", "m/map.ply"}, 8);
  fs::remove_all(dir);
}

TEST(CliTransactions, AFailedCommandLeavesNoEmptyFolder) {
  // Defect: failed or interrupted emission and map left an empty output folder behind.
  const auto dir = test::temp_dir("tx-empty");
  const std::string abs = PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/absorption.json";
  test::write_text(dir / "bad.toml", "[photoemission]\npeak_fraction = 0.2\n[electrodes]\nbias_V = 1.0\n[sources.nope]\npower_nW = 1.0\n");
  const auto r = test::run("emission '" + abs + "' --config bad.toml --out new/deeper", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_FALSE(fs::exists(dir / "new"));
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  const double t = seconds_of("emission '" + abs + "' --config '" PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml' --bias 1 --out e1 --phase-scan 0.5", dir);
  fs::remove_all(dir / "e1");
  EXPECT_EQ(interrupted_run("emission '" + abs + "' --config '" PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml' --bias 1 --out e2 --phase-scan 0.5", dir,
                            std::max(0.05, 0.3 * t)),
            1);
  EXPECT_FALSE(fs::exists(dir / "e2"));
  fs::remove_all(dir);
}

TEST(CliTransactions, TwoMapRunsIntoOneFolderNeverMixTheirFiles) {
  // Defect: two map runs into one folder collided on fixed temporary figure names; both exited 0
  // and the folder mixed the runs.
  const auto dir = test::temp_dir("tx-two-maps");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace d/sensor.toml --photons 20000 --seed 1 --out t1.json --quiet", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace d/sensor.toml --photons 20000 --seed 2 --out t2.json --quiet", dir).exit_code, 0);
  ASSERT_EQ(test::run("map t1.json --sensor d/sensor.toml --out r1 --cell-mm 1", dir).exit_code, 0);
  ASSERT_EQ(test::run("map t2.json --sensor d/sensor.toml --out r2 --cell-mm 1", dir).exit_code, 0);
  const std::string go = "'" PHOTOCHARGE_BIN "' map t1.json --sensor d/sensor.toml --out m --cell-mm 1 2>e1.txt & a=$!; '" PHOTOCHARGE_BIN
                         "' map t2.json --sensor d/sensor.toml --out m --cell-mm 1 2>e2.txt & b=$!; wait $a; echo $? > s1.txt; wait $b; echo $? > s2.txt";
  test::write_text(dir / "two.sh", go);
  (void)std::system(("cd '" + dir.string() + "' && sh two.sh").c_str());
  EXPECT_EQ(test::read_text(dir / "s1.txt"), "0\n") << test::read_text(dir / "e1.txt");
  EXPECT_EQ(test::read_text(dir / "s2.txt"), "0\n") << test::read_text(dir / "e2.txt");
  int from1 = 0, from2 = 0;
  for (const char* f : {"density.npy", "stderr.npy", "map.ply"}) {
    const std::string got = test::read_text(dir / "m" / f);
    from1 += got == test::read_text(dir / "r1" / f);
    from2 += got == test::read_text(dir / "r2" / f);
  }
  EXPECT_TRUE(from1 == 3 || from2 == 3) << from1 << " files from the first run, " << from2 << " from the second";
  for (const auto& [name, bytes] : snapshot(dir / "m")) EXPECT_EQ(name.find(".pc"), std::string::npos) << name;
  fs::remove_all(dir);
}

TEST(CliTransactions, AStaleStagingFolderOfAKilledRunIsRemoved) {
  // Defect: a SIGKILLed run left .DIR.pc<pid>.staging for ever.
  const auto dir = test::temp_dir("tx-stale");
  // A pid that is certainly gone: a child that has exited and been reaped.
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  ::waitpid(child, nullptr, 0);
  const fs::path stale = dir / (".res.pc" + std::to_string(child) + ".staging");
  const fs::path live = dir / (".res.pc" + std::to_string(::getpid()) + ".staging");
  fs::create_directories(stale / "scenarios");
  fs::create_directories(live);
  test::write_text(dir / "s.toml", "[trace]\nphotons = 20000\n[sweeps]\n");
  (void)test::run("run --out res --threads 1 s.toml", dir);  // its result does not matter: the cleanup comes first
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_TRUE(fs::exists(live));  // a live process's folder is kept
  fs::remove_all(dir);
}

namespace {
/// One line, `photocharge: error: `, the code, and `what` in it.
void expect_refused(const test::RunResult& r, int code, const std::string& what) {
  EXPECT_EQ(r.exit_code, code) << r.err;
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_EQ(r.err.rfind("photocharge: error: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find(what), std::string::npos) << "expected '" << what << "' in: " << r.err;
}

const std::string kAbs = PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/absorption.json";
const std::string kPaper = PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml";
const char* kStudyBase =
    "[trace]\nphotons = 20000\nseed = 2\n"
    "[emission]\nbias_V = [-1.0, 1.0]\nvtm_min_V = -1.0\nvtm_step_V = 0.05\nvtm_max_V = 1.0\n"
    "[scenarios]\nduration_s = 40.0\nhold_s = 10.0\n"
    // One staging folder holds every stage, the field's too; without them the runs take a third.
    "[field]\ntransport = \"planar\"\n";
}  // namespace

TEST(CliTransactions, OutputFoldersAreCheckedBeforeTheWork) {
  // Defect: a missing output folder was found only after the trace (16.5 s of work); `run --out ''`
  // wrote to ./photocharge-results.
  const auto dir = test::temp_dir("tx-folders");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  const auto t0 = std::chrono::steady_clock::now();
  expect_refused(test::run("trace d/sensor.toml --photons 100000000 --out missing/a.json", dir), 2, "does not exist");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 30.0);  // 1e8 photons were not traced
  EXPECT_FALSE(fs::exists(dir / "missing"));
  test::write_text(dir / "afile", "x");
  expect_refused(test::run("trace d/sensor.toml --photons 1000 --out afile/a.json", dir), 2, "is not a folder");
  expect_refused(test::run("capacitance d/sensor.toml --out missing/c.json", dir), 2, "does not exist");
  expect_refused(test::run("emission '" + kAbs + "' --config '" + kPaper + "' --out afile/sub", dir), 2, "is not a folder");
  expect_refused(test::run("run --out ''", dir), 2, "the results folder is empty");
  EXPECT_FALSE(fs::exists(dir / "photocharge-results"));
  fs::remove_all(dir);
}

TEST(CliTransactions, LowDefectsAreRefused) {
  const auto dir = test::temp_dir("tx-low");
  const std::string em = "emission '" + kAbs + "' --out e ";
  // --phase-scan 0 scanned nothing; --phase-step-deg without --phase-scan was ignored.
  expect_refused(test::run(em + "--config '" + kPaper + "' --phase-scan 0", dir), 2, "--phase-scan: the duty must be in (0, 1)");
  expect_refused(test::run(em + "--config '" + kPaper + "' --phase-step-deg 20", dir), 2, "give --phase-scan DUTY too");
  // A pulse without phase_deg was taken as 0 deg.
  std::string paper = test::read_text(kPaper);
  test::write_text(dir / "pulse.toml", paper + "\n[sources.led_tm.pulse]\nduty = 0.5\n");
  expect_refused(test::run(em + "--config pulse.toml", dir), 2, "missing required key 'phase_deg'");
  test::write_text(dir / "pulse_ok.toml", paper + "\n[sources.led_tm.pulse]\nduty = 0.5\nphase_deg = 90.0\n");
  EXPECT_EQ(test::run(em + "--config pulse_ok.toml", dir).exit_code, 0);
  // yield_table was ignored silently with yield_model = "fowler".
  test::write_text(dir / "y.csv", "wavelength_nm,relative_yield\n200,2.0\n300,0.5\n");
  std::string fowler = paper;
  fowler.replace(fowler.find("spectral = true"), 15, "spectral = true\nyield_model = \"fowler\"\nyield_table = \"y.csv\"");
  test::write_text(dir / "fowler.toml", fowler);
  expect_refused(test::run(em + "--config fowler.toml", dir), 2, "is used only with yield_model = \"table\"");
  // STUDY.toml [emission] bias_V escaped the 1000-bias limit.
  std::string biases = "[emission]\nbias_V = [";
  for (int i = 0; i < 2000; ++i) biases += (i ? ", " : "") + std::to_string(i % 9 - 4) + ".0";
  test::write_text(dir / "biases.toml", biases + "]\n");
  expect_refused(test::run("run biases.toml --out r1", dir), 2, "2000 biases; at most 1000");
  // [[sweep]] duration_s = 1e12 ran the whole study and exited 0 with every point failed.
  test::write_text(dir / "long.toml", std::string(kStudyBase) + "[sweeps]\nduration_s = 1e12\n"
                                                                "[[sweep]]\nparameter = \"emission.electrodes.bias_V\"\nvalues = [0.5, 1.5]\n");
  expect_refused(test::run("run long.toml --out r2", dir), 2, "cannot run for");
  // [systematics] port_position_mm = 100 was refused only after the trace.
  test::write_text(dir / "ports.toml", std::string(kStudyBase) + "[systematics]\nport_position_mm = 100.0\n");
  const auto t0 = std::chrono::steady_clock::now();
  expect_refused(test::run("run ports.toml --out r3", dir), 2, "port_position_mm");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 60.0);
  for (const char* r : {"r1", "r2", "r3"}) EXPECT_FALSE(fs::exists(dir / r)) << r;
  fs::remove_all(dir);
}

TEST(CliTransactions, PhysicallyImpossibleInputsAreRefused) {
  const auto dir = test::temp_dir("tx-physics");
  const std::string paper = test::read_text(kPaper);
  // Yield tables were unbounded (effective yield >> 1, rho+ = 1.2e9 mV/s).
  test::write_text(dir / "y.csv", "wavelength_nm,relative_yield\n200,1.0\n300,1.0e6\n");
  std::string table = paper;
  table.replace(table.find("spectral = true"), 15, "spectral = true\nyield_model = \"table\"\nyield_table = \"y.csv\"\nyield_reference_nm = 200.0");
  test::write_text(dir / "table.toml", table);
  expect_refused(test::run("emission '" + kAbs + "' --config table.toml --out e", dir), 2, "at most 1 is physical");
  test::write_text(dir / "y_ok.csv", "wavelength_nm,relative_yield\n200,1.0\n300,1.0\n");
  std::string ok = table;
  ok.replace(ok.find("y.csv"), 5, "y_ok.csv");
  test::write_text(dir / "table_ok.toml", ok);
  EXPECT_EQ(test::run("emission '" + kAbs + "' --config table_ok.toml --out e", dir).exit_code, 0);
  // A pair gap of 1e-300 m (1e299 pF in PLANT.json); a pair with no TM area.
  json a = json::parse(test::read_text(kAbs));
  json tiny = a;
  tiny["pairs"][0]["gap_m"] = 1e-300;
  test::write_text(dir / "gap.json", tiny.dump());
  expect_refused(test::run("linearize gap.json --config '" + kPaper + "' --out p.json", dir), 2, "pairs[0].gap_m: must be in [1e-6, 1000] m");
  json no_area = a;
  no_area["pairs"][0]["tm_area_m2"] = 0.0;
  test::write_text(dir / "area.json", no_area.dump());
  expect_refused(test::run("linearize area.json --config '" + kPaper + "' --out p.json", dir), 2, "area.json");  // the table is named, not the config
  EXPECT_FALSE(fs::exists(dir / "p.json"));
  // CAP.json couplings were not checked: negative ones, or a sum 85 x C_T.
  const json cap = json::parse(test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/capacitance.json"));
  json neg = cap;
  neg["surfaces"][0]["C_pF"] = -5.0;
  test::write_text(dir / "neg.json", neg.dump());
  expect_refused(test::run("linearize '" + kAbs + "' --config '" + kPaper + "' --capacitance neg.json --out p.json", dir), 2,
                 "negative beyond 3 standard errors");
  json big = cap;
  for (auto& s : big["surfaces"]) s["C_pF"] = 85.0 * cap["C_T_pF"].get<double>() / static_cast<double>(cap["surfaces"].size());
  test::write_text(dir / "big.json", big.dump());
  expect_refused(test::run("linearize '" + kAbs + "' --config '" + kPaper + "' --capacitance big.json --out p.json", dir), 2,
                 "more than C_T");
  fs::remove_all(dir);
}

TEST(CliTransactions, PinnedCapacitanceNeverRescalesTheCouplings) {
  // Defect: with a pinned C_T and capacitive coupling the couplings were divided by the pinned
  // value (they summed to 1.043 for 34.2 pF against 35.73 pF). They are C_k / C_T of the field
  // solution whatever C_T is pinned: the plant's kappas are the same pinned or not.
  const auto dir = test::temp_dir("tx-pinned");
  std::string paper = test::read_text(kPaper);
  paper.replace(paper.find("tm_coupling = \"none\""), 20, "tm_coupling = \"capacitive\"");
  test::write_text(dir / "pinned.toml", paper);
  std::string free = paper;
  free.erase(free.find("tm_capacitance_pF"), free.find('\n', free.find("tm_capacitance_pF")) - free.find("tm_capacitance_pF") + 1);
  test::write_text(dir / "free.toml", free);
  const std::string cap = PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/capacitance.json";
  for (const char* c : {"pinned", "free"})
    ASSERT_EQ(test::run("linearize '" + kAbs + "' --config " + c + ".toml --capacitance '" + cap + "' --out " + c + ".json", dir).exit_code, 0);
  const json p = json::parse(test::read_text(dir / "pinned.json")), f = json::parse(test::read_text(dir / "free.json"));
  EXPECT_EQ(p["capacitance_pF"], 34.2);
  EXPECT_NE(f["capacitance_pF"], 34.2);
  for (const char* k : {"kappa_injection", "offset_V_per_bias_V", "ac_amplitude_V"})
    EXPECT_EQ(p["tm_coupling"][k], f["tm_coupling"][k]) << k;
  const json cj = json::parse(test::read_text(cap));
  double sum = 0, inj = 0;
  for (const auto& e : cj["surfaces"]) {
    sum += std::max(0.0, e["C_pF"].get<double>());
    if (e["electrode"] == "injection") inj += std::max(0.0, e["C_pF"].get<double>());
  }
  const double base = std::max(sum, cj["C_T_pF"].get<double>());
  EXPECT_NEAR(p["tm_coupling"]["kappa_injection"].get<double>(), inj / base, 1e-12);
  fs::remove_all(dir);
}

TEST(CliTransactions, CapacitanceThatMissesItsTargetSaysSoAndAFlatTestMassIsRefused) {
  // Defect: capacitance exited 0 with an error as large as the value and never said the target was
  // missed; a zero-volume TM ran ~30 min at the default walk cap.
  const auto dir = test::temp_dir("tx-cap");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  auto r = test::run("capacitance d/sensor.toml --target-stderr 1e-4 --max-walks 2000 --out c.json --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: the target relative stderr 0.0001"), std::string::npos) << r.err;
  EXPECT_EQ(json::parse(test::read_text(dir / "c.json"))["method"]["target_reached"], false);
  r = test::run("capacitance d/sensor.toml --target-stderr 0.05 --out c2.json --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("was not reached"), std::string::npos) << r.err;
  EXPECT_EQ(json::parse(test::read_text(dir / "c2.json"))["method"]["target_reached"], true);
  // A closed tetrahedron whose four corners lie in one plane, inside a closed box.
  std::ofstream o(dir / "flat.obj");
  o << "o tm\nv -5 -5 0\nv 5 -5 0\nv 0 5 0\nv 0 0 0\nf 1 2 3\nf 1 4 2\nf 2 4 3\nf 3 4 1\no wall\n";
  for (int i = 0; i < 8; ++i) o << "v " << (i & 1 ? 20 : -20) << " " << (i & 2 ? 20 : -20) << " " << (i & 4 ? 20 : -20) << "\n";
  for (const char* f : {"5 6 8 7", "9 11 12 10", "5 9 10 6", "7 8 12 11", "5 7 11 9", "6 10 12 8"}) o << "f " << f << "\n";
  o.close();
  test::write_text(dir / "flat.toml",
                   "[mesh]\nfile = \"flat.obj\"\nunit = \"mm\"\n[materials.gold]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n"
                   "[[surfaces]]\nname = \"tm\"\nbody = \"test_mass\"\nmaterial = \"gold\"\n"
                   "[[surfaces]]\nname = \"wall\"\nbody = \"housing\"\nmaterial = \"gold\"\n");
  const auto t0 = std::chrono::steady_clock::now();
  r = test::run("capacitance flat.toml --out f.json --quiet", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("the test mass encloses no volume"), std::string::npos) << r.err;
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 60.0);
  EXPECT_FALSE(fs::exists(dir / "f.json"));
  fs::remove_all(dir);
}

TEST(CliTransactions, TamperedTablesAndCheckpointsAreRefused) {
  const auto dir = test::temp_dir("tx-tamper");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace d/sensor.toml --photons 20000 --out t.json --quiet", dir).exit_code, 0);
  const json t = json::parse(test::read_text(dir / "t.json"));
  // map reran a table that claims 1e15 photons (trace's own limit is 1e12) for hours.
  json huge = t;
  huge["provenance"]["photons_requested"] = 1000000000000000LL;
  test::write_text(dir / "huge.json", huge.dump());
  expect_refused(test::run("map huge.json --sensor d/sensor.toml --out m1", dir), 2, "more than 1e12 photons");
  // ... and accepted a TM fraction edited by 1e-6.
  json edited = t;
  edited["sources"][0]["test_mass_absorbed"] = t["sources"][0]["test_mass_absorbed"].get<double>() + 1e-6;
  test::write_text(dir / "edited.json", edited.dump());
  expect_refused(test::run("map edited.json --sensor d/sensor.toml --out m2", dir), 2, "does not give its numbers");
  EXPECT_EQ(test::run("map t.json --sensor d/sensor.toml --out m3 --cell-mm 1", dir).exit_code, 0);
  // A checkpoint's triangle tallies were accepted (a resumed --map with densities of -4.5e8).
  const std::string args = "trace d/sensor.toml --photons 3000000 --seed 5 --quiet --map m.ply";
  const std::string script = "'" PHOTOCHARGE_BIN "' " + args +
                             " --out part.json --checkpoint cp.json --checkpoint-interval 0 2>/dev/null & pid=$!; "
                             "n=0; while [ ! -f cp.json ] && [ $n -lt 1200 ]; do sleep 0.1; n=$((n+1)); done; sleep 0.3; kill -INT $pid; wait $pid";
  test::write_text(dir / "cp.sh", script);
  (void)std::system(("cd '" + dir.string() + "' && sh cp.sh").c_str());
  ASSERT_TRUE(fs::exists(dir / "cp.json"));
  json cp = json::parse(test::read_text(dir / "cp.json"));
  // The triangle tallies sit in the state object (whatever its nesting): set one to 1e30.
  std::function<bool(json&)> poison = [&](json& j) {
    if (j.is_object()) {
      if (j.contains("triangle") && j["triangle"].is_array() && !j["triangle"].empty()) {
        j["triangle"][0] = 1e30;
        return true;
      }
      for (auto& [k, v] : j.items())
        if (poison(v)) return true;
    }
    return false;
  };
  ASSERT_TRUE(poison(cp));
  test::write_text(dir / "bad_cp.json", cp.dump());
  expect_refused(test::run(args + " --out r.json --resume bad_cp.json", dir), 2, "holds more power than the photons traced");
  EXPECT_FALSE(fs::exists(dir / "r.json"));
  fs::remove_all(dir);
}

TEST(CliTransactions, AnInterruptedRunLeavesThePreviousResultsOrTheNewOnes) {
  // `run` builds the study in a staging folder and moves it into place in two renames; a stop
  // waits for them. Interrupted at moments over its whole run (and past it), the results folder
  // is the previous study (seed 2) file for file, or the new complete one (seed 3).
  const auto dir = test::temp_dir("tx-run");
  std::string s2 = kStudyBase, s3 = kStudyBase;
  s3.replace(s3.find("seed = 2"), 8, "seed = 3");
  test::write_text(dir / "s2.toml", s2);
  test::write_text(dir / "s3.toml", s3);
  ASSERT_EQ(test::run("run s3.toml --out new --threads 2", dir).exit_code, 0);
  const double t = seconds_of("run s2.toml --out res --threads 2", dir);
  const auto old = snapshot(dir / "res"), fresh = snapshot(dir / "new");
  ASSERT_FALSE(old.empty());
  auto files_of = [](const std::map<std::string, std::string>& m) {
    std::vector<std::string> k;
    for (const auto& [name, bytes] : m) k.push_back(name);
    return k;
  };
  const int n = 6;
  int kept = 0;
  for (int k = 0; k < n; ++k) {
    const double delay = 0.05 + 1.1 * t * k / (n - 1);
    SCOPED_TRACE("signal after " + std::to_string(delay) + " s of " + std::to_string(t) + " s");
    (void)interrupted_run("run s3.toml --out res --threads 2", dir, delay);
    const auto now = snapshot(dir / "res");
    const bool is_old = now == old;
    // The new set: every file the uninterrupted seed-3 run wrote, its curves (of the seed-3
    // trace) the same.
    const bool is_new = files_of(now) == files_of(fresh) && now.at("emission/curves.csv") == fresh.at("emission/curves.csv");
    EXPECT_TRUE(is_old || is_new) << "a results folder that is neither the previous study nor the new one";
    kept += is_old;
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      EXPECT_EQ(name.find(".staging"), std::string::npos) << name;
      EXPECT_EQ(name.find(".old"), std::string::npos) << name;
    }
    if (!is_old) {  // start the next round from the previous study again
      fs::remove_all(dir / "res");
      for (const auto& [name, bytes] : old) {
        fs::create_directories((dir / "res" / name).parent_path());
        test::write_text(dir / "res" / name, bytes);
      }
    }
  }
  EXPECT_GT(kept, 0);
  fs::remove_all(dir);
}

TEST(CliTransactions, AThickHousingShellWoundInsideOutIsTurnedOrRefusedNeverZero) {
  // Defect: a housing modelled as a thick shell with its winding reversed got 0 pF with 100 % of
  // C_T "outside" while inspect said the housing faces the cavity (its outer faces meet the shell
  // on both sides, so the hit test saw nothing wrong). The faces that see the TM decide now.
  const auto dir = test::temp_dir("tx-shell");
  auto box = [](std::ofstream& o, int first, double h, bool outward) {
    for (int i = 0; i < 8; ++i) o << "v " << (i & 1 ? h : -h) << " " << (i & 2 ? h : -h) << " " << (i & 4 ? h : -h) << "\n";
    const int q[6][4] = {{1, 3, 4, 2}, {5, 6, 8, 7}, {1, 2, 6, 5}, {3, 7, 8, 4}, {1, 5, 7, 3}, {2, 4, 8, 6}};  // outward
    for (const auto& f : q)
      if (outward) o << "f " << first + f[0] << " " << first + f[1] << " " << first + f[2] << " " << first + f[3] << "\n";
      else o << "f " << first + f[3] << " " << first + f[2] << " " << first + f[1] << " " << first + f[0] << "\n";
  };
  for (const bool reversed : {false, true}) {
    std::ofstream o(dir / (reversed ? "rev.obj" : "ok.obj"));
    o << "o tm\n";
    box(o, 0, 5, true);
    o << "o wall\n";
    box(o, 8, 15, reversed);    // the cavity side: toward the TM unless reversed
    box(o, 16, 17, !reversed);  // the outer side: outward unless reversed
  }
  const std::string toml = "[mesh]\nfile = \"X.obj\"\nunit = \"mm\"\n[materials.gold]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n"
                           "[[surfaces]]\nname = \"tm\"\nbody = \"test_mass\"\nmaterial = \"gold\"\n"
                           "[[surfaces]]\nname = \"wall\"\nbody = \"housing\"\nmaterial = \"gold\"\n";
  std::string ok = toml, rev = toml;
  ok.replace(ok.find("X.obj"), 5, "ok.obj");
  rev.replace(rev.find("X.obj"), 5, "rev.obj");
  test::write_text(dir / "ok.toml", ok);
  test::write_text(dir / "rev.toml", rev);
  auto r = test::run("inspect rev.toml", dir);
  EXPECT_NE(r.err.find("housing surface 'wall' faced away from the cavity; flipped"), std::string::npos) << r.err;
  ASSERT_EQ(test::run("capacitance ok.toml --target-stderr 0.01 --out ok.json --quiet", dir).exit_code, 0);
  r = test::run("capacitance rev.toml --target-stderr 0.01 --out rev.json --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json a = json::parse(test::read_text(dir / "ok.json")), b = json::parse(test::read_text(dir / "rev.json"));
  const double ca = a["C_T_pF"], cb = b["C_T_pF"], sa = a["C_T_stderr_pF"], sb = b["C_T_stderr_pF"];
  EXPECT_GT(ca, 1.0);  // a 10 mm cube 10 mm from its walls: a few pF
  EXPECT_NEAR(cb, ca, 3 * std::hypot(sa, sb));
  EXPECT_LT(b["sum_rule"]["outside_pF"].get<double>(), 1e-6 * cb);
  fs::remove_all(dir);
}

TEST(CliTransactions, ASensorSweepValueNamingAFileIsRelativeToTheStudy) {
  // Defect: relative paths in sensor.* sweep values were resolved inside a temporary folder and
  // could never work. A point's mesh beside the STUDY.toml is found: the study gets past its
  // reading (and is then stopped by the results folder it may not replace, before any stage).
  const auto dir = test::temp_dir("tx-sweep-path");
  ASSERT_EQ(test::run("geometry --out study/mine", dir).exit_code, 0);
  fs::copy_file(dir / "study/mine/sensor.obj", dir / "study/alt.obj");
  test::write_text(dir / "study/s.toml", std::string(kStudyBase) + "[geometry]\nsensor = \"mine/sensor.toml\"\n"
                                                                   "[[sweep]]\nparameter = \"sensor.mesh.file\"\nvalues = [\"alt.obj\"]\n");
  fs::create_directories(dir / "taken");
  test::write_text(dir / "taken/notes.txt", "not a study");
  const auto r = test::run("run study/s.toml --out taken", dir);
  expect_refused(r, 2, "holds no photocharge study");
  EXPECT_EQ(r.err.find("alt.obj"), std::string::npos) << r.err;
  fs::remove_all(dir);
}

TEST(CliTransactions, AnInterruptedSimulateLeavesNoFolder) {
  // Defect: a failed or interrupted simulate (and emission, map, geometry) left an empty folder.
  const auto dir = test::temp_dir("tx-sim");
  std::string src = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/paper/variation.toml");
  const auto at = src.find("duration_s = 9000.0");
  ASSERT_NE(at, std::string::npos);
  src.replace(at, 19, "duration_s = 900000.0");
  test::write_text(dir / "s.toml", src);
  EXPECT_EQ(interrupted_run("simulate s.toml --out new/out", dir, 0.5), 1);
  EXPECT_FALSE(fs::exists(dir / "new"));
  fs::remove_all(dir);
}

TEST(CliTransactions, AFailedFigureIsAnErrorAndWritesNothingOfTheSet) {
  // Defect: a disk full while drawing the phase-scan figure exited 0. A figure that fails (here a
  // matplotlib whose pyplot cannot be imported: "No space left on device") ends the command with
  // exit 1 and the log's last line, and the previous set stays as it was.
  const auto dir = test::temp_dir("tx-figure");
  fs::create_directories(dir / "fake/matplotlib");
  test::write_text(dir / "fake/matplotlib/__init__.py", "def use(*args, **kwargs):\n    pass\n");
  test::write_text(dir / "fake/matplotlib/pyplot.py", "raise OSError(28, 'No space left on device')\n");
  const std::string em = "emission '" + kAbs + "' --config '" + kPaper + "' --out e --phase-scan 0.5 --phase-step-deg 30";
  ASSERT_EQ(test::run(em + " --bias 1", dir).exit_code, 0);
  const auto before = snapshot(dir / "e");
  // test::run puts the binary first: `--version` is a harmless first command, then the real one
  // runs with the fake matplotlib on its PYTHONPATH (which the figures' python inherits).
  auto r = test::run("--version >/dev/null; PYTHONPATH='" + (dir / "fake").string() + "' '" PHOTOCHARGE_BIN "' " + em + " --bias 2", dir);
  expect_refused(r, 1, "the phase-scan figure failed");
  EXPECT_NE(r.err.find("No space left on device"), std::string::npos) << r.err;
  EXPECT_EQ(snapshot(dir / "e"), before);
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace d/sensor.toml --photons 20000 --out t.json --quiet", dir).exit_code, 0);
  r = test::run("--version >/dev/null; PYTHONPATH='" + (dir / "fake").string() + "' '" PHOTOCHARGE_BIN "' map t.json --sensor d/sensor.toml --out m --cell-mm 1", dir);
  expect_refused(r, 1, "the map figures failed");
  EXPECT_FALSE(fs::exists(dir / "m"));
  fs::remove_all(dir);
}

TEST(CliTransactions, AReadOnlyOutputFolderIsFoundBeforeTheWork) {
  // Defect: a read-only output folder was found only after the trace (16.5 s of work). A
  // read-only file system is the one read-only folder that binds root too: mounted here in a
  // private mount namespace (gone with the command), or the test is skipped where that is not
  // allowed.
  const auto dir = test::temp_dir("tx-ro");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  fs::create_directories(dir / "ro");
  if (std::system(("unshare -m sh -c 'mount -t tmpfs -o ro,size=1m tmpfs \"" + (dir / "ro").string() + "\"' 2>/dev/null").c_str()) != 0)
    GTEST_SKIP() << "no private mount namespace here";
  const std::string cmd = "cd '" + dir.string() + "' && unshare -m sh -c 'mount -t tmpfs -o ro,size=1m tmpfs ro && exec \"" PHOTOCHARGE_BIN
                          "\" trace d/sensor.toml --photons 100000000 --out ro/a.json' >out.txt 2>err.txt";
  const auto t0 = std::chrono::steady_clock::now();
  const int status = std::system(cmd.c_str());
  test::RunResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.err = test::read_text(dir / "err.txt");
  expect_refused(r, 2, "is not writable");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 30.0);  // refused before 1e8 photons
  fs::remove_all(dir);
}

TEST(CliTransactions, AMeshExportThatRunsOutOfMemorySaysSoAndNeverCrashes) {
  // Defect: a large geometry under a memory cap failed with "cannot export the mesh: " and no
  // reason (assimp swallows std::bad_alloc); lower caps crashed (SIGSEGV) while the half-built
  // scene was destroyed. A 1e6-triangle sensor exported as glb under address-space caps from
  // 100 to 400 MB: every run ends with one line and a reason, none by a signal, and the caps
  // where the export itself runs out say so.
  const auto dir = test::temp_dir("tx-export");
  const auto cfg = test::run("geometry --print-default-config", dir);
  ASSERT_EQ(cfg.exit_code, 0);
  std::string g = cfg.out;
  g.replace(g.find("max_edge_mm = 4.0"), 17, "max_edge_mm = 0.25");
  g.replace(g.find("width_mm = 0.2"), 14, "width_mm = 0.0");  // no grooves: a fine mesh is allowed
  test::write_text(dir / "fine.toml", g);
  int export_said = 0;
  for (int mb = 100; mb <= 400; mb += 25) {
    SCOPED_TRACE(std::to_string(mb) + " MB");
    const std::string cmd = "cd '" + dir.string() + "' && (ulimit -v " + std::to_string(mb * 1000) + "; ulimit -c 0; exec '" PHOTOCHARGE_BIN
                            "' geometry --config fine.toml --out o --format glb) >out.txt 2>err.txt";
    const int status = std::system(cmd.c_str());
    ASSERT_TRUE(WIFEXITED(status)) << "ended by a signal";
    const int code = WEXITSTATUS(status);
    const std::string err = test::read_text(dir / "err.txt");
    if (code == 0) {
      fs::remove_all(dir / "o");
      continue;
    }
    EXPECT_EQ(code, 1) << err;
    EXPECT_EQ(test::line_count(err), 1) << err;
    EXPECT_EQ(err.find("cannot export the mesh as glb: \n"), std::string::npos) << err;  // never without a reason
    export_said += err.find("assimp's exporter gave no reason (971272 triangles: most likely out of memory") != std::string::npos;
    EXPECT_FALSE(fs::exists(dir / "o")) << "a failed geometry left its folder";
  }
  EXPECT_GT(export_said, 0) << "no cap in the range stopped the export itself";
  fs::remove_all(dir);
}
