// Google Benchmark programs for the hot paths: emission curve points, the closed-loop simulator
// on the linear and the photoemission plant, ray tracing and the field basis on the default sensor.
// Run: build/release/bin/photocharge_benchmarks [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include "photocharge/control/simulator.hpp"
#include "photocharge/emission/model.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/grs.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/operations/operations.hpp"

using namespace photocharge;

namespace {

struct DefaultSensor {
  SensorModel model;
  Pairing pairing;
  AbsorptionTable table;
  DefaultSensor() {
    model = build_grs(default_grs_config());
    model.materials[0].optical_constants = {"Au-flat", {200.0, 300.0}, {1.33, 1.33}, {1.64, 1.64}};
    pairing = compute_pairs(model);
    raytrace::TraceOptions o;
    o.photons_per_source = 50000;
    table = raytrace::trace(model, pairing, o).table;
  }
  static const DefaultSensor& get() {
    static const DefaultSensor s;
    return s;
  }
};

emission::EmissionConfig paper_emission() {
  emission::EmissionConfig c;
  c.tm_capacitance_F = 34.2e-12;
  c.source_power_W = {{"led_tm", 25e-9}, {"led_eh", 105e-9}};
  return c;
}

void BM_EmissionCurvePoints(benchmark::State& state) {
  const emission::PhotoemissionModel model(DefaultSensor::get().table, paper_emission());
  double v = -5, sum = 0;
  for (auto _ : state) {
    sum += model.rate_e_per_s(0, 25e-9, 1.0, v);
    v = v > 5 ? -5 : v + 1e-5;
  }
  benchmark::DoNotOptimize(sum);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_EmissionCurvePoints);

/// A photoemission model's build on the default sensor (its phase-averaged escape sums most of
/// it), and a photoemission plant's (the model and its two mode tables).
void BM_PhotoemissionModelBuild(benchmark::State& state) {
  const AbsorptionTable& table = DefaultSensor::get().table;
  for (auto _ : state) benchmark::DoNotOptimize(emission::PhotoemissionModel(table, paper_emission()));
}
BENCHMARK(BM_PhotoemissionModelBuild)->Unit(benchmark::kMillisecond);

/// The rate and both slopes at one potential: three member calls (Arg 0) against one pass (Arg 1).
void BM_EmissionRateAndSlopes(benchmark::State& state) {
  const emission::PhotoemissionModel model(DefaultSensor::get().table, paper_emission());
  double v = -5, sum = 0;
  for (auto _ : state) {
    if (state.range(0) == 0) {
      sum += model.rate_e_per_s(0, 1.0, 1.0, v) + model.rate_slope_vtm(0, 1.0, 1.0, v) + model.rate_slope_bias(0, 1.0, 1.0, v);
    } else {
      const auto r = model.rate_and_slopes(0, 1.0, 1.0, v, true);
      sum += r.rate_e_per_s + r.slope_vtm_e_per_s_per_V + r.slope_bias_e_per_s_per_V;
    }
    v = v > 5 ? -5 : v + 1e-5;
  }
  benchmark::DoNotOptimize(sum);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_EmissionRateAndSlopes)->Arg(0)->Arg(1);

control::SimulationConfig paper_config() {
  control::SimulationConfig c;
  c.duration_s = 9000;
  c.step_s = c.control_period_s = 1e-3;
  c.record_period_s = 1;
  c.reference.levels_mV = {-14, -12, -10};
  c.reference.hold_s = 500;
  c.reference.repeat = 6;
  return c;
}

std::vector<control::ControllerConfig> paper_controllers(double A, double B) {
  control::SlidingLaw law;
  law.kp_per_s = 10;
  law.rho_pos_mV_per_s = law.rho_neg_mV_per_s = 2;
  control::ControllerConfig pid{"pid", control::PidParams{1, 0.04}}, smc{"smc", control::SmcParams{law}},
      dosmc{"dosmc", control::DosmcParams{law, control::AssumedModel{A, B}}};
  return {pid, smc, dosmc};
}

control::Environment variation() {
  control::Environment env;
  env.charging_e_per_s = {{20, 200, 3200, 16000, 40000, 80000}, 1500};
  env.uv_power.kind = env.quantum_yield.kind = control::Schedule::Kind::exponential;
  env.uv_power.final_fraction = 0.3;
  env.uv_power.tau_s = 3000;
  env.quantum_yield.final_fraction = 0.5;
  env.quantum_yield.tau_s = 4000;
  return env;
}

void BM_LinearPlant9000sThreeControllers(benchmark::State& state) {
  const control::LinearPlant plant(3.13e-7, 0.2, 34.2e-12, 1.0, variation());
  const auto cfg = paper_config();
  const auto ctrls = paper_controllers(3.13e-7, 0.2);
  for (auto _ : state) benchmark::DoNotOptimize(control::simulate(plant, cfg, ctrls));
}
BENCHMARK(BM_LinearPlant9000sThreeControllers)->Unit(benchmark::kSecond)->Iterations(1);

/// The paper's configuration with its noise (shot 20 e/s/rtHz, charge 1 fC/rtHz, voltage 30 uV/rtHz).
control::SimulationConfig paper_noisy_config() {
  auto cfg = paper_config();
  cfg.shot_noise_e_per_s_rtHz = 20;
  cfg.charge_noise_fC_rtHz = 1;
  cfg.voltage_noise_uV_rtHz = 30;
  return cfg;
}

/// The noisy variation scenario.
void BM_LinearPlantNoisy9000sThreeControllers(benchmark::State& state) {
  const control::LinearPlant plant(3.13e-7, 0.2, 34.2e-12, 1.0, variation());
  auto cfg = paper_noisy_config();
  const auto ctrls = paper_controllers(3.13e-7, 0.2);
  for (auto _ : state) benchmark::DoNotOptimize(control::simulate(plant, cfg, ctrls));
}
BENCHMARK(BM_LinearPlantNoisy9000sThreeControllers)->Unit(benchmark::kSecond)->Iterations(1);

/// A 16-seed ensemble of a plant with these controllers: one seed at a time (Arg 0) against
/// four seeds a pass in SIMD lanes (Arg 1), one thread; the per-seed results are the same bit for
/// bit.
void ensemble16(benchmark::State& state, const control::Plant& plant, control::SimulationConfig cfg,
                const std::vector<control::ControllerConfig>& ctrls) {
  std::vector<uint64_t> seeds(16);
  for (std::size_t i = 0; i < seeds.size(); ++i) seeds[i] = 1 + i;
  for (auto _ : state) {
    if (state.range(0) == 0) {
      for (uint64_t s : seeds) {
        cfg.seed = s;
        benchmark::DoNotOptimize(control::simulate(plant, cfg, ctrls));
      }
    } else {
      benchmark::DoNotOptimize(control::simulate_lanes(plant, cfg, ctrls, seeds));
    }
  }
  state.SetLabel(state.range(0) == 0 ? "one seed at a time" : std::string("lanes, ") + control::lanes_instruction_set());
}

/// The noisy variation scenario's 16-seed ensemble on the linear plant.
void BM_LinearPlantNoisyEnsemble16(benchmark::State& state) {
  const control::LinearPlant plant(3.13e-7, 0.2, 34.2e-12, 1.0, variation());
  ensemble16(state, plant, paper_noisy_config(), paper_controllers(3.13e-7, 0.2));
}
BENCHMARK(BM_LinearPlantNoisyEnsemble16)->Arg(0)->Arg(1)->Unit(benchmark::kSecond)->Iterations(1);

/// Gaussian white noise, 2^20 samples a call (Philox4x32-10 and the ziggurat).
void BM_WhiteNoiseFill(benchmark::State& state) {
  const control::WhiteNoise w(1.0, 1e-3, 7, 1);
  std::vector<double> out(1 << 20);
  uint64_t k0 = 0;
  for (auto _ : state) {
    w.fill(k0, out.size(), out.data());
    k0 += out.size();
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(out.size()));
}
BENCHMARK(BM_WhiteNoiseFill);

/// Four generators (four seeds) at once, 2^18 samples each a call: scalar (Arg 0) or AVX2 (Arg 1).
void BM_WhiteNoiseFillFour(benchmark::State& state) {
  const bool avx2 = state.range(0) == 1;
  if (avx2 && !__builtin_cpu_supports("avx2")) {
    state.SkipWithError("no AVX2 on this CPU");
    return;
  }
  const control::WhiteNoise w0(1.0, 1e-3, 7, 1), w1(1.0, 1e-3, 8, 1), w2(1.0, 1e-3, 9, 1), w3(1.0, 1e-3, 10, 1);
  const control::WhiteNoise* const four[4] = {&w0, &w1, &w2, &w3};
  const std::size_t n = 1 << 18;
  std::vector<double> out(4 * n);
  uint64_t k0 = 0;
  for (auto _ : state) {
    control::WhiteNoise::fill_four(four, k0, n, out.data(), 4, avx2);
    k0 += n;
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * static_cast<int64_t>(out.size()));
}
BENCHMARK(BM_WhiteNoiseFillFour)->Arg(0)->Arg(1);

/// The default sensor's photoemission plant: the paper's emission, +-1 V bias, 250 nW LEDs, the
/// paper's parameter variation.
control::PhotoemissionPlant default_sensor_plant() {
  auto model = std::make_shared<const emission::PhotoemissionModel>(DefaultSensor::get().table, paper_emission());
  return control::PhotoemissionPlant(model, 1.0, 250e-9, variation());
}

void BM_PhotoemissionPlant9000sThreeControllers(benchmark::State& state) {
  const control::PhotoemissionPlant plant = default_sensor_plant();
  const auto cfg = paper_config();
  const auto ctrls = paper_controllers(0.0, 1.0);
  for (auto _ : state) benchmark::DoNotOptimize(control::simulate(plant, cfg, ctrls));
}
BENCHMARK(BM_PhotoemissionPlant9000sThreeControllers)->Unit(benchmark::kSecond)->Iterations(1);

/// The same with the paper's noise, one realisation and a 16-seed ensemble (one seed at a time,
/// Arg 0, against four seeds a pass in SIMD lanes, Arg 1).
void BM_PhotoemissionPlantNoisy9000sThreeControllers(benchmark::State& state) {
  const control::PhotoemissionPlant plant = default_sensor_plant();
  const auto cfg = paper_noisy_config();
  const auto ctrls = paper_controllers(0.0, 1.0);
  for (auto _ : state) benchmark::DoNotOptimize(control::simulate(plant, cfg, ctrls));
}
BENCHMARK(BM_PhotoemissionPlantNoisy9000sThreeControllers)->Unit(benchmark::kSecond)->Iterations(1);
void BM_PhotoemissionPlantNoisyEnsemble16(benchmark::State& state) {
  const control::PhotoemissionPlant plant = default_sensor_plant();
  ensemble16(state, plant, paper_noisy_config(), paper_controllers(0.0, 1.0));
}
BENCHMARK(BM_PhotoemissionPlantNoisyEnsemble16)->Arg(0)->Arg(1)->Unit(benchmark::kSecond)->Iterations(1);

void BM_PhotoemissionPlantBuild(benchmark::State& state) {
  DefaultSensor::get();  // the trace outside the timing
  for (auto _ : state) benchmark::DoNotOptimize(default_sensor_plant());
}
BENCHMARK(BM_PhotoemissionPlantBuild)->Unit(benchmark::kMillisecond);

void BM_PhotoemissionPlantOneController(benchmark::State& state) {
  const control::PhotoemissionPlant plant = default_sensor_plant();
  const auto cfg = paper_config();
  const auto ctrls = paper_controllers(0.0, 1.0);
  const std::vector<control::ControllerConfig> one{ctrls[static_cast<std::size_t>(state.range(0))]};
  for (auto _ : state) benchmark::DoNotOptimize(control::simulate(plant, cfg, one));
}
BENCHMARK(BM_PhotoemissionPlantOneController)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kSecond)->Iterations(1);

