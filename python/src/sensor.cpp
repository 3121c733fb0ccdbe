// Sensor, trace, capacitance and absorption tables for photocharge._core.
#include "core.hpp"

namespace photocharge::bindings {

// ---------------------------------------------------------------------------------------------
// Sensor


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
    operations::write_sensor_files(dir, s.loaded.model, format);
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
      electrostatics::CapacitanceOptions opt = operations::capacitance_options(s.loaded, checks, target_rel_stderr, seed, threads, max_walks);
      opt.stop = stop;
      opt.progress = cb;
      electrostatics::CapacitanceResult r;
      return operations::capacitance_output_json(s.loaded, s.pairing(), opt, r).dump();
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
      operations::TraceRequest rq;
      rq.photons = photons;
      rq.seed = seed;
      rq.threads = threads;
      rq.target_stderr = target_stderr;
      rq.max_photons = max_photons;
      rq.triangle_tallies = triangle_map;
      raytrace::TraceOptions o = operations::trace_options(s.loaded, rq);
      o.stop = stop;
      o.progress = cb;
      const auto t0 = std::chrono::steady_clock::now();
      raytrace::TraceResult r = raytrace::trace(s.loaded.model, pairing, o);
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const nlohmann::json aj = operations::absorption_output_json(r, o, s.loaded.path, s.loaded.mesh_sha256, wall, photons, max_photons);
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
  if (format == "csv") return products::absorption_csv(t);
  if (format == "split") return products::absorption_split_summary(t);
  if (format == "md") return products::absorption_markdown(t);
  throw InputError("format: expected md | csv | split, not '" + format + "'");
}

}  // namespace photocharge::bindings
