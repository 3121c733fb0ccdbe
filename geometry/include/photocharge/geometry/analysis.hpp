#pragma once
// Mesh checks, TM-housing pairing and the capacitance estimate (CGAL; DESIGN.md "Pairs").
#include <string>
#include <vector>

#include "photocharge/geometry/absorption_table.hpp"
#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge {

struct MeshChecks {
  bool test_mass_present = false;
  bool test_mass_closed = false;        ///< every TM edge shared by exactly two TM triangles
  bool test_mass_outward = false;       ///< after any fix
  int test_mass_shells = 0;             ///< closed TM: its connected components (edge-sharing); one for a single body
  bool housing_faces_cavity = true;     ///< every housing surface's normals face the cavity (after any fix)
  int self_intersections = 0;           ///< pairs of intersecting triangles that share no edge
  int degenerate_triangles = 0;         ///< area below 1e-18 m^2 or repeated vertices
  int non_manifold_edges = 0;           ///< edges with more than two incident triangles
  std::vector<std::string> warnings;    ///< orientation fixes and other notes for the user
};

/// Checks the mesh; when `fix_orientation` is true, an inward TM or a housing surface facing away
/// from the cavity is flipped in place (with a warning). Throws nothing.
MeshChecks check_mesh(SensorModel& model, bool fix_orientation);

struct Pairing {
  std::vector<PairGeometry> pairs;  ///< in housing-surface order
  std::vector<int> pair_surface;    ///< per pair, the housing surface index
  std::vector<int> triangle_pair;   ///< per triangle: pair index, or -1 when it faces nothing
  double capacitance_F = 0.0;       ///< sum of eps0 * tm_area / gap over pairs
  std::vector<double> straddling_tm_area_m2;  ///< per pair: TM area on triangles whose corners face another paired surface
};

/// A warning per pair whose straddling TM area exceeds 2 % of its TM area.
std::vector<std::string> pairing_warnings(const Pairing& pairing);

/// Pairs as DESIGN.md defines them: a TM triangle belongs to the pair of the housing surface hit
/// by the ray from its centroid along its outward normal; a housing triangle takes part in its
/// surface's pair only if the ray along its normal (towards the cavity) hits the TM.
/// gap_m = TM-area-weighted mean of the TM triangles' hit distances.
Pairing compute_pairs(const SensorModel& model);

/// How the test mass sits in its housing: the closest approach of the two bodies, the TM
/// triangles that cross a housing triangle, and the two bodies' bounding boxes.
struct TmHousingFit {
  bool both_present = false;    ///< the model has TM and housing triangles (else nothing below is set)
  double clearance_m = 0;       ///< smallest distance from a TM vertex to the housing or a housing vertex to the TM
  int crossing_triangles = 0;   ///< TM triangles that intersect a housing triangle
  Eigen::Vector3d tm_lo_m = Eigen::Vector3d::Zero(), tm_hi_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d housing_lo_m = Eigen::Vector3d::Zero(), housing_hi_m = Eigen::Vector3d::Zero();
};

TmHousingFit tm_housing_fit(const SensorModel& model);

}  // namespace photocharge
