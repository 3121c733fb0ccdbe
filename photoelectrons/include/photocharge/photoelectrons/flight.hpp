#pragma once
// A photoelectron's flight through the sensor's field (docs/physics.md "Electron flights").
//
// The field is the P1 interpolant of a nodal potential on the tetrahedra of a FieldSpace (for a
// P2 space, of its vertex values): constant in each tetrahedron, so the flight is exactly a
// parabola there, x(t) = x0 + v t + a t^2 / 2 with a = (q / m) E. The exit time is the first root
// of a quadratic in one barycentric coordinate; the electron then walks into the neighbouring
// tetrahedron across that face (no global search) until it crosses a boundary face, whose marker
// (a surface of the sensor, or a cap) is where it lands. The potential is continuous, so the
// kinetic energy at landing equals the initial one plus q (phi(x0) - phi(x)) to rounding: the
// flight reports that difference as its energy error.
#include <Eigen/Core>
#include <array>
#include <vector>

#include "photocharge/electrostatics/field.hpp"

namespace photocharge::photoelectrons {

using electrostatics::FieldSpace;

struct Flight {
  bool landed = false;          ///< false: stopped after max_cells tetrahedra
  int marker = -1;              ///< the boundary face's marker (FieldSpace::face_marker) where it landed
  int face = -1;                ///< the boundary face
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d velocity_m_per_s = Eigen::Vector3d::Zero();
  double time_s = 0;
  double kinetic_J = 0;         ///< at landing
  double energy_error_J = 0;    ///< kinetic_J - (initial kinetic + q (phi(start) - phi(end)) + work_J)
  double work_J = 0;            ///< a changing field's work on the electron, q * integral of dphi/dt (x(t), t) dt
  long long cells = 0;          ///< tetrahedra crossed
};

/// The tetrahedra's face neighbours and the boundary faces' cells, built once for a space. The
/// mesh keeps its own copy of the cells, packed (inverse vertex matrix, neighbours, vertices in
/// one record) and ordered along a Morton curve of their centroids, so that a flight's next cell
/// is usually near in memory: cell indices of this class are its own (face_cell gives them).
class FlightMesh {
 public:
  explicit FlightMesh(const FieldSpace& space);
  const FieldSpace& space() const { return space_; }
  struct Cell {
    Eigen::Matrix4d inverse;          ///< barycentric coordinates = inverse * (x, 1)
    std::array<int, 4> neighbour{};   ///< across the face opposite vertex k: >= 0 a cell, else -(boundary face + 1)
    std::array<int, 4> vertex{};      ///< the space's node of each corner
  };
  std::size_t cell_count() const { return cell_.size(); }
  const Cell& cell(int c) const { return cell_[static_cast<std::size_t>(c)]; }
  /// The cell whose face boundary face `f` is, and that face's local index (the vertex opposite it).
  int face_cell(int f) const { return face_cell_[static_cast<std::size_t>(f)]; }
  int face_local(int f) const { return face_local_[static_cast<std::size_t>(f)]; }
  int neighbour(int c, int k) const { return cell_[static_cast<std::size_t>(c)].neighbour[static_cast<std::size_t>(k)]; }
  const Eigen::Matrix4d& barycentric(int c) const { return cell_[static_cast<std::size_t>(c)].inverse; }
  /// The unit normal of boundary face f pointing into the gap.
  Eigen::Vector3d face_normal_into_gap(int f) const;

 private:
  const FieldSpace& space_;
  std::vector<Cell> cell_;
  std::vector<int> face_cell_, face_local_;
};

struct FlightOptions {
  double charge_C = -1.602176634e-19;   ///< the electron's
  double mass_kg = 9.1093837015e-31;
  long long max_cells = 1000000;
  /// Set: the position at the start, at every tetrahedron's exit and, inside each tetrahedron,
  /// at the middle of the time spent in each tetrahedron (a polyline for drawing the trajectory).
  std::vector<Eigen::Vector3d>* path = nullptr;
};

/// A field that changes in time: phi(x, t) = u(x) + sum_j w_j(t) u_j(x), exact for any electrode
/// waveform because the field is a superposition of conductor solutions. Waveform j is given by its
/// samples w_j(k step_s), k = 0 .. n - 1, and is linear between them: periodic (the last sample
/// joins the first over one more step; period n step_s) or, when not periodic, held at the first
/// sample before t = 0 and at the last after (n - 1) step_s. Inside a tetrahedron the field is
/// uniform and, between two samples, linear in time: the flight is exactly a cubic there, and the
/// exit time the first root of a cubic in one barycentric coordinate.
struct Drive {
  static constexpr std::size_t kMaxWaveforms = 8;
  std::vector<Eigen::VectorXd> basis_V_per_V;   ///< u_j: the nodal potential per volt of waveform j (at most kMaxWaveforms)
  std::vector<std::vector<double>> waveform_V;  ///< w_j at the samples (every waveform the same count)
  double step_s = 0;
  bool periodic = true;
  /// Throws InputError for more than kMaxWaveforms waveforms, a basis of the wrong size, waveforms
  /// of unequal or zero length, a non-positive or non-finite step or a non-finite sample.
  void check(std::size_t nodes) const;
  /// Any waveform not constant.
  bool changes() const;
  /// w_j(t), V.
  double value(std::size_t j, double t_s) const;
};

/// Flies a particle from x0 (on or inside cell `cell`) with velocity v0 through the field of the
/// nodal potential u (V; the space's nodes). Throws InputError for a cell out of range or a
/// non-finite start.
Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, int cell, const Eigen::Vector3d& x0, const Eigen::Vector3d& v0,
           const FlightOptions& options = {});

/// A drive checked (Drive::check) for a mesh's nodes and whether it changes, once for many flights.
struct PreparedDrive {
  PreparedDrive(const Drive& drive, std::size_t nodes);
  const Drive& drive;
  bool changes = false;
};

/// The same flight through the field u + sum_j w_j(t) u_j of a drive, emitted at time t0_s: the
/// field's work over time is Flight::work_J. With waveforms that do not change, the flight is the
/// static one through u + sum_j w_j u_j, bit for bit.
Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, const PreparedDrive& drive, double t0_s, int cell, const Eigen::Vector3d& x0,
           const Eigen::Vector3d& v0, const FlightOptions& options = {});
/// The same, the drive checked for this one flight.
Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, const Drive& drive, double t0_s, int cell, const Eigen::Vector3d& x0,
           const Eigen::Vector3d& v0, const FlightOptions& options = {});

}  // namespace photocharge::photoelectrons
