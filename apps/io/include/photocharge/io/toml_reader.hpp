#pragma once
// Strict TOML reading: every value is checked for type and finiteness, every key must be known,
// and every error carries file:line:col (toml++ source positions).
#include <limits>
#include <optional>
#include <set>
#include <string>
#include <toml++/toml.h>
#include <vector>

#include "photocharge/common/error.hpp"

namespace photocharge::io {

/// Parses a TOML file; a syntax error becomes an InputError at its position.
toml::table parse_toml_file(const std::string& path);

class TomlReader {
 public:
  TomlReader(const toml::table& table, std::string file, std::string prefix = "");
  /// Every number read through this reader and the tables under it must satisfy |v| <= max_abs
  /// (a file-wide guard against finite values that overflow the computation later).
  TomlReader& limit_magnitude(double max_abs) {
    max_abs_ = max_abs;
    return *this;
  }

  bool has(std::string_view key) const;
  double number(std::string_view key) const;  ///< required, finite
  double number_or(std::string_view key, double fallback) const;
  std::optional<double> opt_number(std::string_view key) const;
  long long integer(std::string_view key) const;
  long long integer_or(std::string_view key, long long fallback) const;
  std::string string(std::string_view key) const;
  std::string string_or(std::string_view key, const std::string& fallback) const;
  bool boolean_or(std::string_view key, bool fallback) const;
  std::vector<double> numbers(std::string_view key) const;  ///< an array of finite numbers
  std::vector<std::string> strings(std::string_view key) const;  ///< an array of strings
  /// The key's node as it is (nullptr if absent), for values of several types; marks it used.
  const toml::node* raw(std::string_view key) const { return get(key); }
  std::optional<TomlReader> table(std::string_view key) const;
  std::vector<TomlReader> tables(std::string_view key) const;  ///< an array of tables
  std::vector<std::string> keys() const;

  /// Throws on the first key that no getter asked for ("unknown key").
  void finish() const;

  InputError error(std::string_view key, const std::string& what) const;  ///< at the key's value
  InputError error_here(const std::string& what) const;                    ///< at the table
  const std::string& file() const { return file_; }
  std::string qualified(std::string_view key) const;

 private:
  const toml::node* get(std::string_view key) const;
  const toml::table* table_;
  std::string file_;
  std::string prefix_;
  mutable std::set<std::string, std::less<>> used_;
  double max_abs_ = std::numeric_limits<double>::infinity();
  double check_magnitude(const toml::node& n, std::string_view key, double v) const;
};

}  // namespace photocharge::io
