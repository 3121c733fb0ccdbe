#pragma once
// Setting one value in a TOML document by a dotted path, for study sweeps and overrides.
// A segment "name[key]" selects the element of the array of tables `name` whose `name` is `key`.
#include <string>
#include <toml++/toml.h>

namespace photocharge::io {

/// Sets `path` to `value` (a number, a string, a boolean or a list of floating-point numbers); creates missing tables. Throws
/// InputError when the path runs into a non-table or names no array element.
void set_toml_value(toml::table& root, const std::string& path, const toml::node& value);
std::string toml_text(const toml::table& root);

}  // namespace photocharge::io
