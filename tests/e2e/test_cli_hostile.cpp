// Hostile and careless inputs through the real binary (issue: reliability, second round). Each
// test is one class of docs/errors.md: the answer is one line and exit 2 (bad input), exit 1 (an
// I/O failure or a stop), never a crash, a hang, a shell command, a replaced file or a
// non-finite number.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <nlohmann/json.hpp>
#include <regex>
#include <thread>

#include "support.hpp"

using namespace photocharge;
using test::kCubeObj;
using test::kSensor;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

/// Runs the binary with a hard time limit (a hang fails the test instead of blocking the suite).
test::RunResult run_limited(const std::string& args, const fs::path& dir, int seconds = 60) {
  const auto out = dir / ".stdout", err = dir / ".stderr";
  const std::string cmd = "cd '" + dir.string() + "' && timeout -s KILL " + std::to_string(seconds) + " '" PHOTOCHARGE_BIN "' " + args +
                          " >'" + out.string() + "' 2>'" + err.string() + "' </dev/null";
  const int status = std::system(cmd.c_str());
  test::RunResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = test::read_text(out);
  r.err = test::read_text(err);
  return r;
}

void expect_error(const test::RunResult& r, int code, const std::string& what) {
  EXPECT_EQ(r.exit_code, code) << r.err;
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_EQ(r.err.rfind("photocharge: error: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find(what), std::string::npos) << "expected '" << what << "' in: " << r.err;
}

struct Stopped {
  int exit_code = -1;
  double stop_s = 0;  ///< from the signal to the process's end
  std::string err;
};

/// Starts the binary, waits until `pattern` appears on its stderr (or `wait_file` exists), then
/// `delay` s more, sends `sig` and measures how long it takes to end.
Stopped stop_during(const std::string& args, const fs::path& dir, const char* sig, double delay, const std::string& pattern) {
  const std::string wait = pattern.empty() ? "" : "n=0; while ! grep -q '" + pattern +
                                                      "' err.txt 2>/dev/null && [ $n -lt 1200 ]; do sleep 0.05; n=$((n+1)); done; ";
  const std::string script = "rm -f err.txt; '" PHOTOCHARGE_BIN "' " + args + " 2>err.txt & pid=$!; " + wait + "sleep " +
                             std::to_string(delay) + "; t0=$(date +%s.%N); kill -" + sig +
                             " $pid; wait $pid; echo $? > status.txt; t1=$(date +%s.%N); awk \"BEGIN{print $t1 - $t0}\" > stop.txt";
  test::write_text(dir / "go.sh", script);
  (void)std::system(("cd '" + dir.string() + "' && sh go.sh").c_str());
  Stopped s;
  s.exit_code = std::stoi(test::read_text(dir / "status.txt"));
  s.stop_s = std::stod(test::read_text(dir / "stop.txt"));
  s.err = test::read_text(dir / "err.txt");
  return s;
}

bool has_temporaries(const fs::path& dir) {
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.find(".tmp") != std::string::npos || n.find(".staging") != std::string::npos || n.find(".old") != std::string::npos) return true;
  }
  return false;
}

/// One tampering of a JSON input and the fragment its refusal must name.
struct JsonEdit {
  const char* name;
  std::function<void(json&)> edit;
  const char* what;
};

/// Writes each edit of `base` to dir/bad.json, runs `args` (which reads bad.json and writes
/// `output`) and expects a one-line refusal naming the edit, with nothing written.
void expect_each_edit_refused(const json& base, const std::vector<JsonEdit>& edits, const fs::path& dir, const std::string& args,
                              const std::string& output) {
  for (const auto& c : edits) {
    SCOPED_TRACE(c.name);
    json t = base;
    c.edit(t);
    test::write_text(dir / "bad.json", t.dump());
    expect_error(run_limited(args, dir, 60), 2, c.what);
    EXPECT_FALSE(fs::exists(dir / output));
  }
}

const char* kTinyStudy =
    "[trace]\nphotons = 20000\n[emission]\nbias_V = [-1.0, 1.0]\n"
    "[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = [\"s.toml\"]\nphotoemission = []\n"
    // The field transport's stages are tested in test_cli_run and test_cli_electrons; here they would only add time.
    "[field]\ntransport = \"planar\"\n";

const char* kScenario =
    "[simulation]\nduration_s = 20.0\nstep_s = 0.01\ncontrol_period_s = 0.01\nrecord_period_s = 1.0\n"
    "[reference]\nlevels_mV = [-1.0]\nhold_s = 10.0\n"
    "[plant]\nmodel = \"linear\"\nA_per_s = 0.0\nB = 1.0\n"
    "[[controllers]]\nname = \"p\"\ntype = \"pid\"\nkp_per_s = 0.5\n";

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const auto p = s.find(from);
  EXPECT_NE(p, std::string::npos) << from;
  if (p != std::string::npos) s.replace(p, from.size(), to);
  return s;
}

fs::path small_sensor(const std::string& tag) {
  const auto dir = test::temp_dir(tag);
  test::write_text(dir / "scene.obj", kCubeObj);
  test::write_text(dir / "s.toml", kSensor);
  return dir;
}

}  // namespace

// ---- Shell injection: no user string reaches a shell ----

TEST(CliHostile, OutputFolderNamesWithShellCharactersAreJustNames) {
  const auto dir = test::temp_dir("hostile-shell");
  test::write_text(dir / "study.toml", kTinyStudy);
  test::write_text(dir / "s.toml", kScenario);
  for (const std::string name : {"q';touch PWNED;'", "Bob's results", "$(touch PWNED2)", "a\"b`touch PWNED3`"}) {
    SCOPED_TRACE(name);
    const std::string quoted = "'" + std::regex_replace(name, std::regex("'"), "'\\''") + "'";
    const auto r = run_limited("run study.toml --out " + quoted, dir, 120);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(r.err.find("sh:"), std::string::npos) << r.err;
    EXPECT_TRUE(fs::exists(dir / name / "report.md"));
    const std::string log = test::read_text(dir / name / "plots.log");
    EXPECT_EQ(log.find("sh:"), std::string::npos) << log;
    if (std::system("/usr/bin/python3 -c 'import matplotlib' >/dev/null 2>&1") == 0) EXPECT_TRUE(fs::exists(dir / name / "figures"));
  }
  for (const char* f : {"PWNED", "PWNED2", "PWNED3"}) EXPECT_FALSE(fs::exists(dir / f)) << f;
  EXPECT_FALSE(has_temporaries(dir));
  fs::remove_all(dir);
}

TEST(CliHostile, NoSourceFileCallsAShell) {
  // The audit, kept: the only way to start a program is run_program (posix_spawn with an argv).
  for (const char* f : {"apps/src/study.cpp", "apps/src/cli_common.cpp", "apps/src/main.cpp", "geometry/src/mesh_io.cpp"}) {
    const std::string text = test::read_text(fs::path(PHOTOCHARGE_SOURCE_DIR) / f);
    EXPECT_EQ(text.find("system("), std::string::npos) << f;
    EXPECT_EQ(text.find("popen("), std::string::npos) << f;
    EXPECT_EQ(text.find("\"/bin/sh\""), std::string::npos) << f;
  }
}

// ---- Output targets ----

TEST(CliHostile, OutputsNeverReplaceDevicesFifosInputsOrFolders) {
  const auto dir = small_sensor("hostile-out");
  ASSERT_EQ(::mkfifo((dir / "fifo").c_str(), 0600), 0);
  fs::create_directories(dir / "folder.json");
  const std::string sensor_before = test::read_text(dir / "s.toml");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out /dev/null", dir, 20), 2, "not a regular file");
  EXPECT_TRUE(fs::is_character_file("/dev/null"));
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out fifo", dir, 20), 2, "not a regular file");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out folder.json", dir, 20), 2, "is a folder");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out s.toml", dir, 20), 2, "one of this command's inputs");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out scene.obj", dir, 20), 2, "one of this command's inputs");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out a.json --map s.toml", dir, 20), 2, "one of this command's inputs");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out a.json --map a.json", dir, 20), 2, "--out and --map name the same file");
  test::write_text(dir / "sc.toml", kScenario);
  test::write_text(dir / "afile", "x");
  expect_error(run_limited("simulate sc.toml --out afile", dir, 20), 2, "afile: exists and is not a folder");
  EXPECT_EQ(test::read_text(dir / "afile"), "x");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out ''", dir, 20), 2, "an output path is empty");
  EXPECT_EQ(test::read_text(dir / "s.toml"), sensor_before);
  EXPECT_FALSE(fs::exists(dir / "a.json"));  // refused before any work, nothing written
  EXPECT_FALSE(has_temporaries(dir));
  fs::remove_all(dir);
}

