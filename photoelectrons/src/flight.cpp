// Exact ballistic flights in the piecewise-constant (P1) field, walking from tetrahedron to
// tetrahedron across faces.
#include "photocharge/photoelectrons/flight.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

#include "photocharge/common/error.hpp"

namespace photocharge::photoelectrons {

namespace {
/// The local vertices of the face opposite vertex k.
constexpr int kFace[4][3] = {{1, 2, 3}, {0, 2, 3}, {0, 1, 3}, {0, 1, 2}};

struct FaceKey {
  std::array<int, 3> v;
  int owner;  // 4 * cell + k, or -(boundary face + 1)
  bool operator<(const FaceKey& o) const { return v < o.v || (v == o.v && owner < o.owner); }
};
}  // namespace


FlightMesh::FlightMesh(const FieldSpace& space) : space_(space) {
  const std::size_t nc = space.cells.size();
  std::vector<int> neighbour(4 * nc, std::numeric_limits<int>::min());
  std::vector<FaceKey> keys;
  keys.reserve(4 * nc + space.faces.size());
  for (std::size_t c = 0; c < nc; ++c)
    for (int k = 0; k < 4; ++k) {
      std::array<int, 3> v{};
      for (int j = 0; j < 3; ++j) v[static_cast<std::size_t>(j)] = space.cells[c][static_cast<std::size_t>(kFace[k][j])];
      std::sort(v.begin(), v.end());
      keys.push_back({v, static_cast<int>(4 * c) + k});
    }
  for (std::size_t f = 0; f < space.faces.size(); ++f) {
    std::array<int, 3> v = space.faces[f];
    std::sort(v.begin(), v.end());
    keys.push_back({v, -static_cast<int>(f) - 1});
  }
  std::sort(keys.begin(), keys.end());
  std::vector<int> face_cell(space.faces.size(), -1);
  face_local_.assign(space.faces.size(), -1);
  for (std::size_t i = 0; i + 1 < keys.size(); ++i) {
    if (keys[i].v != keys[i + 1].v) continue;
    const int a = keys[i].owner, b = keys[i + 1].owner;  // a < b: a boundary face sorts first
    if (a < 0 && b >= 0) {
      const int f = -a - 1;
      neighbour[static_cast<std::size_t>(b)] = a;
      face_cell[static_cast<std::size_t>(f)] = b / 4;
      face_local_[static_cast<std::size_t>(f)] = b % 4;
    } else if (a >= 0 && b >= 0) {
      neighbour[static_cast<std::size_t>(a)] = b / 4;
      neighbour[static_cast<std::size_t>(b)] = a / 4;
    }
  }
  for (int n : neighbour)
    if (n == std::numeric_limits<int>::min()) throw InputError("the mesh has a tetrahedron face that is neither shared nor on the boundary");
  // The cells along a Morton curve of their centroids (21 bits an axis).
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (const auto& p : space.nodes_m) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const Eigen::Vector3d scale = (hi - lo).cwiseMax(1e-300).cwiseInverse() * 2097151.0;
  auto spread = [](std::uint64_t x) {
    x &= 0x1fffff;
    x = (x | x << 32) & 0x1f00000000ffffULL;
    x = (x | x << 16) & 0x1f0000ff0000ffULL;
    x = (x | x << 8) & 0x100f00f00f00f00fULL;
    x = (x | x << 4) & 0x10c30c30c30c30c3ULL;
    x = (x | x << 2) & 0x1249249249249249ULL;
    return x;
  };
  std::vector<std::pair<std::uint64_t, int>> order(nc);
  for (std::size_t c = 0; c < nc; ++c) {
    Eigen::Vector3d m = Eigen::Vector3d::Zero();
    for (int k = 0; k < 4; ++k) m += space.nodes_m[static_cast<std::size_t>(space.cells[c][static_cast<std::size_t>(k)])];
    const Eigen::Vector3d q = ((m / 4 - lo).cwiseProduct(scale)).cwiseMax(0.0).cwiseMin(2097151.0);
    order[c] = {spread(static_cast<std::uint64_t>(q.x())) | spread(static_cast<std::uint64_t>(q.y())) << 1 | spread(static_cast<std::uint64_t>(q.z())) << 2,
                static_cast<int>(c)};
  }
  std::sort(order.begin(), order.end());
  std::vector<int> renumber(nc);
  for (std::size_t i = 0; i < nc; ++i) renumber[static_cast<std::size_t>(order[i].second)] = static_cast<int>(i);
  cell_.resize(nc);
  for (std::size_t i = 0; i < nc; ++i) {
    const std::size_t c = static_cast<std::size_t>(order[i].second);
    Cell& out = cell_[i];
    Eigen::Matrix4d m;
    for (int k = 0; k < 4; ++k) {
      out.vertex[static_cast<std::size_t>(k)] = space.cells[c][static_cast<std::size_t>(k)];
      m.block<3, 1>(0, k) = space.nodes_m[static_cast<std::size_t>(out.vertex[static_cast<std::size_t>(k)])];
      m(3, k) = 1.0;
      const int n = neighbour[4 * c + static_cast<std::size_t>(k)];
      out.neighbour[static_cast<std::size_t>(k)] = n >= 0 ? renumber[static_cast<std::size_t>(n)] : n;
    }
    out.inverse = m.inverse();
  }
  face_cell_.resize(face_cell.size());
  for (std::size_t f = 0; f < face_cell.size(); ++f) face_cell_[f] = face_cell[f] >= 0 ? renumber[static_cast<std::size_t>(face_cell[f])] : -1;
}

Eigen::Vector3d FlightMesh::face_normal_into_gap(int f) const {
  const int c = face_cell(f), k = face_local(f);
  // The gradient of the barycentric coordinate of the opposite vertex points from the face into
  // the tetrahedron, that is into the gap.
  return cell_[static_cast<std::size_t>(c)].inverse.block<1, 3>(k, 0).transpose().normalized();
}

Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, int cell, const Eigen::Vector3d& x0, const Eigen::Vector3d& v0,
           const FlightOptions& o) {
  const FieldSpace& s = mesh.space();
  if (cell < 0 || static_cast<std::size_t>(cell) >= mesh.cell_count()) throw InputError("fly: the start cell does not exist");
  if (!x0.allFinite() || !v0.allFinite()) throw InputError("fly: the start must be finite");
  if (u.size() != static_cast<Eigen::Index>(s.nodes_m.size())) throw InputError("fly: one potential per node is needed");
  const double qm = o.charge_C / o.mass_kg;
  auto vertex_values = [&](int c) {
    Eigen::Vector4d uv;
    const auto& vx = mesh.cell(c).vertex;
    for (int k = 0; k < 4; ++k) uv[k] = u[vx[static_cast<std::size_t>(k)]];
    return uv;
  };
  auto potential_at = [&](int c, const Eigen::Vector3d& x) {
    const Eigen::Vector4d l = mesh.barycentric(c) * Eigen::Vector4d(x[0], x[1], x[2], 1.0);
    return l.dot(vertex_values(c));
  };
  Flight f;
  const double phi0 = potential_at(cell, x0);
  const double ke0 = 0.5 * o.mass_kg * v0.squaredNorm();
  Eigen::Vector3d x = x0, v = v0;
  int c = cell;
  if (o.path) o.path->push_back(x);
  for (f.cells = 0; f.cells < o.max_cells; ++f.cells) {
    const Eigen::Matrix4d& m = mesh.barycentric(c);
    const Eigen::Matrix<double, 4, 3> g = m.block<4, 3>(0, 0);
    const Eigen::Vector3d grad = g.transpose() * vertex_values(c);  // grad(phi), constant in the cell
    const Eigen::Vector3d a = -qm * grad;                            // (q / m) E, E = -grad(phi)
    // The first time a barycentric coordinate reaches 0 while decreasing.
    double t_exit = std::numeric_limits<double>::infinity();
    int k_exit = -1;
    const Eigen::Vector4d lam = m * Eigen::Vector4d(x[0], x[1], x[2], 1.0);
    for (int k = 0; k < 4; ++k) {
      const double C = std::max(lam[k], 0.0), B = g.row(k).dot(v), A = 0.5 * g.row(k).dot(a);
      auto consider = [&](double t) {
        if (t >= 0 && t < t_exit && 2 * A * t + B < 0) {
          t_exit = t;
          k_exit = k;
        }
      };
      if (A == 0) {
        if (B < 0) consider(-C / B);
        continue;
      }
      const double disc = B * B - 4 * A * C;
      if (disc < 0) continue;
      const double q = -0.5 * (B + std::copysign(std::sqrt(disc), B));
      if (q != 0) {
        consider(q / A);
        consider(C / q);
      } else {
        consider(0.0);
      }
    }
    if (k_exit < 0) {
      // No root ahead: rounding at a flight grazing an edge or a vertex, outside the cell by a
      // few ulps. Leave now through the face it is moving out of fastest (else the nearest).
      double fastest = 0, nearest = std::numeric_limits<double>::infinity();
      int k_near = 0;
      for (int k = 0; k < 4; ++k) {
        const double B = g.row(k).dot(v);
        if (B < fastest) {
          fastest = B;
          k_exit = k;
        }
        if (lam[k] < nearest) {
          nearest = lam[k];
          k_near = k;
        }
      }
      if (k_exit < 0) k_exit = k_near;
      t_exit = 0;
    }
    if (o.path) {
      const double h = 0.5 * t_exit;
      o.path->push_back(x + v * h + 0.5 * a * h * h);
    }
    x += v * t_exit + 0.5 * a * t_exit * t_exit;
    if (o.path) o.path->push_back(x);
    v += a * t_exit;
    f.time_s += t_exit;
    const int nb = mesh.neighbour(c, k_exit);
    if (nb < 0) {
      f.landed = true;
      ++f.cells;
      f.face = -nb - 1;
      f.marker = s.face_marker[static_cast<std::size_t>(f.face)];
      break;
    }
    c = nb;
  }
  f.position_m = x;
  f.velocity_m_per_s = v;
  f.kinetic_J = 0.5 * o.mass_kg * v.squaredNorm();
  f.energy_error_J = f.kinetic_J - (ke0 + o.charge_C * (phi0 - potential_at(c, x)));
  return f;
}

}  // namespace photocharge::photoelectrons
