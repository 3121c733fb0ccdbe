// A bounded PLY reader (ASCII, binary little and big endian). assimp 5.2's PLY loader can loop
// forever on malformed headers (found by fuzzing), so PLY files are read here instead.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "photocharge/common/error.hpp"
#include "photocharge/geometry/mesh_io.hpp"

namespace photocharge {

namespace {

enum class Fmt { ascii, le, be };

struct Property {
  std::string name, type, count_type;  // count_type non-empty: a list
};
struct Element {
  std::string name;
  uint64_t count = 0;
  std::vector<Property> props;
};

int type_size(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32") return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}

class Cursor {
 public:
  Cursor(const std::string& data, std::size_t pos, Fmt f, const std::string& path) : d_(data), p_(pos), f_(f), path_(path) {}
  double read(const std::string& type) {
    if (f_ == Fmt::ascii) {
      while (p_ < d_.size() && std::isspace(static_cast<unsigned char>(d_[p_]))) ++p_;
      const std::size_t start = p_;
      while (p_ < d_.size() && !std::isspace(static_cast<unsigned char>(d_[p_]))) ++p_;
      if (start == p_) fail("unexpected end of data");
      const std::string tok = d_.substr(start, p_ - start);
      char* end = nullptr;
      const double v = std::strtod(tok.c_str(), &end);
      if (end != tok.c_str() + tok.size() || !std::isfinite(v)) fail("'" + tok + "' is not a finite number");
      return v;
    }
    const int n = type_size(type);
    if (p_ + static_cast<std::size_t>(n) > d_.size()) fail("unexpected end of data");
    unsigned char b[8];
    std::memcpy(b, d_.data() + p_, static_cast<std::size_t>(n));
    p_ += static_cast<std::size_t>(n);
    if ((f_ == Fmt::be) != (std::endian::native == std::endian::big)) std::reverse(b, b + n);
    double v = 0;
    if (type == "char" || type == "int8") v = static_cast<int8_t>(b[0]);
    else if (type == "uchar" || type == "uint8") v = b[0];
    else if (type == "short" || type == "int16") { int16_t x; std::memcpy(&x, b, 2); v = x; }
    else if (type == "ushort" || type == "uint16") { uint16_t x; std::memcpy(&x, b, 2); v = x; }
    else if (type == "int" || type == "int32") { int32_t x; std::memcpy(&x, b, 4); v = x; }
    else if (type == "uint" || type == "uint32") { uint32_t x; std::memcpy(&x, b, 4); v = x; }
    else if (type == "float" || type == "float32") { float x; std::memcpy(&x, b, 4); v = x; }
    else { double x; std::memcpy(&x, b, 8); v = x; }
    if (!std::isfinite(v)) fail("a non-finite number");
    return v;
  }
  [[noreturn]] void fail(const std::string& what) const { throw InputError(path_, 0, 0, "PLY: " + what); }

 private:
  const std::string& d_;
  std::size_t p_;
  Fmt f_;
  const std::string& path_;
};

}  // namespace

std::vector<MeshPart> read_ply(const std::string& path, double unit_m) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, 0, 0, "cannot open mesh file");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string data = ss.str();
  // Header: lines up to "end_header".
  std::size_t pos = 0;
  int lineno = 0;
  auto next_line = [&](std::string& line) {
    if (pos >= data.size()) return false;
    const std::size_t e = data.find('\n', pos);
    line = data.substr(pos, e == std::string::npos ? std::string::npos : e - pos);
    pos = e == std::string::npos ? data.size() : e + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    ++lineno;
    return true;
  };
  std::string line;
  if (!next_line(line) || line != "ply") throw InputError(path, 1, 1, "PLY: the file does not start with 'ply'");
  Fmt fmt = Fmt::ascii;
  bool have_format = false;
  std::vector<Element> elements;
  while (true) {
    if (!next_line(line)) throw InputError(path, lineno, 1, "PLY: no end_header");
    std::istringstream ls(line);
    std::string kw;
    ls >> kw;
    if (kw == "end_header") break;
    if (kw == "comment" || kw == "obj_info" || kw.empty()) continue;
    if (kw == "format") {
      std::string f, v;
      ls >> f >> v;
      if (f == "ascii") fmt = Fmt::ascii;
      else if (f == "binary_little_endian") fmt = Fmt::le;
      else if (f == "binary_big_endian") fmt = Fmt::be;
      else throw InputError(path, lineno, 1, "PLY: unknown format '" + f + "'");
      have_format = true;
    } else if (kw == "element") {
      Element e;
      long long n = -1;
      ls >> e.name >> n;
      if (e.name.empty() || n < 0 || static_cast<unsigned long long>(n) > data.size()) throw InputError(path, lineno, 1, "PLY: bad element line");
      e.count = static_cast<uint64_t>(n);
      elements.push_back(e);
    } else if (kw == "property") {
      if (elements.empty()) throw InputError(path, lineno, 1, "PLY: property before any element");
      Property p;
      std::string t;
      ls >> t;
      if (t == "list") {
        ls >> p.count_type >> p.type >> p.name;
        if (!type_size(p.count_type) || !type_size(p.type)) throw InputError(path, lineno, 1, "PLY: bad list property");
      } else {
        p.type = t;
        ls >> p.name;
        if (!type_size(p.type)) throw InputError(path, lineno, 1, "PLY: unknown property type '" + t + "'");
      }
      if (p.name.empty()) throw InputError(path, lineno, 1, "PLY: property without a name");
      elements.back().props.push_back(p);
    } else {
      throw InputError(path, lineno, 1, "PLY: unexpected header line '" + kw + "'");
    }
  }
  if (!have_format) throw InputError(path, 0, 0, "PLY: no format line");
  MeshPart part;
  part.name = std::filesystem::path(path).stem().string();
  Cursor cur(data, pos, fmt, path);
  for (const Element& e : elements) {
    const bool is_vertex = e.name == "vertex", is_face = e.name == "face";
    for (uint64_t i = 0; i < e.count; ++i) {
      double xyz[3] = {0, 0, 0};
      int seen = 0;
      std::vector<int> poly;
      for (const Property& p : e.props) {
        if (!p.count_type.empty()) {
          const double n = cur.read(p.count_type);
          if (n < 0 || n > 1e6 || n != std::floor(n)) cur.fail("bad list length");
          const bool idx = is_face && (p.name == "vertex_indices" || p.name == "vertex_index");
          for (int k = 0; k < static_cast<int>(n); ++k) {
            const double v = cur.read(p.type);
            if (idx) {
              if (v < 0 || v != std::floor(v) || v >= 2147483647.0) cur.fail("bad vertex index");
              poly.push_back(static_cast<int>(v));
            }
          }
          continue;
        }
        const double v = cur.read(p.type);
        if (is_vertex) {
          if (p.name == "x") xyz[0] = v, seen |= 1;
          if (p.name == "y") xyz[1] = v, seen |= 2;
          if (p.name == "z") xyz[2] = v, seen |= 4;
        }
      }
      if (is_vertex) {
        if (seen != 7) cur.fail("vertices need x, y and z");
        part.vertices_m.emplace_back(xyz[0] * unit_m, xyz[1] * unit_m, xyz[2] * unit_m);
      }
      if (is_face)
        for (std::size_t k = 2; k < poly.size(); ++k) part.triangles.push_back({poly[0], poly[k - 1], poly[k]});
    }
  }
  for (const auto& t : part.triangles)
    for (int v : t)
      if (v >= static_cast<int>(part.vertices_m.size())) throw InputError(path, 0, 0, "PLY: a face names vertex " + std::to_string(v) + " of " + std::to_string(part.vertices_m.size()));
  if (part.triangles.empty()) throw InputError(path, 0, 0, "mesh contains no triangles");
  return {part};
}

}  // namespace photocharge