TEST(CliHostile, SymlinkedOutputsAreFollowedAndPermissionsKept) {
  const auto dir = small_sensor("hostile-link");
  test::write_text(dir / "real.json", "old");
  ASSERT_EQ(::chmod((dir / "real.json").c_str(), 0600), 0);
  fs::create_symlink("real.json", dir / "link.json");
  auto r = run_limited("trace s.toml --photons 2000 --quiet --out link.json", dir, 30);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::is_symlink(dir / "link.json"));  // the link stays, its target is replaced
  EXPECT_NE(test::read_text(dir / "real.json").find("photocharge.absorption/1"), std::string::npos);
  struct stat st{};
  ASSERT_EQ(::stat((dir / "real.json").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0600u);
  // A dangling link is refused rather than replaced.
  fs::create_symlink("nowhere/x.json", dir / "dangling.json");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out dangling.json", dir, 20), 2, "dangling");
  EXPECT_TRUE(fs::is_symlink(dir / "dangling.json"));
  // A valid name at the file-name limit: the temporary name does not grow with it.
  const std::string longname = std::string(250, 'a') + ".js";
  r = run_limited("trace s.toml --photons 2000 --quiet --out " + longname, dir, 30);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(dir / longname));
  EXPECT_FALSE(has_temporaries(dir));
  fs::remove_all(dir);
}

TEST(CliHostile, WriteFailuresAreIoErrorsExit1) {
  const auto dir = small_sensor("hostile-io");
  // /proc/version is a file: nothing can be created below it. That is seen before any work, as a
  // bad output path (exit 2).
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out /proc/version/a.json", dir, 20), 2, "is not a folder");
  test::write_text(dir / "s2.toml", kScenario);
  expect_error(run_limited("simulate s2.toml --out /proc/version/d", dir, 20), 2, "is not a folder");
  // /proc is a folder in which no file can be created, whoever runs the test: a write failure.
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --out /proc/a.json", dir, 20), 1, "cannot create a file");
  expect_error(run_limited("simulate s2.toml --out /proc/d", dir, 20), 1, "cannot create folder");
  fs::remove_all(dir);
}

// ---- Inputs: regular files only, bounded ----

TEST(CliHostile, FifosDevicesFoldersAndHugeFilesAreRefusedAsInputs) {
  const auto dir = small_sensor("hostile-in");
  ASSERT_EQ(::mkfifo((dir / "fifo").c_str(), 0600), 0);
  test::write_text(dir / "em.toml", "[sources.led]\npower_nW = 1.0\n");
  const auto t0 = std::chrono::steady_clock::now();
  expect_error(run_limited("emission fifo --config em.toml --out o", dir, 20), 2, "not a regular file");
  expect_error(run_limited("emission /dev/zero --config em.toml --out o", dir, 20), 2, "not a regular file");
  expect_error(run_limited("simulate fifo --out o", dir, 20), 2, "not a regular file");
  expect_error(run_limited("inspect /dev/zero", dir, 20), 2, "not a regular file");
  fs::create_directories(dir / "d.toml");
  expect_error(run_limited("simulate d.toml --out o", dir, 20), 2, "is a folder, not a file");
  // Optical constants and schedule tables go through the same reader.
  test::write_text(dir / "oc.toml", replace(kSensor, "optical_constants = \"Au-JC1972\"", "optical_constants = \"/dev/zero\""));
  expect_error(run_limited("trace oc.toml --photons 100 --quiet --out a.json", dir, 20), 2, "not a regular file");
  test::write_text(dir / "sched.toml", std::string(kScenario) + "[actuator]\nuv_power = {model = \"table\", file = \"/dev/zero\"}\n");
  expect_error(run_limited("simulate sched.toml --out o", dir, 20), 2, "not a regular file");
  test::write_text(dir / "meshfifo.toml", replace(kSensor, "scene.obj", "fifo"));
  expect_error(run_limited("inspect meshfifo.toml", dir, 20), 2, "not a regular file");
  // Above the documented size limit (a sparse file: no disk is used).
  { std::ofstream(dir / "big.json"); }
  fs::resize_file(dir / "big.json", (256ull << 20) + 1);
  expect_error(run_limited("emission big.json --config em.toml --out o", dir, 20), 2, "larger than the 256 MiB limit");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 60.0);
  EXPECT_FALSE(fs::exists(dir / "o"));
  fs::remove_all(dir);
}

// ---- Tampered checkpoints ----

