// P1/P2 Lagrange finite elements for Laplace's equation on the gap: assembly into a CSR pattern
// built from the cells, Dirichlet data from the boundary faces' markers, CHOLMOD's supernodal
// Cholesky of the interior block, one back substitution per conductor.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <Eigen/CholmodSupport>
#include <Eigen/Dense>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/electrostatics/field.hpp"

namespace photocharge::electrostatics {

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

using ElementMatrix = Eigen::Matrix<double, 10, 10>;

/// The barycentric gradients (rows) and the volume of a tetrahedron.
bool barycentric_gradients(const FieldSpace& s, const std::array<int, 10>& cell, Eigen::Matrix<double, 4, 3>& g, double& volume) {
  Eigen::Matrix4d m;
  for (int k = 0; k < 4; ++k) {
    m.block<3, 1>(0, k) = s.nodes_m[static_cast<std::size_t>(cell[static_cast<std::size_t>(k)])];
    m(3, k) = 1.0;
  }
  const double det = m.determinant();
  volume = std::abs(det) / 6.0;
  if (!(volume > 0)) return false;
  const Eigen::Matrix4d inv = m.inverse();
  g = inv.block<4, 3>(0, 0);
  return true;
}

/// The element stiffness matrix integral grad(N_a) . grad(N_b) dV (exact: P1 has constant
/// gradients, P2's products are quadratic and the 4-point rule is exact for degree 2).
void element_matrix(const FieldSpace& s, const std::array<int, 10>& cell, ElementMatrix& k) {
  Eigen::Matrix<double, 4, 3> g;
  double v = 0;
  if (!barycentric_gradients(s, cell, g, v)) throw std::runtime_error("field: a tetrahedron of the mesh has no volume");
  k.setZero();
  if (s.order == 1) {
    k.topLeftCorner<4, 4>() = v * g * g.transpose();
    return;
  }
  constexpr double a = 0.5854101966249685, b = 0.1381966011250105;
  Eigen::Matrix<double, 10, 3> grad;
  for (int q = 0; q < 4; ++q) {
    double lam[4] = {b, b, b, b};
    lam[q] = a;
    for (int i = 0; i < 4; ++i) grad.row(i) = (4 * lam[i] - 1) * g.row(i);
    for (int e = 0; e < 6; ++e) {
      const int i = kTetEdges[e][0], j = kTetEdges[e][1];
      grad.row(4 + e) = 4 * (lam[i] * g.row(j) + lam[j] * g.row(i));
    }
    k.noalias() += (v / 4) * grad * grad.transpose();
  }
}

}  // namespace

struct FieldSolver::Impl {
  Eigen::SparseMatrix<double, Eigen::RowMajor> K;  // all nodes
  std::vector<int> free_index;                     // node -> interior index or -1
  std::vector<int> interior;                       // interior index -> node
  Eigen::SparseMatrix<double> K_ib;                // interior x all nodes, boundary columns only
  Eigen::CholmodSupernodalLLT<Eigen::SparseMatrix<double>, Eigen::Lower> llt;
  std::vector<std::vector<int>> node_markers;      // boundary nodes: the distinct markers they touch
  std::vector<double> marker_volts;                // scratch
};

