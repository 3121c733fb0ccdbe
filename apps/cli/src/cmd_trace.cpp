// photocharge trace SENSOR.toml [--photons N] [--seed S] [--threads T] --out ABSORPTION.json [--map MAP.ply]
// photocharge bench trace SENSOR.toml [--photons N] [--threads T]
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>
#include <thread>

#include "cli.hpp"
#include "photocharge/services/mpi.hpp"
#include "photocharge/io/absorption_io.hpp"
#include "photocharge/products/absorption_map.hpp"
#include "photocharge/products/absorption_tables.hpp"
#include "photocharge/io/checkpoint_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/products/systematics.hpp"
#include "photocharge/io/version.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::cli {

namespace {

struct TraceCli {
  std::string sensor, out, map, checkpoint, resume, systematics;
  long long photons = 1000000;
  unsigned long long seed = 1;
  int threads = 0;
  bool quiet = false;
  double target_stderr = 0;
  long long max_photons = 100000000;
  double checkpoint_interval_s = 10.0;
};

struct Prepared {
  std::optional<io::SystematicsSpec> systematics;
  io::LoadedSensor sensor;
  Pairing pairing;
  raytrace::TraceOptions options;
};

Prepared prepare(const TraceCli& c) {
  check_trace_request(c.photons, c.target_stderr, c.max_photons);
  if (!(c.checkpoint_interval_s >= 0) || !std::isfinite(c.checkpoint_interval_s)) throw InputError("--checkpoint-interval must be >= 0");
  const std::string csv = c.out.empty() ? "" : products::sibling_path(c.out, ".csv"), md = c.out.empty() ? "" : products::sibling_path(c.out, ".md");
  const std::string syst_csv = c.out.empty() || c.systematics.empty() ? "" : products::sibling_path(c.out, ".systematics.csv");
  if (!syst_csv.empty()) io::check_output_target(syst_csv);
  if (!csv.empty() && std::filesystem::path(csv).filename().string().size() > 255)
    throw InputError("--out: the name is too long for the tables written beside it (" + std::filesystem::path(csv).filename().string() + ")");
  for (const std::string* out : {&c.out, &c.map, &c.checkpoint, &csv, &md})
    if (!out->empty()) io::check_output_file(*out);  // its folder must be there: found now, not after the trace
  // Two outputs naming one file would overwrite each other.
  const std::vector<std::pair<const char*, const std::string*>> outs = {
      {"--out", &c.out}, {"--map", &c.map}, {"--checkpoint", &c.checkpoint}, {"the table beside --out", &csv}, {"the table beside --out", &md}};
  for (std::size_t i = 0; i < outs.size(); ++i)
    for (std::size_t k = i + 1; k < outs.size(); ++k)
      if (!outs[i].second->empty() && !outs[k].second->empty() && io::path_within(*outs[i].second, *outs[k].second))
        throw InputError(std::string(outs[i].first) + " and " + outs[k].first + " name the same file");
  if (!c.resume.empty() && !c.out.empty() && io::path_within(c.out, c.resume)) throw InputError("--out and --resume name the same file");
  Prepared p;
  if (!c.systematics.empty()) {
    p.systematics = io::read_systematics_file(c.systematics);
    if (p.systematics->port_position_mm >= 0)
      throw InputError(c.systematics, 0, 0, "port_position_mm moves the generator's ports: use it in a STUDY.toml [systematics] with geometry.config");
  }
  p.sensor = io::read_sensor(c.sensor);
  for (const auto& w : p.sensor.warnings) warn(w);
  // Again, now that the sensor's files are recorded as inputs: none of them may be overwritten.
  for (const std::string* out : {&c.out, &c.map, &c.checkpoint, &csv, &md})
    if (!out->empty()) io::check_output_target(*out);
  p.pairing = checked_geometry(p.sensor).pairing;
  TraceRequest rq;
  rq.photons = c.photons;
  rq.seed = c.seed;
  rq.threads = c.threads;
  rq.target_stderr = c.target_stderr;
  rq.max_photons = c.max_photons;
  rq.triangle_tallies = !c.map.empty();  // only a map needs the per-triangle power
  p.options = trace_options(p.sensor, rq);
  p.options.stop = &stop_flag();
  return p;
}

void add_common(CLI::App* cmd, TraceCli& c) {
  cmd->add_option("SENSOR", c.sensor, "SENSOR.toml")->required();
  cmd->add_option("--photons", c.photons, "photons per source (default 1e6)");
  cmd->add_option("--threads", c.threads, "worker threads (default: all cores)");
}

}  // namespace

