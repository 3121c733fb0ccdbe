// The field for photocharge._core: computing it for a Sensor (FIELD.vtu + FIELD.json through the
// command line's operation) and reading it back with point evaluation.
#include "core.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/io/field_io.hpp"
#include "photocharge/operations/electrons.hpp"

namespace photocharge::bindings {

std::string sensor_field(PySensor& s, const std::string& stem, double max_edge_mm, double rim_edge_mm, int order, long long threads) {
  return interruptible([&](const std::atomic<bool>*) {
    io::check_output_file(stem + ".json");
    io::check_output_file(stem + ".vtu");
    io::check_output_file(stem + ".coarse.vtu");
    operations::FieldRequest rq;
    rq.max_edge_m = max_edge_mm * units::mm;
    rq.rim_edge_m = rim_edge_mm * units::mm;
    rq.order = order;
    rq.threads = static_cast<int>(std::clamp<long long>(threads, -1, 1 << 20));
    io::LoadedSensor copy = s.loaded;
    const operations::FieldRun run = operations::compute_field(copy, rq);
    return operations::write_field(stem, copy, run).dump();
  });
}

PyField::PyField(const std::string& json_path) : field(io::read_field(json_path)), evaluator(field.space) {}

namespace {
/// Points as an (n, 3) float64 array (any layout: copied C-contiguous).
std::vector<Eigen::Vector3d> points_of(const py::array& a) {
  const auto arr = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(a);
  if (!arr || arr.ndim() != 2 || arr.shape(1) != 3) throw InputError("points must be an (n, 3) array of metres");
  std::vector<Eigen::Vector3d> p(static_cast<std::size_t>(arr.shape(0)));
  const double* d = arr.data();
  for (std::size_t i = 0; i < p.size(); ++i) {
    p[i] = {d[3 * i], d[3 * i + 1], d[3 * i + 2]};
    if (!p[i].allFinite()) throw InputError("points must be finite");
  }
  return p;
}

Eigen::VectorXd combination(const PyField& f, const std::vector<double>& volts) {
  if (volts.size() != f.field.basis.size())
    throw InputError("one potential per conductor is needed (" + std::to_string(f.field.basis.size()) + "), not " + std::to_string(volts.size()));
  Eigen::VectorXd u = Eigen::VectorXd::Zero(f.field.basis[0].size());
  for (std::size_t k = 0; k < volts.size(); ++k) {
    if (!std::isfinite(volts[k])) throw InputError("potentials must be finite");
    u += volts[k] * f.field.basis[k];
  }
  return u;
}
}  // namespace

py::array_t<double> field_potential(const PyField& f, const py::array& points, const std::vector<double>& volts) {
  const auto p = points_of(points);
  const Eigen::VectorXd u = combination(f, volts);
  py::array_t<double> out(static_cast<py::ssize_t>(p.size()));
  auto o = out.mutable_unchecked<1>();
  for (std::size_t i = 0; i < p.size(); ++i) o(static_cast<py::ssize_t>(i)) = f.evaluator.potential(u, p[i]);
  return out;
}

py::array_t<double> field_field(const PyField& f, const py::array& points, const std::vector<double>& volts) {
  const auto p = points_of(points);
  const Eigen::VectorXd u = combination(f, volts);
  py::array_t<double> out({static_cast<py::ssize_t>(p.size()), py::ssize_t{3}});
  auto o = out.mutable_unchecked<2>();
  for (std::size_t i = 0; i < p.size(); ++i) {
    const Eigen::Vector3d e = f.evaluator.field(u, p[i]);
    for (int k = 0; k < 3; ++k) o(static_cast<py::ssize_t>(i), k) = e[k];
  }
  return out;
}

py::dict field_arrays(const PyField& f) {
  const auto& s = f.field.space;
  py::array_t<double> nodes({static_cast<py::ssize_t>(s.nodes_m.size()), py::ssize_t{3}});
  auto n = nodes.mutable_unchecked<2>();
  for (std::size_t i = 0; i < s.nodes_m.size(); ++i)
    for (int k = 0; k < 3; ++k) n(static_cast<py::ssize_t>(i), k) = s.nodes_m[i][k];
  const int npc = s.nodes_per_cell();
  py::array_t<long long> cells({static_cast<py::ssize_t>(s.cells.size()), static_cast<py::ssize_t>(npc)});
  auto c = cells.mutable_unchecked<2>();
  for (std::size_t i = 0; i < s.cells.size(); ++i)
    for (int k = 0; k < npc; ++k) c(static_cast<py::ssize_t>(i), k) = s.cells[i][static_cast<std::size_t>(k)];
  py::dict basis;
  for (std::size_t k = 0; k < f.field.conductors.size(); ++k) {
    const auto& b = f.field.basis[k];
    py::array_t<double> a(static_cast<py::ssize_t>(b.size()));
    std::copy(b.data(), b.data() + b.size(), a.mutable_data());
    basis[py::str(f.field.conductors[k].name)] = a;
  }
  py::dict d;
  d["nodes_m"] = nodes;
  d["cells"] = cells;
  d["basis"] = basis;
  return d;
}

py::dict electrons(const std::string& absorption, const std::string& field, const std::string& config, const std::string& sensor,
                   const std::string& out, long long electrons, const std::vector<double>& vtm_V, long long seed, long long threads, int trajectories,
                   const std::vector<std::string>& modes) {
  operations::ElectronsResult r = interruptible([&](const std::atomic<bool>*) {
    operations::ElectronsRequest rq;
    rq.absorption = absorption;
    rq.field = field;
    rq.config = config;
    rq.sensor = sensor;
    if (electrons > 0) rq.electrons = electrons;
    if (seed >= 0) rq.seed = static_cast<unsigned long long>(seed);
    rq.vtm_V = vtm_V;
    rq.threads = static_cast<int>(std::clamp<long long>(threads, 0, 1 << 20));
    rq.trajectories = trajectories;
    rq.modes = modes;
    if (!out.empty())
      for (const char* f : {"electrons.json", "rates.csv", "fates.csv", "fates.md", "trajectories.vtp", "rates.png"})
        io::check_output_target(out + "/" + f);
    operations::ElectronsResult res = operations::trace_electrons(rq);
    if (!out.empty()) operations::write_electrons(out, res);
    return res;
  });
  const py::ssize_t nm = static_cast<py::ssize_t>(r.modes.size()), nv = static_cast<py::ssize_t>(r.vtm_V.size());
  auto grid = [&](const std::vector<std::vector<double>>& rows) {
    py::array_t<double> a({nm, nv});
    auto o = a.mutable_unchecked<2>();
    for (py::ssize_t i = 0; i < nm; ++i)
      for (py::ssize_t j = 0; j < nv; ++j) o(i, j) = rows[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)];
    return a;
  };
  py::list names, sources;
  std::vector<double> bias;
  for (const auto& m : r.modes) {
    names.append(m.name);
    sources.append(m.name.substr(0, m.name.size() - 2));  // "<source> +" or "<source> -"
    bias.push_back(m.bias_V);
  }
  py::dict d;
  d["vtm_V"] = py::array_t<double>(nv, r.vtm_V.data());
  d["modes"] = names;
  d["sources"] = sources;
  d["bias_V"] = py::array_t<double>(nm, bias.data());
  d["rate_e_per_s"] = grid(r.rate_e_per_s);
  d["stderr_e_per_s"] = grid(r.stderr_e_per_s);
  d["planar_field_couplings_rate_e_per_s"] = grid(r.planar_e_per_s);
  d["discretisation_e_per_s"] = grid(r.discretisation_e_per_s);
  d["summary"] = r.summary.dump();
  return d;
}

}  // namespace photocharge::bindings
