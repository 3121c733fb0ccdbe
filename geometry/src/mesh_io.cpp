// Mesh import and export through assimp; SHA-256 for provenance.
#include "photocharge/geometry/mesh_io.hpp"

#include <assimp/Exporter.hpp>
#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <poll.h>
#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "photocharge/common/error.hpp"
#include "photocharge/common/spawn.hpp"

namespace photocharge {

namespace {

void collect(const aiScene* scene, const aiNode* node, const aiMatrix4x4& parent, double unit_m,
             const std::string& file_stem, std::map<std::string, MeshPart>& parts, std::vector<std::string>& order) {
  const aiMatrix4x4 xf = parent * node->mTransformation;
  for (unsigned i = 0; i < node->mNumMeshes; ++i) {
    const aiMesh* mesh = scene->mMeshes[node->mMeshes[i]];
    std::string name;
    if (node != scene->mRootNode && node->mName.length > 0) name = node->mName.C_Str();
    if (name.empty() && mesh->mName.length > 0) name = mesh->mName.C_Str();
    if (name.empty()) name = file_stem;
    auto [it, inserted] = parts.try_emplace(name);
    if (inserted) {
      it->second.name = name;
      order.push_back(name);
    }
    MeshPart& part = it->second;
    const int base = static_cast<int>(part.vertices_m.size());
    for (unsigned v = 0; v < mesh->mNumVertices; ++v) {
      const aiVector3D p = xf * mesh->mVertices[v];
      part.vertices_m.emplace_back(double(p.x) * unit_m, double(p.y) * unit_m, double(p.z) * unit_m);
    }
    for (unsigned f = 0; f < mesh->mNumFaces; ++f) {
      const aiFace& face = mesh->mFaces[f];
      if (face.mNumIndices != 3) continue;  // points and lines carry no area
      part.triangles.push_back({base + int(face.mIndices[0]), base + int(face.mIndices[1]), base + int(face.mIndices[2])});
    }
  }
  for (unsigned c = 0; c < node->mNumChildren; ++c) collect(scene, node->mChildren[c], xf, unit_m, file_stem, parts, order);
}

}  // namespace

std::vector<MeshPart> read_ply(const std::string& path, double unit_m);  // ply_reader.cpp

namespace {

std::vector<MeshPart> import_with_assimp(const std::string& path, double unit_m) {
  Assimp::Importer importer;
  // Keep part boundaries; only triangulate and weld within a mesh.
  importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE, aiPrimitiveType_POINT | aiPrimitiveType_LINE);
  const aiScene* scene = importer.ReadFile(
      path, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_SortByPType);
  if (!scene || !scene->mRootNode || (scene->mFlags & AI_SCENE_FLAGS_INCOMPLETE))
    throw InputError(path, 0, 0, std::string("cannot read mesh: ") + importer.GetErrorString());
  std::map<std::string, MeshPart> parts;
  std::vector<std::string> order;
  collect(scene, scene->mRootNode, aiMatrix4x4(), unit_m, std::filesystem::path(path).stem().string(), parts, order);
  std::vector<MeshPart> out;
  for (const auto& name : order)
    if (!parts[name].triangles.empty()) out.push_back(std::move(parts[name]));
  return out;
}

// The child's answer: 'E' + message, or 'P' + parts, as raw bytes.
template <class T>
void put(std::string& b, const T& v) {
  b.append(reinterpret_cast<const char*>(&v), sizeof v);
}
template <class T>
bool get(const std::string& b, std::size_t& p, T& v) {
  if (p + sizeof v > b.size()) return false;
  std::memcpy(&v, b.data() + p, sizeof v);
  p += sizeof v;
  return true;
}

std::string encode(const std::vector<MeshPart>& parts) {
  std::string b = "P";
  put(b, static_cast<uint64_t>(parts.size()));
  for (const auto& part : parts) {
    put(b, static_cast<uint64_t>(part.name.size()));
    b += part.name;
    put(b, static_cast<uint64_t>(part.vertices_m.size()));
    for (const auto& v : part.vertices_m) {
      put(b, v.x());
      put(b, v.y());
      put(b, v.z());
    }
    put(b, static_cast<uint64_t>(part.triangles.size()));
    for (const auto& t : part.triangles)
      for (int i : t) put(b, static_cast<int32_t>(i));
  }
  return b;
}

bool decode(const std::string& b, std::vector<MeshPart>& parts) {
  std::size_t p = 1;
  uint64_t n = 0;
  if (!get(b, p, n)) return false;
  for (uint64_t k = 0; k < n; ++k) {
    MeshPart part;
    uint64_t len = 0, nv = 0, nt = 0;
    if (!get(b, p, len) || p + len > b.size()) return false;
    part.name = b.substr(p, len);
    p += len;
    if (!get(b, p, nv)) return false;
    for (uint64_t i = 0; i < nv; ++i) {
      double x, y, z;
      if (!get(b, p, x) || !get(b, p, y) || !get(b, p, z)) return false;
      part.vertices_m.emplace_back(x, y, z);
    }
    if (!get(b, p, nt)) return false;
    for (uint64_t i = 0; i < nt; ++i) {
      int32_t a, c, d;
      if (!get(b, p, a) || !get(b, p, c) || !get(b, p, d)) return false;
      part.triangles.push_back({a, c, d});
    }
    parts.push_back(std::move(part));
  }
  return p == b.size();
}

}  // namespace