void add_trace(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("trace", "Monte Carlo UV ray trace: per-surface and per-pair absorbed fractions (ABSORPTION.json)");
  auto c = std::make_shared<TraceCli>();
  add_common(cmd, *c);
  cmd->add_option("--seed", c->seed, "random seed (default 1)")->check(seed_validator());
  cmd->add_option("--out", c->out, "ABSORPTION.json (ABSORPTION.csv and ABSORPTION.md, the review tables, are written beside it)")->required();
  cmd->add_option("--map", c->map, "write an absorption map (PLY with face densities, per-face colours and surface names)");
  cmd->add_option("--target-stderr", c->target_stderr, "trace on until every surface absorbing > 1 % has a standard error below this");
  cmd->add_option("--max-photons", c->max_photons, "photon cap per source for --target-stderr (default 1e8)");
  cmd->add_flag("--quiet", c->quiet, "no progress bar and no split table");
  cmd->add_option("--checkpoint", c->checkpoint, "save the reduced tallies to this file periodically (every 10 s)");
  cmd->add_option("--checkpoint-interval", c->checkpoint_interval_s, "seconds between checkpoints (default 10; 0 = after every wave)");
  cmd->add_option("--systematics", c->systematics, "SYSTEMATICS.toml: rerun the trace with its [systematics] perturbations and report each fraction's shift");
  cmd->add_option("--resume", c->resume, "continue a trace from a checkpoint: bit-identical to an uninterrupted run");
  cmd->callback([c, &run] {
    run = [c]() -> int {
      const bool distributed = mpi::size() > 1, root = mpi::rank() == 0;
      if (distributed && (!c->checkpoint.empty() || !c->resume.empty() || !c->systematics.empty()))
        throw InputError("--checkpoint, --resume and --systematics run as one process, not on several MPI ranks");
      Prepared p = prepare(*c);
      // Several ranks trace one table: chunk c of a wave on rank c % ranks, the wave's tallies
      // summed over the ranks (each slot from one rank: exact) and reduced in chunk order on
      // every rank, so the table is bit-identical to one process with the same --threads.
      raytrace::ChunkSplit split;
      if (distributed) {
        split = chunk_split_over_ranks(p.options.threads);
        p.options.split = &split;
      }
      const bool bar = !c->quiet && ::isatty(2) && root;
      if (bar)
        p.options.progress = [](double f) {
          const int n = static_cast<int>(f * 40);
          std::fprintf(stderr, "\rtrace [%-40s] %3d%%", std::string(static_cast<std::size_t>(n), '#').c_str(), static_cast<int>(f * 100));
          std::fflush(stderr);
        };
      const nlohmann::json fp = io::checkpoint_fingerprint(p.sensor.mesh_sha256, p.options, p.sensor.model.sources.size());
      raytrace::TraceCheckpoint resumed;
      if (!c->resume.empty()) {
        resumed = io::read_checkpoint(c->resume, fp);
        // Resuming and checkpointing into the same file is the natural use: it is rewritten
        // atomically with a later state.
        if (!c->checkpoint.empty() && io::path_within(c->checkpoint, c->resume)) io::forget_input(c->resume);
        try {
          raytrace::validate_checkpoint(p.sensor.model, p.pairing, p.options, resumed);
        } catch (const InputError& e) {
          throw InputError(c->resume, 0, 0, std::string("checkpoint does not fit this trace: ") + e.what());
        }
        p.options.resume = &resumed;
      }
      p.options.checkpoint_interval_s = c->checkpoint_interval_s;
      if (!c->checkpoint.empty())
        p.options.checkpoint = [&](const raytrace::TraceCheckpoint& cp) { io::write_atomic(c->checkpoint, io::checkpoint_json(cp, fp)); };
      const auto t0 = std::chrono::steady_clock::now();
      raytrace::TraceResult r = raytrace::trace(p.sensor.model, p.pairing, p.options);
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (bar) std::fprintf(stderr, "\n");
      nlohmann::json aj = absorption_output_json(r, p.options, c->sensor, p.sensor.mesh_sha256, wall, c->photons, c->max_photons);
      auto& t = r.table;
      long long photons = 0;
      for (const auto& s : t.sources) photons += s.photons;
      if (root)
        for (const auto& w : io::absorption_warnings(t)) warn(w);
      if (p.systematics) {
        // The perturbed traces: the nominal's seed and options (correlated sampling), its photons
        // unless [systematics] photons says otherwise (then a nominal at those photons too).
        raytrace::TraceOptions so = p.options;
        so.checkpoint = nullptr;
        so.resume = nullptr;
        so.progress = nullptr;
        so.triangle_tallies = false;
        AbsorptionTable nominal = t;
        if (p.systematics->photons > 0 && p.systematics->photons != so.photons_per_source) {
          so.photons_per_source = p.systematics->photons;
          nominal = raytrace::trace(p.sensor.model, p.pairing, so).table;
        }
        if (!c->quiet) std::fprintf(stderr, "photocharge: systematics: %zu perturbed traces\n", products::perturbations(p.sensor.model, *p.systematics).size());
        aj["systematics"] = products::run_systematics(p.sensor.model, p.pairing, so, nominal, *p.systematics);
        aj["systematics"]["file"] = c->systematics;
      }
      io::require_finite(aj, c->sensor);
      if (!root) return 0;  // rank 0 alone writes and reports
      // The review tables come from the table as written (the same numbers `photocharge table` reads back).
      const AbsorptionTable written = io::read_absorption_json(aj, c->out);
      // Every output is one set: staged, then put in place together (or none of them).
      io::OutputSet outs;
      if (!c->map.empty()) outs.stage(c->map, products::absorption_map_ply(p.sensor.model, r));
      outs.stage(products::sibling_path(c->out, ".csv"), products::absorption_csv(written));
      outs.stage(products::sibling_path(c->out, ".md"),
                 products::absorption_markdown(written) + (p.systematics ? products::systematics_markdown(aj["systematics"]) : std::string()));
      if (p.systematics) outs.stage(products::sibling_path(c->out, ".systematics.csv"), products::systematics_csv(aj["systematics"]));
      outs.stage(c->out, aj.dump(1) + "\n");
      throw_if_stopped();
      outs.commit();
      if (!c->quiet) std::fputs(products::absorption_split_summary(written).c_str(), stderr);
      std::fprintf(stderr, "photocharge: traced %lld photons in %.2f s (%.3g photons/s, %.3g rays/s, %d threads%s) -> %s\n", photons, wall,
                   photons / std::max(1e-9, r.trace_time_s), r.rays / std::max(1e-9, r.trace_time_s), t.threads,
                   distributed ? (" x " + std::to_string(mpi::size()) + " ranks").c_str() : "", c->out.c_str());
      return 0;
    };
  });
}

