// Monte Carlo UV photon transport (see tracer.hpp): the driver. Sources one after another, each
// in waves of chunks on the task arena (transport.hpp), the chunks reduced in order
// (tallies.hpp), until its photons are traced or its surfaces converged; checkpoints, resumes
// and the split of the chunks over processes.
#include "photocharge/raytrace/tracer.hpp"

#include <tbb/blocked_range.h>
#include <tbb/partitioner.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <future>
#include <stdexcept>
#include <thread>

#include "photocharge/common/error.hpp"
#include "tallies.hpp"
#include "transport.hpp"

namespace photocharge::raytrace {

using namespace detail;

void validate_for_trace(const SensorModel& m, const TraceOptions& o) {
  if (o.photons_per_source <= 0) throw InputError("photons_per_source must be positive");
  if (o.threads < 0) throw InputError("threads must be >= 0");
  if (m.triangles.empty()) throw InputError("the sensor has no triangles");
  for (const auto& s : m.sources) {
    if (!(s.direction.norm() > 0.5)) throw InputError("source '" + s.name + "' has a zero-length direction");
    if (s.fwhm_nm < 0) throw InputError("source '" + s.name + "' has a negative FWHM");
    for (const auto& mat : m.materials) {
      if (mat.reflection != Reflection::fresnel) continue;
      const auto& w = mat.optical_constants.wavelength_nm;
      const double lo = s.center_nm - 3 * s.fwhm_nm, hi = s.center_nm + 3 * s.fwhm_nm;
      if (w.empty() || lo < w.front() || hi > w.back())
        throw InputError("optical constants '" + mat.optical_constants.name + "' of material '" + mat.name +
                         "' do not cover source '" + s.name + "' (" + std::to_string(lo) + " to " + std::to_string(hi) + " nm)");
    }
  }
}

namespace {
/// Traces photons [first, last) of one source in chunks of `chunk`, chunk c into tallies[c], on
/// the arena's threads; false when stopped.
/// What a wave tells its progress reporter: the photons done so far, and how far the workers
/// may go before the reporter has said so (they wait there), so that no report is skipped.
struct WaveProgress {
  std::atomic<long long> traced{0};
  std::atomic<long long> allowed{0};
  std::atomic<bool> abort{false};
  void add(long long n) {
    while (traced.load(std::memory_order_relaxed) >= allowed.load(std::memory_order_acquire) && !abort.load(std::memory_order_relaxed))
      std::this_thread::yield();
    traced.fetch_add(n, std::memory_order_relaxed);
  }
};

/// The photons of chunks [first, last) on the arena's threads, each chunk into its own tally.
/// `progress` (optional) counts the photons done as they go and can stop the wave.
bool run_wave(tbb::task_arena& arena, const Transport& transport, std::vector<Tally>& tallies, int source, long long first,
              long long last, long long chunk, const TraceOptions& o, std::size_t ns, std::size_t np, std::size_t nb, int64_t* triangles,
              std::size_t nt, WaveProgress* progress = nullptr) {
  const std::atomic<bool>* abort = progress ? &progress->abort : nullptr;
  const std::size_t nchunks = static_cast<std::size_t>((last - first + chunk - 1) / chunk);
  std::atomic<bool> stopped{false};
  arena.execute([&] {
    // One chunk per task (simple partitioner, grain 1): idle threads steal single chunks, so
    // the wave ends with at most one chunk of imbalance.
    tbb::parallel_for(
        tbb::blocked_range<std::size_t>(0, nchunks, 1),
        [&](const tbb::blocked_range<std::size_t>& range) {
          for (std::size_t c = range.begin(); c < range.end(); ++c) {
            if ((o.stop && o.stop->load()) || (abort && abort->load())) {
              stopped = true;
              return;
            }
            Tally& t = tallies[c];
            if (o.split && static_cast<int>(c % static_cast<std::size_t>(o.split->parts)) != o.split->part) {
              t.init(ns, np, nb, nullptr);  // another process's chunk: filled in by the exchange
              continue;
            }
            const int worker = tbb::this_task_arena::current_thread_index();
            if (triangles && (worker < 0 || worker >= arena.max_concurrency()))
              throw std::logic_error("tracer: a worker outside the arena's slots");  // each slot owns one array
            t.init(ns, np, nb, triangles ? triangles + static_cast<std::size_t>(worker) * nt : nullptr, o.record_absorptions);
            const long long begin = first + static_cast<long long>(c) * chunk, end = std::min(begin + chunk, last);
            long long counted = begin;
            for (long long ph = begin; ph < end; ++ph) {
              if ((ph & 63) == 0) {
                if ((o.stop && o.stop->load(std::memory_order_relaxed)) || (abort && abort->load(std::memory_order_relaxed))) {
                  stopped = true;
                  return;
                }
                if (progress && ph - counted >= 1024) {
                  progress->add(ph - counted);
                  counted = ph;
                }
              }
              if (o.record_rays) transport.run_photon<true>(source, ph, t);
              else transport.run_photon<false>(source, ph, t);
            }
            if (progress) progress->add(end - counted);
          }
        },
        tbb::simple_partitioner());
  });
  return !stopped && !(o.stop && o.stop->load());
}

/// run_wave with progress: the wave runs on a helper thread while this thread reports the
/// fraction done (`done` photons before the wave, of `planned`) every 1 %; the workers wait
/// where they would run more than 1.5 % past the last report, so the reports are at most 2 %
/// apart however few the chunks and however busy the machine. A progress callback that throws
/// stops the wave and its exception propagates. The tallies do not depend on any of it.
template <class Wave>
bool run_wave_reporting(const TraceOptions& o, double done, double planned, int threads, Wave&& wave) {
  if (!o.progress) return wave(nullptr);
  WaveProgress p;
  const long long report_every = std::max<long long>(1, static_cast<long long>(0.01 * planned));
  const long long lead = std::max<long long>(1024, static_cast<long long>(0.015 * planned) - 1024LL * std::max(1, threads));
  p.allowed = lead;
  auto fut = std::async(std::launch::async, [&] { return wave(&p); });
  long long reported = 0;
  std::exception_ptr failed;
  while (fut.wait_for(std::chrono::milliseconds(1)) != std::future_status::ready) {
    const long long now = p.traced.load(std::memory_order_relaxed);
    if (now - reported < report_every && now < p.allowed.load()) continue;
    try {
      o.progress(std::min(1.0, (done + static_cast<double>(now)) / planned));
    } catch (...) {
      failed = std::current_exception();
      p.abort = true;
      break;
    }
    reported = now;
    p.allowed.store(now + lead, std::memory_order_release);
  }
  fut.wait();
  if (failed) std::rethrow_exception(failed);
  return fut.get();
}
}  // namespace

TraceResult trace(const SensorModel& m, const Pairing& pairing, const TraceOptions& o) {
  validate_for_trace(m, o);
  if (o.hit_cells && (o.resume || o.checkpoint)) throw InputError("hit_cells cannot be combined with a checkpoint or a resume");
  if (o.record_absorptions && (o.resume || o.checkpoint || o.split))
    throw InputError("recording absorptions cannot be combined with a checkpoint, a resume or several processes");
  if (!o.skip_sources.empty() && (o.resume || o.checkpoint || o.split || o.skip_sources.size() != m.sources.size()))
    throw std::invalid_argument("trace: skip_sources needs one flag per source and no checkpoint, resume or ChunkSplit");
  if (o.resume) validate_checkpoint(m, pairing, o, *o.resume);
  const int threads = o.threads > 0 ? o.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  tbb::task_arena arena(threads);
  const std::vector<double> bins = wavelength_bins(m.sources, o.bin_width_nm);
  const std::size_t ns = m.surfaces.size(), np = pairing.pairs.size(), nb = bins.size(), nt = m.triangles.size();
  const long long chunk = chunk_size(o);

  std::unique_ptr<Transport> transport;
  arena.execute([&] { transport = std::make_unique<Transport>(m, pairing, o, bins); });

  TraceResult result;
  AbsorptionTable& table = result.table;
  table.wavelength_bins_nm = bins;
  const auto areas = m.surface_areas_m2();
  for (std::size_t s = 0; s < ns; ++s) table.surfaces.push_back({m.surfaces[s].name, m.surfaces[s].body, m.surfaces[s].electrode, areas[s]});
  table.pairs = pairing.pairs;
  table.seed = o.seed;
  table.threads = threads;

  const auto t0 = std::chrono::steady_clock::now();
  if (o.split && (o.record_rays || o.checkpoint || o.resume || (o.hit_cells && !o.split->gather_all) || o.split->parts < 1 || o.split->part < 0 || o.split->part >= o.split->parts ||
                  o.split->wave_chunks == 0 || !o.split->sum || !o.split->sum_int))
    throw std::invalid_argument("trace: a ChunkSplit needs 0 <= part < parts, wave_chunks > 0 and both sums, gather_all with hit_cells, and no record_rays, checkpoint or resume");
  const std::size_t wave = o.split ? o.split->wave_chunks : static_cast<std::size_t>(threads) * 32;
  const double planned = static_cast<double>(o.photons_per_source) * static_cast<double>(m.sources.size());
  double done_total = 0;
  long long max_photons = 0;
  auto last_checkpoint = std::chrono::steady_clock::now();
  std::size_t first_source = 0;
  if (o.resume) {
    const TraceCheckpoint& r = *o.resume;  // checked by validate_checkpoint above
    for (std::size_t k = 0; k < r.finished.size(); ++k) {
      table.sources.push_back(r.finished[k]);
      if (o.triangle_tallies) {
        if (k >= r.finished_triangles.size()) throw InputError("the checkpoint has no per-triangle tallies");
        result.triangle_absorbed.push_back(r.finished_triangles[k]);
      }
      max_photons = std::max(max_photons, r.finished[k].photons);
      done_total += static_cast<double>(r.finished[k].photons);
    }
    result.rays = r.finished_rays;
    first_source = static_cast<std::size_t>(r.source);
  }
  for (std::size_t si = first_source; si < m.sources.size(); ++si) {
    if (!o.skip_sources.empty() && o.skip_sources[si]) {
      SourceAbsorption skipped;
      skipped.name = m.sources[si].name;
      skipped.center_nm = m.sources[si].center_nm;
      table.sources.push_back(skipped);
      if (o.triangle_tallies) result.triangle_absorbed.emplace_back(nt, 0.0);
      if (o.hit_cells) {
        result.cell_absorbed.emplace_back();
        result.cell_stderr.emplace_back();
      }
      if (o.record_absorptions) {
        result.absorptions.emplace_back();
        result.surface_bin_absorbed.emplace_back(ns * nb, 0.0);
      }
      continue;
    }
    // The running state of this source is itself the checkpoint: a resume starts from it and a
    // save hands it out as it is.
    TraceCheckpoint st;
    if (o.resume && si == first_source) {
      st = *o.resume;
      st.finished.clear();
      st.finished_triangles.clear();
      done_total += static_cast<double>(st.done);
    } else {
      st = fresh_state(ns, np, nb, nt);
    }
    st.source = static_cast<int>(si);
    auto save = [&](bool force) {
      if (!o.checkpoint) return;
      const auto now = std::chrono::steady_clock::now();
      if (!force && std::chrono::duration<double>(now - last_checkpoint).count() < o.checkpoint_interval_s) return;
      last_checkpoint = now;
      st.finished = table.sources;
      st.finished_triangles = result.triangle_absorbed;
      st.finished_rays = result.rays;
      o.checkpoint(st);
    };
    const long long cap = o.target_stderr > 0 ? std::max(o.max_photons_per_source, o.photons_per_source) : o.photons_per_source;
    std::vector<Tally> tallies(wave);
    CellState cells(o.hit_cells ? o.hit_cells->cell_count() : 0);
    TriangleSums tri_sums(o.triangle_tallies, static_cast<std::size_t>(arena.max_concurrency()), st.triangle);
    auto sync_triangles = [&] { tri_sums.sync(o.split, st.triangle); };
    int64_t* triangles = tri_sums.data();
    BatchSums batch(st);
    std::vector<AbsorptionEvent> events;
    std::vector<double> surface_bin(o.record_absorptions ? ns * nb : 0, 0.0);
    while (!batch.converged(st, o) && st.done < cap) {
      const long long goal = st.done < o.photons_per_source ? o.photons_per_source : cap;
      const long long last = std::min(goal, st.done + static_cast<long long>(wave) * chunk);
      const bool completed = run_wave_reporting(o, done_total, planned, threads, [&](WaveProgress* p) {
        return run_wave(arena, *transport, tallies, static_cast<int>(si), st.done, last, chunk, o, ns, np, nb, triangles, nt, p);
      });
      if (!completed) throw Interrupted();
      if (o.split) exchange_wave(*o.split, tallies, static_cast<std::size_t>((last - st.done + chunk - 1) / chunk), ns, np * nb, o.hit_cells != nullptr);
      if (o.record_absorptions && st.done > 0) {
        // Room for the rest at the rate so far (one allocation, not a doubling's copies).
        const double per_photon = static_cast<double>(events.size()) / static_cast<double>(st.done);
        const double want = std::min(1.1 * per_photon * static_cast<double>(goal) + 1024.0, static_cast<double>(o.record_absorptions_limit));
        if (static_cast<double>(events.capacity()) < want) events.reserve(static_cast<std::size_t>(want));
      }
      // Reduce in chunk order.
      for (long long first = st.done, c = 0; first < last; first += chunk, ++c) {
        const Tally& t = tallies[static_cast<std::size_t>(c)];
        reduce_chunk(t, std::min(first + chunk, last) - first, st);
        batch.add(st);
        if (o.hit_cells) cells.add(t, std::min(first + chunk, last) - first);
        if (o.record_absorptions) {
          if (static_cast<long long>(events.size() + t.events.size()) > o.record_absorptions_limit)
            throw InputError("more than " + std::to_string(o.record_absorptions_limit) + " absorptions of source '" + m.sources[si].name +
                             "' to record: trace fewer photons");
          events.insert(events.end(), t.events.begin(), t.events.end());
          for (std::size_t k = 0; k < surface_bin.size(); ++k) surface_bin[k] += t.surface_bin[k];  // chunk order: any thread count
        }
        if (o.record_rays && static_cast<long long>(result.recorded_rays.size()) < 6 * o.record_rays_limit)
          result.recorded_rays.insert(result.recorded_rays.end(), t.rays_recorded.begin(), t.rays_recorded.end());
      }
      done_total += static_cast<double>(last - st.done);
      st.done = last;
      if (o.progress) o.progress(std::min(1.0, done_total / planned));
      if (o.checkpoint) sync_triangles();
      save(false);
    }
    sync_triangles();
    if (o.triangle_tallies) {
      std::vector<double> tri(nt);
      for (std::size_t k = 0; k < nt; ++k) tri[k] = st.triangle[k] / static_cast<double>(st.done);
      result.triangle_absorbed.push_back(std::move(tri));
    }
    if (o.hit_cells) {
      result.cell_absorbed.emplace_back();
      result.cell_stderr.emplace_back();
      cells.finish(static_cast<double>(st.done), result.cell_absorbed.back(), result.cell_stderr.back());
    }
    if (o.record_absorptions) {
      const long long recorded = o.record_absorptions_photons > 0 ? std::min(st.done, o.record_absorptions_photons) : st.done;
      for (auto& e : events) e.power /= static_cast<double>(recorded);
      result.absorptions.push_back(std::move(events));
      for (auto& x : surface_bin) x /= static_cast<double>(st.done);
      result.surface_bin_absorbed.push_back(std::move(surface_bin));
      result.absorptions_photons = o.record_absorptions_photons;
    }
    result.rays += st.rays;
    table.sources.push_back(source_absorption(m, pairing, m.sources[si], st, nb));
    max_photons = std::max(max_photons, st.done);
  }
  table.photons_per_source = max_photons;
  result.trace_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

double raw_traversal_rays_per_s(const SensorModel& m, const std::vector<float>& rays, int threads, int repeats) {
  const std::size_t n = rays.size() / 6;
  if (n == 0) return 0;
  tbb::task_arena arena(std::max(1, threads));
  std::unique_ptr<EmbreeScene> scene;
  arena.execute([&] { scene = std::make_unique<EmbreeScene>(m.vertices_m, m.triangles); });
  double best = 0;
  for (int r = 0; r < repeats; ++r) {
    std::atomic<long long> hits{0};
    const auto t0 = std::chrono::steady_clock::now();
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& range) {
        long long h = 0;
        for (std::size_t i = range.begin(); i < range.end(); ++i) {
          const float* q = &rays[6 * i];
          EmbreeScene::Hit hit;
          h += scene->intersect(Eigen::Vector3d(q[0], q[1], q[2]), Eigen::Vector3d(q[3], q[4], q[5]), hit);
        }
        hits += h;
      });
    });
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = std::max(best, static_cast<double>(n) / dt);
  }
  return best;
}

}  // namespace photocharge::raytrace
