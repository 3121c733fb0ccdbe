// Point location in a tetrahedral mesh (a uniform grid of the cells' bounding boxes) and the P1/P2
// interpolation of a nodal potential and of its gradient.
#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Dense>

#include "photocharge/common/error.hpp"
#include "photocharge/electrostatics/field.hpp"

namespace photocharge::electrostatics {

FieldEvaluator::FieldEvaluator(const FieldSpace& space) : space_(space) {
  const std::size_t nc = space.cells.size();
  inverse_.resize(nc);
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (const auto& c : space.cells)
    for (int k = 0; k < 4; ++k) {
      lo = lo.cwiseMin(space.nodes_m[static_cast<std::size_t>(c[static_cast<std::size_t>(k)])]);
      hi = hi.cwiseMax(space.nodes_m[static_cast<std::size_t>(c[static_cast<std::size_t>(k)])]);
    }
  const Eigen::Vector3d ext = (hi - lo).cwiseMax(1e-12);
  // About one cell per bin, at most 256 bins per axis.
  const double bin = std::cbrt(ext.prod() / std::max<double>(1.0, static_cast<double>(nc)));
  for (int a = 0; a < 3; ++a) dims_[static_cast<std::size_t>(a)] = std::clamp(static_cast<int>(std::ceil(ext[a] / bin)), 1, 256);
  lo_ = lo - 1e-9 * ext;
  for (int a = 0; a < 3; ++a) cell_size_[a] = ext[a] * (1 + 2e-9) / dims_[static_cast<std::size_t>(a)];
  const std::size_t nb = static_cast<std::size_t>(dims_[0]) * static_cast<std::size_t>(dims_[1]) * static_cast<std::size_t>(dims_[2]);
  std::vector<std::array<int, 6>> range(nc);
  std::vector<int> count(nb + 1, 0);
  for (std::size_t c = 0; c < nc; ++c) {
    Eigen::Matrix4d m;
    Eigen::Vector3d clo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), chi = -clo;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector3d& p = space.nodes_m[static_cast<std::size_t>(space.cells[c][static_cast<std::size_t>(k)])];
      m.block<3, 1>(0, k) = p;
      m(3, k) = 1.0;
      clo = clo.cwiseMin(p);
      chi = chi.cwiseMax(p);
    }
    inverse_[c] = m.inverse();
    for (int a = 0; a < 3; ++a) {
      range[c][static_cast<std::size_t>(a)] = std::clamp(static_cast<int>((clo[a] - lo_[a]) / cell_size_[a]), 0, dims_[static_cast<std::size_t>(a)] - 1);
      range[c][static_cast<std::size_t>(3 + a)] = std::clamp(static_cast<int>((chi[a] - lo_[a]) / cell_size_[a]), 0, dims_[static_cast<std::size_t>(a)] - 1);
    }
    for (int i = range[c][0]; i <= range[c][3]; ++i)
      for (int j = range[c][1]; j <= range[c][4]; ++j)
        for (int k = range[c][2]; k <= range[c][5]; ++k) ++count[static_cast<std::size_t>((k * dims_[1] + j) * dims_[0] + i) + 1];
  }
  for (std::size_t b = 0; b < nb; ++b) count[b + 1] += count[b];
  start_ = count;
  items_.resize(static_cast<std::size_t>(count[nb]));
  for (std::size_t c = 0; c < nc; ++c)
    for (int i = range[c][0]; i <= range[c][3]; ++i)
      for (int j = range[c][1]; j <= range[c][4]; ++j)
        for (int k = range[c][2]; k <= range[c][5]; ++k) items_[static_cast<std::size_t>(count[static_cast<std::size_t>((k * dims_[1] + j) * dims_[0] + i)]++)] = static_cast<int>(c);
}

