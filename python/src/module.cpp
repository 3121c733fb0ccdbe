// photocharge._core: the library for Python (pybind11). The public API is the pure-Python
// package around it (python/photocharge/__init__.py); this module holds the bindings: sensors,
// the tracer, the emission model, the closed loop and the study, each through the same code as
// the command line (apps/src/commands.hpp), so that both give the same numbers and files.
//
// Long calls run on a worker thread with the GIL released while the calling thread watches for
// Ctrl-C (PyErr_CheckSignals): a KeyboardInterrupt stops the work at its next check and nothing
// is written. Input errors become photocharge.InputError (a ValueError) with the CLI's one-line
// "file:line:col: what" message.
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <optional>
#include <thread>

#include "commands.hpp"
#include "photocharge/apps/absorption_io.hpp"
#include "photocharge/apps/absorption_tables.hpp"
#include "photocharge/apps/capacitance_io.hpp"
#include "photocharge/apps/emission_io.hpp"
#include "photocharge/apps/files.hpp"
#include "photocharge/apps/scenario_io.hpp"
#include "photocharge/apps/toml_reader.hpp"
#include "photocharge/apps/sensor_io.hpp"
#include "photocharge/apps/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/grs.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "study.hpp"

namespace py = pybind11;
namespace fs = std::filesystem;
using namespace photocharge;

