// photocharge._core: the library for Python (pybind11). The public API is the pure-Python
// package around it (python/photocharge/__init__.py); this module holds the bindings: sensors,
// the tracer, the emission model, the closed loop and the study, each through the same code as
// the command line (photocharge/operations/operations.hpp), so that both give the same numbers and files.
//
// Long calls run on a worker thread with the GIL released while the calling thread watches for
// Ctrl-C (PyErr_CheckSignals): a KeyboardInterrupt stops the work at its next check and nothing
// is written. Input errors become photocharge.InputError (a ValueError) with the CLI's one-line
// "file:line:col: what" message.
#include "core.hpp"
#include "photocharge/io/toml_edit.hpp"

using namespace photocharge;
using namespace photocharge::bindings;

namespace {
PyObject* g_input_error = nullptr;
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
  m.def("toml_text", [](const py::object& o, const std::string& what) { return io::toml_text(config_doc(o, what).doc); }, py::arg("config"),
        py::arg("what"));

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
             return interruptible([&](const std::atomic<bool>*) { return operations::inspect_json(s.loaded, s.checks(), s.pairing()).dump(); });
           })
      .def("mesh", &sensor_mesh)
      .def("save", &sensor_save, py::arg("dir"), py::arg("format"))
      .def("field_json", &sensor_field, py::arg("stem"), py::arg("max_edge_mm"), py::arg("rim_edge_mm"), py::arg("order"), py::arg("threads"))
      .def("capacitance_json", &sensor_capacitance, py::arg("target_rel_stderr"), py::arg("seed"), py::arg("threads"), py::arg("max_walks"),
           py::arg("progress"));

  py::class_<PyField, std::shared_ptr<PyField>>(m, "Field")
      .def(py::init([](const std::string& path) { return std::make_shared<PyField>(path); }), py::arg("path"))
      .def_property_readonly("json", [](const PyField& f) { return f.field.json.dump(); })
      .def_property_readonly("conductors", [](const PyField& f) {
        std::vector<std::pair<std::string, std::string>> c;
        for (const auto& k : f.field.conductors) c.emplace_back(k.name, k.role);
        return c;
      })
      .def("arrays", &field_arrays)
      .def("potential", &field_potential, py::arg("points"), py::arg("volts"))
      .def("field", &field_field, py::arg("points"), py::arg("volts"));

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

  m.def("electrons", &electrons, py::arg("absorption"), py::arg("field"), py::arg("config"), py::arg("sensor"), py::arg("out"), py::arg("electrons"),
        py::arg("vtm_V"), py::arg("seed"), py::arg("threads"), py::arg("trajectories"), py::arg("modes"));
  m.def("simulate", &simulate, py::arg("scenario"), py::arg("out"), py::arg("threads"));
  m.def("run_study", &run_study, py::arg("study"), py::arg("out"), py::arg("threads"));
  m.def("run_optimize", &run_optimize, py::arg("study"), py::arg("out"), py::arg("threads"));
  m.def("run_sensitivity", &run_sensitivity, py::arg("study"), py::arg("out"), py::arg("threads"));
}