void add_table(CLI::App& app, Action& run) {
  auto* cmd = app.add_subcommand("table", "Review tables of an ABSORPTION.json: per source split, electrode roles, surfaces and pairs with errors");
  struct Opts {
    std::string in, csv, md, format = "md";
  };
  auto o = std::make_shared<Opts>();
  cmd->add_option("ABSORPTION", o->in, "ABSORPTION.json")->required();
  cmd->add_option("--csv", o->csv, "write the CSV table to this file");
  cmd->add_option("--md", o->md, "write the Markdown tables to this file");
  cmd->add_option("--format", o->format, "what to print when no file is given: md (default) | csv | split")->check(CLI::IsMember({"md", "csv", "split"}));
  cmd->callback([o, &run] {
    run = [o]() -> int {
      for (const std::string* out : {&o->csv, &o->md})
        if (!out->empty()) io::check_output_target(*out);
      if (!o->csv.empty() && !o->md.empty() && io::path_within(o->csv, o->md)) throw InputError("--csv and --md name the same file");
      const AbsorptionTable t = io::read_absorption(o->in);
      for (const std::string* out : {&o->csv, &o->md})
        if (!out->empty()) io::check_output_target(*out);  // now that the input is recorded
      io::OutputSet outs;  // --csv and --md together, or neither
      if (!o->csv.empty()) outs.stage(o->csv, products::absorption_csv(t));
      const nlohmann::json j = io::parse_json_file(o->in);
      std::string md = products::absorption_markdown(t);
      try {
        if (j.contains("systematics")) md += products::systematics_markdown(j["systematics"]);
      } catch (const nlohmann::json::exception& e) {
        throw InputError(o->in, 0, 0, std::string("systematics: unexpected content: ") + e.what());
      }
      if (!o->md.empty()) outs.stage(o->md, md);
      outs.commit();
      if (o->csv.empty() && o->md.empty())
        std::cout << (o->format == "csv" ? products::absorption_csv(t) : o->format == "split" ? products::absorption_split_summary(t) : md);
      return 0;
    };
  });
}

