// Python values as photocharge configurations: dicts as TOML tables (bounded nesting, string
// keys, whole numbers), paths or dicts as parsed documents; progress callables for the work thread.
#include "core.hpp"

namespace photocharge::bindings {

/// A progress callable for the work thread: takes the GIL per call; an exception it raises
/// stops the work (and is raised by the caller). It refers to the caller's object (which outlives
/// the call), so copies of the std::function on the work thread touch no Python reference count.
std::function<void(double)> progress_callback(const py::object& callable, CallbackError& err) {
  if (callable.is_none()) return nullptr;
  const py::object* fn = &callable;
  return [fn, &err](double f) {
    py::gil_scoped_acquire gil;
    try {
      (*fn)(f);
    } catch (py::error_already_set& e) {
      const std::lock_guard<std::mutex> lock(err.mu);
      if (!err.error) err.error.emplace(std::move(e));
      throw Interrupted();
    }
  };
}

// ---------------------------------------------------------------------------------------------
// Python values -> TOML (dicts in place of TOML files)

/// How deep dicts and lists may nest in a configuration (TOML files are a few levels deep): a
/// deeper one, or one that contains itself, is refused before it can exhaust the C stack.
constexpr int kMaxNesting = 64;

void to_toml(py::handle v, const std::string& where, const std::function<void(toml::node&&)>& put, int depth);

void check_depth(int depth, const std::string& where) {
  if (depth > kMaxNesting)
    throw InputError((where.empty() ? std::string("the configuration") : where.substr(0, 200)) + ": nested more than " +
                     std::to_string(kMaxNesting) + " levels deep (or a dict or list that contains itself)");
}

toml::table dict_to_table(py::handle d, const std::string& where, int depth) {
  check_depth(depth, where);
  if (!py::isinstance<py::dict>(d)) throw InputError(where + ": expected a dict");
  toml::table t;
  for (auto item : py::reinterpret_borrow<py::dict>(d)) {
    if (!py::isinstance<py::str>(item.first)) throw InputError(where + ": keys must be strings");
    const std::string key = item.first.cast<std::string>();
    const std::string at = where.empty() ? key : where + "." + key;
    if (item.second.is_none()) continue;  // None: the key is left out (its default applies)
    to_toml(item.second, at, [&](toml::node&& n) {
      if (auto* x = n.as_table()) t.insert_or_assign(key, std::move(*x));
      else if (auto* a = n.as_array()) t.insert_or_assign(key, std::move(*a));
      else if (auto* i = n.as_integer()) t.insert_or_assign(key, i->get());
      else if (auto* f = n.as_floating_point()) t.insert_or_assign(key, f->get());
      else if (auto* b = n.as_boolean()) t.insert_or_assign(key, b->get());
      else if (auto* s = n.as_string()) t.insert_or_assign(key, s->get());
    }, depth + 1);
  }
  return t;
}

void to_toml(py::handle v, const std::string& where, const std::function<void(toml::node&&)>& put, int depth) {
  check_depth(depth, where);
  if (py::isinstance<py::bool_>(v)) {
    toml::value<bool> b(v.cast<bool>());
    put(std::move(b));
  } else if (py::isinstance<py::float_>(v)) {
    toml::value<double> f(v.cast<double>());
    put(std::move(f));
  } else if (PyIndex_Check(v.ptr())) {
    long long i = 0;
    try {
      i = py::int_(py::reinterpret_borrow<py::object>(v)).cast<long long>();
    } catch (const py::cast_error&) {
      throw InputError(where + ": integer out of range");
    }
    toml::value<int64_t> n(static_cast<int64_t>(i));
    put(std::move(n));
  } else if (py::isinstance<py::str>(v)) {
    toml::value<std::string> s(v.cast<std::string>());
    put(std::move(s));
  } else if (py::isinstance<py::dict>(v)) {
    put(dict_to_table(v, where, depth));
  } else if (py::isinstance<py::list>(v) || py::isinstance<py::tuple>(v) || py::hasattr(v, "tolist")) {
    py::object seq = py::reinterpret_borrow<py::object>(v);
    if (py::hasattr(v, "tolist")) seq = seq.attr("tolist")();
    if (!py::isinstance<py::list>(seq) && !py::isinstance<py::tuple>(seq)) {
      to_toml(seq, where, put, depth + 1);  // a NumPy scalar
      return;
    }
    toml::array a;
    std::size_t k = 0;
    for (auto item : seq) {
      const std::string at = where + "[" + std::to_string(k++) + "]";
      to_toml(item, at, [&](toml::node&& n) {
        if (auto* x = n.as_table()) a.push_back(std::move(*x));
        else if (auto* y = n.as_array()) a.push_back(std::move(*y));
        else if (auto* i = n.as_integer()) a.push_back(i->get());
        else if (auto* f = n.as_floating_point()) a.push_back(f->get());
        else if (auto* b = n.as_boolean()) a.push_back(b->get());
        else if (auto* s = n.as_string()) a.push_back(s->get());
      }, depth + 1);
    }
    put(std::move(a));
  } else {
    throw InputError(where + ": unsupported value of type " + py::str(py::type::of(v).attr("__name__")).cast<std::string>() +
                     " (numbers, strings, booleans, lists and dicts)");
  }
}
std::optional<std::string> as_path(const py::object& o) {
  if (py::isinstance<py::str>(o)) return o.cast<std::string>();
  if (py::hasattr(o, "__fspath__")) return o.attr("__fspath__")().cast<std::string>();
  return std::nullopt;
}
ConfigDoc config_doc(const py::object& o, const std::string& what) {
  ConfigDoc c;
  if (auto p = as_path(o)) {
    c.doc = io::parse_toml_file(*p);
    c.name = *p;
    c.base = fs::path(*p).parent_path().string();
  } else if (py::isinstance<py::dict>(o)) {
    c.name = "<" + what + " dict>";
    c.doc = dict_to_table(o, "");
    c.base = ".";
  } else {
    throw py::type_error(what + ": expected a path or a dict");
  }
  return c;
}

}  // namespace photocharge::bindings
