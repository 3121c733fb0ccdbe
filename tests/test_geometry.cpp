// Geometry: the GRS generator's invariants, analytic pairing, mesh checks, export/import.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "photocharge/io/sensor_io.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/geometry/grs.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/common/units.hpp"
#include "support.hpp"

using namespace photocharge;
constexpr double mm = 1e-3, mm2 = 1e-6;

namespace {
std::map<std::string, double> areas_by_name(const SensorModel& m) {
  std::map<std::string, double> a;
  const auto v = m.surface_areas_m2();
  for (std::size_t s = 0; s < m.surfaces.size(); ++s) a[m.surfaces[s].name] = v[s];
  return a;
}
const PairGeometry* find_pair(const Pairing& p, const std::string& name) {
  for (const auto& g : p.pairs)
    if (g.housing == name) return &g;
  return nullptr;
}
}  // namespace

TEST(Grs, DefaultHas18ElectrodesWithTheirRolesAndAreas) {
  const GrsConfig c = default_grs_config();
  const SensorModel m = build_grs(c);
  ASSERT_EQ(c.electrodes.size(), 18u);
  std::map<Electrode, int> roles;
  for (const auto& s : m.surfaces)
    if (s.body == Body::housing && s.name.find("wall") == std::string::npos && s.name.find("groove") == std::string::npos)
      ++roles[s.electrode];
  EXPECT_EQ(roles[Electrode::sensing], 8);
  EXPECT_EQ(roles[Electrode::injection], 6);
  EXPECT_EQ(roles[Electrode::bias_pos], 2);
  EXPECT_EQ(roles[Electrode::bias_neg], 2);
  const auto a = areas_by_name(m);
  EXPECT_NEAR(a.at("x_pos_sense_1"), 14.5 * 36.0 * mm2, 1e-12);
  EXPECT_NEAR(a.at("y_neg_sense_2"), 38.2 * 7.1 * mm2, 1e-12);
  EXPECT_NEAR(a.at("y_pos_inj"), 38.2 * 16.0 * mm2, 1e-12);
  EXPECT_NEAR(a.at("z_neg_bias_1"), 6.5 * 37.0 * mm2, 1e-12);
  EXPECT_NEAR(a.at("z_pos_inj_2"), 16.0 * 12.0 * mm2, 1e-12);
  EXPECT_NEAR(a.at("tm"), 6 * 46.0 * 46.0 * mm2, 1e-12);
  EXPECT_EQ(m.surfaces[m.find_surface("z_neg_bias_1")].electrode, Electrode::bias_pos);
  EXPECT_EQ(m.surfaces[m.find_surface("z_pos_bias_1")].electrode, Electrode::bias_neg);
  // Electrode centres: the x_pos_sense_2 triangles sit at x = +27 mm, y in [2.75, 17.25] mm.
  const int s = m.find_surface("x_pos_sense_2");
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    if (m.triangle_surface[t] != s) continue;
    const auto c3 = m.triangle_centroid(t);
    EXPECT_NEAR(c3.x(), 27.0 * mm, 1e-12);
    EXPECT_GT(c3.y(), 2.75 * mm);
    EXPECT_LT(c3.y(), 17.25 * mm);
  }
  // Housing + grooves + ports: the cavity wall area is the box minus the two ports, plus the
  // grooves' extra slanted area.
  double housing = 0;
  for (const auto& [name, area] : a)
    if (name != "tm" && name.find("groove") == std::string::npos) housing += area;
  double groove_plan = 0;
  for (const auto& e : c.electrodes) groove_plan += (e.rect.size_u_m + 2 * c.groove_width_m) * (e.rect.size_v_m + 2 * c.groove_width_m) - e.rect.size_u_m * e.rect.size_v_m;
  const double box = 2 * (54.0 * 51.8 + 54.0 * 53.0 + 51.8 * 53.0) * mm2;
  EXPECT_NEAR(housing + groove_plan, box - 2 * 1.6 * 1.6 * mm2, 1e-10);
}

