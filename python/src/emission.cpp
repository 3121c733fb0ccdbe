// EmissionModel, simulate and run_study for photocharge._core.
#include "core.hpp"

namespace photocharge::bindings {

// ---------------------------------------------------------------------------------------------
// Emission model


std::shared_ptr<PyEmission> emission_new(const std::string& absorption_text, const std::string& absorption_name, const py::object& config,
                                         const py::object& capacitance) {
  ConfigDoc doc = config_doc(config, "emission");
  std::optional<std::string> cap_path, cap_text;
  if (py::isinstance<py::dict>(capacitance)) {
    // A CAP.json dict (Sensor.capacitance()): its JSON text, read as the file would be.
    cap_text = py::module_::import("json").attr("dumps")(capacitance, py::arg("allow_nan") = false).cast<std::string>();
  } else if (!capacitance.is_none()) {
    cap_path = as_path(capacitance);
    if (!cap_path) throw py::type_error("capacitance: expected a CAP.json path or the dict Sensor.capacitance() returns");
  }
  return interruptible([&](const std::atomic<bool>*) {
    AbsorptionTable table = absorption_from_text(absorption_text, absorption_name);
    emission::EmissionConfig cfg = io::read_emission_config(doc.doc, doc.name, doc.base, table);
    std::optional<io::SensorCapacitance> cap;
    if (cap_path) cap = io::read_capacitance(*cap_path);
    if (cap_text) {
      nlohmann::json j;
      try {
        j = nlohmann::json::parse(*cap_text);
      } catch (const nlohmann::json::exception& e) {
        throw InputError("<capacitance dict>", 0, 0, std::string("not JSON: ") + e.what());
      }
      cap = io::read_capacitance_json(j, "<capacitance dict>");
    }
    auto e = std::make_shared<PyEmission>();
    e->setup = operations::emission_setup(std::move(table), std::move(cfg), absorption_name, doc.name,
                                     cap_path.value_or(cap_text ? "<capacitance dict>" : ""), cap ? &*cap : nullptr);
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
  return interruptible([&](const std::atomic<bool>*) { return operations::plant_output_json(e.setup, vtm_V, max_power_nW).dump(); });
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
    operations::ScenarioRun run = operations::run_scenario(s, static_cast<int>(threads), stop);
    rr.r = std::move(run.first);
    const nlohmann::json& mj = run.metrics;
    if (out) {
      operations::write_simulation(*out, rr.r, s.controllers, mj);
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
  return interruptible([&](const std::atomic<bool>*) { return study::run_study(path, *out, static_cast<int>(threads)); });
}

int run_optimize(const py::object& study, const py::object& out_dir, long long threads) {
  auto path = as_path(study);
  if (!path) throw py::type_error("study: expected a STUDY.toml path (with an [optimize] table)");
  auto out = as_path(out_dir);
  if (!out) throw py::type_error("out: expected a folder path");
  if (threads < 0 || threads > 1 << 20) throw InputError("threads must be >= 0 (0 = all cores)");
  return interruptible([&](const std::atomic<bool>*) { return study::run_optimize(*path, *out, static_cast<int>(threads)); });
}

int run_sensitivity(const py::object& study, const py::object& out_dir, long long threads) {
  auto path = as_path(study);
  if (!path) throw py::type_error("study: expected a STUDY.toml path (with an [uncertainty] table)");
  auto out = as_path(out_dir);
  if (!out) throw py::type_error("out: expected a folder path");
  if (threads < 0 || threads > 1 << 20) throw InputError("threads must be >= 0 (0 = all cores)");
  return interruptible([&](const std::atomic<bool>*) { return study::run_sensitivity(*path, *out, static_cast<int>(threads)); });
}

}  // namespace photocharge::bindings
