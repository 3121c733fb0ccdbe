// Design exploration against closed forms: the Ishigami function's and a linear model's Sobol
// indices, a log-normal output's interval from one normal input, the constrained Rosenbrock
// function's optimum (on its active disk constraint) and a bounded one (on its active bound).
#include <gtest/gtest.h>

#include <cmath>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/exploration/optimize.hpp"
#include "photocharge/exploration/sampling.hpp"
#include "photocharge/exploration/sensitivity.hpp"

namespace photocharge::test {
namespace {

using namespace photocharge::exploration;

std::vector<double> evaluate(const SaltelliDesign& d, const std::function<double(const std::vector<double>&)>& f) {
  std::vector<double> v;
  for (const auto& p : d.points) v.push_back(f(p));
  return v;
}

// Ishigami (a = 7, b = 0.1, inputs uniform on [-pi, pi]): V = a^2/8 + b pi^4/5 + b^2 pi^8/18 + 1/2,
// V1 = (1 + b pi^4/5)^2 / 2, V2 = a^2/8, V13 = b^2 pi^8 (1/18 - 1/50); S1 = V1/V, S2 = V2/V,
// S3 = 0; ST1 = (V1 + V13)/V, ST2 = S2, ST3 = V13/V.
TEST(Exploration, IshigamiSobolIndicesAreTheClosedForm) {
  const double a = 7, b = 0.1, pi = units::pi;
  const double p4 = std::pow(pi, 4), p8 = std::pow(pi, 8);
  const double V1 = 0.5 * (1 + b * p4 / 5) * (1 + b * p4 / 5), V2 = a * a / 8, V13 = b * b * p8 * (1.0 / 18 - 1.0 / 50);
  const double V = V1 + V2 + V13;
  const double S[3] = {V1 / V, V2 / V, 0.0}, ST[3] = {(V1 + V13) / V, V2 / V, V13 / V};
  EXPECT_NEAR(S[0], 0.3139, 1e-4);
  EXPECT_NEAR(ST[2], 0.2437, 1e-4);
  const SaltelliDesign d = saltelli_design(3, 1 << 14, 7);
  EXPECT_EQ(d.evaluations(), (1 << 14) * 5);
  const auto f = evaluate(d, [&](const std::vector<double>& u) {
    const double x1 = -pi + 2 * pi * u[0], x2 = -pi + 2 * pi * u[1], x3 = -pi + 2 * pi * u[2];
    return std::sin(x1) + a * std::sin(x2) * std::sin(x2) + b * std::pow(x3, 4) * std::sin(x1);
  });
  const SobolIndices r = sobol_indices(d, f, 1000, 0.99, 3);
  EXPECT_NEAR(r.variance, V, 0.01 * V);
  for (int i = 0; i < 3; ++i) {
    SCOPED_TRACE(i);
    EXPECT_NEAR(r.first[i], S[i], 0.02);
    EXPECT_NEAR(r.total[i], ST[i], 0.02);
    EXPECT_LE(r.first_lo[i], S[i]);
    EXPECT_GE(r.first_hi[i], S[i]);
    EXPECT_LE(r.total_lo[i], ST[i]);
    EXPECT_GE(r.total_hi[i], ST[i]);
    EXPECT_LT(r.first_hi[i] - r.first_lo[i], 0.1);
  }
  // The same seed, the same indices; another seed, another replicate.
  const SobolIndices again = sobol_indices(saltelli_design(3, 1 << 14, 7), f, 1000, 0.99, 3);
  EXPECT_EQ(again.first, r.first);
  EXPECT_EQ(again.total_hi, r.total_hi);
  EXPECT_NE(saltelli_design(3, 4, 8).points[0], d.points[0]);
}

// A linear model y = sum a_i x_i of independent uniforms: S_i = S_Ti = a_i^2 / sum a_j^2.
TEST(Exploration, ALinearModelsIndicesAreItsShares) {
  const double a[4] = {1.0, 2.0, 0.5, 0.0};
  const double sum = 1 + 4 + 0.25;
  const SaltelliDesign d = saltelli_design(4, 1 << 12, 11);
  const auto f = evaluate(d, [&](const std::vector<double>& u) { return 10 + a[0] * u[0] + a[1] * u[1] + a[2] * u[2] + a[3] * u[3]; });
  const SobolIndices r = sobol_indices(d, f, 500, 0.99, 5);
  for (int i = 0; i < 4; ++i) {
    SCOPED_TRACE(i);
    EXPECT_NEAR(r.first[i], a[i] * a[i] / sum, 0.02);
    EXPECT_NEAR(r.total[i], a[i] * a[i] / sum, 0.02);
    EXPECT_LE(r.first_lo[i], a[i] * a[i] / sum + 1e-12);
    EXPECT_GE(r.first_hi[i], a[i] * a[i] / sum - 1e-12);
  }
  EXPECT_NEAR(r.variance, sum / 12, 0.01 * sum / 12);
  EXPECT_NEAR(r.mean, 10 + 0.5 * (1 + 2 + 0.5), 1e-3);
}

// x ~ N(0.1, 0.3), y = exp(x): y is log-normal, its p-quantile exp(0.1 + 0.3 z_p).
TEST(Exploration, AnIntervalThroughAKnownDistributionIsItsQuantiles) {
  Distribution x;
  x.kind = Distribution::Kind::normal;
  x.mean = 0.1;
  x.sd = 0.3;
  x.check();
  ShiftedSobol q(1, 21);
  std::vector<double> y;
  for (int k = 0; k < 4096; ++k) y.push_back(std::exp(x.quantile(q.next()[0])));
  const Interval r = central_interval(y, 0.9, 400, 2);
  const double z = 1.6448536269514722;
  EXPECT_NEAR(r.median, std::exp(0.1), 3 * r.median_stderr + 1e-12);
  EXPECT_NEAR(r.lo, std::exp(0.1 - 0.3 * z), 3 * r.lo_stderr + 1e-12);
  EXPECT_NEAR(r.hi, std::exp(0.1 + 0.3 * z), 3 * r.hi_stderr + 1e-12);
  EXPECT_GT(r.hi_stderr, 0);
  // The distributions' quantiles.
  Distribution u{Distribution::Kind::uniform, 0, 1, 2.0, 5.0};
  EXPECT_DOUBLE_EQ(u.quantile(0.5), 3.5);
  Distribution ln{Distribution::Kind::log_normal, 0.2, 0.5, 0, 1};
  EXPECT_NEAR(ln.quantile(0.5), std::exp(0.2), 1e-12);
  Distribution t{Distribution::Kind::truncated_normal, 0.0, 1.0, 0.0, 10.0};
  EXPECT_NEAR(t.quantile(0.5), 0.6744897501960817, 1e-9);  // the half-normal's median
  Distribution::Kind k;
  EXPECT_TRUE(distribution_kind_from_string("log-normal", k));
  EXPECT_FALSE(distribution_kind_from_string("gauss", k));
  EXPECT_THROW((Distribution{Distribution::Kind::normal, 0, -1, 0, 1}.check()), InputError);
  EXPECT_THROW((Distribution{Distribution::Kind::uniform, 0, 1, 2, 2}.check()), InputError);
  EXPECT_THROW((Distribution{Distribution::Kind::truncated_normal, 0, 1, 40, 41}.check()), InputError);
  EXPECT_THROW(central_interval({1.0}), InputError);
  EXPECT_THROW(ShiftedSobol(0, 1), InputError);
}

double rosenbrock(const std::vector<double>& x) { return (1 - x[0]) * (1 - x[0]) + 100 * (x[1] - x[0] * x[0]) * (x[1] - x[0] * x[0]); }

// Rosenbrock in the box [-1.5, 1.5] x [-0.5, 2.5] and the disk x^2 + y^2 <= 2: the optimum (1, 1)
// lies on the disk's edge (the constraint is active), f = 0.
TEST(Exploration, COBYLAFindsTheConstrainedRosenbrockOptimum) {
  OptimizeProblem p;
  p.lower = {-1.5, -0.5};
  p.upper = {1.5, 2.5};
  p.start = {-1.0, 1.5};
  p.objective = rosenbrock;
  p.constraints = {[](const std::vector<double>& x) { return x[0] * x[0] + x[1] * x[1] - 2; }};
  OptimizeOptions o;
  o.algorithm = "cobyla";
  o.xtol_rel = 1e-12;
  o.max_evaluations = 20000;
  const OptimizeResult r = optimize(p, o);
  EXPECT_NEAR(r.x[0], 1.0, 1e-4);
  EXPECT_NEAR(r.x[1], 1.0, 1e-4);
  EXPECT_LE(r.objective, 1e-7);
  EXPECT_EQ(r.evaluations, static_cast<int>(r.history.size()));
  EXPECT_LE(r.x[0] * r.x[0] + r.x[1] * r.x[1], 2.0);
  const OptimizeResult again = optimize(p, o);
  EXPECT_EQ(again.x, r.x);
  EXPECT_EQ(again.evaluations, r.evaluations);
}

// Rosenbrock with x <= 0.5: along y = x^2 the objective (1 - x)^2 falls until the bound, so the
// optimum is (0.5, 0.25), f = 0.25, on the active bound.
TEST(Exploration, BOBYQAFindsTheOptimumOnAnActiveBound) {
  OptimizeProblem p;
  p.lower = {-2.0, -1.0};
  p.upper = {0.5, 2.0};
  p.start = {-1.2, 1.0};
  p.objective = rosenbrock;
  OptimizeOptions o;
  o.xtol_rel = 1e-12;
  o.max_evaluations = 5000;
  const OptimizeResult r = optimize(p, o);
  EXPECT_NEAR(r.x[0], 0.5, 1e-4);
  EXPECT_NEAR(r.x[1], 0.25, 1e-4);
  EXPECT_NEAR(r.objective, 0.25, 1e-7);
  // Maximising -f is the same problem.
  p.maximise = true;
  p.objective = [](const std::vector<double>& x) { return -rosenbrock(x); };
  const OptimizeResult m = optimize(p, o);
  EXPECT_NEAR(m.x[0], 0.5, 1e-4);
  EXPECT_NEAR(m.objective, -0.25, 1e-7);
}

TEST(Exploration, BadProblemsAreRefused) {
  OptimizeProblem p;
  p.lower = {0.0, 0.0};
  p.upper = {1.0, 1.0};
  p.start = {0.5, 0.5};
  p.objective = rosenbrock;
  OptimizeOptions o;
  EXPECT_NO_THROW(optimize(p, o));
  OptimizeProblem bad = p;
  bad.start = {2.0, 0.5};
  EXPECT_THROW(optimize(bad, o), InputError);
  bad = p;
  bad.lower = {1.0, 0.0};
  EXPECT_THROW(optimize(bad, o), InputError);
  bad = p;
  bad.constraints = {[](const std::vector<double>& x) { return x[0]; }};
  EXPECT_THROW(optimize(bad, o), InputError);  // BOBYQA takes no constraints
  OptimizeOptions oo = o;
  oo.algorithm = "newton";
  EXPECT_THROW(optimize(p, oo), InputError);
  oo = o;
  oo.initial_step = 0;
  EXPECT_THROW(optimize(p, oo), InputError);
  bad = p;
  bad.objective = [](const std::vector<double>& x) { return x[0] > 0.55 ? std::nan("") : x[0]; };
  EXPECT_THROW(optimize(bad, o), std::runtime_error);
  EXPECT_THROW(saltelli_design(0, 10, 1), InputError);
  const SaltelliDesign d = saltelli_design(2, 8, 1);
  EXPECT_THROW(sobol_indices(d, std::vector<double>(3, 1.0)), InputError);
  EXPECT_THROW(sobol_indices(d, std::vector<double>(static_cast<std::size_t>(d.evaluations()), 1.0)), InputError);  // no variance
}

}  // namespace
}  // namespace photocharge::test