FieldSolver::FieldSolver(const SensorModel& model, FieldSpace space, int threads)
    : space_(std::move(space)), conductors_(field_conductors(model)), impl_(std::make_unique<Impl>()) {
  if (space_.order != 1 && space_.order != 2) throw InputError("order must be 1 or 2");
  if (threads < 0) throw InputError("threads must be >= 0");
  const auto t0 = Clock::now();
  const std::size_t n = space_.nodes_m.size();
  const int npc = space_.nodes_per_cell();

  // Boundary nodes and the markers they touch.
  Impl& im = *impl_;
  im.node_markers.assign(n, {});
  auto touch = [&](int node, int marker) {
    auto& v = im.node_markers[static_cast<std::size_t>(node)];
    if (std::find(v.begin(), v.end(), marker) == v.end()) v.push_back(marker);
  };
  for (std::size_t f = 0; f < space_.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) touch(space_.faces[f][static_cast<std::size_t>(k)], space_.face_marker[f]);
    if (space_.order == 2)
      for (int k = 0; k < 3; ++k) touch(space_.face_mid[f][static_cast<std::size_t>(k)], space_.face_marker[f]);
  }
  im.free_index.assign(n, -1);
  for (std::size_t i = 0; i < n; ++i)
    if (im.node_markers[i].empty()) {
      im.free_index[i] = static_cast<int>(im.interior.size());
      im.interior.push_back(static_cast<int>(i));
    }
  if (im.interior.empty()) throw InputError("the mesh has no interior node: refine it (--max-edge-mm)");

  // The pattern: per row, the sorted distinct columns of the cells the node belongs to.
  std::vector<int> count(n + 1, 0);
  for (const auto& c : space_.cells)
    for (int a = 0; a < npc; ++a) count[static_cast<std::size_t>(c[static_cast<std::size_t>(a)]) + 1] += npc;
  for (std::size_t i = 0; i < n; ++i) count[i + 1] += count[i];
  std::vector<int> cols(static_cast<std::size_t>(count[n]));
  {
    std::vector<int> fill(count.begin(), count.end() - 1);
    for (const auto& c : space_.cells)
      for (int a = 0; a < npc; ++a)
        for (int b = 0; b < npc; ++b) cols[static_cast<std::size_t>(fill[static_cast<std::size_t>(c[static_cast<std::size_t>(a)])]++)] = c[static_cast<std::size_t>(b)];
  }
  im.K.resize(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
  {
    std::vector<int> nnz(n);
    std::vector<int> unique_cols;
    unique_cols.reserve(cols.size() / 4);
    std::vector<int> start(n + 1, 0);
    for (std::size_t i = 0; i < n; ++i) {
      auto b = cols.begin() + count[i], e = cols.begin() + count[i + 1];
      std::sort(b, e);
      e = std::unique(b, e);
      start[i + 1] = start[i] + static_cast<int>(e - b);
      unique_cols.insert(unique_cols.end(), b, e);
    }
    cols.clear();
    cols.shrink_to_fit();
    im.K.resizeNonZeros(static_cast<Eigen::Index>(unique_cols.size()));
    std::copy(start.begin(), start.end(), im.K.outerIndexPtr());
    std::copy(unique_cols.begin(), unique_cols.end(), im.K.innerIndexPtr());
    std::fill(im.K.valuePtr(), im.K.valuePtr() + unique_cols.size(), 0.0);
  }

  // Element matrices in parallel blocks, added in cell order (the same sums for any thread count).
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  constexpr std::size_t kBlock = 8192;
  std::vector<ElementMatrix> block(kBlock);
  int* outer = im.K.outerIndexPtr();
  int* inner = im.K.innerIndexPtr();
  double* val = im.K.valuePtr();
  for (std::size_t c0 = 0; c0 < space_.cells.size(); c0 += kBlock) {
    const std::size_t c1 = std::min(space_.cells.size(), c0 + kBlock);
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(c0, c1, 256), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t c = r.begin(); c != r.end(); ++c) element_matrix(space_, space_.cells[c], block[c - c0]);
      });
    });
    for (std::size_t c = c0; c < c1; ++c) {
      const auto& cell = space_.cells[c];
      const ElementMatrix& k = block[c - c0];
      for (int a = 0; a < npc; ++a) {
        const int row = cell[static_cast<std::size_t>(a)];
        int* rb = inner + outer[row];
        int* re = inner + outer[row + 1];
        for (int b = 0; b < npc; ++b) {
          int* p = std::lower_bound(rb, re, cell[static_cast<std::size_t>(b)]);
          val[p - inner] += k(a, b);
        }
      }
    }
  }

  // The interior block (lower triangle) and the interior-boundary coupling.
  const Eigen::Index ni = static_cast<Eigen::Index>(im.interior.size());
  std::vector<Eigen::Triplet<double>> tii, tib;
  tii.reserve(static_cast<std::size_t>(im.K.nonZeros() / 2));
  for (Eigen::Index r = 0; r < ni; ++r) {
    const int node = im.interior[static_cast<std::size_t>(r)];
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(im.K, node); it; ++it) {
      const int col = static_cast<int>(it.col());
      const int fc = im.free_index[static_cast<std::size_t>(col)];
      if (fc >= 0) {
        if (fc <= r) tii.emplace_back(r, fc, it.value());
      } else {
        tib.emplace_back(r, col, it.value());
      }
    }
  }
  Eigen::SparseMatrix<double> K_ii(ni, ni);
  K_ii.setFromTriplets(tii.begin(), tii.end());
  tii.clear();
  tii.shrink_to_fit();
  im.K_ib.resize(ni, static_cast<Eigen::Index>(n));
  im.K_ib.setFromTriplets(tib.begin(), tib.end());
  timings_.assembly_s = seconds_since(t0);

  const auto t1 = Clock::now();
  im.llt.compute(K_ii);
  if (im.llt.info() != Eigen::Success) throw std::runtime_error("field: the Cholesky factorisation of the stiffness matrix failed (a degenerate mesh?)");
  timings_.factorisation_s = seconds_since(t1);
}

FieldSolver::~FieldSolver() = default;

long long FieldSolver::interior_nodes() const { return static_cast<long long>(impl_->interior.size()); }

long long FieldSolver::factor_nonzeros() const {
  return static_cast<long long>(const_cast<Impl&>(*impl_).llt.cholmod().lnz);
}

