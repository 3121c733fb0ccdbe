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

void Drive::check(std::size_t nodes) const {
  if (basis_V_per_V.size() != waveform_V.size()) throw InputError("a drive needs one waveform per basis potential");
  if (basis_V_per_V.size() > kMaxWaveforms) throw InputError("a drive has at most 8 waveforms");
  if (!(std::isfinite(step_s) && step_s > 0)) throw InputError("a drive's time step must be positive and finite");
  for (std::size_t j = 0; j < basis_V_per_V.size(); ++j) {
    if (static_cast<std::size_t>(basis_V_per_V[j].size()) != nodes) throw InputError("a drive's basis potential needs one value per node");
    if (!basis_V_per_V[j].allFinite()) throw InputError("a drive's basis potential must be finite");
    if (waveform_V[j].empty() || waveform_V[j].size() != waveform_V[0].size()) throw InputError("a drive's waveforms need the same, non-zero number of samples");
    for (double w : waveform_V[j])
      if (!std::isfinite(w)) throw InputError("a drive's waveform must be finite");
  }
}

bool Drive::changes() const {
  for (const auto& w : waveform_V)
    for (double x : w)
      if (x != w.front()) return true;
  return false;
}

double Drive::value(std::size_t j, double t) const {
  const auto& w = waveform_V[j];
  const std::size_t n = w.size();
  if (n == 1) return w[0];
  if (periodic) {
    const double period = static_cast<double>(n) * step_s;
    double tau = std::fmod(t, period);
    if (tau < 0) tau += period;
    const double k = std::min(std::floor(tau / step_s), static_cast<double>(n - 1));
    const std::size_t i = static_cast<std::size_t>(k);
    return w[i] + (w[(i + 1) % n] - w[i]) * (tau / step_s - k);
  }
  if (t <= 0) return w[0];
  const double k = std::floor(t / step_s);
  if (k >= static_cast<double>(n - 1)) return w[n - 1];
  const std::size_t i = static_cast<std::size_t>(k);
  return w[i] + (w[i + 1] - w[i]) * (t / step_s - k);
}

namespace {

/// Where a flight is in its drive's waveforms: the segment between two samples (its absolute
/// index) and the time left in it (infinite when nothing changes any more).
class DriveClock {
 public:
  DriveClock(const PreparedDrive* p, double t0) : d_(p ? &p->drive : nullptr) {
    if (!d_ || d_->basis_V_per_V.empty()) return;
    n_ = static_cast<long long>(d_->waveform_V[0].size());
    count_ = d_->basis_V_per_V.size();
    if (!p->changes || n_ == 1) {
      for (std::size_t j = 0; j < count_; ++j) w_[j] = d_->waveform_V[j][0];
      return;
    }
    const double step = d_->step_s;
    if (!d_->periodic && t0 < 0) {
      k_ = -1;
      left_ = -t0;
    } else if (!d_->periodic && t0 >= static_cast<double>(n_ - 1) * step) {
      k_ = n_ - 1;
    } else {
      k_ = static_cast<long long>(std::floor(t0 / step));
      if (!d_->periodic) k_ = std::min(k_, n_ - 2);
      left_ = std::min(static_cast<double>(k_ + 1) * step - t0, step);
      if (left_ <= 0) {
        ++k_;
        left_ = step;
      }
    }
    if (!d_->periodic && k_ >= n_ - 1) left_ = kForever;
    set();
  }
  bool any() const { return count_ > 0; }
  bool moving() const { return moving_; }
  double left() const { return left_; }
  double value(std::size_t j) const { return w_[j]; }
  double slope(std::size_t j) const { return s_[j]; }
  /// Moves the clock on by dt (< left) or to the segment's end.
  void advance(double dt, bool to_end) {
    if (left_ == kForever) return;
    if (!to_end) {
      left_ -= dt;
      for (std::size_t j = 0; j < count_; ++j) w_[j] = base_[j] + s_[j] * (d_->step_s - left_);
      return;
    }
    ++k_;
    left_ = !d_->periodic && k_ >= n_ - 1 ? kForever : d_->step_s;
    set();
  }

