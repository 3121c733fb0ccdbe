// Flights through a field that changes in time, phi(x, t) = u(x) + sum_j w_j(t) u_j(x), against
// closed forms: a constant waveform is the static flight bit for bit; a linear ramp across a
// uniform gap gives the landing time, position, energy and the field's work of the cubic
// z(t) = v_z t + (e / m d) (V0 t^2 / 2 + k t^3 / 6); kinetic plus potential energy minus the
// field's work holds along every flight of a sinusoidal drive in a non-uniform field; a drive far
// slower than the flight is the static field of the emission time.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <map>
#include <random>

#include "record.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/photoelectrons/flight.hpp"

namespace photocharge::test {
namespace {

using electrostatics::FieldSpace;
using photoelectrons::Drive;
using photoelectrons::Flight;
using photoelectrons::FlightMesh;

constexpr double kE = 1.602176634e-19, kMe = 9.1093837015e-31;

/// A slab [-w/2, w/2]^2 x [0, d] of n x n x nz cubes, each cut into six tetrahedra along its
/// main diagonal (Kuhn: conforming across cubes); boundary faces marked 0 (z = 0), 1 (z = d),
/// 2 (the sides).
FieldSpace slab(double w, double d, int n, int nz) {
  FieldSpace s;
  s.order = 1;
  s.surface_count = 3;
  auto id = [&](int i, int j, int k) { return (k * (n + 1) + j) * (n + 1) + i; };
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i) s.nodes_m.emplace_back(-w / 2 + w * i / n, -w / 2 + w * j / n, d * k / nz);
  const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  std::map<std::array<int, 3>, int> faces;
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        for (const auto& p : perms) {
          std::array<int, 3> at{i, j, k};
          std::array<int, 10> cell{};
          cell[0] = id(at[0], at[1], at[2]);
          for (int m = 0; m < 3; ++m) {
            ++at[static_cast<std::size_t>(p[m])];
            cell[static_cast<std::size_t>(m + 1)] = id(at[0], at[1], at[2]);
          }
          s.cells.push_back(cell);
          for (int skip = 0; skip < 4; ++skip) {
            std::array<int, 3> f{};
            int q = 0;
            for (int m = 0; m < 4; ++m)
              if (m != skip) f[static_cast<std::size_t>(q++)] = cell[static_cast<std::size_t>(m)];
            std::sort(f.begin(), f.end());
            ++faces[f];
          }
        }
  for (const auto& [f, count] : faces) {
    if (count != 1) continue;
    s.faces.push_back(f);
    double zmax = 0, zmin = d;
    for (int v : f) {
      zmax = std::max(zmax, s.nodes_m[static_cast<std::size_t>(v)].z());
      zmin = std::min(zmin, s.nodes_m[static_cast<std::size_t>(v)].z());
    }
    s.face_marker.push_back(zmax < 1e-15 ? 0 : zmin > d - 1e-15 ? 1 : 2);
  }
  return s;
}

/// A nodal potential from a function of position.
template <class F>
Eigen::VectorXd nodal(const FieldSpace& s, F f) {
  Eigen::VectorXd u(static_cast<Eigen::Index>(s.nodes_m.size()));
  for (std::size_t i = 0; i < s.nodes_m.size(); ++i) u[static_cast<Eigen::Index>(i)] = f(s.nodes_m[i]);
  return u;
}

/// The cell that holds p (brute force) or -1.
int cell_of(const FlightMesh& fm, const Eigen::Vector3d& p) {
  for (std::size_t c = 0; c < fm.cell_count(); ++c) {
    const Eigen::Vector4d l = fm.barycentric(static_cast<int>(c)) * Eigen::Vector4d(p.x(), p.y(), p.z(), 1.0);
    if (l.minCoeff() >= -1e-12) return static_cast<int>(c);
  }
  return -1;
}

TEST(ElectronDrive, AWaveformThatDoesNotChangeIsTheStaticFlightBitForBit) {
  const double d = 0.002;
  const FieldSpace s = slab(0.004, d, 4, 4);
  const FlightMesh fm(s);
  // Non-uniform potentials: the field changes from cell to cell.
  const Eigen::VectorXd u = nodal(s, [&](const Eigen::Vector3d& p) { return 0.4 * (p.z() / d) * (p.z() / d) - 50 * p.x(); });
  Drive drive;
  drive.basis_V_per_V = {nodal(s, [&](const Eigen::Vector3d& p) { return p.z() / d + 30 * p.y() * p.z() / d; })};
  drive.waveform_V = {std::vector<double>(16, -1.7)};
  drive.step_s = 1e-9;
  drive.check(s.nodes_m.size());
  EXPECT_FALSE(drive.changes());
  const Eigen::VectorXd combined = u + -1.7 * drive.basis_V_per_V[0];
  const Eigen::Vector3d x0(0.0003, -0.0002, 0.0);
  const int c0 = cell_of(fm, x0);
  ASSERT_GE(c0, 0);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u01(0, 1);
  for (int i = 0; i < 200; ++i) {
    const double e_eV = 0.1 + 2 * u01(rng), th = std::acos(u01(rng)), ph = 2 * units::pi * u01(rng);
    const double speed = std::sqrt(2 * e_eV * kE / kMe);
    const Eigen::Vector3d v0 = speed * Eigen::Vector3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
    const Flight a = photoelectrons::fly(fm, combined, c0, x0, v0);
    const Flight b = photoelectrons::fly(fm, u, drive, 3.3e-8 * u01(rng), c0, x0, v0);
    ASSERT_EQ(a.landed, b.landed) << i;
    EXPECT_EQ(a.marker, b.marker) << i;
    EXPECT_EQ(a.cells, b.cells) << i;
    EXPECT_EQ(a.time_s, b.time_s) << i;
    EXPECT_EQ(a.kinetic_J, b.kinetic_J) << i;
    EXPECT_EQ(a.energy_error_J, b.energy_error_J) << i;
    EXPECT_EQ(b.work_J, 0.0) << i;
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(a.position_m[k], b.position_m[k]) << i;
      EXPECT_EQ(a.velocity_m_per_s[k], b.velocity_m_per_s[k]) << i;
    }
  }
}

