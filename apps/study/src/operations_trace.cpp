// The trace as `photocharge trace`, the study and Python run it: the options of a request on a
// loaded sensor, the MPI share of its chunks, and ABSORPTION.json.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>
#include <thread>
#include <unistd.h>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/checkpoint_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "photocharge/study/absorption_map.hpp"
#include "photocharge/study/absorption_tables.hpp"
#include "photocharge/study/mpi.hpp"
#include "photocharge/study/operations.hpp"
#include "photocharge/study/runtime.hpp"
#include "photocharge/study/systematics.hpp"

namespace photocharge::study {

raytrace::ChunkSplit chunk_split_over_ranks(int threads) {
  const int local = threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  raytrace::ChunkSplit split;
  split.part = mpi::rank();
  split.parts = mpi::size();
  split.wave_chunks = static_cast<std::size_t>(mpi::max(local)) * 32;  // one process's wave at the largest thread count
  split.sum = [](std::vector<double>& v) { mpi::sum(v); };
  split.sum_int = [](std::vector<int64_t>& v) { mpi::sum(v); };
  split.gather_all = [](const std::vector<double>& v) { return mpi::gather_all(v); };
  return split;
}

void check_trace_request(long long photons, double target_stderr, long long max_photons) {
  if (photons <= 0) throw InputError("--photons must be positive");
  if (photons > 1000000000000LL) throw InputError("--photons must be at most 1e12 per source");
  if (target_stderr < 0 || !std::isfinite(target_stderr)) throw InputError("--target-stderr must be >= 0");
  if (max_photons <= 0 || max_photons > 1000000000000LL) throw InputError("--max-photons must be in 1..1e12");
}

raytrace::TraceOptions trace_options(const io::LoadedSensor& sensor, const TraceRequest& rq) {
  check_trace_request(rq.photons, rq.target_stderr, rq.max_photons);
  raytrace::TraceOptions o;
  o.photons_per_source = rq.photons;
  o.seed = rq.seed;
  o.threads = cap_threads(rq.threads, "--threads");
  o.polarization = sensor.polarization;
  o.max_bounces = sensor.max_bounces;
  o.roulette_weight = sensor.roulette_weight;
  o.target_stderr = rq.target_stderr;
  o.max_photons_per_source = rq.max_photons;
  o.triangle_tallies = rq.triangle_tallies;
  try {
    raytrace::validate_for_trace(sensor.model, o);
  } catch (const InputError& e) {
    throw InputError(sensor.path, 0, 0, e.what());
  }
  if (sensor.model.sources.empty()) throw InputError(sensor.path, 0, 0, "the sensor declares no [[sources]] to trace");
  return o;
}

nlohmann::json absorption_output_json(raytrace::TraceResult& r, const raytrace::TraceOptions& o, const std::string& sensor_path,
                                      const std::string& mesh_sha256, double wall_s, long long photons_requested, long long max_photons) {
  auto& t = r.table;
  t.version = photocharge::version;
  t.sensor = sensor_path;
  t.mesh_sha256 = mesh_sha256;
  t.wall_time_s = wall_s;
  long long photons = 0;
  for (const auto& s : t.sources) photons += s.photons;
  const nlohmann::json extra = {{"rays", r.rays},
                                {"rays_per_s", r.rays / std::max(1e-9, r.trace_time_s)},
                                {"photons_per_s", photons / std::max(1e-9, r.trace_time_s)},
                                {"polarization", o.polarization},
                                {"max_bounces", o.max_bounces},
                                {"roulette_weight", o.roulette_weight},
                                {"target_stderr", o.target_stderr},
                                {"photons_requested", photons_requested},
                                {"max_photons", max_photons}};
  return io::absorption_json(t, extra);
}

}  // namespace photocharge::study