TEST(Grs, DefaultPairsAreThe24ElectrodesAndWallsWithConfiguredGaps) {
  const SensorModel m = build_grs(default_grs_config());
  const Pairing p = compute_pairs(m);
  ASSERT_EQ(p.pairs.size(), 24u);
  double tm_total = 0;
  for (const auto& g : p.pairs) {
    EXPECT_EQ(g.housing.find("groove"), std::string::npos) << g.housing;
    tm_total += g.tm_area_m2;
    const char axis = g.housing[0] == 'w' ? g.housing[5] : g.housing[0];
    const double gap = axis == 'x' ? 4.0 : axis == 'y' ? 2.9 : 3.5;
    EXPECT_NEAR(g.gap_m, gap * mm, 1e-12) << g.housing;
    EXPECT_GT(g.housing_area_m2, 0) << g.housing;
  }
  // Every TM face fully paired.
  EXPECT_NEAR(tm_total, 6 * 46.0 * 46.0 * mm2, 1e-12);
  // Every TM face is paired at its gap: the parallel-plate sum in closed form,
  // eps0 (46 mm)^2 2 (1/4.0 + 1/2.9 + 1/3.5) / mm = 33.0 pF.
  const double closed = 8.8541878128e-12 * 46.0 * 46.0 * mm2 * 2 * (1 / 4.0 + 1 / 2.9 + 1 / 3.5) / mm;
  EXPECT_NEAR(p.capacitance_F, closed, 1e-9 * closed);
  EXPECT_NEAR(closed, 33.0e-12, 0.05e-12);
  // An electrode's housing-side area is exactly the electrode: it fully faces the TM.
  EXPECT_NEAR(find_pair(p, "x_pos_sense_1")->housing_area_m2, 14.5 * 36.0 * mm2, 1e-12);
}

TEST(Grs, RefinementChangesNeitherAreasNorPairs) {
  GrsConfig coarse = default_grs_config(), fine = default_grs_config();
  coarse.max_edge_m = 8 * mm;
  fine.max_edge_m = 1.5 * mm;
  const SensorModel a = build_grs(coarse), b = build_grs(fine);
  EXPECT_GT(b.triangles.size(), 3 * a.triangles.size());
  const auto aa = areas_by_name(a), ab = areas_by_name(b);
  for (const auto& [name, area] : aa) EXPECT_NEAR(area, ab.at(name), 1e-12 + 1e-9 * area) << name;
  const Pairing pa = compute_pairs(a), pb = compute_pairs(b);
  ASSERT_EQ(pa.pairs.size(), pb.pairs.size());
  for (std::size_t i = 0; i < pa.pairs.size(); ++i) {
    EXPECT_EQ(pa.pairs[i].housing, pb.pairs[i].housing);
    EXPECT_NEAR(pa.pairs[i].tm_area_m2, pb.pairs[i].tm_area_m2, 1e-13);
    EXPECT_NEAR(pa.pairs[i].housing_area_m2, pb.pairs[i].housing_area_m2, 1e-13);
    EXPECT_NEAR(pa.pairs[i].gap_m, pb.pairs[i].gap_m, 1e-13);
  }
  EXPECT_NEAR(pa.capacitance_F, pb.capacitance_F, 1e-9 * pa.capacitance_F);
}

TEST(Grs, RejectsOverlappingElectrodesAndElectrodesOffTheWall) {
  GrsConfig c = default_grs_config();
  c.electrodes[1].rect.center_u_m = c.electrodes[0].rect.center_u_m + 5 * mm;
  EXPECT_THROW(build_grs(c), InputError);
  c = default_grs_config();
  c.electrodes[0].rect.center_v_m = 20 * mm;  // 36 mm tall electrode leaves the 53 mm wall
  EXPECT_THROW(build_grs(c), InputError);
  c = default_grs_config();
  c.ports[0].rect.center_u_m = 15 * mm;  // onto a bias electrode
  c.ports[0].rect.center_v_m = 0;
  EXPECT_THROW(build_grs(c), InputError);
  c = default_grs_config();
  c.gap_y_m = -1 * mm;
  EXPECT_THROW(build_grs(c), InputError);
}

