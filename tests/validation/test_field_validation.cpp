// The finite-element field against closed forms and an independent method: concentric spheres
// (the potential everywhere and C = 4 pi eps0 a b / (b - a), with the convergence rate), eccentric
// spheres (the image-charge series), a guarded parallel-plate region (|E| = V / d), superposition
// of the basis, and a cube in a box against the walk on spheres.
#include <gtest/gtest.h>

#include <cmath>

#include "../capacitance_meshes.hpp"
#include "record.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/electrostatics/capacitance.hpp"
#include "photocharge/photoelectrons/flight.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/operations/operations.hpp"

namespace photocharge::test {
namespace {

using electrostatics::FieldResult;

FieldResult basis(const SensorModel& m, double gap_m, double edge_m, int order, double rim_edge_m = 0) {
  const auto boundary = electrostatics::gap_boundary(m, gap_m);
  const auto mesh = operations::mesh_gap(boundary, edge_m, rim_edge_m > 0 ? rim_edge_m : edge_m);
  return electrostatics::solve_field_basis(m, mesh, order, 0);
}

/// The largest error of the TM's basis potential at the nodes against (1/r - 1/b) / (1/a - 1/b).
double concentric_max_error(const FieldResult& r, double a, double b) {
  double worst = 0;
  for (std::size_t i = 0; i < r.space.nodes_m.size(); ++i) {
    const double rr = r.space.nodes_m[i].norm();
    const double exact = std::clamp((1 / rr - 1 / b) / (1 / a - 1 / b), 0.0, 1.0);
    worst = std::max(worst, std::abs(r.basis[0][static_cast<Eigen::Index>(i)] - exact));
  }
  return worst;
}

// Radii 10 and 20 mm; the icosphere level and the volume edge halve together, so the mesh size h
// halves from one resolution to the next. The spheres are polyhedra: their vertices lie on the
// sphere, their faces up to (1 - inscribed fraction) r inside it, a geometric error O(h^2) that
// both element orders share, so the potential's error falls as h^2 for P1 and P2 alike.
TEST(Field, ConcentricSpheresPotentialCapacitanceAndConvergence) {
  const double a = 0.010, b = 0.020;
  const double exact_C = spheres(a, b);
  std::vector<double> err_p2, err_c;
  for (int level : {2, 3, 4}) {
    const SensorModel m = concentric(a, b, level, false);
    const double h = (b - a) / std::pow(2.0, level - 1);
    const FieldResult r = basis(m, b - a, h, 2);
    err_p2.push_back(concentric_max_error(r, a, b));
    err_c.push_back(std::abs(r.maxwell_F(0, 0) / exact_C - 1));
    // The matrix of one conductor; the couplings sum to C_T (the reference is all of the housing).
    EXPECT_NEAR(r.tm_coupling_F[1] / r.maxwell_F(0, 0), 1.0, 1e-10);
  }
  // P2 at level 4 (h = 1.25 mm, 5120 faces per sphere): <= 0.5 % of the unit potential, C within 0.3 %.
  VALIDATE_AT_MOST("spheres 10 / 20 mm, P2, h = 1.25 mm: largest potential error at the nodes (of 1 V)", err_p2[2], 5e-3,
                   "(1/r - 1/b) / (1/a - 1/b)");
  VALIDATE_AT_MOST("the same: |C / C_exact - 1|", err_c[2], 3e-3, "C = 4 pi eps0 a b / (b - a)");
  // The rate: each halving of h divides the potential's error by about 4 (order 2: at least 2^1.6).
  for (std::size_t k = 0; k < 2; ++k) {
    VALIDATE_AT_LEAST("potential error ratio, h = " + g(10.0 / std::pow(2.0, static_cast<double>(k) + 1)) + " mm to half of it", err_p2[k] / err_p2[k + 1],
                      std::pow(2.0, 1.6), "order 2 in h (the facets' geometric error): 4, at least 2^1.6");
    VALIDATE_AT_LEAST("capacitance error ratio, h = " + g(10.0 / std::pow(2.0, static_cast<double>(k) + 1)) + " mm to half of it", err_c[k] / err_c[k + 1],
                      std::pow(2.0, 1.6), "order 2 in h: at least 2^1.6");
  }
}

/// C of a sphere (radius a, centre z = d) inside a grounded sphere (radius b, centre 0) by images:
/// a charge at the inner centre raises it to 1 V; each charge inside the inner sphere has its
/// image in the outer sphere (-q b / |z| at b^2 / z), whose image in the inner sphere
/// (-q' a / t at d + a^2 / t, t = z' - d) keeps the inner sphere at 1 V; C is the sum of the
/// charges inside the inner sphere.
double eccentric_images(double a, double b, double d) {
  const double k = 4 * units::pi * units::epsilon0_F_per_m;
  double q = k * a, z = d, total = q;
  for (int i = 0; i < 10000; ++i) {
    const double q1 = -q * b / std::abs(z), z1 = b * b / z;
    const double t = z1 - d;
    q = -q1 * a / std::abs(t);
    z = d + a * a / t;
    total += q;
    if (std::abs(q) < 1e-16 * std::abs(total)) break;
  }
  return total;
}

TEST(Field, EccentricSpheresMatchTheImageSeries) {
  const double a = 0.010, b = 0.020, d = 0.004;
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  m.surfaces.push_back({"outer", Body::housing, Electrode::ground, 0});
  add_sphere(m, a, 4, 0, false);
  for (auto& p : m.vertices_m) p.z() += d;
  add_sphere(m, b, 4, 1, true);
  const double exact = eccentric_images(a, b, d);
  // The series against the concentric closed form at d -> 0 (a check of the series itself).
  EXPECT_NEAR(eccentric_images(a, b, 1e-9) / spheres(a, b), 1.0, 1e-6);
  const FieldResult r = basis(m, b - a - d, 0.00125, 2);
  VALIDATE_REL("spheres 10 / 20 mm, centres 4 mm apart, P2: C", r.maxwell_F(0, 0), exact, 5e-3,
               "image-charge series (converged to 1e-16); 0.5 %");
}

// A slab TM (40 x 40 x 4 mm) 2 mm below the housing's +z wall, whose central 16 x 16 mm is an
// electrode: over the centre the field is the parallel plates' V / d (the fringe fields of the
// slab's edges, 20 mm away, fall as exp(-pi x / d)).
SensorModel guarded_plates(double d) {
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  m.surfaces.push_back({"wall", Body::housing, Electrode::ground, 0});
  m.surfaces.push_back({"electrode", Body::housing, Electrode::bias_pos, 0});
  add_box(m, {0.020, 0.020, 0.002}, 0, false, 10);
  add_box(m, {0.020 + d, 0.020 + d, 0.002 + d}, 1, true, 12, 0.008, 2);
  return m;
}

TEST(Field, GuardedParallelPlatesGiveVOverDAtTheCentre) {
  const double d = 0.002;
  const SensorModel m = guarded_plates(d);
  const FieldResult r = basis(m, d, 0.002, 2, 0.0005);
  ASSERT_EQ(r.conductors.size(), 2u);
  const electrostatics::FieldEvaluator ev(r.space);
  // TM at 1 V, electrode at 0: E = 1 / d along +z; electrode at 1 V, TM at 0: along -z.
  for (const double z : {0.0025, 0.003, 0.0035}) {
    const Eigen::Vector3d p(0.0003, -0.0002, z);
    const Eigen::Vector3d e_tm = ev.field(r.basis[0], p), e_el = ev.field(r.basis[1], p);
    VALIDATE_NEAR("guarded plates (d = 2 mm), TM at 1 V: |E| d at z = " + g(z * 1e3) + " mm (V)", e_tm.norm() * d, 1.0, 1e-3, "V / d of parallel plates; 1e-3");
    EXPECT_NEAR(e_el.norm() * d, 1.0, 1e-3) << z;
    EXPECT_GT(e_tm.z(), 0);
    EXPECT_LT(e_el.z(), 0);
    VALIDATE_NEAR("the potential there (V)", ev.potential(r.basis[0], p), 1 - (z - 0.002) / d, 1e-3, "linear between the plates; 1e-3");
  }
  // The Maxwell matrix: symmetric, off-diagonal negative, rows summing to the coupling to ground.
  EXPECT_NEAR(r.maxwell_F(0, 1) / r.maxwell_F(1, 0), 1.0, 1e-10);
  EXPECT_LT(r.maxwell_F(0, 1), 0);
  EXPECT_GE(r.maxwell_F(0, 0) + r.maxwell_F(0, 1), 0);
  EXPECT_GE(r.maxwell_F(1, 0) + r.maxwell_F(1, 1), 0);
  // The electrode's coupling to the TM: eps0 A / d. At a potential step in a plane facing a
  // parallel plate the TM's charge density is (eps0 V / d) / (1 + exp(pi x / d)) (the strip's
  // conformal map), whose deficit inside the rim equals its excess outside: the coupling is the
  // parallel plates' up to the corners, O(d^2 / A).
  const double area = m.surface_areas_m2()[2];
  const double plates = units::epsilon0_F_per_m * area / d;
  VALIDATE_REL("the electrode's coupling to the TM", -r.maxwell_F(0, 1), plates, 0.02,
               "eps0 A / d (edge deficit and excess cancel); corners O(d^2 / A): 2 %");
}

TEST(Field, SuperpositionOfTheBasisEqualsADirectSolve) {
  const double d = 0.002;
  const SensorModel m = guarded_plates(d);
  const auto boundary = electrostatics::gap_boundary(m, d);
  const auto mesh = operations::mesh_gap(boundary, 0.003, 0.003);
  electrostatics::FieldSolver solver(m, electrostatics::field_space(mesh, 2, static_cast<int>(m.surfaces.size())), 0);
  const Eigen::VectorXd tm = solver.solve({1.0, 0.0}), el = solver.solve({0.0, 1.0});
  const Eigen::VectorXd direct = solver.solve({0.7, -1.3});
  const Eigen::VectorXd sum = 0.7 * tm - 1.3 * el;
  EXPECT_LE((direct - sum).cwiseAbs().maxCoeff(), 1e-10 * direct.cwiseAbs().maxCoeff());
  // The energy form is symmetric and the Maxwell entries follow from it.
  EXPECT_NEAR(solver.energy_form_F(tm, el) / solver.energy_form_F(el, tm), 1.0, 1e-10);
}

// Electrons from the slab's top face under the electrode, in the uniform field V / d: projectile
// motion. Retarding (electrode at -2 V, 1 eV at 30 degrees): back on the TM after t = 2 v_z / a
// at x0 + v_x t; accelerating (+2 V): on the electrode at d = v_z t + a t^2 / 2 with the kinetic
// energy 1 eV + 2 eV.
TEST(Field, ElectronFlightsInAUniformFieldAreProjectiles) {
  const double d = 0.002;
  const SensorModel m = guarded_plates(d);
  const FieldResult r = basis(m, d, 0.002, 1, 0.0005);
  const photoelectrons::FlightMesh fm(r.space);
  const Eigen::Vector3d x0(0.0003, -0.0002, 0.002);
  int face = -1;
  for (std::size_t f = 0; f < r.space.faces.size() && face < 0; ++f) {
    if (r.space.face_marker[f] != 0) continue;
    const auto& t = r.space.faces[f];
    const Eigen::Vector3d a = r.space.nodes_m[static_cast<std::size_t>(t[0])], b = r.space.nodes_m[static_cast<std::size_t>(t[1])],
                          c = r.space.nodes_m[static_cast<std::size_t>(t[2])];
    if (std::abs(a.z() - d) > 1e-12 || std::abs(b.z() - d) > 1e-12 || std::abs(c.z() - d) > 1e-12) continue;
    auto side = [&](const Eigen::Vector3d& p, const Eigen::Vector3d& q) { return (q.x() - p.x()) * (x0.y() - p.y()) - (q.y() - p.y()) * (x0.x() - p.x()); };
    const double s1 = side(a, b), s2 = side(b, c), s3 = side(c, a);
    if ((s1 >= 0 && s2 >= 0 && s3 >= 0) || (s1 <= 0 && s2 <= 0 && s3 <= 0)) face = static_cast<int>(f);
  }
  ASSERT_GE(face, 0);
  EXPECT_NEAR(fm.face_normal_into_gap(face).z(), 1.0, 1e-12);
  const double e = 1.602176634e-19, me = 9.1093837015e-31;
  const double speed = std::sqrt(2 * 1.0 * e / me), th = 30 * units::pi / 180;
  const Eigen::Vector3d v0(speed * std::sin(th), 0, speed * std::cos(th));
  for (const double volts : {-2.0, 2.0}) {
    const Eigen::VectorXd u = volts * r.basis[1];
    const auto f = photoelectrons::fly(fm, u, fm.face_cell(face), x0, v0);
    ASSERT_TRUE(f.landed) << volts;
    const double acc = e * volts / (me * d);  // along +z towards a positive electrode
    EXPECT_LE(std::abs(f.energy_error_J), 1e-9 * e) << volts;
    if (volts < 0) {
      EXPECT_EQ(f.marker, 0);
      const double t = 2 * v0.z() / -acc;
      VALIDATE_REL("1 eV electron at 30 deg against -2 V over 2 mm: flight time (s)", f.time_s, t, 1e-6, "2 v_z / a (projectile)");
      VALIDATE_REL("its landing x (m)", f.position_m.x() - x0.x(), v0.x() * t, 1e-6, "v_x t");
      EXPECT_NEAR(f.kinetic_J / e, 1.0, 1e-6);
    } else {
      EXPECT_EQ(f.marker, 2);
      const double t = (-v0.z() + std::sqrt(v0.z() * v0.z() + 2 * acc * d)) / acc;
      VALIDATE_REL("1 eV electron at 30 deg towards +2 V over 2 mm: flight time (s)", f.time_s, t, 1e-6, "root of d = v_z t + a t^2 / 2");
      VALIDATE_REL("its landing x (m)", f.position_m.x() - x0.x(), v0.x() * t, 1e-6, "v_x t");
      EXPECT_NEAR(f.position_m.z(), 2 * d, 1e-12);
      VALIDATE_REL("its kinetic energy on landing (eV)", f.kinetic_J / e, 3.0, 1e-6, "1 eV + 2 eV");
    }
    EXPECT_GT(f.cells, 1);
  }
}

// A cube (side 20 mm) in a box with a 4 mm gap: the FEM C_T, with its two-resolution estimate,
// against the walk on spheres within 3 combined standard uncertainties.
TEST(Field, CubeInABoxAgreesWithTheWalkOnSpheres) {
  const SensorModel m = cube_in_box(0.020, 0.004);
  const FieldResult fine = basis(m, 0.004, 0.001, 2, 0.00025);
  const FieldResult coarse = basis(m, 0.004, 0.002, 2, 0.0005);
  const double c = fine.maxwell_F(0, 0), est = std::abs(c - coarse.maxwell_F(0, 0));
  electrostatics::CapacitanceOptions o;
  o.target_rel_stderr = 1e-3;
  o.threads = 0;
  const auto wos = electrostatics::tm_capacitance(m, o);
  const double combined = std::hypot(est, wos.C_T_stderr_F);
  VALIDATE_NEAR("20 mm cube in a box, 4 mm gap: FEM C_T (F)", c, wos.C_T_F, 3 * combined,
                "walk on spheres at 0.1 %; 3 x (the FEM's two-resolution estimate (+) the walks' sigma)");
  EXPECT_LE(est, 0.005 * c);
}

TEST(Field, RefusesAnOpenTestMassAndAnUncappableOpening) {
  SensorModel m = cube_in_box(0.020, 0.004);
  SensorModel open = m;
  open.triangles.erase(open.triangles.begin());
  open.triangle_surface.erase(open.triangle_surface.begin());
  EXPECT_THROW(electrostatics::gap_boundary(open, 0.004), InputError);
  EXPECT_THROW(electrostatics::gap_boundary(m, 0.0), InputError);
  // A housing wall's triangle removed: a triangular opening, planar and star-shaped: capped.
  SensorModel port = m;
  const std::size_t last = port.triangles.size() - 1;
  port.triangles.erase(port.triangles.begin() + static_cast<long>(last));
  port.triangle_surface.pop_back();
  const auto g = electrostatics::gap_boundary(port, 0.004);
  EXPECT_EQ(g.cap_count, 1);
  EXPECT_GT(g.cap_area_m2, 0);
}

}  // namespace
}  // namespace photocharge::test