Eigen::VectorXd FieldSolver::solve(const std::vector<double>& conductor_V) {
  if (conductor_V.size() != conductors_.size()) throw InputError("solve: one potential per conductor is needed");
  for (double v : conductor_V)
    if (!std::isfinite(v)) throw InputError("solve: conductor potentials must be finite");
  const auto t0 = Clock::now();
  Impl& im = *impl_;
  // The potential of each marker: a conductor's, or 0 (ground surfaces and caps).
  im.marker_volts.assign(static_cast<std::size_t>(space_.surface_count) + 1, 0.0);
  for (std::size_t c = 0; c < conductors_.size(); ++c)
    for (int s : conductors_[c].surfaces) im.marker_volts[static_cast<std::size_t>(s)] = conductor_V[c];
  const std::size_t n = space_.nodes_m.size();
  Eigen::VectorXd u = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const auto& mk = im.node_markers[i];
    if (mk.empty()) continue;
    double s = 0;
    for (int m : mk) s += m < space_.surface_count ? im.marker_volts[static_cast<std::size_t>(m)] : 0.0;
    u[static_cast<Eigen::Index>(i)] = s / static_cast<double>(mk.size());
  }
  const Eigen::VectorXd rhs = -(im.K_ib * u);
  const Eigen::VectorXd x = im.llt.solve(rhs);
  if (im.llt.info() != Eigen::Success || !x.allFinite()) throw std::runtime_error("field: the back substitution failed");
  for (std::size_t r = 0; r < im.interior.size(); ++r) u[im.interior[r]] = x[static_cast<Eigen::Index>(r)];
  timings_.solves_s += seconds_since(t0);
  return u;
}

Eigen::VectorXd FieldSolver::stiffness_times(const Eigen::VectorXd& u) const { return impl_->K * u; }

double FieldSolver::energy_form_F(const Eigen::VectorXd& a, const Eigen::VectorXd& b) const {
  const Eigen::VectorXd kb = impl_->K * b;  // evaluated once (a lazy product inside dot() is O(n^2))
  return units::epsilon0_F_per_m * a.dot(kb);
}

Eigen::VectorXd FieldSolver::marker_indicator(int marker) const {
  const std::size_t n = space_.nodes_m.size();
  Eigen::VectorXd v = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const auto& mk = impl_->node_markers[i];
    if (std::find(mk.begin(), mk.end(), marker) != mk.end()) v[static_cast<Eigen::Index>(i)] = 1.0 / static_cast<double>(mk.size());
  }
  return v;
}

Eigen::VectorXd FieldSolver::caps_indicator() const {
  const std::size_t n = space_.nodes_m.size();
  Eigen::VectorXd v = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i) {
    const auto& mk = impl_->node_markers[i];
    int caps = 0;
    for (int m : mk) caps += m >= space_.surface_count;
    if (caps) v[static_cast<Eigen::Index>(i)] = static_cast<double>(caps) / static_cast<double>(mk.size());
  }
  return v;
}

FieldResult solve_field_basis(const SensorModel& model, const TetMesh& mesh, int order, int threads) {
  FieldSolver solver(model, field_space(mesh, order, static_cast<int>(model.surfaces.size())), threads);
  FieldResult r;
  r.conductors = solver.conductors();
  const std::size_t nc = r.conductors.size();
  for (std::size_t k = 0; k < nc; ++k) {
    std::vector<double> v(nc, 0.0);
    v[k] = 1.0;
    r.basis.push_back(solver.solve(v));
  }
  // C_ij = eps0 phi_i^T K phi_j from K phi_j once per conductor; the couplings C_k of every
  // surface are the indicator's forms with K phi_TM.
  std::vector<Eigen::VectorXd> kb;
  for (const auto& b : r.basis) kb.push_back(solver.stiffness_times(b));
  const double eps0 = units::epsilon0_F_per_m;
  r.maxwell_F.resize(static_cast<Eigen::Index>(nc), static_cast<Eigen::Index>(nc));
  for (std::size_t i = 0; i < nc; ++i)
    for (std::size_t j = 0; j < nc; ++j) r.maxwell_F(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) = eps0 * r.basis[i].dot(kb[j]);
  r.tm_coupling_F.assign(model.surfaces.size(), 0.0);
  for (std::size_t s = 0; s < model.surfaces.size(); ++s)
    if (model.surfaces[s].body == Body::housing) r.tm_coupling_F[s] = -eps0 * solver.marker_indicator(static_cast<int>(s)).dot(kb[0]);
  r.outside_F = -eps0 * solver.caps_indicator().dot(kb[0]);
  r.timings = solver.timings();
  r.interior_nodes = solver.interior_nodes();
  r.factor_nonzeros = solver.factor_nonzeros();
  r.space = solver.space();
  r.cell_quality.resize(r.space.cells.size());
  for (std::size_t c = 0; c < r.space.cells.size(); ++c) {
    const auto& cell = r.space.cells[c];
    r.cell_quality[c] = tet_quality(r.space.nodes_m[static_cast<std::size_t>(cell[0])], r.space.nodes_m[static_cast<std::size_t>(cell[1])],
                                    r.space.nodes_m[static_cast<std::size_t>(cell[2])], r.space.nodes_m[static_cast<std::size_t>(cell[3])]);
  }
  return r;
}

}  // namespace photocharge::electrostatics
