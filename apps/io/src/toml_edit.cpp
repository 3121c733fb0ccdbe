#include "photocharge/io/toml_edit.hpp"

#include <sstream>

#include "photocharge/common/error.hpp"

namespace photocharge::io {

void set_toml_value(toml::table& root, const std::string& path, const toml::node& value) {
  std::vector<std::string> parts;
  std::stringstream ss(path);
  for (std::string p; std::getline(ss, p, '.');) parts.push_back(p);
  if (parts.empty()) throw InputError("empty parameter path");
  toml::table* t = &root;
  for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
    std::string seg = parts[i];
    const auto lb = seg.find('[');
    if (lb != std::string::npos && seg.back() == ']') {
      const std::string name = seg.substr(0, lb), key = seg.substr(lb + 1, seg.size() - lb - 2);
      toml::array* arr = t->get_as<toml::array>(name);
      if (!arr) throw InputError("parameter '" + path + "': no [[" + name + "]] list");
      toml::table* found = nullptr;
      for (auto& e : *arr)
        if (auto* et = e.as_table(); et && et->get_as<std::string>("name") && et->get_as<std::string>("name")->get() == key) found = et;
      if (!found) throw InputError("parameter '" + path + "': no [[" + name + "]] entry named '" + key + "'");
      t = found;
      continue;
    }
    toml::node* n = t->get(seg);
    if (!n) {
      t->insert(seg, toml::table{});
      n = t->get(seg);
    }
    if (!n->is_table()) throw InputError("parameter '" + path + "': '" + seg + "' is not a table");
    t = n->as_table();
  }
  const std::string& leaf = parts.back();
  if (auto d = value.as_floating_point()) t->insert_or_assign(leaf, d->get());
  else if (auto i = value.as_integer()) t->insert_or_assign(leaf, i->get());
  else if (auto s = value.as_string()) t->insert_or_assign(leaf, s->get());
  else if (auto b = value.as_boolean()) t->insert_or_assign(leaf, b->get());
  else if (auto a = value.as_array()) {
    toml::array out;
    for (const auto& e : *a) {
      if (!e.is_number()) throw InputError("parameter '" + path + "': a list value must hold numbers only");
      out.push_back(e.value<double>().value());
    }
    t->insert_or_assign(leaf, std::move(out));
  }
  else throw InputError("parameter '" + path + "': values must be numbers, strings, booleans or lists of numbers");
}

std::string toml_text(const toml::table& root) {
  std::ostringstream o;
  o << toml::toml_formatter(root) << "\n";
  return o.str();
}

}  // namespace photocharge::io