TEST(CliHostile, TamperedCheckpointsAreRefusedWithTheField) {
  const auto dir = test::temp_dir("hostile-cp");
  ASSERT_EQ(run_limited("geometry --out d", dir).exit_code, 0);
  // A checkpoint after every wave; the last one is the state before the final wave's sums.
  auto r = run_limited("trace d/sensor.toml --photons 300000 --quiet --out full.json --checkpoint cp.json --checkpoint-interval 0", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json cp = json::parse(test::read_text(dir / "cp.json"));
  ASSERT_GT(cp["chunk_n"].size(), 1u);
  // Untampered: the resume is accepted (so the refusals below are about the tampering).
  r = run_limited("trace d/sensor.toml --photons 300000 --quiet --out ok.json --resume cp.json", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::vector<JsonEdit> cases = {
      {"emptied chunk list", [](json& j) { j["chunk_surface"][0] = json::array(); }, "chunk_surface[0]"},
      {"lengthened chunk list", [](json& j) { j["chunk_pair_tm"][0].push_back(0.5); }, "chunk_pair_tm[0]"},
      {"lengthened chunk_n", [](json& j) { j["chunk_n"].push_back(4096); }, "chunk_escaped"},
      {"emptied surface sums", [](json& j) { j["surface"] = json::array(); }, "surface"},
      {"negative done", [](json& j) { j["done"] = -5; }, "done"},
      {"zero chunk", [](json& j) { j["chunk_n"][0] = 0; }, "chunk_n[0]"},
      {"inflated tallies", [](json& j) {
         for (auto& v : j["surface"]) v = v.get<double>() * 2500;
         for (auto& c : j["chunk_surface"])
           for (auto& v : c) v = v.get<double>() * 2500;
       }, "more power than the photons emitted"},
      {"source out of range", [](json& j) { j["source"] = 7; }, "source"},
      {"float count", [](json& j) { j["done"] = 1.5; }, "done"},
      {"finished mismatch", [](json& j) { j["finished"] = json::array(); }, "finished"},
      {"nan-like string", [](json& j) { j["escaped"] = "nan"; }, "malformed checkpoint"},
  };
  expect_each_edit_refused(cp, cases, dir, "trace d/sensor.toml --photons 300000 --quiet --out res.json --resume bad.json", "res.json");
  fs::remove_all(dir);
}

// ---- Threads ----

TEST(CliHostile, AbsurdThreadCountsAreCappedOrRefused) {
  const auto dir = small_sensor("hostile-threads");
  auto r = run_limited("trace s.toml --photons 20000 --quiet --threads 100000 --out a.json", dir, 60);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: --threads 100000 is more than 4 x"), std::string::npos) << r.err;
  r = run_limited("trace s.toml --photons 20000 --quiet --threads 1 --out b.json", dir, 60);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // Thread-count independence: the same numbers with 1 and with the capped count.
  EXPECT_EQ(json::parse(test::read_text(dir / "a.json"))["sources"], json::parse(test::read_text(dir / "b.json"))["sources"]);
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --threads -1 --out c.json", dir, 20), 2, "--threads");
  expect_error(run_limited("trace s.toml --photons 2000 --quiet --threads 4294967297 --out c.json", dir, 20), 2, "--threads");
  test::write_text(dir / "st.toml", "[trace]\nthreads = 4294967297\n");
  expect_error(run_limited("run st.toml --out res", dir, 20), 2, "trace.threads: must be in 0..4096");
  fs::remove_all(dir);
}

// ---- Signals in every long stage ----

TEST(CliHostile, EveryLongStageStopsWithinASecond) {
  const auto dir = test::temp_dir("hostile-stop");
  // Mesh generation of a fine sensor (seconds of CGAL-free work) and its inspection.
  test::write_text(dir / "fine.toml", "[mesh]\nmax_edge_mm = 0.15\n[grooves]\nwidth_mm = 0.0\n");
  auto s = stop_during("geometry --config fine.toml --out fine", dir, "TERM", 1.0, "");
  EXPECT_EQ(s.exit_code, 1) << s.err;
  EXPECT_LT(s.stop_s, 1.5);
  EXPECT_NE(s.err.find("interrupted; no output was written"), std::string::npos) << s.err;
  EXPECT_FALSE(fs::exists(dir / "fine" / "sensor.toml"));
  ASSERT_EQ(run_limited("geometry --config fine.toml --out fine", dir, 300).exit_code, 0);
  s = stop_during("inspect fine/sensor.toml", dir, "TERM", 1.5, "");
  EXPECT_EQ(s.exit_code, 1) << s.err;
  EXPECT_LT(s.stop_s, 1.5);
  // A closed mirror box: photons bounce up to max_bounces times; the trace still stops at once.
  test::write_text(dir / "mirror.toml", "[material]\nreflection = \"constant\"\nreflectance = 1.0\nscattering = \"specular\"\n");
  ASSERT_EQ(run_limited("geometry --config mirror.toml --out m", dir, 60).exit_code, 0);
  std::string sensor = test::read_text(dir / "m/sensor.toml");
  test::write_text(dir / "m/sensor.toml", sensor + "\n[trace]\nmax_bounces = 100000\nroulette_weight = 0.0\n");
  s = stop_during("trace m/sensor.toml --photons 100000000 --quiet --out a.json", dir, "INT", 2.0, "");
  EXPECT_EQ(s.exit_code, 1) << s.err;
  EXPECT_LT(s.stop_s, 1.5);
  EXPECT_FALSE(fs::exists(dir / "a.json"));
  // A glTF that makes assimp 5.2 loop: the importer runs in a helper process (posix_spawn of the
  // binary itself), which dies with photocharge.
  fs::copy_file(fs::path(PHOTOCHARGE_SOURCE_DIR) / "tests/fuzz/regressions/mesh/assimp-gltf-hang.gltf", dir / "stuck.gltf");
  test::write_text(dir / "hang.toml", "[mesh]\nfile = \"stuck.gltf\"\nunit = \"mm\"\n[materials.g]\nreflection = \"constant\"\n"
                                     "reflectance = 0.0\nscattering = \"lambertian\"\n[[surfaces]]\nname = \"*\"\nbody = \"housing\"\n"
                                     "material = \"g\"\n");
  s = stop_during("inspect hang.toml", dir, "TERM", 1.5, "");
  EXPECT_EQ(s.exit_code, 1) << s.err;
  EXPECT_LT(s.stop_s, 1.5);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  // ('[_]' keeps the pattern from matching the shell that runs pgrep.)
  EXPECT_NE(std::system("pgrep -f '[_]_import-mesh .*stuck.gltf' >/dev/null"), 0) << "the importer helper outlived photocharge";
  // Nonsensical limits are refused.
  test::write_text(dir / "m/sensor.toml", sensor + "\n[trace]\nmax_bounces = 2000000000\n");
  expect_error(run_limited("trace m/sensor.toml --photons 100 --quiet --out a.json", dir, 20), 2, "max_bounces: must be in 1..100000");
  EXPECT_FALSE(has_temporaries(dir));
  fs::remove_all(dir);
}

TEST(CliHostile, RunStopsInTheFiguresStageAndKeepsThePreviousResults) {
  const auto dir = test::temp_dir("hostile-run-stop");
  test::write_text(dir / "study.toml", kTinyStudy);
  test::write_text(dir / "s.toml", kScenario);
  ASSERT_EQ(run_limited("run study.toml --out res", dir, 120).exit_code, 0);
  const std::string report = test::read_text(dir / "res/report.md");
  const auto files_before = std::distance(fs::recursive_directory_iterator(dir / "res"), fs::recursive_directory_iterator());
  // The progress line of the last simulation is printed just before the figures start.
  for (const char* pattern : {"geometry (", "simulate s ("}) {
    SCOPED_TRACE(pattern);
    const auto s = stop_during("run study.toml --out res", dir, "INT", 0.05, pattern);
    EXPECT_EQ(s.exit_code, 1) << s.err;
    EXPECT_LT(s.stop_s, 1.5);
    EXPECT_NE(s.err.find("interrupted; no output was written"), std::string::npos) << s.err;
    EXPECT_EQ(test::read_text(dir / "res/report.md"), report);
    EXPECT_EQ(std::distance(fs::recursive_directory_iterator(dir / "res"), fs::recursive_directory_iterator()), files_before);
    EXPECT_FALSE(has_temporaries(dir));
  }
  fs::remove_all(dir);
}

// ---- run: validated first, built aside, moved into place whole ----

TEST(CliHostile, RunValidatesEveryInputBeforeTheFirstStage) {
  const auto dir = test::temp_dir("hostile-run-validate");
  test::write_text(dir / "s.toml", kScenario);
  test::write_text(dir / "study.toml", kTinyStudy);
  ASSERT_EQ(run_limited("run study.toml --out res", dir, 120).exit_code, 0);
  const std::string report = test::read_text(dir / "res/report.md");
  // A scenario with an error: named in the user's file, found before geometry runs.
  test::write_text(dir / "s.toml", replace(kScenario, "step_s = 0.01", "step_s = -0.01"));
  auto r = run_limited("run study.toml --out res", dir, 60);
  expect_error(r, 2, "s.toml:3:");
  EXPECT_NE(r.err.find("simulation.step_s: must be positive"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("res/"), std::string::npos) << r.err;  // the user's file, not a copy
  EXPECT_EQ(test::read_text(dir / "res/report.md"), report);
  EXPECT_FALSE(has_temporaries(dir));
  // An emission config with an error is found up front too.
  test::write_text(dir / "s.toml", kScenario);
  test::write_text(dir / "em.toml", "[electrodes]\nbias_V = 1e300\n");
  test::write_text(dir / "study2.toml", replace(kTinyStudy, "[emission]\n", "[emission]\nconfig = \"em.toml\"\n"));
  expect_error(run_limited("run study2.toml --out res", dir, 60), 2, "em.toml:2:");
  // A sweep point that makes the generator invalid: refused before the first stage, at the sweep.
  test::write_text(dir / "study4.toml", std::string(kTinyStudy) + "[[sweep]]\nparameter = \"geometry.gaps.x_mm\"\nvalues = [4.0, 1e300]\n");
  r = run_limited("run study4.toml --out res", dir, 60);
  expect_error(r, 2, "study4.toml:14:10: sweep.values: the sweep point geometry.gaps.x_mm = 1e+300 is invalid");
  EXPECT_EQ(r.err.find("[1/"), std::string::npos);
  // Two scenarios with the same file name in different folders.
  fs::create_directories(dir / "other");
  test::write_text(dir / "other/s.toml", kScenario);
  test::write_text(dir / "study3.toml", replace(kTinyStudy, "linear = [\"s.toml\"]", "linear = [\"s.toml\", \"other/s.toml\"]"));
  expect_error(run_limited("run study3.toml --out res", dir, 60), 2, "two scenarios are named 's'");
  // A folder of the user's that is not a photocharge result is never replaced.
  fs::create_directories(dir / "mine");
  test::write_text(dir / "mine/thesis.tex", "precious");
  expect_error(run_limited("run study.toml --out mine", dir, 60), 2, "holds no photocharge study");
  EXPECT_EQ(test::read_text(dir / "mine/thesis.tex"), "precious");
  // An input inside the results folder (which a run replaces whole) is refused.
  test::write_text(dir / "res/study.toml", kTinyStudy);
  test::write_text(dir / "res/s.toml", kScenario);
  expect_error(run_limited("run res/study.toml --out res", dir, 60), 2, "holds one of this study's inputs");
  EXPECT_EQ(test::read_text(dir / "res/report.md"), report);
  EXPECT_FALSE(has_temporaries(dir));
  fs::remove_all(dir);
}

TEST(CliHostile, ScenarioFilesKeepTheirRelativePathsInAStudy) {
  const auto dir = test::temp_dir("hostile-run-rel");
  fs::create_directories(dir / "sc");
  test::write_text(dir / "sc/uv.csv", "t_s,value\n0,1.0\n30,0.5\n");
  test::write_text(dir / "sc/s.toml", std::string(kScenario) + "[actuator]\nuv_power = {model = \"table\", file = \"uv.csv\"}\n");
  test::write_text(dir / "study.toml", replace(kTinyStudy, "\"s.toml\"", "\"sc/s.toml\""));
  const auto r = run_limited("run study.toml --out res", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(dir / "res/sim/s/metrics.json"));
  fs::remove_all(dir);
}

// ---- Values nobody checked ----

TEST(CliHostile, NonFiniteAndAbsurdMeshesAndGeneratorSizesAreRefused) {
  const auto dir = small_sensor("hostile-mesh");
  test::write_text(dir / "scene.obj", replace(kCubeObj, "v 1.5 -1.5 -1.5", "v nan -1.5 -1.5"));
  expect_error(run_limited("inspect s.toml", dir, 20), 2, "not finite");
  test::write_text(dir / "scene.obj", replace(kCubeObj, "v 1.5 -1.5 -1.5", "v 1e8 -1.5 -1.5"));
  expect_error(run_limited("inspect s.toml", dir, 20), 2, "is mesh.unit right?");
  test::write_text(dir / "scene.obj", replace(kCubeObj, "v -3 -3 3", "v -3 -3 inf"));
  expect_error(run_limited("inspect s.toml", dir, 20), 2, "not finite");
  test::write_text(dir / "grs.toml", "[gaps]\nx_mm = 1e300\n");
  expect_error(run_limited("geometry --config grs.toml --out g", dir, 20), 2, "gaps.x_mm: must be at most 10000 mm");
  test::write_text(dir / "grs.toml", "[mesh]\nmax_edge_mm = 0.001\n[grooves]\nwidth_mm = 0.0\n");
  expect_error(run_limited("geometry --config grs.toml --out g", dir, 20), 2, "the generator's limit is 2e7");
  // The documented minimum, max_edge = 6 x groove width, is accepted despite floating point.
  test::write_text(dir / "grs.toml", "[mesh]\nmax_edge_mm = 1.2\n[grooves]\nwidth_mm = 0.2\n");
  EXPECT_EQ(run_limited("geometry --config grs.toml --out g6", dir, 60).exit_code, 0);
  test::write_text(dir / "big.toml", replace(kSensor, "direction = [0.0, 0.0, -1.0]", "direction = [1e300, 1e300, -1e300]"));
  test::write_text(dir / "scene.obj", kCubeObj);
  expect_error(run_limited("trace big.toml --photons 100 --quiet --out a.json", dir, 20), 2, "sources.direction");
  EXPECT_FALSE(fs::exists(dir / "g"));
  fs::remove_all(dir);
}

namespace {
json good_absorption() {
  json j;
  j["format"] = "photocharge.absorption/1";
  j["wavelength_bins_nm"] = {250.0};
  j["surfaces"] = {{{"name", "tm"}, {"body", "test_mass"}, {"electrode", nullptr}, {"area_m2", 1e-2}},
                   {{"name", "zb"}, {"body", "housing"}, {"electrode", "bias_pos"}, {"area_m2", 2e-4}},
                   {{"name", "zn"}, {"body", "housing"}, {"electrode", "bias_neg"}, {"area_m2", 2e-4}}};
  j["pairs"] = {{{"housing", "zb"}, {"tm_area_m2", 2e-4}, {"housing_area_m2", 2e-4}, {"gap_m", 0.004}},
                {{"housing", "zn"}, {"tm_area_m2", 2e-4}, {"housing_area_m2", 2e-4}, {"gap_m", 0.004}}};
  json s = {{"name", "led"}, {"center_nm", 250.0}, {"fwhm_nm", 0.0}, {"photons", 10000}, {"escaped", 0.1}, {"escaped_stderr", 0.001}};
  s["surfaces"] = {{{"name", "tm"}, {"absorbed", 0.5}, {"stderr", 0.001}},
                   {{"name", "zb"}, {"absorbed", 0.2}, {"stderr", 0.001}},
                   {{"name", "zn"}, {"absorbed", 0.2}, {"stderr", 0.001}}};
  s["pairs"] = {{{"housing", "zb"}, {"tm_absorbed", 0.1}, {"housing_absorbed", 0.2}, {"tm_spectrum", {0.1}}, {"housing_spectrum", {0.2}}},
                {{"housing", "zn"}, {"tm_absorbed", 0.1}, {"housing_absorbed", 0.2}, {"tm_spectrum", {0.1}}, {"housing_spectrum", {0.2}}}};
  j["sources"] = {s};
  return j;
}
const char* kEm = "[electrodes]\nbias_V = 1.0\ntm_capacitance_pF = 34.2\n[sources.led]\npower_nW = 20.0\n";
}  // namespace

TEST(CliHostile, ImpossibleAbsorptionTablesAreRefused) {
  const auto dir = test::temp_dir("hostile-abs");
  test::write_text(dir / "em.toml", kEm);
  test::write_text(dir / "abs.json", good_absorption().dump());
  ASSERT_EQ(run_limited("linearize abs.json --config em.toml --out p.json", dir, 20).exit_code, 0);
  const std::vector<JsonEdit> cases = {
      {"pair fraction 50", [](json& j) { j["sources"][0]["pairs"][0]["tm_absorbed"] = 50.0; }, "tm_absorbed: must be a fraction in [0, 1]"},
      {"escaped -3", [](json& j) { j["sources"][0]["escaped"] = -3.0; }, "escaped: must be a fraction"},
      {"surfaces summing above 1", [](json& j) { j["sources"][0]["surfaces"][0]["absorbed"] = 0.9; }, "exceeds the emitted power"},
      {"duplicated pair", [](json& j) { j["pairs"].push_back(j["pairs"][0]); }, "duplicate pair 'zb'"},
      {"duplicated source pair", [](json& j) { j["sources"][0]["pairs"][1] = j["sources"][0]["pairs"][0]; }, "duplicate pair 'zb'"},
      {"duplicated surface", [](json& j) { j["surfaces"].push_back(j["surfaces"][1]); }, "duplicate surface 'zb'"},
      {"spectrum not summing", [](json& j) { j["sources"][0]["pairs"][0]["tm_spectrum"] = {0.05}; }, "tm_spectrum: sums to"},
      {"pairs above the TM", [](json& j) { j["sources"][0]["surfaces"][0]["absorbed"] = 0.1; }, "exceed the TM's absorbed fraction"},
      {"photons not whole", [](json& j) { j["sources"][0]["photons"] = 1.5; }, "photons: must be a whole number"},
      {"pair on the TM", [](json& j) { j["pairs"][0]["housing"] = "tm"; }, "is not a housing surface"},
  };
  expect_each_edit_refused(good_absorption(), cases, dir, "linearize bad.json --config em.toml --out q.json", "q.json");
  fs::remove_all(dir);
}

TEST(CliHostile, ExtremeFiniteEmissionInputsAreRefusedNotWrittenAsNull) {
  const auto dir = test::temp_dir("hostile-em");
  test::write_text(dir / "abs.json", good_absorption().dump());
  const std::vector<std::pair<std::string, std::string>> cases = {
      {replace(kEm, "power_nW = 20.0", "power_nW = 1e308"), "power_nW: must be in [0, 1e9] nW"},
      {replace(kEm, "bias_V = 1.0", "bias_V = 1e308"), "bias_V: must be in [-1e4, 1e4] V"},
      {std::string(kEm) + "[photoemission]\nquantum_yield.housing = 1e308\n", "quantum_yield.housing: must be in [0, 1]"},
      {std::string(kEm) + "[photoemission]\nwork_function_eV = 1e308\n", "work_function_eV: must be in (0, 20] eV"},
      {replace(kEm, "tm_capacitance_pF = 34.2", "tm_capacitance_pF = 1e-300"), "tm_capacitance_pF: must be in [1e-3, 1e6] pF"},
  };
  for (const auto& [text, what] : cases) {
    SCOPED_TRACE(text);
    test::write_text(dir / "em.toml", text);
    const auto r = run_limited("linearize abs.json --config em.toml --out p.json", dir, 20);
    expect_error(r, 2, what);
    EXPECT_FALSE(fs::exists(dir / "p.json"));
  }
  fs::remove_all(dir);
}

// ---- Memory a small input can demand ----

TEST(CliHostile, HugeOutputsAndSchedulesAreRefusedWithALimit) {
  const auto dir = test::temp_dir("hostile-mem");
  test::write_text(dir / "abs.json", good_absorption().dump());
  test::write_text(dir / "em.toml", kEm);
  expect_error(run_limited("emission abs.json --config em.toml --out o --vtm -5:1e-7:5", dir, 20), 2, "more than 1e6 points");
  std::string biases;
  for (int i = 0; i < 60000; ++i) biases += (i ? "," : "") + std::to_string(i % 10);
  expect_error(run_limited("emission abs.json --config em.toml --out o --bias " + biases, dir, 20), 2, "more than 1000 biases");
  expect_error(run_limited("emission abs.json --config em.toml --out o --bias 1,2,3,4,5,6,7,8,9,10 --vtm -5:1e-5:5", dir, 20), 2,
               "exceed the limit of 5e6");
  test::write_text(dir / "s.toml", replace(kScenario, "hold_s = 10.0", "hold_s = 1e-6\nrepeat = 2000000000"));
  expect_error(run_limited("simulate s.toml --out o", dir, 20), 2, "repeat: must be in 1..1000000");
  test::write_text(dir / "s.toml", replace(kScenario, "hold_s = 10.0", "hold_s = 1e-6"));
  expect_error(run_limited("simulate s.toml --out o", dir, 20), 2, "more than 1e7 reference holds");
  test::write_text(dir / "s.toml", replace(kScenario, "record_period_s = 1.0", "record_period_s = 0.001"));
  expect_error(run_limited("simulate s.toml --out o", dir, 20), 2, "record_period_s: must not be smaller than step_s");
  test::write_text(dir / "s.toml", replace(replace(kScenario, "duration_s = 20.0", "duration_s = 1e6"), "record_period_s = 1.0", "record_period_s = 0.01"));
  expect_error(run_limited("simulate s.toml --out o", dir, 20), 2, "more than 1e7 rows");
  EXPECT_FALSE(fs::exists(dir / "o"));
  fs::remove_all(dir);
}

// ---- Smaller contract breaks ----

TEST(CliHostile, SmallerContractBreaks) {
  const auto dir = small_sensor("hostile-small");
  expect_error(run_limited("trace s.toml --seed -1 --out a.json", dir, 20), 2, "--seed");
  test::write_text(dir / "r.toml", replace(kScenario, "hold_s = 10.0", "hold_s = 10.0\nrepeat = 4294967297"));
  expect_error(run_limited("simulate r.toml --out o", dir, 20), 2, "repeat: must be in 1..1000000");
  test::write_text(dir / "c.toml", replace(kScenario, "name = \"p\"", "name = \"p,q\""));
  expect_error(run_limited("simulate c.toml --out o", dir, 20), 2, "controllers.name: a controller name is");
  test::write_text(dir / "c.toml", replace(kScenario, "name = \"p\"", "name = \"p\\nq\""));
  expect_error(run_limited("simulate c.toml --out o", dir, 20), 2, "controllers.name");
  test::write_text(dir / "n.toml", replace(kScenario, "type = \"pid\"\nkp_per_s = 0.5", "type = \"smc\"\nkp_per_s = 0.5\nrho_mV_per_s = -1.0"));
  expect_error(run_limited("simulate n.toml --out o", dir, 20), 2, "rho_mV_per_s: must be >= 0");
  test::write_text(dir / "k.toml", replace(kScenario, "type = \"pid\"\nkp_per_s = 0.5",
                                           "type = \"dosmc\"\nkp_per_s = 0.5\nrho_mV_per_s = 0.1\nK1_per_s2 = 1e4\nK2_per_s = 1e7"));
  expect_error(run_limited("simulate k.toml --out o", dir, 20), 2, "k.toml:");
  expect_error(run_limited("frobnicate", dir, 20), 2, "unknown subcommand 'frobnicate'");
  test::write_text(dir / "x.toml", replace(kScenario, "A_per_s = 0.0", "A_per_s = 1e300"));
  expect_error(run_limited("simulate x.toml --out o", dir, 20), 2, "x.toml:11:11: plant.A_per_s: must be within +-1e+12");
  test::write_text(dir / "uv.csv", "t_s,value\n0,1e308\n");
  test::write_text(dir / "x.toml", std::string(kScenario) + "[actuator]\nuv_power = {model = \"table\", file = \"uv.csv\"}\n");
  expect_error(run_limited("simulate x.toml --out o", dir, 20), 2, "uv.csv:2:1: out of range");
  test::write_text(dir / "abs.json", good_absorption().dump());
  test::write_text(dir / "em.toml", kEm);
  expect_error(run_limited("linearize abs.json --config em.toml --out p.json --vtm 1,2", dir, 20), 2, "expected one operating point");
  // No steady window (the run ends before the second half of the first hold): null, not 0.
  test::write_text(dir / "w.toml", replace(kScenario, "duration_s = 20.0", "duration_s = 4.0"));
  auto r = run_limited("simulate w.toml --out o", dir, 20);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json m = json::parse(test::read_text(dir / "o/metrics.json"));
  EXPECT_TRUE(m["controllers"][0]["steady_error_max_mV"].is_null()) << m.dump();
  // Source names become CSV values and columns: a comma is refused.
  test::write_text(dir / "sn.toml", replace(kSensor, "name = \"led\"", "name = \"led,1\""));
  expect_error(run_limited("inspect sn.toml", dir, 20), 2, "sources.name: a name is 1-64 letters");
  // Resuming and checkpointing into one file is allowed (the file is rewritten atomically).
  r = run_limited("trace s.toml --photons 40000 --quiet --out a.json --checkpoint cp.json --checkpoint-interval 0", dir, 60);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = run_limited("trace s.toml --photons 40000 --quiet --out b.json --checkpoint cp.json --resume cp.json", dir, 60);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(test::read_text(dir / "a.json"))["sources"], json::parse(test::read_text(dir / "b.json"))["sources"]);
  // An open TM mesh is traced with a warning.
  test::write_text(dir / "scene.obj", replace(kCubeObj, "f 4 5 8\n", ""));
  r = run_limited("trace s.toml --photons 2000 --quiet --out a.json", dir, 20);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: test mass: the mesh is not closed"), std::string::npos) << r.err;
  fs::remove_all(dir);
}

// ---- Users' strings, files that claim what they describe, bounded work (fourth round) ----

namespace {
/// The box sensor (a 20 mm TM in a 28 mm housing) traced, with the emission config of its LED.
fs::path box_sensor_dir(const std::string& tag) {
  const auto dir = test::temp_dir(tag);
  test::write_text(dir / "box.obj", test::box_in_box_obj(10, 0, 14));
  test::write_text(dir / "box.toml", test::kBoxSensor);
  test::write_text(dir / "em.toml", "[electrodes]\nbias_V = 1.0\n[sources.led]\npower_nW = 20.0\n");
  EXPECT_EQ(run_limited("trace box.toml --photons 20000 --quiet --out abs.json", dir).exit_code, 0);
  return dir;
}

/// The base64 of a file's bytes as report.html would embed them (the first 24 characters).
std::string base64_prefix(const std::string& bytes) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string o;
  for (std::size_t i = 0; i + 2 < bytes.size() && o.size() < 24; i += 3) {
    const unsigned n = (static_cast<unsigned char>(bytes[i]) << 16) | (static_cast<unsigned char>(bytes[i + 1]) << 8) | static_cast<unsigned char>(bytes[i + 2]);
    for (int s : {18, 12, 6, 0}) o += k[(n >> s) & 63];
  }
  return o;
}
}  // namespace

TEST(CliHostile, TheSharedReportEmbedsOnlyTheStudysOwnFiguresWhateverThePathSays) {
  const auto dir = test::temp_dir("hostile-disclose");
  const std::string secret = "private key material that must not leave this machine\n";
  test::write_text(dir / "secret.png", secret);
  // A study folder whose name is Markdown for two images: a readable file and an endless device.
  const fs::path study_dir = dir / "L" / ("![x](/dev/zero)![y](" + (dir / "secret.png").string() + ")");
  fs::create_directories(study_dir);
  test::write_text(study_dir / "study.toml", kTinyStudy);
  test::write_text(study_dir / "s.toml", kScenario);
  const auto r = run_limited("run '" + (study_dir / "study.toml").string() + "' --out res --figures summary", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string html = test::read_text(dir / "res" / "report.html"), md = test::read_text(dir / "res" / "report.md");
  EXPECT_EQ(html.find(base64_prefix(secret)), std::string::npos) << "the secret's bytes are in report.html";
  EXPECT_NE(html.find("data:image/png;base64,"), std::string::npos) << "the study's own figures are embedded";
  // The path reads as itself: a code span in report.md, code (escaped) in the page.
  EXPECT_NE(md.find("study: `" + (study_dir / "study.toml").string() + "`"), std::string::npos) << md.substr(0, 400);
  EXPECT_NE(html.find("<code>" + (study_dir / "study.toml").string() + "</code>"), std::string::npos);
  fs::remove_all(dir);
}

TEST(CliHostile, AScenarioFileNameThatIsMarkupIsRefused) {
  const auto dir = test::temp_dir("hostile-scenario-name");
  test::write_text(dir / "a`b.toml", kScenario);
  std::string study = kTinyStudy;
  study.replace(study.find("\"s.toml\""), 8, "\"a`b.toml\"");
  test::write_text(dir / "study.toml", study);
  expect_error(run_limited("run study.toml --out res", dir), 2, "its name without .toml is 1-64 letters, digits");
  EXPECT_FALSE(fs::exists(dir / "res"));
  fs::remove_all(dir);
}

TEST(CliHostile, AMeshPartNameThatIsMarkupOrBreaksATableIsRefusedAndACadNameIsKept) {
  // A part's name becomes a surface name: a CSV field, a Markdown and an HTML table cell, a PLY
  // comment. Markup, a comma, a quote, a '|', a line separator or 65 characters are refused at
  // the mesh with one line (control characters shown as '?'); a CAD export's "Body_1.001" is kept
  // whole in every table.
  const auto dir = test::temp_dir("hostile-part-name");
  const std::string sensor = test::kBoxSensor;
  auto with_name = [&](const std::string& name, bool in_toml = true) {
    std::string obj = test::box_in_box_obj(10, 0, 14), toml = sensor;
    obj.replace(obj.find("o box"), 5, "o " + name);
    if (in_toml) toml.replace(toml.find("name = \"box\""), 12, "name = \"" + name + "\"");
    test::write_text(dir / "box.obj", obj);
    test::write_text(dir / "box.toml", toml);
  };
  for (const std::string evil : {std::string("<!--<script>\u2028"), std::string("tm,x"), std::string("a|b"), std::string("a&amp;"),
                                 std::string(65, 'x')}) {
    with_name(evil);
    expect_error(run_limited("trace box.toml --photons 2000 --quiet --out abs.json", dir), 2,
                 "box.toml:2:8: mesh.file: mesh part '");
    EXPECT_FALSE(fs::exists(dir / "abs.json")) << evil;
  }
  with_name(std::string("a\x01") + "b", false);  // the part is checked before any entry names it
  const auto r = run_limited("inspect box.toml", dir);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("mesh part 'a?b'"), std::string::npos) << r.err;
  with_name("Body_1.001");
  ASSERT_EQ(run_limited("trace box.toml --photons 2000 --quiet --out abs.json", dir).exit_code, 0);
  const std::string csv = test::read_text(dir / "abs.csv");
  EXPECT_NE(csv.find("led,surface,Body_1.001,housing,bias_pos,"), std::string::npos) << csv;
  EXPECT_NE(test::read_text(dir / "abs.md").find("| Body\\_1.001 |"), std::string::npos);
  fs::remove_all(dir);
}

TEST(CliHostile, IntegerOptionsOutsideTheirRangeAreRefusedBeforeTheWork) {
  const auto dir = test::temp_dir("hostile-integers");
  for (const auto& [args, what] : std::vector<std::pair<std::string, std::string>>{
           {"electrons a.json --field f.json --config c.toml --out e --electrons 0", "--electrons: must be a whole number in 100..1000000000, not '0'"},
           {"electrons a.json --field f.json --config c.toml --out e --site-photons -1", "--site-photons: must be a whole number in 0..1000000000000"},
           {"electrons a.json --field f.json --config c.toml --out e --seed -1", "--seed: must be a whole number in 0..9223372036854775807, not '-1'"},
           {"electrons a.json --field f.json --config c.toml --out e --seed 9223372036854775808", "not '9223372036854775808'"},
           {"electrons a.json --field f.json --config c.toml --out e --trajectories 100001", "--trajectories: must be a whole number in 0..100000"},
           {"trace a.toml --out t.json --seed 9223372036854775808", "--seed: must be a whole number"},
           {"capacitance a.toml --out c.json --seed 1e3", "--seed: must be a whole number"},
       })
    expect_error(run_limited(args, dir), 2, what);
  fs::remove_all(dir);
}

TEST(CliHostile, OutputFoldersAreCheckedBeforeTheWork) {
  const auto dir = box_sensor_dir("hostile-outdir");
  test::write_text(dir / "file", "x");
  // view into a missing folder, map and electrons into a file: refused before the rerun trace.
  expect_error(run_limited("view abs.json --sensor box.toml --out missing/v.html", dir), 2, "missing/v.html");
  expect_error(run_limited("map abs.json --sensor box.toml --out file", dir), 2, "file");
  expect_error(run_limited("electrons abs.json --field f.json --config em.toml --out file", dir), 2, "file");
  fs::remove_all(dir);
}

TEST(CliHostile, AKilledFieldsScratchFolderIsRemovedByTheNextRun) {
  const auto dir = box_sensor_dir("hostile-scratch");
  const auto tmp = dir / "tmp";
  fs::create_directories(tmp);
  // A process that has ended: its pid names a folder it left behind (as SIGKILL leaves one).
  const pid_t pid = ::fork();
  if (pid == 0) ::_exit(0);
  ASSERT_GT(pid, 0);
  int status = 0;
  ::waitpid(pid, &status, 0);
  const auto dead = tmp / ("photocharge-field-" + std::to_string(pid) + "-AbC123");
  const auto alive = tmp / ("photocharge-field-" + std::to_string(::getpid()) + "-XyZ789");
  fs::create_directories(dead);
  fs::create_directories(alive);
  test::write_text(dead / "gap.smesh", "left behind");
  const std::string cmd = "cd '" + dir.string() + "' && TMPDIR='" + tmp.string() + "' '" PHOTOCHARGE_BIN "' field box.toml --order 1 --out g 2>/dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  EXPECT_FALSE(fs::exists(dead)) << "a dead process's scratch folder survived";
  EXPECT_TRUE(fs::exists(alive)) << "a live process's scratch folder was removed";
  std::size_t left = 0;
  for (const auto& e : fs::directory_iterator(tmp)) left += e.path() != alive;
  EXPECT_EQ(left, 0u) << "the run left its own scratch folder";
  fs::remove_all(dir);
}

namespace {
/// A VTU DataArray (format="binary": the base64 of its UInt64 byte count, 12 characters, then
/// the base64 of the values) with its first value replaced by `value`.
std::string vtu_with_first_value(const std::string& vtu, const std::string& array, double value) {
  static const std::string k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  const auto tag = vtu.find("Name=\"" + array + "\"");
  const auto start = vtu.find('>', tag) + 1 + 12;
  // The values' first 12 base64 characters are 9 bytes: the first value and one byte more.
  std::string bytes;
  for (std::size_t i = 0; i < 12; i += 4) {
    unsigned n = 0;
    for (int j = 0; j < 4; ++j) n = (n << 6) | static_cast<unsigned>(k.find(vtu[start + i + static_cast<std::size_t>(j)]));
    for (int s : {16, 8, 0}) bytes += static_cast<char>((n >> s) & 255);
  }
  std::memcpy(bytes.data(), &value, 8);
  std::string enc;
  for (std::size_t i = 0; i < 9; i += 3) {
    const unsigned n = (static_cast<unsigned char>(bytes[i]) << 16) | (static_cast<unsigned char>(bytes[i + 1]) << 8) | static_cast<unsigned char>(bytes[i + 2]);
    for (int s : {18, 12, 6, 0}) enc += k[(n >> s) & 63];
  }
  std::string out = vtu;
  out.replace(start, 12, enc);
  return out;
}
}  // namespace

TEST(CliHostile, AFieldWhoseConductorsOrBasisAreNotTheSensorsIsRefused) {
  const auto dir = box_sensor_dir("hostile-field");
  ASSERT_EQ(run_limited("field box.toml --order 1 --out f", dir).exit_code, 0);
  const json f = json::parse(test::read_text(dir / "f.json"));
  ASSERT_EQ(f["conductors"].size(), 2u);  // the TM and the bias_pos box
  const std::string electrons = "electrons abs.json --field bad.json --config em.toml --electrons 1000 --vtm -1:1:1 --out e";
  // Untampered: accepted (the refusals below are about the tampering).
  fs::copy_file(dir / "f.json", dir / "bad.json");
  ASSERT_EQ(run_limited(electrons, dir).exit_code, 0);
  fs::remove_all(dir / "e");
  const std::vector<JsonEdit> cases = {
      {"unknown role", [](json& j) { j["conductors"][1]["role"] = "wizard"; }, "'box' has role 'wizard', not 'bias_pos'"},
      {"swapped role", [](json& j) { j["conductors"][1]["role"] = "bias_neg"; }, "not 'bias_pos'"},
      {"listed twice", [](json& j) { j["conductors"].push_back(j["conductors"][1]); }, "3 conductors where the sensor has 2"},
      {"duplicate in place", [](json& j) { j["conductors"][1] = j["conductors"][0]; }, "'test_mass' is listed twice"},
      {"surfaces changed", [](json& j) { j["conductors"][1]["surfaces"] = json::array({"tm"}); }, "does not list the sensor's surfaces"},
  };
  expect_each_edit_refused(f, cases, dir, electrons, "e");
  // capacitance --field holds it against the sensor too.
  json swapped = f;
  swapped["conductors"][1]["role"] = "injection";
  test::write_text(dir / "bad.json", swapped.dump());
  expect_error(run_limited("capacitance box.toml --field bad.json --target-stderr 0.05 --quiet --out c.json", dir), 2, "not 'bias_pos'");
  EXPECT_FALSE(fs::exists(dir / "c.json"));
  // A basis value far outside [0, 1] in the VTU.
  test::write_text(dir / "bad.json", f.dump());
  test::write_text(dir / "f.vtu.orig", test::read_text(dir / "f.vtu"));
  test::write_text(dir / "f.vtu", vtu_with_first_value(test::read_text(dir / "f.vtu.orig"), "phi_test_mass", 1e308));
  expect_error(run_limited(electrons, dir), 2, "array 'phi_test_mass' has values in");
  EXPECT_FALSE(fs::exists(dir / "e"));
  fs::remove_all(dir);
}

TEST(CliHostile, RatesBeyondWhatTheSourcesEmitAndCapacitancesOfOtherSurfacesAreRefused) {
  const auto dir = box_sensor_dir("hostile-rates");
  ASSERT_EQ(run_limited("field box.toml --order 1 --out f", dir).exit_code, 0);
  ASSERT_EQ(run_limited("electrons abs.json --field f.json --config em.toml --electrons 2000 --vtm -1:1:1 --out e", dir).exit_code, 0);
  test::write_text(dir / "emf.toml", test::read_text(dir / "em.toml") + "[photoemission]\ntransport = \"field\"\nrates = \"e/rates.csv\"\n");
  ASSERT_EQ(run_limited("linearize abs.json --config emf.toml --out p.json", dir).exit_code, 0) << test::read_text(dir / ".stderr");
  auto lines = test::lines(test::read_text(dir / "e" / "rates.csv"));
  auto fields = test::split(lines[1], ',');
  fields[4] = "1e300";
  std::string row;
  for (std::size_t i = 0; i < fields.size(); ++i) row += (i ? "," : "") + fields[i];
  lines[1] = row;
  std::string csv;
  for (const auto& l : lines) csv += l + "\n";
  test::write_text(dir / "e" / "rates.csv", csv);
  expect_error(run_limited("linearize abs.json --config emf.toml --out q.json", dir), 2, "rates.csv:2:5: a rate of");
  EXPECT_FALSE(fs::exists(dir / "q.json"));
  // The discretisation column (the field names its coarse resolution): negative or beyond the
  // source's emission, refused at its column.
  ASSERT_EQ(fields.size(), 8u) << lines[0];
  for (const char* bad : {"-1", "1e300", "nan"}) {
    auto f2 = test::split(lines[2], ',');
    f2[7] = bad;
    std::string edited;
    for (std::size_t i = 0; i < lines.size(); ++i) {
      std::string l = lines[i];
      if (i == 2) {
        l.clear();
        for (std::size_t k = 0; k < f2.size(); ++k) l += (k ? "," : "") + f2[k];
      }
      if (i != 1) edited += l + "\n";
    }
    test::write_text(dir / "e" / "rates.csv", edited);
    expect_error(run_limited("linearize abs.json --config emf.toml --out q.json", dir), 2, "rates.csv:2:8: ");
    EXPECT_FALSE(fs::exists(dir / "q.json")) << bad;
  }
  // A FIELD.json whose coarse resolution is named outside its folder.
  json fj = json::parse(test::read_text(dir / "f.json"));
  fj["mesh"]["coarse"]["mesh_file"] = "../f.coarse.vtu";
  test::write_text(dir / "f.json", fj.dump());
  expect_error(run_limited("electrons abs.json --field f.json --config em.toml --electrons 2000 --vtm -1:1:1 --out e2", dir), 2,
               "f.json: mesh.coarse.mesh_file must name a file beside FIELD.json");
  EXPECT_FALSE(fs::exists(dir / "e2"));
  // CAP.json: every housing surface of the table, no other.
  const json cap = {{"format", "photocharge.capacitance/1"}, {"C_T_pF", 40.0}, {"C_T_stderr_pF", 0.1},
                    {"surfaces", json::array({{{"surface", "box"}, {"C_pF", 40.0}, {"stderr_pF", 0.1}}})}};
  test::write_text(dir / "cap.json", cap.dump());
  ASSERT_EQ(run_limited("linearize abs.json --config em.toml --capacitance cap.json --out c1.json", dir).exit_code, 0);
  json missing = cap, other = cap;
  missing["surfaces"] = json::array();
  other["surfaces"].push_back({{"surface", "elsewhere"}, {"C_pF", 0.0}, {"stderr_pF", 0.1}});
  test::write_text(dir / "cap.json", missing.dump());
  expect_error(run_limited("linearize abs.json --config em.toml --capacitance cap.json --out c2.json", dir), 2, "names no coupling of housing surface 'box'");
  test::write_text(dir / "cap.json", other.dump());
  expect_error(run_limited("linearize abs.json --config em.toml --capacitance cap.json --out c2.json", dir), 2, "'elsewhere' is not a housing surface");
  EXPECT_FALSE(fs::exists(dir / "c2.json"));
  fs::remove_all(dir);
}

TEST(CliHostile, ACheckpointWhoseTriangleTalliesDoNotRefineItsSurfacesIsRefused) {
  const auto dir = box_sensor_dir("hostile-cp-triangles");
  auto r = run_limited("trace box.toml --photons 300000 --quiet --map m.ply --out full.json --checkpoint cp.json --checkpoint-interval 0", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json cp = json::parse(test::read_text(dir / "cp.json"));
  ASSERT_FALSE(cp["triangle"].empty());
  r = run_limited("trace box.toml --photons 300000 --quiet --map m2.ply --out ok.json --resume cp.json", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::vector<JsonEdit> cases = {
      {"halves", [](json& j) { for (auto& v : j["triangle"]) v = 0.5; }, "the tallies do not belong together"},
      {"off the fixed-point grid", [](json& j) { j["triangle"][0] = j["triangle"][0].get<double>() + 1e-12; }, "not a whole number of the tally's unit"},
  };
  expect_each_edit_refused(cp, cases, dir, "trace box.toml --photons 300000 --quiet --map m3.ply --out res.json --resume bad.json", "res.json");
  fs::remove_all(dir);
}

TEST(CliHostile, AnObjectNameTheMeshReaderWouldDropIsRefusedAtItsLine) {
  const auto dir = test::temp_dir("hostile-long-name");
  std::string obj = test::box_in_box_obj(10, 0, 14);
  obj.replace(obj.find("o box"), 5, "o box" + std::string(1100, 'x'));
  test::write_text(dir / "box.obj", obj);
  test::write_text(dir / "box.toml", test::kBoxSensor);
  expect_error(run_limited("inspect box.toml", dir), 2, "box.obj:22:3: an object or group name of 1103 bytes; at most 1023");
  // "o box 2" would reach the sensor as "box" (and merge with any other "box ..." part).
  obj = test::box_in_box_obj(10, 0, 14);
  obj.replace(obj.find("o box"), 5, "o box 2");
  test::write_text(dir / "box.obj", obj);
  expect_error(run_limited("inspect box.toml", dir), 2,
               "box.obj:22:6: an object or group name with a space: the mesh reader keeps only its first word ('box'); join the words with '_'");
  fs::remove_all(dir);
}

TEST(CliHostile, APlantRefusesRatesTracedForAnotherTableFieldOrEmissionConfig) {
  const auto dir = box_sensor_dir("hostile-rates-cache");
  ASSERT_EQ(run_limited("field box.toml --order 1 --out f", dir).exit_code, 0);
  ASSERT_EQ(run_limited("field box.toml --order 1 --max-edge-mm 1.5 --out g", dir).exit_code, 0);
  ASSERT_EQ(run_limited("electrons abs.json --field f.json --config em.toml --electrons 2000 --vtm -1:1:1 --out e", dir).exit_code, 0);
  const std::string field_keys = "[photoemission]\ntransport = \"field\"\nrates = \"e/rates.csv\"\n";
  // The configuration it was traced with (another LED power: the rates are per watt) and its field.
  test::write_text(dir / "same.toml", "[electrodes]\nbias_V = 1.0\n[sources.led]\npower_nW = 35.0\n" + field_keys + "field = \"f.json\"\n");
  ASSERT_EQ(run_limited("linearize abs.json --config same.toml --out p.json", dir).exit_code, 0) << test::read_text(dir / ".stderr");
  // Another table of the same mesh (another seed: other numbers), other yields, another field.
  ASSERT_EQ(run_limited("trace box.toml --photons 20000 --seed 7 --quiet --out other.json", dir).exit_code, 0);
  expect_error(run_limited("linearize other.json --config same.toml --out q.json", dir), 2, "e/rates.csv: was traced from another absorption table");
  test::write_text(dir / "yield.toml", test::read_text(dir / "em.toml") + field_keys + "quantum_yield.test_mass = 4e-5\n");
  expect_error(run_limited("linearize abs.json --config yield.toml --out q.json", dir), 2, "was traced with other emission settings");
  test::write_text(dir / "phases.toml", test::read_text(dir / "em.toml") + field_keys + "[electrons]\nphases = 32\n");
  expect_error(run_limited("linearize abs.json --config phases.toml --out q.json", dir), 2, "was traced with other emission settings");
  test::write_text(dir / "field.toml", test::read_text(dir / "em.toml") + field_keys + "field = \"g.json\"\n");
  expect_error(run_limited("linearize abs.json --config field.toml --out q.json", dir), 2, "is not the field e/rates.csv was traced through");
  EXPECT_FALSE(fs::exists(dir / "q.json"));
  // A rates folder written without the fingerprints is refused, not trusted.
  json ej = json::parse(test::read_text(dir / "e" / "electrons.json"));
  ej["provenance"].erase("emission_sha256");
  test::write_text(dir / "e" / "electrons.json", ej.dump());
  expect_error(run_limited("linearize abs.json --config same.toml --out q.json", dir), 2, "records no fingerprints");
  fs::remove_all(dir);
}

TEST(CliHostile, AFieldOnAFullTemporaryFolderSaysSo) {
  const auto dir = box_sensor_dir("hostile-full-tmp");
  fs::create_directories(dir / "small");
  // A 1 MiB tmpfs, filled, as TMPDIR: in a private mount namespace (root, or a user namespace).
  const std::string script = "cd '" + dir.string() +
                             "' && unshare -rm sh -c 'mount -t tmpfs -o size=1m tmpfs small || exit 77; "
                             "dd if=/dev/zero of=small/fill bs=4096 2>/dev/null; TMPDIR=\"$PWD/small\" \"$0\" field box.toml --order 1 --out f "
                             "2>err.txt; echo $? > rc.txt' '" PHOTOCHARGE_BIN "' 2>/dev/null";
  const int status = std::system(script.c_str());
  if (!fs::exists(dir / "rc.txt") || (WIFEXITED(status) && WEXITSTATUS(status) == 77)) GTEST_SKIP() << "no private tmpfs here (unshare -rm, mount)";
  EXPECT_EQ(std::stoi(test::read_text(dir / "rc.txt")), 1);
  const std::string err = test::read_text(dir / "err.txt");
  EXPECT_EQ(test::line_count(err), 1) << err;
  EXPECT_NE(err.find("photocharge: error: the temporary folder "), std::string::npos) << err;
  EXPECT_NE(err.find(" is full ("), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(dir / "f.json"));
  fs::remove_all(dir);
}

TEST(CliHostile, AStudyOnASmallTestMassRefusesAnUnresolvedFieldAndTakesAFinerMesh) {
  // A 3 mm TM in a 10 mm box: at the default mesh size (half the 3.5 mm gap) the two resolutions'
  // C_T differ by ~30 %: the study reports the field as not computed; [field] max_edge_mm resolves it.
  const auto dir = test::temp_dir("hostile-study-mesh");
  std::string sensor = test::kBoxSensor;
  sensor.replace(sensor.find("[0.0, 0.0, 12.5]"), 16, "[0.0, 0.0, 4.5]");
  test::write_text(dir / "box.obj", test::box_in_box_obj(1.5, 0, 5));
  test::write_text(dir / "box.toml", sensor);
  test::write_text(dir / "em.toml", "[electrodes]\nbias_V = 1.0\n[sources.led]\npower_nW = 20.0\n");
  test::write_text(dir / "s.toml", kScenario);
  const std::string study = "[geometry]\nsensor = \"box.toml\"\n[emission]\nconfig = \"em.toml\"\n[trace]\nphotons = 20000\n"
                            "[scenarios]\nlinear = [\"s.toml\"]\nphotoemission = []\n[field]\nelectrons = 1000\nvtm_min_V = -1.0\nvtm_step_V = 1.0\nvtm_max_V = 1.0\n";
  test::write_text(dir / "coarse.toml", study);
  test::write_text(dir / "fine.toml", study + "max_edge_mm = 0.5\n");
  auto r = run_limited("run coarse.toml --out c --figures none", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  json sj = json::parse(test::read_text(dir / "c" / "study.json"));
  EXPECT_FALSE(sj["field"]["ran"].get<bool>());
  EXPECT_NE(sj["field"]["not_run"].get<std::string>().find("the field is not resolved"), std::string::npos) << sj["field"];
  r = run_limited("run fine.toml --out f --figures none", dir, 120);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  sj = json::parse(test::read_text(dir / "f" / "study.json"));
  EXPECT_TRUE(sj["field"]["ran"].get<bool>()) << sj["field"];
  const json fj = json::parse(test::read_text(dir / "f" / "field" / "field.json"));
  EXPECT_DOUBLE_EQ(fj["mesh"]["max_edge_m"].get<double>(), 0.5e-3);
  fs::remove_all(dir);
}
