#pragma once
// What the SENSOR.toml and GRS.toml readers share: bounded lists of tables, and the rule for
// names that become CSV columns and file names; the number and string forms they write.
#include <cstddef>
#include <iomanip>
#include <sstream>
#include <string>
#include <vector>

#include "photocharge/common/names.hpp"
#include "photocharge/io/toml_reader.hpp"

namespace photocharge::io {

inline constexpr std::size_t kMaxListEntries = 1000;  // sources, electrodes, ports

/// Source names appear in CSV columns and file names: a plain identifier.
inline void check_name(const TomlReader& t, const std::string& name) {
  if (!is_plain_name(name))
    throw t.error("name", "a name is 1-64 letters, digits, '_', '-' or '+' (it names CSV columns and files)");
}

/// root's [[key]] tables, at most kMaxListEntries of them.
inline std::vector<TomlReader> bounded_tables(const TomlReader& root, const char* key) {
  auto list = root.tables(key);
  if (list.size() > kMaxListEntries) throw root.error(key, "at most 1000 [[" + std::string(key) + "]] entries");
  return list;
}

/// A number as TOML writes it back exactly enough (12 digits; always with a '.' or an exponent).
inline std::string fmt(double v) {
  std::ostringstream s;
  s << std::setprecision(12) << v;
  std::string t = s.str();
  if (t.find_first_of(".eEn") == std::string::npos) t += ".0";
  return t;
}

/// A TOML basic string.
inline std::string quoted(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out.push_back('\\');
    out.push_back(c);
  }
  return out + "\"";
}

}  // namespace photocharge::io