namespace {
std::string& helper_path() {
  static std::string p;
  return p;
}
}  // namespace

void set_mesh_import_helper(const std::string& executable) { helper_path() = executable; }
const std::string& mesh_import_helper() { return helper_path(); }

int run_mesh_import_helper(const std::string& path, double unit_m, long parent_pid) {
  ::prctl(PR_SET_PDEATHSIG, SIGKILL);  // dies with photocharge (a stop signal ends it at once)
  if (::getppid() != static_cast<pid_t>(parent_pid)) return 1;
#if !defined(__SANITIZE_ADDRESS__) && !defined(__has_feature)
  // A crafted file (a glTF buffer naming /dev/zero with a huge byteLength) cannot make the
  // importer take the machine's memory: 8 GiB of address space at most.
  const rlimit cap{8ull << 30, 8ull << 30};
  ::setrlimit(RLIMIT_AS, &cap);
#endif
  std::string answer;
  try {
    answer = encode(import_with_assimp(path, unit_m));
  } catch (const std::exception& e) {
    answer = std::string("E") + e.what();
  }
  std::size_t off = 0;
  while (off < answer.size()) {
    const ssize_t w = ::write(1, answer.data() + off, answer.size() - off);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return 1;
    off += static_cast<std::size_t>(w);
  }
  return 0;
}

namespace {
/// assimp keeps names of at most kMaxAssimpName bytes (aiString) and only the first word of an
/// OBJ object or group name: a longer name would reach the sensor as another name (the file's
/// stem), and "o Body 1" and "o Body 2" would merge into one part "Body", so both are refused
/// here, at their line, before the import.
constexpr std::size_t kMaxAssimpName = 1023;
void check_obj_names(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.rfind("o ", 0) != 0 && line.rfind("g ", 0) != 0) continue;
    const std::size_t begin = line.find_first_not_of(" \t", 2), end = line.find_last_not_of(" \t\r");
    if (begin == std::string::npos) continue;
    const std::size_t size = end + 1 - begin;
    if (size > kMaxAssimpName)
      throw InputError(path, n, 3, "an object or group name of " + std::to_string(size) + " bytes; at most " + std::to_string(kMaxAssimpName) +
                                       " (the mesh reader keeps at most that many bytes of a name)");
    const std::size_t gap = line.find_first_of(" \t", begin);
    if (gap < end)
      throw InputError(path, n, static_cast<int>(gap) + 1, "an object or group name with a space: the mesh reader keeps only its first word ('" +
                                                              line.substr(begin, gap - begin) + "'); join the words with '_'");
  }
}
}  // namespace