// The far plate's potential ramps, V(t) = V0 + k t from -2 V (retarding: with a static field the
// 1 eV electron would turn back after 5.8 ns) through 0 at 2 ns; E = -V(t) / d is uniform, so
// z(t) = v_z t + (e / m d) (V0 t^2 / 2 + k t^3 / 6) exactly, whose root at d is the landing time.
TEST(ElectronDrive, ALinearRampAcrossAUniformGapLandsWhereTheCubicSays) {
  const double d = 0.002;
  const FieldSpace s = slab(0.008, d, 4, 6);
  const FlightMesh fm(s);
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(s.nodes_m.size()));
  const double V0 = -2.0, k = 1e9;  // V, V/s
  Drive drive;
  drive.basis_V_per_V = {nodal(s, [&](const Eigen::Vector3d& p) { return p.z() / d; })};
  drive.step_s = 1e-7;
  drive.waveform_V = {{V0, V0 + k * drive.step_s}};
  drive.periodic = false;
  drive.check(s.nodes_m.size());
  const Eigen::Vector3d x0(0.0003, -0.0002, 0.0);
  const double speed = std::sqrt(2 * 1.0 * kE / kMe), th = 30 * units::pi / 180;
  const Eigen::Vector3d v0(speed * std::sin(th), 0, speed * std::cos(th));
  for (const double t0 : {0.0, 1.5e-9}) {
    const Flight f = photoelectrons::fly(fm, zero, drive, t0, cell_of(fm, x0), x0, v0);
    ASSERT_TRUE(f.landed);
    EXPECT_EQ(f.marker, 1);
    // The closed form, solved independently in long double: z(T) = d.
    const long double gk = static_cast<long double>(kE) / (static_cast<long double>(kMe) * d);
    const long double vz = v0.z(), V = V0 + k * t0;
    auto z = [&](long double t) { return vz * t + gk * (V * t * t / 2 + k * t * t * t / 6); };
    auto dz = [&](long double t) { return vz + gk * (V * t + k * t * t / 2); };
    // z rises, slows while V < 0 (its apex would be 0.74 mm) and rises again: one crossing of d.
    long double lo = 0, hi = 1e-9L;
    while (z(hi) < d) hi *= 1.5L;
    for (int it = 0; it < 200; ++it) {
      const long double m = (lo + hi) / 2;
      (z(m) < d ? lo : hi) = m;
    }
    const long double T = (lo + hi) / 2;
    const long double vzT = dz(T);
    const long double ke = 0.5L * kMe * (static_cast<long double>(v0.x()) * v0.x() + vzT * vzT);
    // The field's work on the electron: q * integral of dphi/dt = -e (k / d) * integral of z dt.
    const long double work = -static_cast<long double>(kE) * k / d * (vz * T * T / 2 + gk * (V * T * T * T / 6 + k * T * T * T * T / 24));
    const std::string at = "t0 = " + g(t0 * 1e9) + " ns";
    VALIDATE_REL("ramp -2 V + 1 V/ns over 2 mm, 1 eV at 30 deg, " + at + ": landing time (s)", f.time_s, static_cast<double>(T), 1e-9,
                 "root of v_z t + (e / m d)(V0 t^2 / 2 + k t^3 / 6) = d; 1e-9");
    VALIDATE_REL("its landing x (m)", f.position_m.x() - x0.x(), v0.x() * static_cast<double>(T), 1e-9, "v_x T; 1e-9");
    VALIDATE_REL("its kinetic energy on landing (J)", f.kinetic_J, static_cast<double>(ke), 1e-9, "m (v_x^2 + v_z(T)^2) / 2; 1e-9");
    VALIDATE_REL("the ramp's work on it (J)", f.work_J, static_cast<double>(work), 1e-9, "-e (k / d) integral of z(t) dt; 1e-9");
    EXPECT_LE(std::abs(f.energy_error_J), 1e-9 * static_cast<double>(ke));
    EXPECT_GT(f.cells, 6);
  }
}

