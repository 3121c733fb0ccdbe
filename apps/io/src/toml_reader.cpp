#include "photocharge/io/toml_reader.hpp"

#include <cmath>
#include <cstdio>

#include "photocharge/io/files.hpp"

namespace photocharge::io {

namespace {
InputError at(const std::string& file, const toml::source_region& r, const std::string& what) {
  return InputError(file, static_cast<int>(r.begin.line), static_cast<int>(r.begin.column), what);
}
}  // namespace

toml::table parse_toml_file(const std::string& path) {
  const std::string text = read_file(path);
  try {
    return toml::parse(text, path);
  } catch (const toml::parse_error& e) {
    const auto& r = e.source();
    if (r.begin.line == 0) throw InputError(path, 0, 0, std::string(e.description()));
    throw at(path, r, std::string(e.description()));
  }
}

TomlReader::TomlReader(const toml::table& table, std::string file, std::string prefix)
    : table_(&table), file_(std::move(file)), prefix_(std::move(prefix)) {}

std::string TomlReader::qualified(std::string_view key) const {
  return prefix_.empty() ? std::string(key) : prefix_ + "." + std::string(key);
}

const toml::node* TomlReader::get(std::string_view key) const {
  used_.insert(std::string(key));
  return table_->get(key);
}

bool TomlReader::has(std::string_view key) const { return table_->contains(key); }

InputError TomlReader::error(std::string_view key, const std::string& what) const {
  const toml::node* n = table_->get(key);
  if (n) return at(file_, n->source(), qualified(key) + ": " + what);
  return error_here(qualified(key) + ": " + what);
}

InputError TomlReader::error_here(const std::string& what) const { return at(file_, table_->source(), what); }

std::optional<double> TomlReader::opt_number(std::string_view key) const {
  const toml::node* n = get(key);
  if (!n) return std::nullopt;
  double v;
  if (auto i = n->as_integer()) v = static_cast<double>(i->get());
  else if (auto f = n->as_floating_point()) v = f->get();
  else throw at(file_, n->source(), qualified(key) + ": expected a number");
  if (!std::isfinite(v)) throw at(file_, n->source(), qualified(key) + ": must be finite (NaN and inf are not allowed)");
  return check_magnitude(*n, key, v);
}

double TomlReader::check_magnitude(const toml::node& n, std::string_view key, double v) const {
  if (std::abs(v) > max_abs_) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", max_abs_);
    throw at(file_, n.source(), qualified(key) + ": must be within +-" + b + " (a larger value overflows the computation)");
  }
  return v;
}

double TomlReader::number(std::string_view key) const {
  auto v = opt_number(key);
  if (!v) throw error_here("missing required key '" + qualified(key) + "'");
  return *v;
}

double TomlReader::number_or(std::string_view key, double fallback) const { return opt_number(key).value_or(fallback); }

long long TomlReader::integer(std::string_view key) const {
  const toml::node* n = get(key);
  if (!n) throw error_here("missing required key '" + qualified(key) + "'");
  if (auto i = n->as_integer()) return i->get();
  throw at(file_, n->source(), qualified(key) + ": expected an integer");
}

long long TomlReader::integer_or(std::string_view key, long long fallback) const {
  return has(key) ? integer(key) : (used_.insert(std::string(key)), fallback);
}

std::string TomlReader::string(std::string_view key) const {
  const toml::node* n = get(key);
  if (!n) throw error_here("missing required key '" + qualified(key) + "'");
  if (auto s = n->as_string()) return s->get();
  throw at(file_, n->source(), qualified(key) + ": expected a string");
}

std::string TomlReader::string_or(std::string_view key, const std::string& fallback) const {
  return has(key) ? string(key) : (used_.insert(std::string(key)), fallback);
}

bool TomlReader::boolean_or(std::string_view key, bool fallback) const {
  const toml::node* n = get(key);
  if (!n) return fallback;
  if (auto b = n->as_boolean()) return b->get();
  throw at(file_, n->source(), qualified(key) + ": expected true or false");
}

std::vector<std::string> TomlReader::strings(std::string_view key) const {
  const toml::node* n = get(key);
  if (!n) throw error_here("missing required key '" + qualified(key) + "'");
  const toml::array* a = n->as_array();
  if (!a) throw at(file_, n->source(), qualified(key) + ": expected an array of strings");
  std::vector<std::string> out;
  for (const auto& e : *a) {
    if (!e.is_string()) throw at(file_, e.source(), qualified(key) + ": expected a string");
    out.push_back(e.as_string()->get());
  }
  return out;
}

std::vector<double> TomlReader::numbers(std::string_view key) const {
  const toml::node* n = get(key);
  if (!n) throw error_here("missing required key '" + qualified(key) + "'");
  const toml::array* a = n->as_array();
  if (!a) throw at(file_, n->source(), qualified(key) + ": expected an array of numbers");
  std::vector<double> out;
  for (const auto& e : *a) {
    double v;
    if (auto i = e.as_integer()) v = static_cast<double>(i->get());
    else if (auto f = e.as_floating_point()) v = f->get();
    else throw at(file_, e.source(), qualified(key) + ": expected a number");
    if (!std::isfinite(v)) throw at(file_, e.source(), qualified(key) + ": must be finite (NaN and inf are not allowed)");
    out.push_back(check_magnitude(e, key, v));
  }
  return out;
}

std::optional<TomlReader> TomlReader::table(std::string_view key) const {
  const toml::node* n = get(key);
  if (!n) return std::nullopt;
  const toml::table* t = n->as_table();
  if (!t) throw at(file_, n->source(), qualified(key) + ": expected a table");
  TomlReader r(*t, file_, qualified(key));
  r.max_abs_ = max_abs_;
  return r;
}

std::vector<TomlReader> TomlReader::tables(std::string_view key) const {
  const toml::node* n = get(key);
  std::vector<TomlReader> out;
  if (!n) return out;
  const toml::array* a = n->as_array();
  if (!a) throw at(file_, n->source(), qualified(key) + ": expected an array of tables ([[" + qualified(key) + "]])");
  for (const auto& e : *a) {
    const toml::table* t = e.as_table();
    if (!t) throw at(file_, e.source(), qualified(key) + ": expected a table");
    out.emplace_back(*t, file_, qualified(key));
    out.back().max_abs_ = max_abs_;
  }
  return out;
}

std::vector<std::string> TomlReader::keys() const {
  std::vector<std::string> k;
  for (const auto& [key, value] : *table_) k.emplace_back(key.str());
  return k;
}

void TomlReader::finish() const {
  for (const auto& [key, value] : *table_) {
    if (!used_.count(key.str())) {
      const auto& r = key.source().begin.line ? key.source() : value.source();
      throw at(file_, r, "unknown key '" + qualified(key.str()) + "'");
    }
  }
}

}  // namespace photocharge::io