 private:
  static constexpr double kForever = std::numeric_limits<double>::infinity();
  const double& sample(std::size_t j, long long k) const {
    const long long i = d_->periodic ? ((k % n_) + n_) % n_ : std::clamp(k, 0LL, n_ - 1);
    return d_->waveform_V[j][static_cast<std::size_t>(i)];
  }
  /// The segment's start values and slopes, and the values at the current time.
  void set() {
    moving_ = false;
    for (std::size_t j = 0; j < count_; ++j) {
      const bool flat = k_ < 0 || (!d_->periodic && k_ >= n_ - 1);
      base_[j] = k_ < 0 ? sample(j, 0) : sample(j, k_);
      s_[j] = flat ? 0.0 : (sample(j, k_ + 1) - base_[j]) / d_->step_s;
      w_[j] = base_[j] + s_[j] * (left_ == kForever || k_ < 0 ? 0.0 : d_->step_s - left_);
      moving_ |= s_[j] != 0;
    }
  }
  const Drive* d_ = nullptr;
  long long n_ = 0, k_ = 0;
  double left_ = kForever;
  std::size_t count_ = 0;
  std::array<double, Drive::kMaxWaveforms> w_{}, s_{}, base_{};
  bool moving_ = false;
};

/// A barycentric coordinate along a flight under a changing field: c + b t + a t^2 + d t^3.
struct Cubic {
  double c, b, a, d;
  double operator()(double t) const { return c + t * (b + t * (a + t * d)); }
  double slope(double t) const { return b + t * (2 * a + t * 3 * d); }
  /// The rounding level of its terms at t.
  double noise(double t) const { return 4 * std::numeric_limits<double>::epsilon() * (std::abs(c) + std::abs(t * b) + std::abs(t * t * a) + std::abs(t * t * t * d)); }
};

/// The first piece of [0, h] on which the cubic falls from above zero to zero or below: the
/// interval split at its turning points. Returns false when it stays above zero; lo = hi = 0 when
/// it starts on zero falling.
bool first_fall(const Cubic& f, double h, double& lo, double& hi) {
  if (f.c <= 0 && f.b < 0) {
    lo = hi = 0;
    return true;
  }
  if (f.b >= 0 && f.a >= 0 && f.d >= 0) return false;  // every coefficient non-negative: f only grows
  double cut[4] = {0, h, h, h};
  int nc = 1;
  const double disc = 4 * f.a * f.a - 12 * f.b * f.d;  // of 3 d t^2 + 2 a t + b
  if (disc >= 0) {
    const double q = -0.5 * (2 * f.a + std::copysign(std::sqrt(disc), 2 * f.a));
    double r[2] = {q != 0 ? q / (3 * f.d) : 0.0, q != 0 ? f.b / q : 0.0};
    if (r[0] > r[1]) std::swap(r[0], r[1]);
    for (double t : r)
      if (t > 0 && t < h) cut[nc++] = t;
  }
  cut[nc++] = h;
  for (int i = 0; i + 1 < nc; ++i)
    if (f(cut[i]) > 0 && f(cut[i + 1]) <= 0) {
      lo = cut[i];
      hi = cut[i + 1];
      return true;
    }
  return false;
}

/// The root in [lo, hi] where f(lo) > 0 >= f(hi) and f is monotone: Newton's method from where
/// the chord crosses zero (the cubic term is a small correction of a parabola over a
/// tetrahedron), kept inside the bracket, stopped at the rounding level.
double fall_root(const Cubic& f, double lo, double hi) {
  double flo = f(lo), fhi = f(hi);
  if (fhi == 0 || lo == hi) return hi;
  double t = lo + (hi - lo) * flo / (flo - fhi);
  for (int it = 0; it < 100; ++it) {
    const double ft = f(t);
    if (std::abs(ft) <= f.noise(t)) return t;
    if (ft > 0) lo = t; else hi = t;
    const double g = f.slope(t);
    double next = g != 0 ? t - ft / g : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    if (std::abs(next - t) <= 2 * std::numeric_limits<double>::epsilon() * t || hi - lo <= 2 * std::numeric_limits<double>::epsilon() * hi) return next;
    t = next;
  }
  return t;
}

Flight fly_through(const FlightMesh& mesh, const Eigen::VectorXd& u, const PreparedDrive* prepared, double t0, int cell, const Eigen::Vector3d& x0,
                   const Eigen::Vector3d& v0, const FlightOptions& o) {
  const FieldSpace& s = mesh.space();
  if (cell < 0 || static_cast<std::size_t>(cell) >= mesh.cell_count()) throw InputError("fly: the start cell does not exist");
  if (!x0.allFinite() || !v0.allFinite()) throw InputError("fly: the start must be finite");
  if (u.size() != static_cast<Eigen::Index>(s.nodes_m.size())) throw InputError("fly: one potential per node is needed");
  const Drive* drive = prepared ? &prepared->drive : nullptr;
  if (drive) {  // the sizes here; the values once per drive (PreparedDrive)
    if (drive->basis_V_per_V.size() != drive->waveform_V.size() || !(drive->step_s > 0) || !std::isfinite(t0))
      throw InputError("fly: a drive needs one waveform per basis potential, a positive step and a finite emission time");
    for (std::size_t j = 0; j < drive->basis_V_per_V.size(); ++j)
      if (drive->basis_V_per_V[j].size() != u.size() || drive->waveform_V[j].size() != drive->waveform_V[0].size() || drive->waveform_V[j].empty())
        throw InputError("fly: a drive's basis needs one value per node and its waveforms the same number of samples");
  }
  DriveClock clock(prepared, t0);
  const double qm = o.charge_C / o.mass_kg;
  auto values_of = [&](const Eigen::VectorXd& field, int c) {
    Eigen::Vector4d uv;
    const auto& vx = mesh.cell(c).vertex;
    for (int k = 0; k < 4; ++k) uv[k] = field[vx[static_cast<std::size_t>(k)]];
    return uv;
  };
  // The potential's vertex values now, and (with a moving drive) their rate of change.
  Eigen::Vector4d rate = Eigen::Vector4d::Zero();
  auto vertex_values = [&](int c) {
    Eigen::Vector4d uv = values_of(u, c);
    if (clock.any()) {
      rate.setZero();
      for (std::size_t j = 0; j < drive->basis_V_per_V.size(); ++j) {
        const Eigen::Vector4d bj = values_of(drive->basis_V_per_V[j], c);
        uv += clock.value(j) * bj;
        if (clock.moving()) rate += clock.slope(j) * bj;
      }
    }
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
  long long steps = 0;
  for (; steps < o.max_cells; ++steps) {
    const Eigen::Matrix4d& m = mesh.barycentric(c);
    const Eigen::Matrix<double, 4, 3> g = m.block<4, 3>(0, 0);
    const Eigen::Vector3d grad = g.transpose() * vertex_values(c);  // grad(phi), constant in the cell
    const Eigen::Vector3d a = -qm * grad;                            // (q / m) E, E = -grad(phi)
    const bool moving = clock.moving();
    const Eigen::Vector3d jerk = moving ? Eigen::Vector3d(-qm * (g.transpose() * rate)) : Eigen::Vector3d::Zero();
    const double horizon = clock.left();
    // The first time a barycentric coordinate reaches 0 while decreasing.
    double t_exit = std::numeric_limits<double>::infinity();
    int k_exit = -1;
    const Eigen::Vector4d lam = m * Eigen::Vector4d(x[0], x[1], x[2], 1.0);
    Cubic cubic[4];
    int face[4], ncubic = 0;
    for (int k = 0; k < 4; ++k) {
      const double C = std::max(lam[k], 0.0), B = g.row(k).dot(v), A = 0.5 * g.row(k).dot(a);
      auto consider = [&](double t) {
        if (t >= 0 && t < t_exit && 2 * A * t + B < 0) {
          t_exit = t;
          k_exit = k;
        }
      };
      if (moving) {
        const double D = g.row(k).dot(jerk) / 6;
        if (D != 0) {
          cubic[ncubic] = {C, B, A, D};
          face[ncubic++] = k;
          continue;
        }
      }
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
    // The faces a changing field moves on a cubic: each one's first fall bracketed within the
    // horizon, then solved in the order of their chords' estimates, each against the earliest
    // exit so far (a face that is still above zero there leaves later).
    if (ncubic > 0) {
      double lo[4], hi[4], guess[4];
      bool open[4];
      const double h = std::min(horizon, t_exit);
      for (int i = 0; i < ncubic; ++i) {
        open[i] = first_fall(cubic[i], h, lo[i], hi[i]);
        if (open[i]) {
          const double flo = cubic[i](lo[i]), fhi = cubic[i](hi[i]);
          guess[i] = lo[i] == hi[i] || flo == fhi ? lo[i] : lo[i] + (hi[i] - lo[i]) * flo / (flo - fhi);
        }
      }
      for (;;) {
        int best = -1;
        for (int i = 0; i < ncubic; ++i)
          if (open[i] && (best < 0 || guess[i] < guess[best])) best = i;
        if (best < 0) break;
        open[best] = false;
        if (lo[best] == 0 && hi[best] == 0) {  // on the face and falling: leaves now
          if (0 < t_exit) t_exit = 0, k_exit = face[best];
          continue;
        }
        if (!(lo[best] < t_exit)) continue;
        const double top = std::min(hi[best], t_exit);
        if (cubic[best](top) > 0) continue;  // still inside at the earliest exit so far
        const double t = fall_root(cubic[best], lo[best], top);
        if (t < t_exit) {
          t_exit = t;
          k_exit = face[best];
        }
      }
    }
    const bool to_segment_end = k_exit < 0 ? horizon < std::numeric_limits<double>::infinity() : t_exit > horizon;
    if (to_segment_end) {
      t_exit = horizon;  // the waveforms' next sample comes first: fly to it in this cell
    } else if (k_exit < 0) {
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
    if (!moving) {
      if (o.path) {
        const double h = 0.5 * t_exit;
        o.path->push_back(x + v * h + 0.5 * a * h * h);
      }
      x += v * t_exit + 0.5 * a * t_exit * t_exit;
      if (o.path) o.path->push_back(x);
      v += a * t_exit;
    } else {
      const double t = t_exit;
      auto at = [&](double h) { return Eigen::Vector3d(x + v * h + 0.5 * a * h * h + jerk * (h * h * h / 6)); };
      // The field's work: q * integral of dphi/dt along the cubic. dphi/dt = w . x + w0 is affine
      // in x (w = grad of the potential's rate of change), so along x(t) a cubic in time,
      // integrated exactly term by term.
      const Eigen::Vector3d w = g.transpose() * rate;
      const double psi0 = w.dot(x) + m.col(3).dot(rate);
      f.work_J += o.charge_C * t * (psi0 + t * (w.dot(v) / 2 + t * (w.dot(a) / 6 + t * w.dot(jerk) / 24)));
      if (o.path) o.path->push_back(at(0.5 * t));
      x = at(t);
      if (o.path) o.path->push_back(x);
      v += a * t + jerk * (0.5 * t * t);
    }
    f.time_s += t_exit;
    clock.advance(t_exit, to_segment_end);
    if (to_segment_end) continue;
    ++f.cells;
    const int nb = mesh.neighbour(c, k_exit);
    if (nb < 0) {
      f.landed = true;
      f.face = -nb - 1;
      f.marker = s.face_marker[static_cast<std::size_t>(f.face)];
      break;
    }
    c = nb;
  }
  f.position_m = x;
  f.velocity_m_per_s = v;
  f.kinetic_J = 0.5 * o.mass_kg * v.squaredNorm();
  f.energy_error_J = f.kinetic_J - (ke0 + o.charge_C * (phi0 - potential_at(c, x)) + f.work_J);
  return f;
}

}  // namespace

Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, int cell, const Eigen::Vector3d& x0, const Eigen::Vector3d& v0,
           const FlightOptions& o) {
  return fly_through(mesh, u, nullptr, 0.0, cell, x0, v0, o);
}

PreparedDrive::PreparedDrive(const Drive& d, std::size_t nodes) : drive(d) {
  d.check(nodes);
  changes = d.changes();
}

Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, const PreparedDrive& drive, double t0_s, int cell, const Eigen::Vector3d& x0,
           const Eigen::Vector3d& v0, const FlightOptions& o) {
  return fly_through(mesh, u, &drive, t0_s, cell, x0, v0, o);
}

Flight fly(const FlightMesh& mesh, const Eigen::VectorXd& u, const Drive& drive, double t0_s, int cell, const Eigen::Vector3d& x0,
           const Eigen::Vector3d& v0, const FlightOptions& o) {
  const PreparedDrive prepared(drive, mesh.space().nodes_m.size());
  return fly_through(mesh, u, &prepared, t0_s, cell, x0, v0, o);
}

}  // namespace photocharge::photoelectrons