void add_bench(CLI::App& app, Action& run) {
  auto* bench = app.add_subcommand("bench", "Benchmarks");
  bench->require_subcommand(1);
  add_bench_capacitance(*bench, run);
  add_bench_electrons(*bench, run);
  add_bench_ensemble(*bench, run);
  auto* cmd = bench->add_subcommand("trace", "Tracer throughput against raw Embree traversal of the same rays (JSON)");
  auto c = std::make_shared<TraceCli>();
  c->photons = 200000;
  add_common(cmd, *c);
  cmd->callback([c, &run] {
    run = [c]() -> int {
      Prepared p = prepare(*c);
      // A short run records the rays the tracer issues (and warms up); the measured runs trace
      // without recording; the raw Embree rate is measured on the recorded rays (the first
      // 10^5 photons of each source: the same rays the measured runs start with).
      auto rec = p.options;
      rec.photons_per_source = std::min<long long>(100000, c->photons);
      rec.record_rays = true;
      rec.record_rays_limit = 4000000;
      const raytrace::TraceResult recorded = raytrace::trace(p.sensor.model, p.pairing, rec);
      // Best of three, like the raw rate below, so that neither side gains from machine noise.
      raytrace::TraceResult r = raytrace::trace(p.sensor.model, p.pairing, p.options);
      for (int k = 1; k < 3; ++k) {
        raytrace::TraceResult again = raytrace::trace(p.sensor.model, p.pairing, p.options);
        if (again.trace_time_s < r.trace_time_s) r = std::move(again);
      }
      long long photons = 0;
      for (const auto& s : r.table.sources) photons += s.photons;
      const double raw = raytrace::raw_traversal_rays_per_s(p.sensor.model, recorded.recorded_rays, r.table.threads);
      const double rays_per_s = r.rays / r.trace_time_s;
      nlohmann::json j = {{"photons_per_s", photons / r.trace_time_s},
                          {"rays_per_s", rays_per_s},
                          {"raw_rays_per_s", raw},
                          {"ratio", raw > 0 ? rays_per_s / raw : 0.0},
                          {"threads", r.table.threads},
                          {"triangles", p.sensor.model.triangles.size()},
                          {"photons", photons},
                          {"rays", r.rays},
                          {"trace_time_s", r.trace_time_s}};
      std::cout << j.dump() << "\n";
      return 0;
    };
  });
}

}  // namespace photocharge::cli
