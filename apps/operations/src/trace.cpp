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
#include "photocharge/products/absorption_map.hpp"
#include "photocharge/products/absorption_tables.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/services/runtime.hpp"
#include "photocharge/products/systematics.hpp"

namespace photocharge::operations {

// Every operation runs under the process services and writes the products of its results.
using namespace photocharge::services;
using namespace photocharge::products;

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


raytrace::TraceOptions rerun_options(const std::string& abs_name, const AbsorptionTable& table, const nlohmann::json& aj, const io::LoadedSensor& sensor,
                                     int threads) {
  const nlohmann::json prov = aj.value("provenance", nlohmann::json::object());
  raytrace::TraceOptions to;
  to.seed = table.seed;
  to.photons_per_source = prov.contains("photons_requested") && prov["photons_requested"].is_number_integer() ? prov["photons_requested"].get<long long>()
                                                                                                              : table.photons_per_source;
  to.target_stderr = prov.value("target_stderr", 0.0);
  if (to.target_stderr > 0 && !prov.contains("photons_requested"))
    throw InputError(abs_name, 0, 0, "traced to a target stderr by an older photocharge: rerun the trace to map it");
  to.max_photons_per_source = prov.value("max_photons", to.max_photons_per_source);
  if (to.photons_per_source <= 0) throw InputError(abs_name, 0, 0, "provenance.photons_per_source: missing or not positive");
  // The rerun is the table's trace: no more photons than a trace may have (its own limit).
  constexpr long long kMaxPhotons = 1000000000000LL;
  if (to.photons_per_source > kMaxPhotons || to.max_photons_per_source > kMaxPhotons)
    throw InputError(abs_name, 0, 0, "claims more than 1e12 photons per source, more than photocharge trace traces: not a table it wrote");
  for (const auto& s : table.sources)
    if (s.photons > kMaxPhotons) throw InputError(abs_name, 0, 0, "source '" + s.name + "' claims more than 1e12 photons: not a table photocharge trace wrote");
  to.threads = threads;
  to.polarization = sensor.polarization;
  to.max_bounces = sensor.max_bounces;
  to.roulette_weight = sensor.roulette_weight;
  to.triangle_tallies = false;
  to.stop = &stop_flag();
  return to;
}

raytrace::TraceResult rerun_trace(const std::string& abs_name, const AbsorptionTable& table, const nlohmann::json& aj, const io::LoadedSensor& sensor,
                                  const std::string& sensor_name, const Pairing& pairing, const raytrace::TraceOptions& to) {
  const nlohmann::json prov = aj.value("provenance", nlohmann::json::object());
  raytrace::TraceResult r = raytrace::trace(sensor.model, pairing, to);
  // The rerun must be the table's trace: the same fractions to the last bit and the same rays.
  // The rays of every source (a trace of some sources is checked source by source below).
  if (to.skip_sources.empty() && prov.contains("rays") && prov["rays"].is_number_integer() && prov["rays"].get<long long>() != r.rays)
    throw InputError(abs_name, 0, 0, "rerunning its trace on " + sensor_name + " does not give its numbers (" + std::to_string(r.rays) +
                                         " rays, the table " + std::to_string(prov["rays"].get<long long>()) +
                                         "): another sensor file, [trace] options or photocharge version?");
  for (std::size_t s = 0; s < r.table.sources.size(); ++s) {
    if (!to.skip_sources.empty() && to.skip_sources[s]) continue;
    const SourceAbsorption* a = table.find_source(r.table.sources[s].name);
    const SourceAbsorption& b = r.table.sources[s];
    // Every fraction of the table, bit for bit: surfaces, bodies, escape and pairs.
    bool same = a && a->surfaces.size() == b.surfaces.size() && a->pairs.size() == b.pairs.size() && a->photons == b.photons && a->escaped == b.escaped;
    // The bodies' totals as the file states them (the reader sums the surfaces instead).
    if (same && aj.contains("sources") && aj["sources"].is_array())
      for (const auto& js : aj["sources"])
        if (js.is_object() && js.value("name", std::string()) == b.name)
          for (const auto& [key, v] : {std::pair<const char*, double>{"test_mass_absorbed", b.test_mass_absorbed}, {"housing_absorbed", b.housing_absorbed}})
            if (js.contains(key) && !(js[key].is_number() && js[key].get<double>() == v)) same = false;
    for (std::size_t k = 0; same && k < a->surfaces.size(); ++k) same = a->surfaces[k].absorbed == b.surfaces[k].absorbed;
    for (std::size_t k = 0; same && k < a->pairs.size(); ++k)
      same = a->pairs[k].tm_absorbed == b.pairs[k].tm_absorbed && a->pairs[k].housing_absorbed == b.pairs[k].housing_absorbed;
    if (!same)
      throw InputError(abs_name, 0, 0, "rerunning its trace on " + sensor_name + " does not give its numbers (source '" + r.table.sources[s].name +
                                           "'): another sensor file, [trace] options or photocharge version?");
  }
  return r;
}

}  // namespace photocharge::operations
