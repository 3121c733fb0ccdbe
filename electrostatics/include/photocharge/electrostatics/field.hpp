#pragma once
// The sensor's electrostatic field by finite elements (docs/physics.md "The field by finite
// elements").
//
// The vacuum between the TM and the housing is meshed into tetrahedra conforming to every
// surface of the sensor (the mesher is TetGen, run by the study layer on the boundary built here;
// openings of the housing are closed by grounded caps). On that mesh the potential of each
// conductor at 1 V, every other conductor at 0 V, is solved with P1 or P2 Lagrange elements: the
// stiffness matrix K_ij = integral grad(N_i) . grad(N_j) dV is assembled once, its interior block
// factorised once (CHOLMOD's supernodal Cholesky through Eigen) and each conductor costs one back
// substitution. The Maxwell capacitance matrix is C_ij = eps0 phi_i^T K phi_j.
//
// Conductors: the TM (all its surfaces), then every housing surface whose electrode role is not
// ground, in surface order. Ground surfaces and the caps are the 0 V reference. A boundary node
// shared by surfaces at different potentials (an electrode's rim on a ground wall) takes the mean
// of their potentials, so the step is resolved to one element.
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge::electrostatics {

/// The closed boundary of the gap handed to the mesher: the sensor's triangles (marker = surface
/// index) and one cap per opening of the housing (marker = surfaces.size() + cap index).
struct GapBoundary {
  std::vector<Eigen::Vector3d> points_m;
  std::vector<std::array<int, 3>> triangles;
  std::vector<int> marker;
  int surface_count = 0;                 ///< markers below this are sensor surfaces
  int cap_count = 0;
  double cap_area_m2 = 0;
  Eigen::Vector3d tm_inside_m = Eigen::Vector3d::Zero();  ///< a point inside the TM (a hole for the mesher)
  Eigen::Vector3d vacuum_point_m = Eigen::Vector3d::Zero();  ///< a point of the gap (the region seed)
  double gap_volume_m3 = 0;              ///< the volume enclosed by housing + caps minus the TM's
  /// Per point: true on a rim, where surfaces at different potentials meet (an electrode's edge on
  /// a ground wall, two electrodes); the field is singular there and the mesh is graded to it.
  std::vector<char> rim;
};

/// Builds the gap's boundary. `min_gap_m` is the smallest TM-housing distance (it places the
/// region seed). Throws InputError for a TM that is missing or not closed, a housing opening
/// that is not planar and star-shaped from its centroid (it cannot be capped), or a housing that
/// is still open after capping.
GapBoundary gap_boundary(const SensorModel& model, double min_gap_m);

/// A tetrahedral mesh of the gap: the vertices, the tetrahedra (positively oriented after
/// reading) and the boundary faces with the GapBoundary marker of the facet they lie on.
struct TetMesh {
  std::vector<Eigen::Vector3d> vertices_m;
  std::vector<std::array<int, 4>> tets;
  std::vector<std::array<int, 3>> faces;
  std::vector<int> face_marker;
};

/// The mesh with every tetrahedron split into 8 (edge midpoints; the inner octahedron cut along
/// its shortest diagonal) and every boundary face into 4 with its marker: half the edge length.
TetMesh refine_uniformly(const TetMesh& mesh);

struct Conductor {
  std::string name;            ///< "test_mass" or the housing surface's name
  std::string role;            ///< "test_mass", or the surface's electrode role
  std::vector<int> surfaces;   ///< SensorModel surface indices
};

/// The conductors of a sensor, in basis order (the TM first).
std::vector<Conductor> field_conductors(const SensorModel& model);

/// The shape measure of a tetrahedron, 6 sqrt(2) V / l_rms^3: 1 for the regular tetrahedron,
/// 0 for a flat one.
double tet_quality(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, const Eigen::Vector3d& d);

/// A tetrahedron's edges by local vertex, in VTK's order of a quadratic tetrahedron's edge nodes.
inline constexpr int kTetEdges[6][2] = {{0, 1}, {1, 2}, {0, 2}, {0, 3}, {1, 3}, {2, 3}};

/// P1 or P2 Lagrange space on a TetMesh. Nodes: the vertices, then (P2) one node per edge at its
/// midpoint. Cell node order is VTK's: 4 vertices, then the edges (0,1) (1,2) (0,2) (0,3) (1,3)
/// (2,3).
struct FieldSpace {
  int order = 2;
  std::vector<Eigen::Vector3d> nodes_m;
  std::vector<std::array<int, 10>> cells;   ///< order 1: the first 4 are used
  std::vector<std::array<int, 3>> faces;    ///< boundary faces (vertex indices)
  std::vector<std::array<int, 3>> face_mid;  ///< P2: the nodes of each face's edges (0,1) (1,2) (2,0)
  std::vector<int> face_marker;
  int surface_count = 0;
  int nodes_per_cell() const { return order == 1 ? 4 : 10; }
};

FieldSpace field_space(const TetMesh& mesh, int order, int surface_count);

struct FieldTimings {
  double assembly_s = 0, factorisation_s = 0, solves_s = 0;
};

/// The assembled and factorised problem. solve() gives the nodal potential for the conductors'
/// potentials (one per conductor, V); the caps and ground surfaces are at 0 V.
class FieldSolver {
 public:
  /// Throws InputError for an order other than 1 or 2 or a mesh without interior nodes, and
  /// std::runtime_error when the factorisation fails (a numerical failure).
  FieldSolver(const SensorModel& model, FieldSpace space, int threads);
  ~FieldSolver();
  FieldSolver(const FieldSolver&) = delete;
  FieldSolver& operator=(const FieldSolver&) = delete;

  const FieldSpace& space() const { return space_; }
  const std::vector<Conductor>& conductors() const { return conductors_; }
  Eigen::VectorXd solve(const std::vector<double>& conductor_V);
  /// K u over all nodes (its interior entries vanish for a solution).
  Eigen::VectorXd stiffness_times(const Eigen::VectorXd& u) const;
  /// eps0 a^T K b (F for potentials in V): the mutual energy form.
  double energy_form_F(const Eigen::VectorXd& a, const Eigen::VectorXd& b) const;
  /// The boundary indicator of one surface (markers < surface_count) with the mean rule at shared
  /// nodes; 0 at interior nodes. Summed over every marker it is 1 on the whole boundary.
  Eigen::VectorXd marker_indicator(int marker) const;
  /// The indicator of all caps.
  Eigen::VectorXd caps_indicator() const;
  const FieldTimings& timings() const { return timings_; }
  long long interior_nodes() const;
  long long factor_nonzeros() const;

 private:
  struct Impl;
  FieldSpace space_;
  std::vector<Conductor> conductors_;
  std::unique_ptr<Impl> impl_;
  FieldTimings timings_;
};

/// The basis and what follows from it.
struct FieldResult {
  FieldSpace space;
  std::vector<Conductor> conductors;
  std::vector<Eigen::VectorXd> basis;       ///< per conductor, per node (V per V)
  Eigen::MatrixXd maxwell_F;                ///< conductors x conductors
  std::vector<double> tm_coupling_F;        ///< per sensor surface: C_k = -C_TM,k (0 for TM surfaces)
  double outside_F = 0;                     ///< the TM's coupling to the caps
  FieldTimings timings;
  long long interior_nodes = 0, factor_nonzeros = 0;
  std::vector<double> cell_quality;         ///< per tetrahedron
};

FieldResult solve_field_basis(const SensorModel& model, const TetMesh& mesh, int order, int threads);

/// Point evaluation of a field: locates points in the mesh (a uniform grid of the tetrahedra's
/// bounding boxes) and interpolates with the space's shape functions.
class FieldEvaluator {
 public:
  FieldEvaluator(const FieldSpace& space);
  /// The cell containing p (barycentric coordinates within -1e-9), or -1 outside the mesh.
  int locate(const Eigen::Vector3d& p, Eigen::Vector4d& bary) const;
  /// The potential of the nodal values u at p; NaN outside the mesh.
  double potential(const Eigen::VectorXd& u, const Eigen::Vector3d& p) const;
  /// E = -grad(u) at p; NaN outside the mesh.
  Eigen::Vector3d field(const Eigen::VectorXd& u, const Eigen::Vector3d& p) const;

 private:
  const FieldSpace& space_;
  Eigen::Vector3d lo_, cell_size_;
  std::array<int, 3> dims_{};
  std::vector<int> start_, items_;
  std::vector<Eigen::Matrix4d> inverse_;  // barycentric coordinates = inverse * (x, y, z, 1)
};

/// The P1 space of a space's vertices (the corners of its cells), renumbered 0.. in order, with
/// its boundary faces and markers: what flights read, a P2 field's midpoint nodes dropped.
/// `vertex_node` gets, per new vertex, its node in `space`.
FieldSpace vertex_space(const FieldSpace& space, std::vector<int>& vertex_node);

}  // namespace photocharge::electrostatics
