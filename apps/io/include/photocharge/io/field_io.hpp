#pragma once
// The field's files: the mesher's input and outputs (TetGen's .smesh, .node, .ele, .face), the
// basis as a VTK XML unstructured grid (FIELD.vtu, base64 binary, readable by ParaView and
// meshio) and FIELD.json (photocharge.field/1), with their readers.
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "photocharge/electrostatics/field.hpp"

namespace photocharge::io {

/// TetGen's piecewise-linear complex of the gap: every boundary triangle with marker + 1, a hole
/// inside the TM and a region seed in the gap with attribute 1 and the volume bound `max_volume_m3`.
std::string tetgen_smesh(const electrostatics::GapBoundary& boundary, double max_volume_m3);

/// TetGen's sizing function at the PLC's points (gap.mtr, read with -m): `size_m` everywhere and
/// `rim_size_m` at the rims, where the field is singular.
std::string tetgen_mtr(const electrostatics::GapBoundary& boundary, double size_m, double rim_size_m);

/// Reads TetGen's output `<stem>.node`, `.ele` (with region attributes) and `.face`: keeps the
/// tetrahedra of region 1, orients them positively and gives each boundary face of the kept
/// region the marker of its facet. Throws IoError when the files are missing or malformed.
electrostatics::TetMesh read_tetgen(const std::string& stem);

/// FIELD.vtu: the nodes, the cells (VTK_TETRA or VTK_QUADRATIC_TETRA), point data phi_<conductor>
/// per basis potential and cell data "quality".
std::string field_vtu(const electrostatics::FieldResult& r);

/// The field as read back: the space (with its boundary faces and markers), the conductors, the basis.
struct LoadedField {
  std::string json_path, vtu_path;
  nlohmann::json json;
  int caps = 0;  ///< markers surface_count .. surface_count + caps - 1 are the caps
  electrostatics::FieldSpace space;
  std::vector<electrostatics::Conductor> conductors;
  std::vector<Eigen::VectorXd> basis;
};

/// Reads FIELD.json and the VTU it names (beside it). Throws InputError with the file for a
/// wrong schema, a missing array or sizes that do not agree.
LoadedField read_field(const std::string& json_path);

/// The coarse resolution of a field read by read_field (its FIELD.json's mesh.coarse.mesh_file,
/// the same conductors at twice the mesh size), checked as the fine one; nullopt when the file
/// names none (a field written without it).
std::optional<LoadedField> read_coarse_field(const LoadedField& fine);

/// The SHA-256 of a field's solution: the bytes of the FIELD.vtu its FIELD.json names (the mesh
/// and every conductor's basis; FIELD.json's own bytes carry the run's timings).
std::string field_fingerprint(const std::string& json_path);

/// Refuses (InputError naming FIELD.json) a field whose conductors are not the sensor's: the same
/// conductors in basis order (the TM first, then each electrode), each once, with its role and
/// the sensor's surfaces of it.
void check_field_conductors(const LoadedField& field, const SensorModel& model, const std::string& sensor_path);

}  // namespace photocharge::io
