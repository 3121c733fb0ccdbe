// The real binary: `photocharge field` on the default sensor (against the walk on spheres of the
// shipped CAP.json; the VTU read back by python3-meshio and by the library's reader) and on bad
// inputs (one line, exit 2, nothing written).
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "photocharge/io/field_io.hpp"
#include "support.hpp"

using namespace photocharge;
using nlohmann::json;
namespace fs = std::filesystem;

TEST(CliField, DefaultSensorAgreesWithTheWalkOnSpheresAndItsVtuReadsInMeshio) {
  const auto dir = test::temp_dir("field");
  ASSERT_EQ(test::run("geometry --out sensor", dir).exit_code, 0);
  auto r = test::run("field sensor/sensor.toml --out f", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("C_T = "), std::string::npos) << r.err;
  const json f = json::parse(test::read_text(dir / "f.json"));
  const json w = json::parse(test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/capacitance.json"));
  EXPECT_EQ(f["schema"], "photocharge.field/1");
  EXPECT_EQ(f["order"], 2);
  const json& c = f["capacitance"];
  // C_T and every electrode's coupling within 3 combined standard uncertainties of the walk on
  // spheres (its stderr; the FEM's two-resolution estimate), and C_T within 0.5 %.
  const double ct = c["C_T_pF"], ct_est = c["C_T_discretisation_pF"], wt = w["C_T_pF"], wse = w["C_T_stderr_pF"];
  EXPECT_LE(std::abs(ct - wt), 3 * std::hypot(ct_est, wse)) << ct << " +- " << ct_est << " vs " << wt << " +- " << wse;
  EXPECT_LE(std::abs(ct / wt - 1), 5e-3);
  std::map<std::string, json> wos;
  for (const auto& s : w["surfaces"]) wos[s["surface"]] = s;
  // The couplings are a family of N comparisons: each at the two-sided z whose family-wise false
  // alarm rate is that of one 3-sigma test (0.27 %): 2 N Q(z) = 0.0027 (Sidak), z = 4.0 for N = 40.
  const double family = static_cast<double>(c["tm_coupling"].size());
  double lo = 3, hi = 8;
  for (int i = 0; i < 100; ++i) {
    const double z = 0.5 * (lo + hi);
    (family * std::erfc(z / std::sqrt(2.0)) > 0.0027 ? lo : hi) = z;
  }
  const double z_family = lo;
  int electrodes = 0;
  for (const auto& k : c["tm_coupling"]) {
    const auto it = wos.find(k["surface"]);
    ASSERT_NE(it, wos.end()) << k["surface"];
    const double a = k["C_pF"], ae = k["discretisation_pF"], b = it->second["C_pF"], be = it->second["stderr_pF"];
    EXPECT_LE(std::abs(a - b), z_family * std::hypot(ae, be)) << k["surface"] << ": " << a << " +- " << ae << " vs " << b << " +- " << be;
    electrodes += k["electrode"] != "ground";
  }
  EXPECT_EQ(electrodes + 1, static_cast<int>(f["conductors"].size()));
  // The Maxwell matrix: symmetric, off-diagonals negative, each row's sum (the coupling to the
  // reference) not negative beyond the discretisation estimate.
  const json& m = c["maxwell_pF"];
  const json& me = c["maxwell_discretisation_pF"];
  const std::size_t n = m.size();
  for (std::size_t i = 0; i < n; ++i) {
    double row = 0, row_err = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const double mij = m[i][j], mji = m[j][i];
      EXPECT_NEAR(mij, mji, 1e-9 * std::abs(double(m[i][i])));
      if (i != j) EXPECT_LT(mij, 0) << i << " " << j;
      row += mij;
      row_err += double(me[i][j]);
    }
    EXPECT_GE(row, -row_err) << i;
  }
  EXPECT_NEAR(double(c["ground_sum_pF"]) + double(c["outside_pF"]) - double(m[0][0]) + [&] {
    double s = 0;
    for (std::size_t j = 1; j < n; ++j) s -= double(m[0][j]);
    return s;
  }(), 0.0, 1e-9 * ct);

  // meshio (Debian's python3-meshio) reads the VTU: the node and cell counts and one array per
  // conductor, whose sums equal those of the library's reader.
  const io::LoadedField lf = io::read_field((dir / "f.json").string());
  ASSERT_EQ(lf.basis.size(), n);
  test::write_text(dir / "read.py",
                   "import sys, meshio\n"
                   "m = meshio.read(sys.argv[1])\n"
                   "print(len(m.points), sum(len(c.data) for c in m.cells), ' '.join(c.type for c in m.cells))\n"
                   "for k in sorted(m.point_data): print(k, repr(float(m.point_data[k].sum())), float(m.point_data[k].min()), float(m.point_data[k].max()))\n");
  const int status = std::system(("cd '" + dir.string() + "' && /usr/bin/python3 read.py f.vtu >py.out 2>py.err").c_str());
  ASSERT_EQ(status, 0) << test::read_text(dir / "py.err");
  const std::string py_out = test::read_text(dir / "py.out");
  const auto out = test::lines(py_out);
  ASSERT_EQ(out.size(), n + 1) << py_out;
  EXPECT_EQ(out[0], std::to_string(std::size_t(f["mesh"]["nodes"])) + " " + std::to_string(std::size_t(f["mesh"]["tetrahedra"])) + " tetra10");
  std::map<std::string, double> sums;
  for (std::size_t k = 0; k < n; ++k) sums["phi_" + lf.conductors[k].name] = lf.basis[k].sum();
  for (std::size_t i = 1; i < out.size(); ++i) {
    const auto parts = test::split(out[i], ' ');
    ASSERT_EQ(parts.size(), 4u) << out[i];
    ASSERT_TRUE(sums.count(parts[0])) << parts[0];
    EXPECT_NEAR(std::stod(parts[1]), sums[parts[0]], 1e-12 * std::abs(sums[parts[0]])) << parts[0];
    // Each basis potential within [0, 1] (the maximum principle) up to the P2 overshoot.
    EXPECT_GE(std::stod(parts[2]), -0.05) << parts[0];
    EXPECT_LE(std::stod(parts[3]), 1.05) << parts[0];
  }
}

