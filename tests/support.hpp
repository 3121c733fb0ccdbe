#pragma once
// Test helpers: temporary folders, files, and running the real binary.
#include <cmath>
#include <cctype>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace photocharge::test {

inline std::filesystem::path temp_dir(const std::string& tag) {
  static int counter = 0;
  auto p = std::filesystem::temp_directory_path() /
           ("photocharge-test-" + tag + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p;
}

inline void write_text(const std::filesystem::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

inline std::string read_text(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

struct RunResult {
  int exit_code = -1;
  std::string out, err;
};

/// Runs `photocharge <args>` (a shell fragment) in `dir`, capturing stdout and stderr.
inline RunResult run(const std::string& args, const std::filesystem::path& dir = std::filesystem::current_path()) {
  const auto out = dir / ".stdout", err = dir / ".stderr";
  const std::string cmd = "cd '" + dir.string() + "' && '" PHOTOCHARGE_BIN "' " + args + " >'" + out.string() +
                          "' 2>'" + err.string() + "' </dev/null";
  const int status = std::system(cmd.c_str());
  RunResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = read_text(out);
  r.err = read_text(err);
  return r;
}

/// Number of lines in a string (a trailing newline does not start a line).
inline int line_count(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  if (!s.empty() && s.back() != '\n') ++n;
  return n;
}

/// The lines of a text (without their newlines).
inline std::vector<std::string> lines(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string l; std::getline(ss, l);) out.push_back(l);
  return out;
}

/// The fields of one CSV line (no quoting).
inline std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string f; std::getline(ss, f, sep);) out.push_back(f);
  if (!s.empty() && s.back() == sep) out.emplace_back();
  return out;
}

/// A CSV file's rows as column -> value maps (no quoted cells).
inline std::vector<std::map<std::string, std::string>> csv_rows(const std::string& text) {
  const auto ls = lines(text);
  std::vector<std::map<std::string, std::string>> rows;
  if (ls.empty()) return rows;
  const auto head = split(ls[0], ',');
  for (std::size_t i = 1; i < ls.size(); ++i) {
    const auto f = split(ls[i], ',');
    std::map<std::string, std::string> r;
    for (std::size_t k = 0; k < head.size() && k < f.size(); ++k) r[head[k]] = f[k];
    rows.push_back(r);
  }
  return rows;
}

/// A small sensor: a closed 3 mm cube TM under a 6 mm plate, one LED.
inline const char* kCubeObj =
    "o tm\nv -1.5 -1.5 -1.5\nv 1.5 -1.5 -1.5\nv 1.5 1.5 -1.5\nv -1.5 1.5 -1.5\nv -1.5 -1.5 1.5\nv 1.5 -1.5 1.5\nv 1.5 1.5 1.5\nv -1.5 1.5 1.5\n"
    "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"
    "o plate\nv -3 -3 3\nv 3 -3 3\nv 3 3 3\nv -3 3 3\nf 9 11 10\nf 9 12 11\n";
inline const char* kSensor =
    "[mesh]\nfile = \"scene.obj\"\nunit = \"mm\"\n\n"
    "[materials.gold]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n\n"
    "[[surfaces]]\nname = \"tm\"\nbody = \"test_mass\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"gold\"\n\n"
    "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 2.5]\ndirection = [0.0, 0.0, -1.0]\nprofile = \"cone\"\n"
    "half_angle_deg = 20.0\ncenter_nm = 250.0\nfwhm_nm = 0.0\n";


/// A cube TM of half-side `tm` (mm) shifted by `dx` along x, in a cube housing of half-side
/// `housing` (normals toward the cavity); both wound consistently.
inline std::string box_in_box_obj(double tm, double dx, double housing) {
  std::string s;
  const int faces[12][3] = {{1, 3, 2}, {1, 4, 3}, {5, 6, 7}, {5, 7, 8}, {1, 2, 6}, {1, 6, 5},
                            {2, 3, 7}, {2, 7, 6}, {3, 4, 8}, {3, 8, 7}, {4, 1, 5}, {4, 5, 8}};
  auto cube = [&](const char* name, double h, double x0, int base, bool inward) {
    s += std::string("o ") + name + "\n";
    for (int k = 0; k < 8; ++k) {
      const double x = (k == 1 || k == 2 || k == 5 || k == 6) ? h : -h, y = (k == 2 || k == 3 || k == 6 || k == 7) ? h : -h, z = k >= 4 ? h : -h;
      s += "v " + std::to_string(x + x0) + " " + std::to_string(y) + " " + std::to_string(z) + "\n";
    }
    for (const auto& f : faces)
      s += "f " + std::to_string(base + f[0]) + " " + std::to_string(base + (inward ? f[2] : f[1])) + " " + std::to_string(base + (inward ? f[1] : f[2])) +
           "\n";
  };
  cube("tm", tm, dx, 0, false);
  cube("box", housing, 0, 8, true);
  return s;
}

inline const char* kBoxSensor =
    "[mesh]\nfile = \"box.obj\"\nunit = \"mm\"\n\n"
    "[materials.gold]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n\n"
    "[[surfaces]]\nname = \"tm\"\nbody = \"test_mass\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"box\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"gold\"\n\n"
    "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 12.5]\ndirection = [0.0, 0.0, -1.0]\nprofile = \"cone\"\n"
    "half_angle_deg = 20.0\ncenter_nm = 250.0\nfwhm_nm = 0.0\n";


/// Whether `text` quotes `value` with its standard error `error` as "V ± E" (after `prefix`, or
/// anywhere when it is empty) to the digits the error warrants: E has two significant digits and is
/// the error rounded there (a whole number above 100 rounded at its second digit), V is the value
/// rounded at the same digit, and V's digits go no further than E's.
inline bool quotes_with_error(const std::string& text, double value, double error, const std::string& prefix = "") {
  const std::string pm = " \xC2\xB1 ";  // " ± "
  for (std::size_t at = text.find(prefix); at != std::string::npos; at = text.find(prefix, at + 1)) {
    const std::size_t p = text.find(pm, at + prefix.size());
    if (p == std::string::npos) return false;
    std::size_t vb = p;
    while (vb > 0 && (std::isdigit(static_cast<unsigned char>(text[vb - 1])) || text[vb - 1] == '.' || text[vb - 1] == '-')) --vb;
    std::size_t ee = p + pm.size();
    while (ee < text.size() && (std::isdigit(static_cast<unsigned char>(text[ee])) || text[ee] == '.')) ++ee;
    const std::string vs = text.substr(vb, p - vb), es = text.substr(p + pm.size(), ee - p - pm.size());
    if (!prefix.empty() && vb != at + prefix.size()) continue;
    if (vs.empty() || es.empty()) continue;
    auto decimals = [](const std::string& s) { const auto d = s.find('.'); return d == std::string::npos ? 0 : static_cast<int>(s.size() - d - 1); };
    const double place = std::pow(10.0, std::floor(std::log10(error)) - 1);  // the error's second significant digit
    const double v = std::stod(vs), e = std::stod(es);
    const bool digits = place < 1 ? decimals(vs) == decimals(es) && std::abs(std::pow(10.0, -decimals(es)) - place) < 1e-9 * place : decimals(vs) == 0 && decimals(es) == 0;
    if (digits && std::abs(e - error) <= 0.5 * place * (1 + 1e-9) && std::abs(v - value) <= 0.5 * place * (1 + 1e-9)) return true;
    if (!prefix.empty()) return false;
  }
  return false;
}

}  // namespace photocharge::test
