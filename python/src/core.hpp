#pragma once
// What the binding files of photocharge._core share: the Ctrl-C-aware call of long work, the
// conversions of Python values into configurations, and the objects behind Sensor and
// EmissionModel (module.cpp registers them; convert.cpp, sensor.cpp, emission.cpp define them).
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

#include "photocharge/operations/operations.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/products/absorption_tables.hpp"
#include "photocharge/io/capacitance_io.hpp"
#include "photocharge/io/emission_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/scenario_io.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/grs.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/study/study.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/io/field_io.hpp"

namespace py = pybind11;
namespace fs = std::filesystem;

namespace photocharge::bindings {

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
  services::clear_stop();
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
          services::request_stop();
        }
      }
      lock.lock();
    }
    lock.unlock();
    worker.join();
  }
  services::clear_stop();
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
std::function<void(double)> progress_callback(const py::object& callable, CallbackError& err);
/// A dict of a configuration as a TOML table (nesting bounded; keys strings).
toml::table dict_to_table(py::handle d, const std::string& where, int depth = 0);


/// A configuration given as a path (str / os.PathLike) or a dict: the parsed document, the name
/// it goes by in messages and the folder its relative paths are against.
struct ConfigDoc {
  toml::table doc;
  std::string name, base;
};
/// A str or os.PathLike as a path; nullopt for anything else.
std::optional<std::string> as_path(const py::object& o);
/// A configuration given as a path or a dict, parsed.
ConfigDoc config_doc(const py::object& o, const std::string& what);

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
    if (!pairing_) {
      // The sensor checks every subcommand runs (InputError with the measured numbers).
      operations::check_tm_in_housing(loaded);
      auto p = std::make_shared<const Pairing>(compute_pairs(loaded.model));
      operations::check_pairs_found(loaded, *p);
      pairing_ = std::move(p);
    }
    return *pairing_;
  }
  std::vector<std::string> warnings() {
    std::vector<std::string> w = loaded.warnings;
    for (const auto& s : checks().warnings) w.push_back(s);
    for (const auto& s : pairing_warnings(pairing())) w.push_back(s);
    return w;
  }
};

std::shared_ptr<PySensor> sensor_load(const std::string& path);
std::shared_ptr<PySensor> sensor_generate(const py::object& overrides);
py::dict sensor_mesh(PySensor& s);
void sensor_save(PySensor& s, const std::string& dir, const std::string& format);
std::string sensor_capacitance(PySensor& s, double target_rel_stderr, unsigned long long seed, long long threads, long long max_walks,
                               const py::object& progress);
py::tuple trace(PySensor& s, long long photons, unsigned long long seed, long long threads, double target_stderr, long long max_photons,
                bool triangle_map, const py::object& progress);
AbsorptionTable absorption_from_text(const std::string& text, const std::string& name);
std::string absorption_load(const std::string& path);
void write_json(const std::string& path, const std::string& text, const std::string& cause);
std::string absorption_tables(const std::string& text, const std::string& format);

struct PyEmission {
  operations::EmissionSetup setup;
  double k_V_per_e = 0;  // e / C_T
};

std::shared_ptr<PyEmission> emission_new(const std::string& absorption_text, const std::string& absorption_name, const py::object& config,
                                         const py::object& capacitance);
double power_of(const PyEmission& e, const std::string& source, const std::optional<double>& power_nW);
py::array_t<double> emission_eval(PyEmission& e, const std::string& source, double bias_V,
                                  const py::array_t<double, py::array::c_style | py::array::forcecast>& vtm,
                                  const std::optional<double>& power_nW, bool dvdt);
py::list emission_equilibria(PyEmission& e, const std::string& source, double bias_V, double vmin_V, double step_V, double vmax_V,
                             const std::optional<double>& power_nW);
std::string emission_linearize(PyEmission& e, double vtm_V, double max_power_nW);
std::string emission_curves(PyEmission& e, const std::vector<std::string>& sources, const std::vector<double>& biases, double vmin_V,
                            double step_V, double vmax_V);
py::tuple simulate(const py::object& scenario, const py::object& out_dir, long long threads);
int run_study(const py::object& study, const py::object& out_dir, long long threads);
/// `photocharge optimize STUDY.toml --out DIR` (its exit status).
int run_optimize(const py::object& study, const py::object& out_dir, long long threads);
/// `photocharge sensitivity STUDY.toml --out DIR` (its exit status).
int run_sensitivity(const py::object& study, const py::object& out_dir, long long threads);

// ---------------------------------------------------------------------------------------------
// Field (field.cpp)

std::string sensor_field(PySensor& s, const std::string& stem, double max_edge_mm, double rim_edge_mm, int order, long long threads);

/// A FIELD.json and its VTU, read back, with the point locator.
struct PyField {
  explicit PyField(const std::string& json_path);
  io::LoadedField field;
  electrostatics::FieldEvaluator evaluator;
};
py::array_t<double> field_potential(const PyField& f, const py::array& points, const std::vector<double>& volts);
py::array_t<double> field_field(const PyField& f, const py::array& points, const std::vector<double>& volts);
py::dict field_arrays(const PyField& f);
/// photocharge electrons (operations::trace_electrons): the rates as arrays and electrons.json's text;
/// with `out` non-empty the folder is written as the command line writes it.
py::dict electrons(const std::string& absorption, const std::string& field, const std::string& config, const std::string& sensor,
                   const std::string& out, long long electrons, const std::vector<double>& vtm_V, long long seed, long long threads, int trajectories,
                   const std::vector<std::string>& modes);

}  // namespace photocharge::bindings