// A 10 mm TM cube centred in a 16 mm box (3 mm gaps) whose top wall is two electrodes split at x = 0.
TEST(Pairing, CubeInBoxWithSplitTopWall) {
  GrsConfig c;
  c.tm_size_m = 10 * mm;
  c.gap_x_m = c.gap_y_m = c.gap_z_m = 3 * mm;
  c.groove_width_m = 0;
  c.max_edge_m = 2.5 * mm;
  c.gold = default_grs_config().gold;
  c.electrodes = {{"top_a", Electrode::bias_pos, {Face::z_pos, -4 * mm, 0, 8 * mm, 16 * mm}},
                  {"top_b", Electrode::bias_neg, {Face::z_pos, 4 * mm, 0, 8 * mm, 16 * mm}}};
  const SensorModel m = build_grs(c);
  const Pairing p = compute_pairs(m);
  ASSERT_EQ(p.pairs.size(), 7u);  // 5 walls + 2 electrodes (the +z wall remainder is empty)
  for (const char* name : {"top_a", "top_b"}) {
    const auto* g = find_pair(p, name);
    ASSERT_NE(g, nullptr);
    EXPECT_NEAR(g->tm_area_m2, 50 * mm2, 1e-15);
    EXPECT_NEAR(g->housing_area_m2, 50 * mm2, 1e-15);
    EXPECT_NEAR(g->gap_m, 3 * mm, 1e-15);
  }
  const auto* wall = find_pair(p, "wall_x_neg");
  ASSERT_NE(wall, nullptr);
  EXPECT_NEAR(wall->tm_area_m2, 100 * mm2, 1e-15);
  EXPECT_NEAR(wall->housing_area_m2, 100 * mm2, 1e-15);  // the part of the 16 x 16 wall facing the TM
  EXPECT_NEAR(p.capacitance_F, units::epsilon0_F_per_m * 600 * mm2 / (3 * mm), 1e-9 * p.capacitance_F);
  // Triangles facing nothing: housing wall corners beside the TM belong to no pair.
  int unpaired_housing = 0;
  for (std::size_t t = 0; t < m.triangles.size(); ++t)
    unpaired_housing += m.surfaces[m.triangle_surface[t]].body == Body::housing && p.triangle_pair[t] < 0;
  EXPECT_GT(unpaired_housing, 0);
}

TEST(MeshChecks, DefaultSensorIsClean) {
  SensorModel m = build_grs(default_grs_config());
  const MeshChecks c = check_mesh(m, true);
  EXPECT_TRUE(c.test_mass_closed);
  EXPECT_TRUE(c.test_mass_outward);
  EXPECT_TRUE(c.housing_faces_cavity);
  EXPECT_EQ(c.self_intersections, 0);
  EXPECT_EQ(c.degenerate_triangles, 0);
  EXPECT_EQ(c.non_manifold_edges, 0);
  EXPECT_TRUE(c.warnings.empty());
}

TEST(MeshChecks, FindsAnOpenTestMass) {
  SensorModel m = build_grs(default_grs_config());
  for (std::size_t t = 0; t < m.triangles.size(); ++t)
    if (m.triangle_surface[t] == 0) {
      m.triangles.erase(m.triangles.begin() + static_cast<long>(t));
      m.triangle_surface.erase(m.triangle_surface.begin() + static_cast<long>(t));
      break;
    }
  EXPECT_FALSE(check_mesh(m, true).test_mass_closed);
}

TEST(MeshChecks, FixesAFlippedTestMassAndAFlippedWall) {
  SensorModel m = build_grs(default_grs_config());
  const int wall = m.find_surface("wall_y_pos");
  for (std::size_t t = 0; t < m.triangles.size(); ++t)
    if (m.triangle_surface[t] == 0 || m.triangle_surface[t] == wall) std::swap(m.triangles[t][1], m.triangles[t][2]);
  const MeshChecks c = check_mesh(m, true);
  EXPECT_TRUE(c.test_mass_closed);
  EXPECT_TRUE(c.test_mass_outward);
  EXPECT_EQ(c.warnings.size(), 2u);
  // Fixed in place: the TM's +z face normal points up again, the +y wall's towards -y.
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    if (m.triangle_surface[t] == 0 && m.triangle_centroid(t).z() > 22.9 * mm) EXPECT_GT(m.triangle_normal(t).z(), 0.99);
    if (m.triangle_surface[t] == wall) EXPECT_LT(m.triangle_normal(t).y(), -0.99);
  }
  EXPECT_EQ(compute_pairs(m).pairs.size(), 24u);
}

TEST(MeshChecks, FindsSelfIntersections) {
  SensorModel m = build_grs(default_grs_config());
  // A triangle piercing the TM's +z face.
  const int base = static_cast<int>(m.vertices_m.size());
  m.vertices_m.push_back({0, 0, 20 * mm});
  m.vertices_m.push_back({1 * mm, 0, 25 * mm});
  m.vertices_m.push_back({0, 1 * mm, 25 * mm});
  m.triangles.push_back({base, base + 1, base + 2});
  m.triangle_surface.push_back(m.find_surface("wall_z_pos"));
  EXPECT_GE(check_mesh(m, false).self_intersections, 1);
}