// A sinusoid of 3 V at 50 MHz on a non-uniform basis over a non-uniform static potential: every
// flight's kinetic + potential energy changes by the field's work, to rounding.
TEST(ElectronDrive, EnergyChangesByTheFieldsWorkAlongEveryFlight) {
  const double d = 0.002;
  const FieldSpace s = slab(0.004, d, 5, 5);
  const FlightMesh fm(s);
  const Eigen::VectorXd u = nodal(s, [&](const Eigen::Vector3d& p) { return 0.5 * (p.z() / d) * (p.z() / d) + 80 * p.x() * p.z() / d; });
  Drive drive;
  drive.basis_V_per_V = {nodal(s, [&](const Eigen::Vector3d& p) { return p.z() / d * (1 + 100 * p.y()); })};
  const int n = 64;
  drive.step_s = 2e-8 / n;
  drive.waveform_V.assign(1, std::vector<double>(n));
  for (int i = 0; i < n; ++i) drive.waveform_V[0][static_cast<std::size_t>(i)] = 3.0 * std::sin(2 * units::pi * i / n);
  drive.check(s.nodes_m.size());
  const Eigen::Vector3d x0(-0.0004, 0.0005, 0.0);
  const int c0 = cell_of(fm, x0);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u01(0, 1);
  double worst = 0, work = 0;
  int landed = 0;
  for (int i = 0; i < 400; ++i) {
    const double e_eV = 0.05 + 1.5 * u01(rng), th = std::acos(u01(rng)), ph = 2 * units::pi * u01(rng);
    const double speed = std::sqrt(2 * e_eV * kE / kMe);
    const Eigen::Vector3d v0 = speed * Eigen::Vector3d(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
    const Flight f = photoelectrons::fly(fm, u, drive, 2e-8 * u01(rng), c0, x0, v0);
    if (!f.landed) continue;
    ++landed;
    worst = std::max(worst, std::abs(f.energy_error_J) / kE);
    work = std::max(work, std::abs(f.work_J) / kE);
  }
  EXPECT_GT(landed, 390);
  EXPECT_GT(work, 0.1);  // the drive does work of the order of its volts
  VALIDATE_AT_MOST("a 3 V, 50 MHz drive over a non-uniform field: largest |kinetic + potential - work| change over 400 flights (eV)", worst, 1e-9,
                   "energy conservation with the field's work (exact per cell: rounding); 1e-9 eV");
}

// A drive far slower than the flight (1 s period): the flight is the static one through the
// potential at its emission time.
TEST(ElectronDrive, ADriveFarSlowerThanTheFlightIsTheStaticFieldOfItsEmissionTime) {
  const double d = 0.002;
  const FieldSpace s = slab(0.004, d, 4, 4);
  const FlightMesh fm(s);
  const Eigen::VectorXd u = nodal(s, [&](const Eigen::Vector3d& p) { return 0.3 * p.z() / d; });
  Drive drive;
  drive.basis_V_per_V = {nodal(s, [&](const Eigen::Vector3d& p) { return (p.z() / d) * (p.z() / d); })};
  const int n = 256;
  drive.step_s = 1.0 / n;
  drive.waveform_V.assign(1, std::vector<double>(n));
  for (int i = 0; i < n; ++i) drive.waveform_V[0][static_cast<std::size_t>(i)] = 2.0 * std::sin(2 * units::pi * i / n);
  const Eigen::Vector3d x0(0.0001, 0.0002, 0.0);
  const Eigen::Vector3d v0(1e5, -2e5, 4e5);
  for (const double t0 : {0.1, 0.3, 0.77}) {
    const Flight slow = photoelectrons::fly(fm, u, drive, t0, cell_of(fm, x0), x0, v0);
    const Flight frozen = photoelectrons::fly(fm, Eigen::VectorXd(u + drive.value(0, t0) * drive.basis_V_per_V[0]), cell_of(fm, x0), x0, v0);
    ASSERT_TRUE(slow.landed && frozen.landed);
    EXPECT_EQ(slow.marker, frozen.marker);
    // The waveform moves by |dV/dt| T ~ 12.6 V/s x 10 ns = 1e-7 V during the flight.
    EXPECT_NEAR(slow.time_s / frozen.time_s, 1.0, 1e-6) << t0;
    EXPECT_NEAR(slow.kinetic_J / frozen.kinetic_J, 1.0, 1e-6) << t0;
  }
}

TEST(ElectronDrive, TheWaveformIsLinearBetweenItsSamplesAndBadDrivesAreRefused) {
  Drive p;
  p.basis_V_per_V = {Eigen::VectorXd::Zero(3)};
  p.waveform_V = {{0.0, 1.0, 3.0, -1.0}};
  p.step_s = 2.0;
  EXPECT_DOUBLE_EQ(p.value(0, 1.0), 0.5);
  EXPECT_DOUBLE_EQ(p.value(0, 5.0), 1.0);
  EXPECT_DOUBLE_EQ(p.value(0, 7.0), -0.5);   // the last sample joins the first
  EXPECT_DOUBLE_EQ(p.value(0, 9.0), 0.5);    // periodic: 8 s
  EXPECT_DOUBLE_EQ(p.value(0, -7.0), 0.5);
  p.periodic = false;
  EXPECT_DOUBLE_EQ(p.value(0, -1.0), 0.0);
  EXPECT_DOUBLE_EQ(p.value(0, 5.0), 1.0);
  EXPECT_DOUBLE_EQ(p.value(0, 100.0), -1.0);
  EXPECT_NO_THROW(p.check(3));
  EXPECT_THROW(p.check(4), InputError);
  Drive bad = p;
  bad.step_s = 0;
  EXPECT_THROW(bad.check(3), InputError);
  bad = p;
  bad.waveform_V[0][1] = std::nan("");
  EXPECT_THROW(bad.check(3), InputError);
  bad = p;
  bad.waveform_V.push_back({1.0});
  bad.basis_V_per_V.push_back(Eigen::VectorXd::Zero(3));
  EXPECT_THROW(bad.check(3), InputError);
}

}  // namespace
}  // namespace photocharge::test