void BM_TraceDefaultSensor(benchmark::State& state) {
  const auto& s = DefaultSensor::get();
  raytrace::TraceOptions o;
  o.photons_per_source = 500000;  // long enough that the scene build and the last wave's tail are small
  o.threads = static_cast<int>(state.range(0));
  o.triangle_tallies = false;     // as `photocharge trace` without --map
  long long photons = 0;
  for (auto _ : state) {
    const auto r = raytrace::trace(s.model, s.pairing, o);
    photons += 2 * o.photons_per_source;
  }
  state.SetItemsProcessed(photons);
}
BENCHMARK(BM_TraceDefaultSensor)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

// The default sensor's whole field basis as `photocharge field` computes its result: the gap meshed
// by TetGen at half the smallest gap (rims at a quarter of that), P2, every conductor solved
// (without the second, coarse resolution of the estimate).
void BM_FieldBasisDefaultSensor(benchmark::State& state) {
  const auto& s = DefaultSensor::get();
  const double gap = tm_housing_fit(s.model).clearance_m;
  const auto boundary = electrostatics::gap_boundary(s.model, gap);
  for (auto _ : state) {
    const auto mesh = operations::mesh_gap(boundary, gap / 2, gap / 8);
    const auto r = electrostatics::solve_field_basis(s.model, mesh, 2, static_cast<int>(state.range(0)));
    state.counters["nodes"] = static_cast<double>(r.space.nodes_m.size());
    state.counters["tetrahedra"] = static_cast<double>(r.space.cells.size());
    state.counters["assembly_s"] = r.timings.assembly_s;
    state.counters["factorisation_s"] = r.timings.factorisation_s;
    state.counters["solves_s"] = r.timings.solves_s;
  }
}
BENCHMARK(BM_FieldBasisDefaultSensor)->Arg(2)->Unit(benchmark::kSecond)->Iterations(1)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
