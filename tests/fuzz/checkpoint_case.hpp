#pragma once
// The trace-checkpoint reader on a fixed small sensor (a closed 3 mm cube TM under a plate, one
// LED): the input's fingerprint is replaced by the sensor's, so that every other field is
// exercised; an accepted checkpoint is resumed for real. Shared by the fuzz target and the
// regression test.
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "photocharge/io/checkpoint_io.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/geometry/analysis.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::fuzz {

struct CheckpointRig {
  io::LoadedSensor sensor;
  Pairing pairing;
  raytrace::TraceOptions options;
  nlohmann::json fingerprint;

  explicit CheckpointRig(const std::filesystem::path& dir) {
    std::filesystem::create_directories(dir);
    std::ofstream(dir / "scene.obj")
        << "o tm\nv -1.5 -1.5 -1.5\nv 1.5 -1.5 -1.5\nv 1.5 1.5 -1.5\nv -1.5 1.5 -1.5\nv -1.5 -1.5 1.5\nv 1.5 -1.5 1.5\nv 1.5 1.5 1.5\n"
           "v -1.5 1.5 1.5\nf 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"
           "o plate\nv -3 -3 3\nv 3 -3 3\nv 3 3 3\nv -3 3 3\nf 9 11 10\nf 9 12 11\n";
    std::ofstream(dir / "s.toml") << "[mesh]\nfile = \"scene.obj\"\nunit = \"mm\"\n[materials.gold]\nreflection = \"fresnel\"\n"
                                     "optical_constants = \"Au-JC1972\"\n[[surfaces]]\nname = \"tm\"\nbody = \"test_mass\"\n"
                                     "material = \"gold\"\n[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nmaterial = \"gold\"\n"
                                     "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 2.5]\ndirection = [0.0, 0.0, -1.0]\n"
                                     "profile = \"cone\"\nhalf_angle_deg = 20.0\ncenter_nm = 250.0\nfwhm_nm = 4.0\n";
    sensor = io::read_sensor((dir / "s.toml").string());
    (void)check_mesh(sensor.model, true);
    pairing = compute_pairs(sensor.model);
    options.photons_per_source = 64;
    options.threads = 1;
    options.triangle_tallies = true;
    fingerprint = io::checkpoint_fingerprint(sensor.mesh_sha256, options, sensor.model.sources.size());
  }

  /// Reads `text` as a checkpoint of this rig's trace and resumes it; InputError for bad input.
  void replay(const std::string& text, const std::filesystem::path& file) const {
    nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
    std::string content = text;
    if (j.is_object()) {
      j["fingerprint"] = fingerprint;
      content = j.dump();
    }
    std::ofstream(file, std::ios::binary) << content;
    const raytrace::TraceCheckpoint cp = io::read_checkpoint(file.string(), fingerprint);
    raytrace::validate_checkpoint(sensor.model, pairing, options, cp);
    raytrace::TraceOptions o = options;
    o.resume = &cp;
    const raytrace::TraceResult r = raytrace::trace(sensor.model, pairing, o);
    for (const auto& s : r.table.sources)
      if (!(s.test_mass_absorbed >= 0 && s.test_mass_absorbed <= 1.01)) throw std::logic_error("impossible result from a resumed checkpoint");
  }

  /// A valid checkpoint of this rig's trace (the seed for the fuzzer).
  std::string seed() const {
    std::string last;
    raytrace::TraceOptions o = options;
    o.chunk_photons = 8;
    o.checkpoint_interval_s = 0;
    o.checkpoint = [&](const raytrace::TraceCheckpoint& c) { last = io::checkpoint_json(c, fingerprint); };
    (void)raytrace::trace(sensor.model, pairing, o);
    return last;
  }
};

}  // namespace photocharge::fuzz