namespace {

PyObject* g_input_error = nullptr;

// ---------------------------------------------------------------------------------------------
// Ctrl-C and the GIL

/// Runs work(stop) on a worker thread with the GIL released; the calling (main) thread checks
/// for signals every 20 ms and, on a KeyboardInterrupt, sets `stop` (and the CLI's stop flag,
/// which the study's stages and its child processes watch), waits for the work to end and
/// raises the interrupt. An error raised by a Python callback inside the work is re-raised.
struct CallbackError {
  std::mutex mu;
  std::optional<py::error_already_set> error;  // guarded by mu; touched with the GIL held
};

template <class F>
auto interruptible(F&& work) {
  using R = decltype(work(static_cast<const std::atomic<bool>*>(nullptr)));
  io::forget_inputs();
  cli::clear_stop();
  std::atomic<bool> stop{false};
  std::optional<R> result;
  std::exception_ptr failure;
  std::mutex mu;
  std::condition_variable cv;
  bool done = false;
  std::optional<py::error_already_set> interrupt;
  {
    py::gil_scoped_release nogil;
    std::thread worker([&] {
      try {
        result.emplace(work(&stop));
      } catch (...) {
        failure = std::current_exception();
      }
      const std::lock_guard<std::mutex> lock(mu);
      done = true;
      cv.notify_all();
    });
    std::unique_lock<std::mutex> lock(mu);
    while (!done) {
      cv.wait_for(lock, std::chrono::milliseconds(20));
      if (done || interrupt) continue;
      lock.unlock();
      {
        py::gil_scoped_acquire gil;
        if (PyErr_CheckSignals() != 0) {
          interrupt.emplace();  // fetches (and clears) the KeyboardInterrupt
          stop.store(true);
          cli::request_stop();
        }
      }
      lock.lock();
    }
    lock.unlock();
    worker.join();
  }
  cli::clear_stop();
  if (interrupt) {
    io::remove_temporaries();
    throw std::move(*interrupt);
  }
  if (failure) {
    io::remove_temporaries();
    std::rethrow_exception(failure);
  }
  return std::move(*result);
}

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

toml::table dict_to_table(py::handle d, const std::string& where, int depth = 0) {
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

/// A configuration given as a path (str / os.PathLike) or a dict: the parsed document, the name
/// it goes by in messages and the folder its relative paths are against.
struct ConfigDoc {
  toml::table doc;
  std::string name, base;
};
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

// ---------------------------------------------------------------------------------------------
// Sensor

struct PySensor {
  io::LoadedSensor loaded;
  bool generated = false;
  std::optional<GrsConfig> grs;
  std::shared_ptr<const Pairing> pairing_;
  std::shared_ptr<const MeshChecks> checks_;
  std::mutex mu;

  const MeshChecks& checks() {
    const std::lock_guard<std::mutex> lock(mu);
    if (!checks_) checks_ = std::make_shared<const MeshChecks>(check_mesh(loaded.model, true));
    return *checks_;
  }
  const Pairing& pairing() {
    const std::lock_guard<std::mutex> lock(mu);
    if (!pairing_) pairing_ = std::make_shared<const Pairing>(compute_pairs(loaded.model));
    return *pairing_;
  }
  std::vector<std::string> warnings() {
    std::vector<std::string> w = loaded.warnings;
    for (const auto& s : checks().warnings) w.push_back(s);
    for (const auto& s : pairing_warnings(pairing())) w.push_back(s);
    return w;
  }
};

std::shared_ptr<PySensor> sensor_load(const std::string& path) {
  return interruptible([&](const std::atomic<bool>*) {
    auto s = std::make_shared<PySensor>();
    s->loaded = io::read_sensor(path);
    return s;
  });
}

std::shared_ptr<PySensor> sensor_generate(const py::object& overrides) {
  std::optional<toml::table> doc;
  if (!overrides.is_none()) doc = dict_to_table(overrides, "");
  return interruptible([&](const std::atomic<bool>*) {
    auto s = std::make_shared<PySensor>();
    s->grs = doc ? io::read_grs_config(*doc, "<Sensor.default>") : default_grs_config();
    s->loaded.model = io::build_sensor(*s->grs, ".");
    s->loaded.path = "<Sensor.default>";
    s->loaded.unit = "mm";
    s->loaded.mesh_sha256 = sha256_hex(export_mesh_bytes(s->loaded.model, "obj", units::mm));
    s->generated = true;
    return s;
  });
}

py::dict sensor_mesh(PySensor& s) {
  const SensorModel& m = s.loaded.model;
  py::array_t<double> v({static_cast<py::ssize_t>(m.vertices_m.size()), py::ssize_t{3}});
  auto vv = v.mutable_unchecked<2>();
  for (std::size_t i = 0; i < m.vertices_m.size(); ++i)
    for (int k = 0; k < 3; ++k) vv(static_cast<py::ssize_t>(i), k) = m.vertices_m[i][k];
  py::array_t<long long> t({static_cast<py::ssize_t>(m.triangles.size()), py::ssize_t{3}});
  auto tt = t.mutable_unchecked<2>();
  for (std::size_t i = 0; i < m.triangles.size(); ++i)
    for (int k = 0; k < 3; ++k) tt(static_cast<py::ssize_t>(i), k) = m.triangles[i][k];
  py::array_t<long long> ts(static_cast<py::ssize_t>(m.triangle_surface.size()));
  auto tsv = ts.mutable_unchecked<1>();
  for (std::size_t i = 0; i < m.triangle_surface.size(); ++i) tsv(static_cast<py::ssize_t>(i)) = m.triangle_surface[i];
  py::list names;
  for (const auto& sf : m.surfaces) names.append(sf.name);
  py::dict d;
  d["vertices_m"] = v;
  d["triangles"] = t;
  d["triangle_surface"] = ts;
  d["surface_names"] = names;
  return d;
}

void sensor_save(PySensor& s, const std::string& dir, const std::string& format) {
  if (!s.generated) throw py::value_error("Sensor.save: only a generated sensor (Sensor.default) is saved; a loaded one is its files");
  if (format != "obj" && format != "glb" && format != "stl") throw InputError("format: expected obj | glb | stl, not '" + format + "'");
  interruptible([&](const std::atomic<bool>*) {
    const std::string mesh_name = "sensor." + format;
    io::check_output_folder(dir);
    for (const std::string& f : {std::string("sensor.toml"), mesh_name}) io::check_output_target((fs::path(dir) / f).string());
    cli::write_sensor_files(dir, s.loaded.model, format);
    return 0;
  });
}

std::string sensor_capacitance(PySensor& s, double target_rel_stderr, unsigned long long seed, long long threads, long long max_walks,
                               const py::object& progress) {
  CallbackError err;
  auto cb = progress_callback(progress, err);
  std::string out;
  try {
    out = interruptible([&](const std::atomic<bool>* stop) {
      const MeshChecks& checks = s.checks();
      electrostatics::CapacitanceOptions opt = cli::capacitance_options(s.loaded, checks, target_rel_stderr, seed, threads, max_walks);
      opt.stop = stop;
      opt.progress = cb;
      electrostatics::CapacitanceResult r;
      return cli::capacitance_output_json(s.loaded, s.pairing(), opt, r).dump();
    });
  } catch (const Interrupted&) {
    if (err.error) throw std::move(*err.error);
    throw;
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Trace

py::tuple trace(PySensor& s, long long photons, unsigned long long seed, long long threads, double target_stderr, long long max_photons,
                bool triangle_map, const py::object& progress) {
  CallbackError err;
  auto cb = progress_callback(progress, err);
  struct Out {
    std::string json;
    std::vector<std::vector<double>> triangles;
  };
  Out out;
  try {
    out = interruptible([&](const std::atomic<bool>* stop) {
      (void)s.checks();
      const Pairing& pairing = s.pairing();
      cli::TraceRequest rq;
      rq.photons = photons;
      rq.seed = seed;
      rq.threads = threads;
      rq.target_stderr = target_stderr;
      rq.max_photons = max_photons;
      rq.triangle_tallies = triangle_map;
      raytrace::TraceOptions o = cli::trace_options(s.loaded, rq);
      o.stop = stop;
      o.progress = cb;
      const auto t0 = std::chrono::steady_clock::now();
      raytrace::TraceResult r = raytrace::trace(s.loaded.model, pairing, o);
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const nlohmann::json aj = cli::absorption_output_json(r, o, s.loaded.path, s.loaded.mesh_sha256, wall, photons, max_photons);
      io::require_finite(aj, s.loaded.path);
      return Out{aj.dump(), std::move(r.triangle_absorbed)};
    });
  } catch (const Interrupted&) {
    if (err.error) throw std::move(*err.error);
    throw;
  }
  py::object tri = py::none();
  if (!out.triangles.empty()) {
    const std::size_t nt = out.triangles.front().size();
    py::array_t<double> a({static_cast<py::ssize_t>(out.triangles.size()), static_cast<py::ssize_t>(nt)});
    auto av = a.mutable_unchecked<2>();
    for (std::size_t k = 0; k < out.triangles.size(); ++k)
      for (std::size_t i = 0; i < nt; ++i) av(static_cast<py::ssize_t>(k), static_cast<py::ssize_t>(i)) = out.triangles[k][i];
    tri = a;
  }
  return py::make_tuple(out.json, tri);
}

/// Validates ABSORPTION.json text (as read from `name`) and returns it re-serialised.
AbsorptionTable absorption_from_text(const std::string& text, const std::string& name) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw InputError(name, 0, 0, std::string("not valid JSON: ") + e.what());
  }
  return io::read_absorption_json(j, name);
}

std::string absorption_load(const std::string& path) {
  return interruptible([&](const std::atomic<bool>*) {
    const nlohmann::json j = io::parse_json_file(path);
    (void)io::read_absorption_json(j, path);
    return j.dump();
  });
}

void write_json(const std::string& path, const std::string& text, const std::string& cause) {
  interruptible([&](const std::atomic<bool>*) {
    const nlohmann::json j = nlohmann::json::parse(text);
    io::require_finite(j, cause);
    io::check_output_target(path);
    io::write_atomic(path, j.dump(1) + "\n");
    return 0;
  });
}

std::string absorption_tables(const std::string& text, const std::string& format) {
  const AbsorptionTable t = absorption_from_text(text, "<Absorption>");
  if (format == "csv") return io::absorption_csv(t);
  if (format == "split") return io::absorption_split_summary(t);
  if (format == "md") return io::absorption_markdown(t);
  throw InputError("format: expected md | csv | split, not '" + format + "'");
}

// ---------------------------------------------------------------------------------------------
// Emission model

struct PyEmission {
  cli::EmissionSetup setup;
  double k_V_per_e = 0;  // e / C_T
};

std::shared_ptr<PyEmission> emission_new(const std::string& absorption_text, const std::string& absorption_name, const py::object& config,
                                         const py::object& capacitance) {
  ConfigDoc doc = config_doc(config, "emission");
  std::optional<std::string> cap_path;
  if (!capacitance.is_none()) {
    cap_path = as_path(capacitance);
    if (!cap_path) throw py::type_error("capacitance: expected a CAP.json path");
  }
  return interruptible([&](const std::atomic<bool>*) {
    AbsorptionTable table = absorption_from_text(absorption_text, absorption_name);
    emission::EmissionConfig cfg = io::read_emission_config(doc.doc, doc.name, doc.base, table);
    std::optional<io::SensorCapacitance> cap;
    if (cap_path) cap = io::read_capacitance(*cap_path);
    auto e = std::make_shared<PyEmission>();
    e->setup = cli::emission_setup(std::move(table), std::move(cfg), absorption_name, doc.name, cap_path.value_or(""), cap ? &*cap : nullptr);
    e->k_V_per_e = units::elementary_charge_C / e->setup.model->capacitance_F();
    return e;
  });
}

int source_of(const PyEmission& e, const std::string& name) {
  const int s = e.setup.model->source_index(name);
  if (s < 0) throw InputError("source: '" + name + "' is not a source of the absorption table");
  return s;
}

double power_of(const PyEmission& e, const std::string& source, const std::optional<double>& power_nW) {
  if (power_nW) {
    if (!std::isfinite(*power_nW) || *power_nW < 0 || *power_nW > 1e9) throw InputError("power_nW must be in [0, 1e9]");
    return *power_nW * units::nW;
  }
  return e.setup.config.source_power_W.at(source);
}

void check_potential(double v, const char* what) {
  if (!std::isfinite(v) || std::abs(v) > 1e4) throw InputError(std::string(what) + " must be finite and within +-1e4 V");
}

/// A V_TM grid vmin:step:vmax of at most 1e6 steps within +-1e4 V.
void check_range(double vmin_V, double step_V, double vmax_V, const char* what) {
  check_potential(vmin_V, "vmin_V");
  check_potential(vmax_V, "vmax_V");
  if (!(step_V > 0) || vmax_V < vmin_V || (vmax_V - vmin_V) / step_V > 1e6)
    throw InputError(std::string(what) + ": need step_V > 0, vmax_V >= vmin_V and at most 1e6 steps");
}

/// rate (e/s) or dV/dt (V/s) at every element of vtm_V, without per-point Python work. The
/// array is read as a C-contiguous float64 copy when it is not one already (any layout, stride
/// or order: reversed, sliced, transposed, Fortran), and evaluated in blocks with the GIL
/// released, checking for Ctrl-C between blocks.
py::array_t<double> emission_eval(PyEmission& e, const std::string& source, double bias_V,
                                  const py::array_t<double, py::array::c_style | py::array::forcecast>& vtm,
                                  const std::optional<double>& power_nW, bool dvdt) {
  const int s = source_of(e, source);
  const double P = power_of(e, source, power_nW);
  check_potential(bias_V, "bias_V");
  std::vector<py::ssize_t> shape(vtm.shape(), vtm.shape() + vtm.ndim());
  py::array_t<double> out(shape);
  const py::ssize_t n = vtm.size();
  const double* in = vtm.data();
  double* o = out.mutable_data();
  const auto& m = *e.setup.model;
  const double k = dvdt ? e.k_V_per_e : 1.0;
  constexpr py::ssize_t kBlock = 1 << 18;
  for (py::ssize_t b = 0; b < n; b += kBlock) {
    bool bad = false;
    {
      py::gil_scoped_release nogil;
      const py::ssize_t end = std::min(n, b + kBlock);
      for (py::ssize_t i = b; i < end; ++i) {
        const double v = in[i];
        if (!(std::abs(v) <= 1e4)) {
          bad = true;
          break;
        }
        o[i] = m.rate_e_per_s(s, P, bias_V, v) * k;
      }
    }
    if (bad) throw InputError("vtm_V must be finite and within +-1e4 V");
    if (PyErr_CheckSignals() != 0) throw py::error_already_set();
  }
  return out;
}

py::list emission_equilibria(PyEmission& e, const std::string& source, double bias_V, double vmin_V, double step_V, double vmax_V,
                             const std::optional<double>& power_nW) {
  const int s = source_of(e, source);
  const double P = power_of(e, source, power_nW);
  check_potential(bias_V, "bias_V");
  check_range(vmin_V, step_V, vmax_V, "equilibria");
  const auto& m = *e.setup.model;
  const double k = e.k_V_per_e;
  std::vector<emission::Equilibrium> roots;
  {
    py::gil_scoped_release nogil;
    roots = emission::find_roots([&](double v) { return m.rate_e_per_s(s, P, bias_V, v); },
                                 [&](double v) { return m.rate_slope_vtm(s, P, bias_V, v) * k; }, vmin_V, step_V, vmax_V);
  }
  py::list out;
  for (const auto& r : roots) {
    py::dict d;
    d["vtm_V"] = r.v_V;
    d["stable"] = r.stable;
    d["slope_per_s"] = r.slope_per_s;
    out.append(d);
  }
  return out;
}

std::string emission_linearize(PyEmission& e, double vtm_V, double max_power_nW) {
  return interruptible([&](const std::atomic<bool>*) { return cli::plant_output_json(e.setup, vtm_V, max_power_nW).dump(); });
}

std::string emission_curves(PyEmission& e, const std::vector<std::string>& sources, const std::vector<double>& biases, double vmin_V,
                            double step_V, double vmax_V) {
  std::vector<int> idx;
  for (const auto& s : sources) idx.push_back(source_of(e, s));
  for (double b : biases) check_potential(b, "bias_V");
  check_range(vmin_V, step_V, vmax_V, "curves");
  return interruptible([&](const std::atomic<bool>*) {
    const io::Curves c = io::discharge_curves(*e.setup.model, e.setup.config, idx, biases, vmin_V, step_V, vmax_V);
    nlohmann::json j = {{"csv", c.csv}, {"equilibria", c.equilibria}};
    io::require_finite(j, e.setup.config_name);
    return j.dump();
  });
}

// ---------------------------------------------------------------------------------------------
// Closed loop and study

py::tuple simulate(const py::object& scenario, const py::object& out_dir, long long threads) {
  if (threads < 0 || threads > 1 << 20) throw InputError("threads must be >= 0 (0 = all cores)");
  ConfigDoc doc = config_doc(scenario, "scenario");
  std::optional<std::string> out;
  if (!out_dir.is_none()) {
    out = as_path(out_dir);
    if (!out) throw py::type_error("out: expected a folder path");
  }
  struct Result {
    control::SimulationResult r;
    std::vector<control::ControllerConfig> controllers;
    std::string metrics;
    std::vector<std::string> warnings;
  };
  Result res = interruptible([&](const std::atomic<bool>* stop) {
    const io::Scenario s = io::read_scenario(doc.doc, doc.name, doc.base);
    if (out) {
      io::check_output_folder(*out);
      for (const char* f : {"timeseries.csv", "metrics.json"}) io::check_output_target((fs::path(*out) / f).string());
    }
    Result rr;
    cli::ScenarioRun run = cli::run_scenario(s, static_cast<int>(threads), stop);
    rr.r = std::move(run.first);
    const nlohmann::json& mj = run.metrics;
    if (out) {
      cli::write_simulation(*out, rr.r, s.controllers, mj);
    }
    rr.metrics = mj.dump();
    rr.controllers = s.controllers;
    rr.warnings = s.warnings;
    return rr;
  });
  auto arr = [](const std::vector<double>& v) { return py::array_t<double>(static_cast<py::ssize_t>(v.size()), v.data()); };
  py::dict series;
  series["t_s"] = arr(res.r.t_s);
  series["reference_mV"] = arr(res.r.reference_mV);
  for (std::size_t k = 0; k < res.controllers.size(); ++k) {
    const auto& n = res.controllers[k].name;
    const auto& s = res.r.series[k];
    series[py::str(n + ".vtm_mV")] = arr(s.vtm_mV);
    series[py::str(n + ".u_mV_per_s")] = arr(s.u_mV_per_s);
    series[py::str(n + ".error_mV")] = arr(s.error_mV);
    if (!s.fhat_mV_per_s.empty()) series[py::str(n + ".fhat_mV_per_s")] = arr(s.fhat_mV_per_s);
  }
  series["charging_e_per_s"] = arr(res.r.charging_e_per_s);
  series["uv_power"] = arr(res.r.uv_power);
  series["quantum_yield"] = arr(res.r.quantum_yield);
  return py::make_tuple(series, res.metrics, res.warnings);
}

int run_study(const py::object& study, const py::object& out_dir, long long threads) {
  std::string path;
  if (!study.is_none()) {
    auto p = as_path(study);
    if (!p) throw py::type_error("study: expected a STUDY.toml path or None (the built-in study)");
    path = *p;
  }
  auto out = as_path(out_dir);
  if (!out) throw py::type_error("out: expected a folder path");
  if (threads < 0 || threads > 1 << 20) throw InputError("threads must be >= 0 (0 = all cores)");
  return interruptible([&](const std::atomic<bool>*) { return cli::run_study(path, *out, static_cast<int>(threads)); });
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "photocharge's C++ core (use the photocharge package, not this module)";
  m.attr("version") = std::string(photocharge::version);

  static py::exception<InputError> input_error(m, "InputError", PyExc_ValueError);
  g_input_error = input_error.ptr();
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const InputError& e) {
      PyErr_SetString(g_input_error, e.located().c_str());
    } catch (const Interrupted&) {
      PyErr_SetString(PyExc_KeyboardInterrupt, "interrupted; no output was written");
    } catch (const io::IoError& e) {
      PyErr_SetString(PyExc_OSError, e.what());
    }
  });

  m.def("set_mesh_import_helper", &set_mesh_import_helper, py::arg("executable"));
  m.def("default_grs_toml", [] { return io::grs_toml(default_grs_config()); });

  py::class_<PySensor, std::shared_ptr<PySensor>>(m, "Sensor")
      .def_static("load", &sensor_load, py::arg("path"))
      .def_static("generate", &sensor_generate, py::arg("overrides"))
      .def_property_readonly("path", [](const PySensor& s) { return s.loaded.path; })
      .def_property_readonly("mesh_path", [](const PySensor& s) { return s.loaded.mesh_path; })
      .def_property_readonly("mesh_sha256", [](const PySensor& s) { return s.loaded.mesh_sha256; })
      .def_property_readonly("generated", [](const PySensor& s) { return s.generated; })
      .def_property_readonly("grs_toml", [](const PySensor& s) -> py::object {
        if (!s.grs) return py::none();
        return py::str(io::grs_toml(*s.grs));
      })
      .def("warnings", [](PySensor& s) { return interruptible([&](const std::atomic<bool>*) { return s.warnings(); }); })
      .def("inspect_json",
           [](PySensor& s) {
             return interruptible([&](const std::atomic<bool>*) { return cli::inspect_json(s.loaded, s.checks(), s.pairing()).dump(); });
           })
      .def("mesh", &sensor_mesh)
      .def("save", &sensor_save, py::arg("dir"), py::arg("format"))
      .def("capacitance_json", &sensor_capacitance, py::arg("target_rel_stderr"), py::arg("seed"), py::arg("threads"), py::arg("max_walks"),
           py::arg("progress"));

  m.def("trace", &trace, py::arg("sensor"), py::arg("photons"), py::arg("seed"), py::arg("threads"), py::arg("target_stderr"),
        py::arg("max_photons"), py::arg("triangle_map"), py::arg("progress"));
  m.def("absorption_load", &absorption_load, py::arg("path"));
  m.def("absorption_check", [](const std::string& text, const std::string& name) { (void)absorption_from_text(text, name); }, py::arg("text"),
        py::arg("name"));
  m.def("absorption_warnings", [](const std::string& text) { return io::absorption_warnings(absorption_from_text(text, "<trace>")); },
        py::arg("text"));
  m.def("absorption_tables", &absorption_tables, py::arg("text"), py::arg("format"));
  m.def("write_json", &write_json, py::arg("path"), py::arg("text"), py::arg("cause"));

  py::class_<PyEmission, std::shared_ptr<PyEmission>>(m, "EmissionModel")
      .def(py::init(&emission_new), py::arg("absorption_text"), py::arg("absorption_name"), py::arg("config"), py::arg("capacitance"))
      .def_property_readonly("sources",
                             [](const PyEmission& e) {
                               std::vector<std::string> n;
                               for (int s = 0; s < e.setup.model->source_count(); ++s) n.push_back(e.setup.model->source_name(s));
                               return n;
                             })
      .def_property_readonly("capacitance_pF", [](const PyEmission& e) { return e.setup.model->capacitance_F() / units::pF; })
      .def_property_readonly("config_name", [](const PyEmission& e) { return e.setup.config_name; })
      .def_property_readonly("warnings", [](const PyEmission& e) { return e.setup.warnings; })
      .def("power_nW", [](const PyEmission& e, const std::string& s) { return power_of(e, s, std::nullopt) / units::nW; }, py::arg("source"))
      .def("evaluate", &emission_eval, py::arg("source"), py::arg("bias_V"), py::arg("vtm_V"), py::arg("power_nW"), py::arg("dvdt"))
      .def("equilibria", &emission_equilibria, py::arg("source"), py::arg("bias_V"), py::arg("vmin_V"), py::arg("step_V"), py::arg("vmax_V"),
           py::arg("power_nW"))
      .def("linearize_json", &emission_linearize, py::arg("vtm_V"), py::arg("max_power_nW"))
      .def("curves_json", &emission_curves, py::arg("sources"), py::arg("biases"), py::arg("vmin_V"), py::arg("step_V"), py::arg("vmax_V"));

  m.def("simulate", &simulate, py::arg("scenario"), py::arg("out"), py::arg("threads"));
  m.def("run_study", &run_study, py::arg("study"), py::arg("out"), py::arg("threads"));
}