// Run after the default sensor's field: inspect and capacitance put the two methods side by side.
TEST(CliField, InspectAndCapacitanceShowBothMethodsAndRefuseAFieldOfAnotherMesh) {
  const auto dir = test::temp_dir("field-side");
  ASSERT_EQ(test::run("geometry --out sensor", dir).exit_code, 0);
  auto r = test::run("field sensor/sensor.toml --max-edge-mm 2.9 --out f --slice z=0 --slice y=-10.5 --vtm-V 0.3", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // The slice figures (when matplotlib is there: it is in scripts/setup).
  for (const char* png : {"f.slice-z0mm.png", "f.slice-y-10.5mm.png"}) {
    ASSERT_TRUE(fs::exists(dir / png)) << png << "\n" << r.err;
    EXPECT_GT(fs::file_size(dir / png), 20000u) << png;
  }
  // The same files for another thread count (the assembly adds in cell order).
  r = test::run("field sensor/sensor.toml --max-edge-mm 2.9 --out g --threads 1", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(test::read_text(dir / "f.vtu"), test::read_text(dir / "g.vtu"));
  EXPECT_EQ(test::read_text(dir / "f.coarse.vtu"), test::read_text(dir / "g.coarse.vtu"));
  {
    json a = json::parse(test::read_text(dir / "f.json")), b = json::parse(test::read_text(dir / "g.json"));
    EXPECT_EQ(a["capacitance"], b["capacitance"]);
    EXPECT_EQ(a["mesh"]["coarse"]["mesh_file"], "f.coarse.vtu");  // each names its own coarse resolution
    EXPECT_EQ(b["mesh"]["coarse"]["mesh_file"], "g.coarse.vtu");
    a["mesh"]["coarse"].erase("mesh_file");
    b["mesh"]["coarse"].erase("mesh_file");
    EXPECT_EQ(a["mesh"], b["mesh"]);
  }
  r = test::run("inspect sensor/sensor.toml --json --capacitance " PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/capacitance.json --field f.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  const json& rows = j["field_comparison"]["rows"];
  ASSERT_GE(rows.size(), 2u);
  EXPECT_EQ(rows[0]["quantity"], "C_T");
  const double sigma = rows[0]["difference_sigma"];
  EXPECT_NEAR(sigma, (double(rows[0]["fem_pF"]) - double(rows[0]["walk_on_spheres_pF"])) /
                         std::hypot(double(rows[0]["fem_discretisation_pF"]), double(rows[0]["walk_on_spheres_stderr_pF"])),
              1e-12);
  EXPECT_EQ(j["fem_capacitance"]["C_T_pF"], json::parse(test::read_text(dir / "f.json"))["capacitance"]["C_T_pF"]);
  r = test::run("inspect sensor/sensor.toml --capacitance " PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/capacitance.json --field f.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("walk on spheres (pF)      finite elements (pF)"), std::string::npos) << r.out;
  r = test::run("capacitance sensor/sensor.toml --target-stderr 0.02 --field f.json --out c.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(test::read_text(dir / "c.json"))["field_comparison"]["rows"][0]["quantity"], "C_T");
  // A FIELD.json of another mesh: one line, exit 2, no CAP.json.
  json other = json::parse(test::read_text(dir / "f.json"));
  other["provenance"]["mesh_sha256"] = std::string(64, '0');
  test::write_text(dir / "other.json", other.dump());
  r = test::run("capacitance sensor/sensor.toml --field other.json --out d.json", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("other.json: was computed for another mesh"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "d.json"));
}

TEST(CliField, BadInputsGetOneLineExitTwoAndNothingWritten) {
  const auto dir = test::temp_dir("field-bad");
  ASSERT_EQ(test::run("geometry --out sensor", dir).exit_code, 0);
  test::write_text(dir / "scene.obj", test::kCubeObj);
  test::write_text(dir / "plate.toml", test::kSensor);
  struct Case {
    std::string args, message;
  };
  const std::vector<Case> cases = {
      {"field sensor/sensor.toml --out f --order 3", "--order must be 1 or 2"},
      {"field sensor/sensor.toml --out f --max-edge-mm 5", "is below the mesh size --max-edge-mm"},
      {"field sensor/sensor.toml --out f --max-edge-mm -1", "--max-edge-mm must be positive"},
      {"field sensor/sensor.toml --out f --max-edge-mm 1 --rim-edge-mm 2", "--rim-edge-mm must not exceed --max-edge-mm"},
      {"field sensor/sensor.toml --out f --max-edge-mm 0.02", "GiB"},
      {"field plate.toml --out f", "does not enclose the TM"},
      {"field missing.toml --out f", "missing.toml"},
      {"field sensor/sensor.toml --out f --slice w=3", "--slice must be AXIS=MM"},
      {"field sensor/sensor.toml --out f --slice z=abc", "--slice must be AXIS=MM with a finite position"},
      {"field sensor/sensor.toml --out f --slice z=999", "does not cross the sensor"},
      {"field sensor/sensor.toml --out f --slice z=0 --bias-V nan", "--bias-V"},
  };
  for (const auto& c : cases) {
    const auto r = test::run(c.args, dir);
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find("photocharge: error: "), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(c.message), std::string::npos) << c.args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(dir / "f.json")) << c.args;
    EXPECT_FALSE(fs::exists(dir / "f.vtu")) << c.args;
  }
}
