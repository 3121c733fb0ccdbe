#pragma once
// Mesh import and export through assimp. Named parts: OBJ o/g, glTF node/mesh, PLY/STL file name.
#include <string>
#include <vector>

#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge {

struct MeshPart {
  std::string name;
  std::vector<Eigen::Vector3d> vertices_m;
  std::vector<std::array<int, 3>> triangles;
};

/// Reads every triangle of a mesh file, grouped by part name (parts of the same name are merged),
/// node transforms applied, coordinates scaled by `unit_m` once. PLY is read by photocharge's
/// own bounded reader; other formats by assimp — in a helper process that must answer within
/// `timeout_s` when a helper is set (set_mesh_import_helper), in this process otherwise.
/// Throws InputError(path, ...).
std::vector<MeshPart> import_mesh(const std::string& path, double unit_m, double timeout_s = 120.0);

/// The executable that imports meshes out of process: it is started (posix_spawn, no shell) as
/// `<executable> __import-mesh PATH UNIT_M PARENT_PID` and must call run_mesh_import_helper.
/// The photocharge binary sets itself; empty (the default) imports in this process.
void set_mesh_import_helper(const std::string& executable);
const std::string& mesh_import_helper();
/// The helper's side: imports with assimp and writes the parts (or "E" + message) to stdout;
/// dies with its parent. Returns the exit status.
int run_mesh_import_helper(const std::string& path, double unit_m, long parent_pid);

/// The model's mesh file as bytes, one named part per surface, coordinates divided by `unit_m`
/// (the command line writes them with its own atomic, checked write).
std::string export_mesh_bytes(const SensorModel& model, const std::string& format, double unit_m);

/// Writes the model's mesh, one named part per surface, coordinates divided by `unit_m`.
/// `format`: "obj" | "ply" | "glb" | "stl". Writes atomically (temporary file, then rename).
void export_mesh(const SensorModel& model, const std::string& path, const std::string& format,
                 double unit_m);

/// Appends parts to the model mesh, welding bit-identical vertices; part i's triangles get
/// surface part_surface[i]. Used by the SENSOR.toml reader.
void append_parts(SensorModel& model, const std::vector<MeshPart>& parts, const std::vector<int>& part_surface);

/// SHA-256 of a byte string, lowercase hex.
std::string sha256_hex(const std::string& bytes);

}  // namespace photocharge