int FieldEvaluator::locate(const Eigen::Vector3d& p, Eigen::Vector4d& bary) const {
  std::array<int, 3> ijk{};
  for (int a = 0; a < 3; ++a) {
    const double t = (p[a] - lo_[a]) / cell_size_[a];
    if (!(t >= 0) || t >= dims_[static_cast<std::size_t>(a)]) return -1;
    ijk[static_cast<std::size_t>(a)] = static_cast<int>(t);
  }
  const std::size_t b = static_cast<std::size_t>((ijk[2] * dims_[1] + ijk[1]) * dims_[0] + ijk[0]);
  int best = -1;
  double best_min = -std::numeric_limits<double>::infinity();
  const Eigen::Vector4d x(p[0], p[1], p[2], 1.0);
  for (int i = start_[b]; i < start_[b + 1]; ++i) {
    const int c = items_[static_cast<std::size_t>(i)];
    const Eigen::Vector4d l = inverse_[static_cast<std::size_t>(c)] * x;
    const double mn = l.minCoeff();
    if (mn > best_min) {
      best_min = mn;
      best = c;
      bary = l;
      if (mn >= 0) break;
    }
  }
  return best_min >= -1e-9 ? best : -1;
}

double FieldEvaluator::potential(const Eigen::VectorXd& u, const Eigen::Vector3d& p) const {
  Eigen::Vector4d l;
  const int c = locate(p, l);
  if (c < 0) return std::numeric_limits<double>::quiet_NaN();
  const auto& cell = space_.cells[static_cast<std::size_t>(c)];
  if (space_.order == 1) {
    double v = 0;
    for (int k = 0; k < 4; ++k) v += l[k] * u[cell[static_cast<std::size_t>(k)]];
    return v;
  }
  double v = 0;
  for (int k = 0; k < 4; ++k) v += l[k] * (2 * l[k] - 1) * u[cell[static_cast<std::size_t>(k)]];
  for (int e = 0; e < 6; ++e) v += 4 * l[kTetEdges[e][0]] * l[kTetEdges[e][1]] * u[cell[static_cast<std::size_t>(4 + e)]];
  return v;
}

Eigen::Vector3d FieldEvaluator::field(const Eigen::VectorXd& u, const Eigen::Vector3d& p) const {
  Eigen::Vector4d l;
  const int c = locate(p, l);
  if (c < 0) return Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  const auto& cell = space_.cells[static_cast<std::size_t>(c)];
  const Eigen::Matrix<double, 4, 3> g = inverse_[static_cast<std::size_t>(c)].block<4, 3>(0, 0);
  Eigen::Vector3d grad = Eigen::Vector3d::Zero();
  if (space_.order == 1) {
    for (int k = 0; k < 4; ++k) grad += u[cell[static_cast<std::size_t>(k)]] * g.row(k).transpose();
    return -grad;
  }
  for (int k = 0; k < 4; ++k) grad += (4 * l[k] - 1) * u[cell[static_cast<std::size_t>(k)]] * g.row(k).transpose();
  for (int e = 0; e < 6; ++e) {
    const int i = kTetEdges[e][0], j = kTetEdges[e][1];
    grad += 4 * u[cell[static_cast<std::size_t>(4 + e)]] * (l[i] * g.row(j) + l[j] * g.row(i)).transpose();
  }
  return -grad;
}

FieldSpace vertex_space(const FieldSpace& s, std::vector<int>& vertex_node) {
  std::vector<int> index(s.nodes_m.size(), -1);
  for (const auto& c : s.cells)
    for (int k = 0; k < 4; ++k) index[static_cast<std::size_t>(c[static_cast<std::size_t>(k)])] = 0;
  vertex_node.clear();
  FieldSpace v;
  v.order = 1;
  v.surface_count = s.surface_count;
  for (std::size_t i = 0; i < index.size(); ++i)
    if (index[i] == 0) {
      index[i] = static_cast<int>(vertex_node.size());
      vertex_node.push_back(static_cast<int>(i));
      v.nodes_m.push_back(s.nodes_m[i]);
    }
  v.cells.resize(s.cells.size());
  for (std::size_t c = 0; c < s.cells.size(); ++c) {
    v.cells[c].fill(-1);
    for (int k = 0; k < 4; ++k) v.cells[c][static_cast<std::size_t>(k)] = index[static_cast<std::size_t>(s.cells[c][static_cast<std::size_t>(k)])];
  }
  v.faces.resize(s.faces.size());
  for (std::size_t f = 0; f < s.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int n = index[static_cast<std::size_t>(s.faces[f][static_cast<std::size_t>(k)])];
      if (n < 0) throw InputError("a boundary face names a node that is no cell's corner");
      v.faces[f][static_cast<std::size_t>(k)] = n;
    }
  v.face_marker = s.face_marker;
  return v;
}

}  // namespace photocharge::electrostatics
