// SIGINT / SIGTERM midway through trace, simulate and run: a clear message, exit 1, and no
// partial output file (outputs are written to a temporary name and renamed when complete).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;

namespace {
/// Starts `photocharge <args>` in the background, sends `sig` after `delay` seconds, returns
/// the exit status and stderr.
test::RunResult interrupt(const std::string& args, const std::filesystem::path& dir, const char* sig, double delay,
                          const std::string& wait_for = "") {
  // With wait_for, the signal goes out `delay` seconds after that file appears (at most 120 s).
  const std::string wait = wait_for.empty() ? "" : "n=0; while [ ! -f '" + wait_for + "' ] && [ $n -lt 1200 ]; do sleep 0.1; n=$((n+1)); done; ";
  const std::string script = "'" PHOTOCHARGE_BIN "' " + args + " 2>err.txt & pid=$!; " + wait + "sleep " + std::to_string(delay) +
                             "; kill -" + sig + " $pid; wait $pid; echo $? > status.txt";
  test::write_text(dir / "go.sh", script);
  const std::string cmd = "cd '" + dir.string() + "' && sh go.sh";
  (void)std::system(cmd.c_str());
  test::RunResult r;
  r.exit_code = std::stoi(test::read_text(dir / "status.txt"));
  r.err = test::read_text(dir / "err.txt");
  return r;
}

bool no_temporaries(const std::filesystem::path& dir) {
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir))
    if (e.path().string().find(".tmp") != std::string::npos) return false;
  return true;
}
}  // namespace

TEST(CliInterrupt, TraceStopsAtTheNextChunkAndWritesNothing) {
  for (const char* sig : {"INT", "TERM"}) {
    SCOPED_TRACE(sig);
    const auto dir = test::temp_dir("int-trace");
    ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
    const auto r = interrupt("trace d/sensor.toml --photons 50000000 --out a.json --quiet", dir, sig, 1.5);
    EXPECT_EQ(r.exit_code, 1) << r.err;
    EXPECT_NE(r.err.find("interrupted; no output was written"), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "a.json"));
    EXPECT_TRUE(no_temporaries(dir));
    std::filesystem::remove_all(dir);
  }
}

TEST(CliInterrupt, SimulateAndRunStopWithoutPartialFiles) {
  const auto dir = test::temp_dir("int-sim");
  // 100 times the paper's run (9e5 s at 1 ms): still running at the signal on any machine.
  std::string src = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/paper/variation.toml");
  const auto at = src.find("duration_s = 9000.0");
  ASSERT_NE(at, std::string::npos);
  src.replace(at, 19, "duration_s = 900000.0");
  test::write_text(dir / "s.toml", src);
  auto r = interrupt("simulate s.toml --out out", dir, "INT", 0.5);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("interrupted"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out/metrics.json"));
  EXPECT_FALSE(std::filesystem::exists(dir / "out/timeseries.csv"));
  r = interrupt("run --out res", dir, "TERM", 2.5);
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "res/report.md"));
  EXPECT_TRUE(no_temporaries(dir));
  std::filesystem::remove_all(dir);
}

TEST(CliInterrupt, ResumedTraceIsBitIdenticalToAnUninterruptedOne) {
  const auto dir = test::temp_dir("resume");
  ASSERT_EQ(test::run("geometry --out d", dir).exit_code, 0);
  const std::string args = "trace d/sensor.toml --photons 3000000 --seed 5 --quiet";
  ASSERT_EQ(test::run(args + " --out full.json", dir).exit_code, 0);
  const auto r = interrupt(args + " --out part.json --checkpoint cp.json --checkpoint-interval 0", dir, "INT", 0.3, "cp.json");
  ASSERT_EQ(r.exit_code, 1) << r.err;
  ASSERT_TRUE(std::filesystem::exists(dir / "cp.json"));
  EXPECT_FALSE(std::filesystem::exists(dir / "part.json"));
  const auto rr = test::run(args + " --out resumed.json --resume cp.json", dir);
  ASSERT_EQ(rr.exit_code, 0) << rr.err;
  const auto a = nlohmann::json::parse(test::read_text(dir / "full.json"));
  const auto b = nlohmann::json::parse(test::read_text(dir / "resumed.json"));
  EXPECT_EQ(a["sources"], b["sources"]);
  EXPECT_EQ(a["wavelength_bins_nm"], b["wavelength_bins_nm"]);
  // A checkpoint of other inputs is refused.
  const auto bad = test::run("trace d/sensor.toml --photons 3000000 --seed 6 --quiet --out x.json --resume cp.json", dir);
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_NE(bad.err.find("written for other inputs"), std::string::npos) << bad.err;
  // The checkpoint has no per-triangle tallies: resuming it into a map would give a partial map.
  const auto map = test::run(args + " --out m.json --map m.ply --resume cp.json", dir);
  EXPECT_EQ(map.exit_code, 2) << map.err;
  EXPECT_NE(map.err.find("--map"), std::string::npos) << map.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "m.ply"));
  EXPECT_FALSE(std::filesystem::exists(dir / "m.json"));
  std::filesystem::remove_all(dir);
}