class RoundTrip : public ::testing::TestWithParam<std::string> {};

TEST_P(RoundTrip, ExportImportKeepsNamesAreasAndPairs) {
  const auto dir = test::temp_dir("roundtrip");
  const SensorModel m = build_grs(default_grs_config());
  const std::string mesh = "sensor." + GetParam();
  export_mesh(m, (dir / mesh).string(), GetParam(), units::mm);
  test::write_text(dir / "sensor.toml", io::sensor_toml(m, mesh, "mm"));
  const io::LoadedSensor back = io::read_sensor((dir / "sensor.toml").string());
  const auto a = areas_by_name(m), b = areas_by_name(back.model);
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, area] : a) EXPECT_NEAR(b.at(name), area, 1e-6 * area) << name;  // float storage
  const Pairing pa = compute_pairs(m), pb = compute_pairs(back.model);
  ASSERT_EQ(pa.pairs.size(), pb.pairs.size());
  for (std::size_t i = 0; i < pa.pairs.size(); ++i) {
    EXPECT_EQ(pa.pairs[i].housing, pb.pairs[i].housing);
    EXPECT_NEAR(pa.pairs[i].tm_area_m2, pb.pairs[i].tm_area_m2, 1e-6 * pa.pairs[i].tm_area_m2);
    EXPECT_NEAR(pa.pairs[i].gap_m, pb.pairs[i].gap_m, 1e-6 * pa.pairs[i].gap_m);
  }
  ASSERT_EQ(back.model.sources.size(), 2u);
  EXPECT_NEAR((back.model.sources[0].direction - m.sources[0].direction).norm(), 0, 1e-9);
  std::filesystem::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Formats, RoundTrip, ::testing::Values("obj", "glb", "stl"));

TEST(Import, SinglePartPlyAndStlTakeTheFileName) {
  const auto dir = test::temp_dir("ply");
  // A unit cube, 12 triangles, as ASCII PLY.
  std::string ply = "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 12\nproperty list uchar int vertex_indices\nend_header\n";
  for (int i = 0; i < 8; ++i) ply += std::to_string(i & 1) + " " + std::to_string((i >> 1) & 1) + " " + std::to_string((i >> 2) & 1) + "\n";
  const int f[12][3] = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4}, {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  for (const auto& t : f) ply += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  test::write_text(dir / "cube.ply", ply);
  const auto parts = import_mesh((dir / "cube.ply").string(), 1e-2);
  ASSERT_EQ(parts.size(), 1u);
  EXPECT_EQ(parts[0].name, "cube");
  SensorModel m;
  m.surfaces.push_back({"cube", Body::test_mass, Electrode::ground, 0});
  append_parts(m, parts, {0});
  EXPECT_NEAR(m.surface_areas_m2()[0], 6e-4, 1e-12);
  const MeshChecks c = check_mesh(m, true);
  EXPECT_TRUE(c.test_mass_closed);
  EXPECT_TRUE(c.test_mass_outward);
  // Binary PLY (assimp's exporter) of the default sensor: one part, the same total area.
  const SensorModel grs = build_grs(default_grs_config());
  export_mesh(grs, (dir / "grs.ply").string(), "ply", units::mm);
  const auto ply_parts = import_mesh((dir / "grs.ply").string(), units::mm);
  ASSERT_EQ(ply_parts.size(), 1u);
  SensorModel back;
  back.surfaces.push_back({"grs", Body::housing, Electrode::ground, 0});
  append_parts(back, ply_parts, {0});
  double a = 0;
  for (double x : grs.surface_areas_m2()) a += x;
  EXPECT_NEAR(back.surface_areas_m2()[0], a, 1e-6 * a);
  EXPECT_EQ(back.triangles.size(), grs.triangles.size());
  // A malformed header is an error, not a hang.
  test::write_text(dir / "bad.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float xp\nroperty float y\nend_header\n");
  EXPECT_THROW(import_mesh((dir / "bad.ply").string(), 1.0), InputError);
  std::filesystem::remove_all(dir);
}
