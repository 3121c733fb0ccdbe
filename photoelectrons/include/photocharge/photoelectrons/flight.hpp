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
  double energy_error_J = 0;    ///< kinetic_J - (initial kinetic + q (phi(start) - phi(end)))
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

/// Flies a particle from x0 (on or inside cell `cell`) with velocity v0 through the field of the
/// nodal potential u (V; the space's nodes). Throws InputError for a cell out of range or a
/// non-finite start.
Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, int cell, const Eigen::Vector3d& x0, const Eigen::Vector3d& v0,
           const FlightOptions& options = {});

}  // namespace photocharge::photoelectrons
