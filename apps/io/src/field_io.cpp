// TetGen's files, FIELD.vtu (VTK XML, base64 binary with UInt64 block headers) and its reader.
#include "photocharge/io/field_io.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/io/absorption_io.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <optional>
#include <fstream>
#include <map>
#include <sstream>
#include <string_view>

#include "photocharge/common/error.hpp"
#include "photocharge/io/files.hpp"

namespace photocharge::io {

namespace {

constexpr char kB64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

void base64_append(std::string& out, const unsigned char* p, std::size_t n) {
  std::size_t i = 0;
  for (; i + 2 < n; i += 3) {
    const std::uint32_t v = (std::uint32_t{p[i]} << 16) | (std::uint32_t{p[i + 1]} << 8) | p[i + 2];
    out += kB64[(v >> 18) & 63];
    out += kB64[(v >> 12) & 63];
    out += kB64[(v >> 6) & 63];
    out += kB64[v & 63];
  }
  if (i < n) {
    std::uint32_t v = std::uint32_t{p[i]} << 16;
    if (i + 1 < n) v |= std::uint32_t{p[i + 1]} << 8;
    out += kB64[(v >> 18) & 63];
    out += kB64[(v >> 12) & 63];
    out += i + 1 < n ? kB64[(v >> 6) & 63] : '=';
    out += '=';
  }
}

/// Decodes one padded base64 block starting at `pos` of `s` into `out`; returns the position after
/// it (after its padding), or npos when malformed.
std::size_t base64_block(const std::string& s, std::size_t pos, std::size_t bytes, std::vector<unsigned char>& out) {
  static const std::array<int, 256> table = [] {
    std::array<int, 256> t{};
    t.fill(-1);
    for (int i = 0; i < 64; ++i) t[static_cast<unsigned char>(kB64[i])] = i;
    return t;
  }();
  const std::size_t chars = 4 * ((bytes + 2) / 3);
  if (pos + chars > s.size()) return std::string::npos;
  out.resize(bytes);
  std::size_t o = 0;
  for (std::size_t i = 0; i < chars; i += 4) {
    std::uint32_t v = 0;
    for (int k = 0; k < 4; ++k) {
      const char c = s[pos + i + static_cast<std::size_t>(k)];
      const int d = c == '=' ? 0 : table[static_cast<unsigned char>(c)];
      if (d < 0) return std::string::npos;
      v = (v << 6) | static_cast<std::uint32_t>(d);
    }
    for (int k = 0; k < 3 && o < bytes; ++k) out[o++] = static_cast<unsigned char>((v >> (16 - 8 * k)) & 255);
  }
  return pos + chars;
}

template <class T>
void data_array(std::string& out, const char* type, const std::string& name, int components, const std::vector<T>& v, bool field_data = false) {
  out += "<DataArray type=\"";
  out += type;
  out += "\" Name=\"" + name + "\"";
  if (components > 1) out += " NumberOfComponents=\"" + std::to_string(components) + "\"";
  if (field_data) out += " NumberOfTuples=\"" + std::to_string(v.size() / static_cast<std::size_t>(components)) + "\"";
  out += " format=\"binary\">\n";
  const std::uint64_t bytes = v.size() * sizeof(T);
  base64_append(out, reinterpret_cast<const unsigned char*>(&bytes), sizeof bytes);
  base64_append(out, reinterpret_cast<const unsigned char*>(v.data()), bytes);
  out += "\n</DataArray>\n";
}

/// The lines of text that hold more than blanks, each cut at a '#' (TetGen's comments): views
/// into text.
std::vector<std::string_view> split_lines(const std::string& text) {
  std::vector<std::string_view> lines;
  std::size_t at = 0;
  while (at < text.size()) {
    std::size_t end = text.find('\n', at);
    if (end == std::string::npos) end = text.size();
    std::string_view line(text.data() + at, end - at);
    if (const auto hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);
    if (line.find_first_not_of(" \t\r") != std::string_view::npos) lines.push_back(line);
    at = end + 1;
  }
  return lines;
}

/// The blank-separated numbers of one line, read in order (std::from_chars: the correctly
/// rounded value, as strtod gives it). next() is false at the line's end or on a token that is
/// not wholly a number of that type.
class LineNumbers {
 public:
  explicit LineNumbers(std::string_view line) : p_(line.data()), end_(line.data() + line.size()) {}
  template <class T>
  bool next(T& value) {
    while (p_ < end_ && (*p_ == ' ' || *p_ == '\t' || *p_ == '\r')) ++p_;
    const auto [q, ec] = std::from_chars(p_, end_, value);
    if (ec != std::errc() || (q < end_ && *q != ' ' && *q != '\t' && *q != '\r')) return false;
    p_ = q;
    return true;
  }

