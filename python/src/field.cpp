// The field for photocharge._core: computing it for a Sensor (FIELD.vtu + FIELD.json through the
// command line's operation) and reading it back with point evaluation.
#include "core.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/io/field_io.hpp"

namespace photocharge::bindings {

std::string sensor_field(PySensor& s, const std::string& stem, double max_edge_mm, double rim_edge_mm, int order, long long threads) {
  return interruptible([&](const std::atomic<bool>*) {
    io::check_output_file(stem + ".json");
    io::check_output_file(stem + ".vtu");
    study::FieldRequest rq;
    rq.max_edge_m = max_edge_mm * units::mm;
    rq.rim_edge_m = rim_edge_mm * units::mm;
    rq.order = order;
    rq.threads = static_cast<int>(std::clamp<long long>(threads, -1, 1 << 20));
    io::LoadedSensor copy = s.loaded;
    const study::FieldRun run = study::compute_field(copy, rq);
    return study::write_field(stem, copy, run).dump();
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

}  // namespace photocharge::bindings
