// Mesh import through assimp: the first byte picks the format (OBJ, PLY, STL, glTF, GLB).
#include "fuzz_support.hpp"
#include "photocharge/geometry/mesh_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace photocharge;
  if (size < 1) return 0;
  static const char* ext[] = {"obj", "ply", "stl", "gltf", "glb"};
  const std::string path = fuzz::write(std::string("mesh.") + ext[data[0] % 5], data + 1, size - 1);
  fuzz::expect_input_errors_only([&] {
    const auto parts = import_mesh(path, 1e-3, 10.0);
    SensorModel m;
    std::vector<int> ids;
    for (std::size_t i = 0; i < parts.size(); ++i) {
      m.surfaces.push_back({parts[i].name, i == 0 ? Body::test_mass : Body::housing, Electrode::ground, 0});
      ids.push_back(static_cast<int>(i));
    }
    m.materials.resize(1);
    append_parts(m, parts, ids);
  });
  return 0;
}