 private:
  const char* p_;
  const char* end_;
};

std::string read_whole(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError("the mesher wrote no " + path);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace

std::string tetgen_smesh(const electrostatics::GapBoundary& g, double max_volume_m3) {
  std::ostringstream s;
  s.precision(17);
  s << "# the gap of a photocharge sensor: nodes (m), facets with marker = boundary marker + 1\n";
  s << g.points_m.size() << " 3 0 0\n";
  for (std::size_t i = 0; i < g.points_m.size(); ++i) s << i << " " << g.points_m[i].x() << " " << g.points_m[i].y() << " " << g.points_m[i].z() << "\n";
  s << g.triangles.size() << " 1\n";
  for (std::size_t t = 0; t < g.triangles.size(); ++t)
    s << "3 " << g.triangles[t][0] << " " << g.triangles[t][1] << " " << g.triangles[t][2] << " " << g.marker[t] + 1 << "\n";
  s << "1\n0 " << g.tm_inside_m.x() << " " << g.tm_inside_m.y() << " " << g.tm_inside_m.z() << "\n";
  s << "1\n0 " << g.vacuum_point_m.x() << " " << g.vacuum_point_m.y() << " " << g.vacuum_point_m.z() << " 1 " << max_volume_m3 << "\n";
  return s.str();
}

std::string tetgen_mtr(const electrostatics::GapBoundary& g, double size_m, double rim_size_m) {
  std::ostringstream s;
  s.precision(17);
  s << g.points_m.size() << " 1\n";
  for (std::size_t i = 0; i < g.points_m.size(); ++i) s << (i < g.rim.size() && g.rim[i] ? rim_size_m : size_m) << "\n";
  return s.str();
}

electrostatics::TetMesh read_tetgen(const std::string& stem) {
  electrostatics::TetMesh m;
  auto bad = [&](const std::string& file) { return IoError("the mesher's output " + file + " is malformed"); };
  {
    const std::string path = stem + ".node";
    const std::string text = read_whole(path);
    const auto lines = split_lines(text);
    if (lines.empty()) throw bad(path);
    LineNumbers h(lines[0]);
    long long n = 0, dim = 0;
    if (!h.next(n) || !h.next(dim) || dim != 3 || n < 4 || static_cast<std::size_t>(n) + 1 > lines.size()) throw bad(path);
    m.vertices_m.resize(static_cast<std::size_t>(n));
    for (long long i = 0; i < n; ++i) {
      LineNumbers l(lines[static_cast<std::size_t>(i) + 1]);
      long long id = 0;
      double x = 0, y = 0, z = 0;
      if (!l.next(id) || !l.next(x) || !l.next(y) || !l.next(z) || id != i || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
        throw bad(path);
      m.vertices_m[static_cast<std::size_t>(i)] = {x, y, z};
    }
  }
  {
    const std::string path = stem + ".ele";
    const std::string text = read_whole(path);
    const auto lines = split_lines(text);
    if (lines.empty()) throw bad(path);
    LineNumbers h(lines[0]);
    long long n = 0, npt = 0, nattr = 0;
    if (!h.next(n) || !h.next(npt) || !h.next(nattr) || npt != 4 || nattr != 1 || static_cast<std::size_t>(n) + 1 > lines.size()) throw bad(path);
    const long long nv = static_cast<long long>(m.vertices_m.size());
    m.tets.reserve(static_cast<std::size_t>(n));
    for (long long i = 0; i < n; ++i) {
      LineNumbers l(lines[static_cast<std::size_t>(i) + 1]);
      long long id = 0;
      std::array<long long, 4> v{};
      double attr = 0;
      if (!l.next(id) || !l.next(v[0]) || !l.next(v[1]) || !l.next(v[2]) || !l.next(v[3]) || !l.next(attr)) throw bad(path);
      for (long long k : v)
        if (k < 0 || k >= nv) throw bad(path);
      if (attr != 1.0) continue;
      std::array<int, 4> t{static_cast<int>(v[0]), static_cast<int>(v[1]), static_cast<int>(v[2]), static_cast<int>(v[3])};
      const auto& p = m.vertices_m;
      const double det = (p[static_cast<std::size_t>(t[1])] - p[static_cast<std::size_t>(t[0])])
                             .dot((p[static_cast<std::size_t>(t[2])] - p[static_cast<std::size_t>(t[0])]).cross(p[static_cast<std::size_t>(t[3])] - p[static_cast<std::size_t>(t[0])]));
      if (det < 0) std::swap(t[1], t[2]);
      m.tets.push_back(t);
    }
    if (m.tets.empty()) throw IoError("the mesher found no tetrahedron in the gap");
  }
  // The marked faces (sorted vertex triple -> surface), in file order among equal triples: the
  // last one a triple is given holds.
  std::vector<std::pair<std::array<int, 3>, int>> marker;
  {
    const std::string path = stem + ".face";
    const std::string text = read_whole(path);
    const auto lines = split_lines(text);
    if (lines.empty()) throw bad(path);
    LineNumbers h(lines[0]);
    long long n = 0, nbm = 0;
    if (!h.next(n) || !h.next(nbm) || nbm != 1 || static_cast<std::size_t>(n) + 1 > lines.size()) throw bad(path);
    marker.reserve(static_cast<std::size_t>(n));
    for (long long i = 0; i < n; ++i) {
      LineNumbers l(lines[static_cast<std::size_t>(i) + 1]);
      long long id = 0, mk = 0;
      std::array<int, 3> f{};
      if (!l.next(id) || !l.next(f[0]) || !l.next(f[1]) || !l.next(f[2]) || !l.next(mk)) throw bad(path);
      std::sort(f.begin(), f.end());
      if (mk > 0) marker.push_back({f, static_cast<int>(mk - 1)});
    }
    std::stable_sort(marker.begin(), marker.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  }
  // The boundary of the kept region: the faces of one kept tetrahedron only, in the order of
  // their sorted vertex triples.
  static constexpr int kFaces[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};
  struct Face {
    std::array<int, 3> key, f;
  };
  std::vector<Face> faces;
  faces.reserve(4 * m.tets.size());
  for (const auto& t : m.tets)
    for (const auto& fv : kFaces) {
      Face x{{}, {t[static_cast<std::size_t>(fv[0])], t[static_cast<std::size_t>(fv[1])], t[static_cast<std::size_t>(fv[2])]}};
      x.key = x.f;
      std::sort(x.key.begin(), x.key.end());
      faces.push_back(x);
    }
  std::sort(faces.begin(), faces.end(), [](const Face& a, const Face& b) { return a.key < b.key; });
  for (std::size_t i = 0; i < faces.size();) {
    std::size_t j = i + 1;
    while (j < faces.size() && faces[j].key == faces[i].key) ++j;
    if (j == i + 1) {
      const auto after = std::upper_bound(marker.begin(), marker.end(), faces[i].key, [](const std::array<int, 3>& k, const auto& e) { return k < e.first; });
      if (after == marker.begin() || std::prev(after)->first != faces[i].key)
        throw IoError("the mesher left a boundary face of the gap on no surface of the sensor");
      m.faces.push_back(faces[i].f);
      m.face_marker.push_back(std::prev(after)->second);
    }
    i = j;
  }
  return m;
}

std::string field_vtu(const electrostatics::FieldResult& r) {
  const auto& s = r.space;
  std::string out;
  out.reserve(s.nodes_m.size() * (3 + r.basis.size()) * 11 + s.cells.size() * 120);
  out += "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n";
  out += "<UnstructuredGrid>\n";
  // The boundary faces of the gap (vertex indices) and their markers (a sensor surface's index,
  // or surface_count + cap): where electrons land. FieldData, which ParaView keeps and ignores.
  out += "<FieldData>\n";
  std::vector<std::int64_t> faces;
  faces.reserve(3 * s.faces.size());
  for (const auto& f : s.faces) faces.insert(faces.end(), {f[0], f[1], f[2]});
  data_array(out, "Int64", "boundary_faces", 3, faces, true);
  data_array(out, "Int32", "boundary_marker", 1, std::vector<std::int32_t>(s.face_marker.begin(), s.face_marker.end()), true);
  out += "</FieldData>\n";
  out += "<Piece NumberOfPoints=\"" + std::to_string(s.nodes_m.size()) + "\" NumberOfCells=\"" + std::to_string(s.cells.size()) + "\">\n";
  out += "<Points>\n";
  std::vector<double> xyz;
  xyz.reserve(3 * s.nodes_m.size());
  for (const auto& p : s.nodes_m) xyz.insert(xyz.end(), {p.x(), p.y(), p.z()});
  data_array(out, "Float64", "Points", 3, xyz);
  out += "</Points>\n<Cells>\n";
  const int npc = s.nodes_per_cell();
  std::vector<std::int64_t> conn, offsets;
  conn.reserve(s.cells.size() * static_cast<std::size_t>(npc));
  for (const auto& c : s.cells) {
    for (int k = 0; k < npc; ++k) conn.push_back(c[static_cast<std::size_t>(k)]);
    offsets.push_back(static_cast<std::int64_t>(conn.size()));
  }
  data_array(out, "Int64", "connectivity", 1, conn);
  data_array(out, "Int64", "offsets", 1, offsets);
  data_array(out, "UInt8", "types", 1, std::vector<std::uint8_t>(s.cells.size(), s.order == 1 ? 10 : 24));
  out += "</Cells>\n<PointData>\n";
  for (std::size_t k = 0; k < r.conductors.size(); ++k)
    data_array(out, "Float64", "phi_" + r.conductors[k].name, 1, std::vector<double>(r.basis[k].data(), r.basis[k].data() + r.basis[k].size()));
  out += "</PointData>\n<CellData>\n";
  data_array(out, "Float64", "quality", 1, r.cell_quality);
  out += "</CellData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n";
  return out;
}

namespace {

/// The arrays of a FIELD.vtu by name (raw bytes) and the Piece's sizes.
struct VtuArrays {
  std::uint64_t points = 0, cells = 0;
  std::map<std::string, std::pair<std::string, std::vector<unsigned char>>> arrays;  // name -> (type, bytes)
};

std::string attribute(const std::string& tag, const std::string& name) {
  const std::string key = " " + name + "=\"";
  const auto p = tag.find(key);
  if (p == std::string::npos) return "";
  const auto e = tag.find('"', p + key.size());
  return e == std::string::npos ? "" : tag.substr(p + key.size(), e - p - key.size());
}

VtuArrays parse_vtu(const std::string& text, const std::string& path) {
  VtuArrays v;
  auto fail = [&](const std::string& what) { return InputError(path, 0, 0, what); };
  const auto piece = text.find("<Piece ");
  if (text.find("header_type=\"UInt64\"") == std::string::npos || piece == std::string::npos)
    throw fail("not a photocharge FIELD.vtu (VTK XML with UInt64 headers)");
  const std::string ptag = text.substr(piece, text.find('>', piece) - piece);
  try {
    v.points = std::stoull(attribute(ptag, "NumberOfPoints"));
    v.cells = std::stoull(attribute(ptag, "NumberOfCells"));
  } catch (const std::exception&) {
    throw fail("the Piece has no NumberOfPoints / NumberOfCells");
  }
  std::size_t pos = text.find("<UnstructuredGrid");
  while ((pos = text.find("<DataArray ", pos)) != std::string::npos) {
    const auto close = text.find('>', pos);
    if (close == std::string::npos) throw fail("a DataArray is not closed");
    const std::string tag = text.substr(pos, close - pos);
    const std::string name = attribute(tag, "Name"), type = attribute(tag, "type");
    if (attribute(tag, "format") != "binary") throw fail("DataArray '" + name + "' is not in binary format");
    std::size_t p = text.find_first_not_of(" \t\r\n", close + 1);
    std::vector<unsigned char> header, data;
    if (p == std::string::npos || (p = base64_block(text, p, 8, header)) == std::string::npos) throw fail("DataArray '" + name + "' has no header");
    std::uint64_t bytes = 0;
    std::memcpy(&bytes, header.data(), 8);
    if (bytes > text.size()) throw fail("DataArray '" + name + "' is longer than the file");
    if (base64_block(text, p, bytes, data) == std::string::npos) throw fail("DataArray '" + name + "' is truncated or not base64");
    v.arrays[name] = {type, std::move(data)};
    pos = close;
  }
  return v;
}

template <class T>
std::vector<T> typed(const VtuArrays& v, const std::string& name, const char* type, std::size_t count, const std::string& path) {
  const auto it = v.arrays.find(name);
  if (it == v.arrays.end()) throw InputError(path, 0, 0, "no array '" + name + "'");
  if (it->second.first != type || it->second.second.size() != count * sizeof(T))
    throw InputError(path, 0, 0, "array '" + name + "' is not " + std::to_string(count) + " values of " + type);
  std::vector<T> out(count);
  std::memcpy(out.data(), it->second.second.data(), count * sizeof(T));
  return out;
}

}  // namespace

namespace {
/// How far a conductor's solution may leave [0, 1]: a finite-element solution over- and undershoots
/// where its cells are obtuse (P1 on the default sensor: down to -0.05).
constexpr double kBasisTolerance = 0.25;
}  // namespace

/// The mesh, boundary faces and basis of f.vtu_path into f (its order, conductors,
/// surface_count and caps set), each array checked.
void read_vtu_into(LoadedField& f) {
  const VtuArrays v = parse_vtu(read_file(f.vtu_path, kMaxMeshBytes), f.vtu_path);
  const std::size_t np = v.points, nc = v.cells;
  const int npc = f.space.nodes_per_cell();
  const auto xyz = typed<double>(v, "Points", "Float64", 3 * np, f.vtu_path);
  const auto conn = typed<std::int64_t>(v, "connectivity", "Int64", nc * static_cast<std::size_t>(npc), f.vtu_path);
  f.space.nodes_m.resize(np);
  for (std::size_t i = 0; i < np; ++i) {
    f.space.nodes_m[i] = {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]};
    if (!f.space.nodes_m[i].allFinite()) throw InputError(f.vtu_path, 0, 0, "a point is not finite");
  }
  f.space.cells.resize(nc);
  for (std::size_t c = 0; c < nc; ++c) {
    f.space.cells[c].fill(-1);
    for (int k = 0; k < npc; ++k) {
      const std::int64_t n = conn[c * static_cast<std::size_t>(npc) + static_cast<std::size_t>(k)];
      if (n < 0 || static_cast<std::size_t>(n) >= np) throw InputError(f.vtu_path, 0, 0, "a cell names a point that does not exist");
      f.space.cells[c][static_cast<std::size_t>(k)] = static_cast<int>(n);
    }
  }
  // The boundary faces (FieldData): vertex indices of a cell's corners, markers below
  // surface_count + caps.
  const auto fit = v.arrays.find("boundary_marker");
  if (fit == v.arrays.end()) throw InputError(f.vtu_path, 0, 0, "has no boundary faces (written by an older photocharge): recompute the field");
  const std::size_t nf = fit->second.second.size() / sizeof(std::int32_t);
  const auto marker = typed<std::int32_t>(v, "boundary_marker", "Int32", nf, f.vtu_path);
  const auto faces = typed<std::int64_t>(v, "boundary_faces", "Int64", 3 * nf, f.vtu_path);
  const int max_marker = f.space.surface_count + f.caps;
  std::vector<char> corner(np, 0);
  for (std::size_t c = 0; c < nc; ++c)
    for (int k = 0; k < 4; ++k) corner[static_cast<std::size_t>(f.space.cells[c][static_cast<std::size_t>(k)])] = 1;
  f.space.faces.resize(nf);
  f.space.face_marker.resize(nf);
  for (std::size_t i = 0; i < nf; ++i) {
    for (int k = 0; k < 3; ++k) {
      const std::int64_t n = faces[3 * i + static_cast<std::size_t>(k)];
      if (n < 0 || static_cast<std::size_t>(n) >= np || !corner[static_cast<std::size_t>(n)])
        throw InputError(f.vtu_path, 0, 0, "a boundary face names a point that is not a cell's corner");
      f.space.faces[i][static_cast<std::size_t>(k)] = static_cast<int>(n);
    }
    if (marker[i] < 0 || marker[i] >= max_marker) throw InputError(f.vtu_path, 0, 0, "a boundary face's marker is neither a surface nor a cap");
    f.space.face_marker[i] = marker[i];
  }
  for (const auto& c : f.conductors) {
    const auto phi = typed<double>(v, "phi_" + c.name, "Float64", np, f.vtu_path);
    f.basis.emplace_back(Eigen::Map<const Eigen::VectorXd>(phi.data(), static_cast<Eigen::Index>(np)));
    if (!f.basis.back().allFinite()) throw InputError(f.vtu_path, 0, 0, "array 'phi_" + c.name + "' is not finite");
    // A conductor's solution is 1 on it and 0 on the others: by the maximum principle every value
    // lies in [0, 1], to the solver's rounding and P2's small overshoot.
    const double lo = f.basis.back().minCoeff(), hi = f.basis.back().maxCoeff();
    if (lo < -kBasisTolerance || hi > 1 + kBasisTolerance)
      throw InputError(f.vtu_path, 0, 0, "array 'phi_" + c.name + "' has values in [" + std::to_string(lo) + ", " + std::to_string(hi) +
                                             "]; a conductor's solution lies in [0, 1]");
  }
}

LoadedField read_field(const std::string& json_path) {
  LoadedField f;
  f.json_path = json_path;
  try {
    f.json = nlohmann::json::parse(read_file(json_path));
  } catch (const nlohmann::json::exception& e) {
    throw InputError(json_path, 0, 0, std::string("not JSON: ") + e.what());
  }
  auto fail = [&](const std::string& what) { return InputError(json_path, 0, 0, what); };
  if (!f.json.is_object() || f.json.value("schema", "") != "photocharge.field/1") throw fail("not a photocharge.field/1 file");
  try {
    const std::string vtu = f.json.at("mesh_file").get<std::string>();
    if (vtu.empty() || vtu.find('/') != std::string::npos) throw fail("mesh_file must name a file beside FIELD.json");
    f.vtu_path = (std::filesystem::path(json_path).parent_path() / vtu).string();
    const int order = f.json.at("order").get<int>();
    if (order != 1 && order != 2) throw fail("order must be 1 or 2");
    f.space.order = order;
    for (const auto& c : f.json.at("conductors")) {
      electrostatics::Conductor k;
      k.name = c.at("name").get<std::string>();
      k.role = c.at("role").get<std::string>();
      f.conductors.push_back(k);
    }
    if (f.conductors.empty()) throw fail("no conductors");
    f.space.surface_count = f.json.at("surface_count").get<int>();
    f.caps = f.json.at("mesh").at("caps").get<int>();
    if (f.space.surface_count < 1 || f.space.surface_count > 1000000 || f.caps < 0 || f.caps > 1000000)
      throw fail("surface_count or mesh.caps out of range");
  } catch (const nlohmann::json::exception& e) {
    throw fail(std::string("a key is missing or of the wrong type: ") + e.what());
  }
  read_vtu_into(f);
  return f;
}

std::optional<LoadedField> read_coarse_field(const LoadedField& fine) {
  const nlohmann::json* coarse = nullptr;
  if (fine.json.contains("mesh") && fine.json["mesh"].is_object() && fine.json["mesh"].contains("coarse")) coarse = &fine.json["mesh"]["coarse"];
  if (!coarse || !coarse->is_object() || !coarse->contains("mesh_file")) return std::nullopt;
  LoadedField f;
  f.json_path = fine.json_path;
  f.json = fine.json;
  f.caps = fine.caps;
  f.conductors = fine.conductors;
  f.space.order = fine.space.order;
  f.space.surface_count = fine.space.surface_count;
  const auto& name = (*coarse)["mesh_file"];
  if (!name.is_string() || name.get<std::string>().empty() || name.get<std::string>().find('/') != std::string::npos)
    throw InputError(fine.json_path, 0, 0, "mesh.coarse.mesh_file must name a file beside FIELD.json");
  f.vtu_path = (std::filesystem::path(fine.json_path).parent_path() / name.get<std::string>()).string();
  read_vtu_into(f);
  return f;
}

std::string field_fingerprint(const std::string& json_path) {
  const nlohmann::json j = parse_json_file(json_path);
  std::string vtu;
  try {
    vtu = j.at("mesh_file").get<std::string>();
  } catch (const nlohmann::json::exception& e) {
    throw InputError(json_path, 0, 0, std::string("mesh_file: ") + e.what());
  }
  if (vtu.empty() || vtu.find('/') != std::string::npos) throw InputError(json_path, 0, 0, "mesh_file must name a file beside FIELD.json");
  return sha256_hex(read_file((std::filesystem::path(json_path).parent_path() / vtu).string(), kMaxMeshBytes));
}

void check_field_conductors(const LoadedField& f, const SensorModel& model, const std::string& sensor_path) {
  const std::vector<electrostatics::Conductor> want = electrostatics::field_conductors(model);
  auto fail = [&](const std::string& what) { return InputError(f.json_path, 0, 0, "conductors: " + what + " (" + sensor_path + "'s surfaces and roles)"); };
  const nlohmann::json& list = f.json.at("conductors");
  if (f.conductors.size() != want.size())
    throw fail(std::to_string(f.conductors.size()) + " conductors where the sensor has " + std::to_string(want.size()));
  for (std::size_t k = 0; k < want.size(); ++k) {
    const auto& got = f.conductors[k];
    for (std::size_t j = 0; j < k; ++j)
      if (f.conductors[j].name == got.name) throw fail("'" + got.name + "' is listed twice");
    if (got.name != want[k].name) throw fail("conductor " + std::to_string(k) + " is '" + got.name + "', not '" + want[k].name + "'");
    if (got.role != want[k].role) throw fail("'" + got.name + "' has role '" + got.role + "', not '" + want[k].role + "'");
    std::vector<std::string> names;
    for (int s : want[k].surfaces) names.push_back(model.surfaces[static_cast<std::size_t>(s)].name);
    const nlohmann::json* sj = list.at(k).contains("surfaces") ? &list.at(k).at("surfaces") : nullptr;
    if (!sj || !sj->is_array() || sj->size() != names.size()) throw fail("'" + got.name + "' does not list the sensor's surfaces of it");
    for (std::size_t i = 0; i < names.size(); ++i)
      if (!sj->at(i).is_string() || sj->at(i).get<std::string>() != names[i]) throw fail("'" + got.name + "' does not list the sensor's surfaces of it");
  }
}

}  // namespace photocharge::io