std::vector<MeshPart> import_mesh(const std::string& path, double unit_m, double timeout_s) {
  if (!std::filesystem::is_regular_file(path)) throw InputError(path, 0, 0, "cannot open mesh file");
  std::string ext = std::filesystem::path(path).extension().string();
  for (char& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (ext == ".ply") return read_ply(path, unit_m);
  if (ext == ".obj") check_obj_names(path);
  if (mesh_import_helper().empty()) {
    std::vector<MeshPart> parts = import_with_assimp(path, unit_m);
    if (parts.empty()) throw InputError(path, 0, 0, "mesh contains no triangles");
    return parts;
  }
  // assimp runs in a helper process (the binary itself, `__import-mesh`, started with
  // posix_spawn: safe in a multithreaded process, unlike fork): a malformed file that makes it
  // loop or crash (both found by fuzzing assimp 5.2) ends in a clear error here instead of a hung
  // or crashed photocharge.
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error(path + ": cannot create a pipe for the mesh importer");
  char unit[64];
  std::snprintf(unit, sizeof unit, "%.17g", unit_m);
  const std::string parent = std::to_string(::getpid());
  std::vector<std::string> argv_s = {mesh_import_helper(), "__import-mesh", path, unit, parent};
  SpawnIo io;
  io.stdout_fd = fds[1];
  int rc = 0;
  const pid_t pid = spawn_program(argv_s, io, rc);
  if (rc != 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    throw std::runtime_error(path + ": cannot start the mesh importer: " + std::strerror(rc));
  }
  ::close(fds[1]);
  std::string answer;
  char buf[65536];
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  bool timed_out = false;
  while (true) {
    const double left = std::chrono::duration<double>(deadline - std::chrono::steady_clock::now()).count();
    if (left <= 0) {
      timed_out = true;
      break;
    }
    pollfd pfd{fds[0], POLLIN, 0};
    const int r = ::poll(&pfd, 1, static_cast<int>(std::min(left * 1000.0, 1000.0)) + 1);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) continue;
    const ssize_t n = ::read(fds[0], buf, sizeof buf);
    if (n <= 0) break;
    answer.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fds[0]);
  if (timed_out) ::kill(pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (timed_out)
    throw InputError(path, 0, 0, "the mesh importer did not finish within " + std::to_string(static_cast<int>(timeout_s)) +
                                     " s (a malformed file?)");
  if (WIFSIGNALED(status) || answer.empty()) throw InputError(path, 0, 0, "the mesh importer (assimp) crashed reading this file");
  if (answer[0] == 'E') throw InputError(path, 0, 0, answer.substr(1).rfind(path + ": ", 0) == 0 ? answer.substr(1 + path.size() + 2) : answer.substr(1));
  std::vector<MeshPart> parts;
  if (!decode(answer, parts)) throw InputError(path, 0, 0, "the mesh importer returned a malformed answer");
  if (parts.empty()) throw InputError(path, 0, 0, "mesh contains no triangles");
  return parts;
}

void append_parts(SensorModel& model, const std::vector<MeshPart>& parts, const std::vector<int>& part_surface) {
  std::map<std::array<double, 3>, int> index;
  for (std::size_t v = 0; v < model.vertices_m.size(); ++v) {
    const auto& p = model.vertices_m[v];
    index.try_emplace({p.x(), p.y(), p.z()}, static_cast<int>(v));
  }
  for (std::size_t i = 0; i < parts.size(); ++i) {
    std::vector<int> remap(parts[i].vertices_m.size());
    for (std::size_t v = 0; v < parts[i].vertices_m.size(); ++v) {
      const auto& p = parts[i].vertices_m[v];
      auto [it, inserted] = index.try_emplace({p.x(), p.y(), p.z()}, static_cast<int>(model.vertices_m.size()));
      if (inserted) model.vertices_m.push_back(p);
      remap[v] = it->second;
    }
    for (const auto& t : parts[i].triangles) {
      model.triangles.push_back({remap[t[0]], remap[t[1]], remap[t[2]]});
      model.triangle_surface.push_back(part_surface[i]);
    }
  }
}

std::string export_mesh_bytes(const SensorModel& m, const std::string& format, double unit_m) {
  if (format == "stl") {
    // ASCII STL with one named solid per surface (assimp's STL exporter merges parts).
    std::ostringstream o;
    o.precision(9);
    for (std::size_t s = 0; s < m.surfaces.size(); ++s) {
      bool any = false;
      for (std::size_t t = 0; t < m.triangles.size(); ++t) {
        if (m.triangle_surface[t] != static_cast<int>(s)) continue;
        if (!any) o << "solid " << m.surfaces[s].name << "\n";
        any = true;
        const Eigen::Vector3d n = m.triangle_normal(t);
        o << "facet normal " << n.x() << " " << n.y() << " " << n.z() << "\nouter loop\n";
        for (int v : m.triangles[t]) {
          const Eigen::Vector3d p = m.vertices_m[v] / unit_m;
          o << "vertex " << p.x() << " " << p.y() << " " << p.z() << "\n";
        }
        o << "endloop\nendfacet\n";
      }
      if (any) o << "endsolid " << m.surfaces[s].name << "\n";
    }
    return o.str();
  }
  std::string id;
  if (format == "obj") id = "objnomtl";
  else if (format == "ply") id = "plyb";
  else if (format == "glb") id = "glb2";
  else throw InputError("unknown mesh export format '" + format + "' (obj | ply | glb | stl)");

  aiScene scene;
  scene.mNumMaterials = 1;
  scene.mMaterials = new aiMaterial*[1]{new aiMaterial()};
  std::vector<int> used;
  for (std::size_t s = 0; s < m.surfaces.size(); ++s)
    for (std::size_t t = 0; t < m.triangles.size(); ++t)
      if (m.triangle_surface[t] == static_cast<int>(s)) {
        used.push_back(static_cast<int>(s));
        break;
      }
  // Exception-safe under an allocation failure: every array starts null-filled and every count
  // grows only with what is in place, so the scene's destructor frees exactly what was made.
  scene.mMeshes = new aiMesh*[used.size()]();
  scene.mNumMeshes = 0;
  scene.mRootNode = new aiNode("sensor");
  scene.mRootNode->mChildren = new aiNode*[used.size()]();
  scene.mRootNode->mNumChildren = 0;
  for (std::size_t k = 0; k < used.size(); ++k) {
    const int s = used[k];
    std::vector<int> tris;
    for (std::size_t t = 0; t < m.triangles.size(); ++t)
      if (m.triangle_surface[t] == s) tris.push_back(static_cast<int>(t));
    auto* mesh = new aiMesh();
    scene.mMeshes[k] = mesh;
    scene.mNumMeshes = static_cast<unsigned>(k + 1);
    mesh->mName = m.surfaces[s].name;
    mesh->mMaterialIndex = 0;
    mesh->mPrimitiveTypes = aiPrimitiveType_TRIANGLE;
    std::map<int, unsigned> local;
    for (int t : tris)
      for (int v : m.triangles[t]) local.try_emplace(v, static_cast<unsigned>(local.size()));
    mesh->mVertices = new aiVector3D[local.size()];
    mesh->mNumVertices = static_cast<unsigned>(local.size());
    for (const auto& [v, l] : local) {
      const auto& p = m.vertices_m[v];
      mesh->mVertices[l] = aiVector3D(ai_real(p.x() / unit_m), ai_real(p.y() / unit_m), ai_real(p.z() / unit_m));
    }
    mesh->mFaces = new aiFace[tris.size()];
    mesh->mNumFaces = static_cast<unsigned>(tris.size());
    for (std::size_t f = 0; f < tris.size(); ++f) {
      mesh->mFaces[f].mIndices = new unsigned[3];
      mesh->mFaces[f].mNumIndices = 3;
      for (int c = 0; c < 3; ++c) mesh->mFaces[f].mIndices[c] = local[m.triangles[tris[f]][c]];
    }
    auto* node = new aiNode(m.surfaces[s].name);
    node->mParent = scene.mRootNode;
    scene.mRootNode->mChildren[k] = node;
    scene.mRootNode->mNumChildren = static_cast<unsigned>(k + 1);
    node->mMeshes = new unsigned[1]{static_cast<unsigned>(k)};
    node->mNumMeshes = 1;
  }
  Assimp::Exporter exporter;
  const aiExportDataBlob* blob = exporter.ExportToBlob(&scene, id);
  if (!blob) {
    // assimp swallows std::bad_alloc and leaves no message: say what is known.
    std::string why = exporter.GetErrorString() ? exporter.GetErrorString() : "";
    if (why.empty())
      why = "assimp's exporter gave no reason (" + std::to_string(m.triangles.size()) + " triangles: most likely out of memory; export fewer or use obj)";
    throw std::runtime_error("cannot export the mesh as " + format + ": " + why);
  }
  return std::string(static_cast<const char*>(blob->data), blob->size);
}

void export_mesh(const SensorModel& m, const std::string& path, const std::string& format, double unit_m) {
  const std::string bytes = export_mesh_bytes(m, format, unit_m);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary);
    f << bytes;
    if (!f) {
      std::remove(tmp.c_str());
      throw InputError(path, 0, 0, "cannot write mesh");
    }
  }
  std::filesystem::rename(tmp, path);
}


// ---- SHA-256 (FIPS 180-4) ----
std::string sha256_hex(const std::string& bytes) {
  static constexpr uint32_t k[64] = {
      0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
      0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
      0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
      0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
      0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
      0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
      0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
      0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};
  uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
  std::string msg = bytes;
  const uint64_t bit_len = static_cast<uint64_t>(bytes.size()) * 8;
  msg.push_back(static_cast<char>(0x80));
  while (msg.size() % 64 != 56) msg.push_back(0);
  for (int i = 7; i >= 0; --i) msg.push_back(static_cast<char>((bit_len >> (8 * i)) & 0xff));
  auto rotr = [](uint32_t x, int n) { return (x >> n) | (x << (32 - n)); };
  for (std::size_t off = 0; off < msg.size(); off += 64) {
    uint32_t w[64];
    for (int i = 0; i < 16; ++i)
      w[i] = (uint32_t(uint8_t(msg[off + 4 * i])) << 24) | (uint32_t(uint8_t(msg[off + 4 * i + 1])) << 16) |
             (uint32_t(uint8_t(msg[off + 4 * i + 2])) << 8) | uint32_t(uint8_t(msg[off + 4 * i + 3]));
    for (int i = 16; i < 64; ++i) {
      const uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
      const uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], hh = h[7];
    for (int i = 0; i < 64; ++i) {
      const uint32_t S1 = rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25);
      const uint32_t ch = (e & f) ^ (~e & g);
      const uint32_t t1 = hh + S1 + ch + k[i] + w[i];
      const uint32_t S0 = rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22);
      const uint32_t maj = (a & b) ^ (a & c) ^ (b & c);
      const uint32_t t2 = S0 + maj;
      hh = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += hh;
  }
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (uint32_t v : h)
    for (int i = 28; i >= 0; i -= 4) out.push_back(hex[(v >> i) & 0xf]);
  return out;
}

}  // namespace photocharge
