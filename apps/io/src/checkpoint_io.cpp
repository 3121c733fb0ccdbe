// Trace checkpoints (photocharge.trace-checkpoint/1): the reduced tallies of an unfinished trace.
#include "photocharge/io/checkpoint_io.hpp"

#include "photocharge/io/absorption_io.hpp"
#include "photocharge/common/error.hpp"

namespace photocharge::io {

namespace {

nlohmann::json source_to_json(const SourceAbsorption& s) {
  nlohmann::json j = {{"name", s.name}, {"center_nm", s.center_nm}, {"fwhm_nm", s.fwhm_nm}, {"photons", s.photons},
                      {"escaped", s.escaped}, {"escaped_stderr", s.escaped_stderr}, {"terminated", s.terminated},
                      {"tm", s.test_mass_absorbed}, {"tm_stderr", s.test_mass_stderr}, {"h", s.housing_absorbed},
                      {"h_stderr", s.housing_stderr}};
  for (const auto& a : s.surfaces) j["surfaces"].push_back({a.name, a.absorbed, a.stderr_});
  for (const auto& p : s.pairs)
    j["pairs"].push_back({{"housing", p.housing}, {"tm", p.tm_absorbed}, {"h", p.housing_absorbed}, {"tm_stderr", p.tm_stderr},
                          {"h_stderr", p.housing_stderr}, {"tm_spectrum", p.tm_spectrum}, {"h_spectrum", p.housing_spectrum}});
  j["groups"] = nlohmann::json::array();
  for (const auto& g : s.groups) j["groups"].push_back({g.name, g.absorbed, g.stderr_});
  return j;
}

SourceAbsorption source_from_json(const nlohmann::json& j) {
  SourceAbsorption s;
  s.name = j.at("name");
  s.center_nm = j.at("center_nm");
  s.fwhm_nm = j.at("fwhm_nm");
  const auto& ph = j.at("photons");
  s.photons = ph.is_number_integer() ? ph.get<long long>() : -1;  // validate_checkpoint refuses < 1
  s.escaped = j.at("escaped");
  s.escaped_stderr = j.at("escaped_stderr");
  s.terminated = j.at("terminated");
  s.test_mass_absorbed = j.at("tm");
  s.test_mass_stderr = j.at("tm_stderr");
  s.housing_absorbed = j.at("h");
  s.housing_stderr = j.at("h_stderr");
  for (const auto& a : j.at("surfaces")) s.surfaces.push_back({a.at(0), a.at(1), a.at(2)});
  for (const auto& p : j.at("pairs"))
    s.pairs.push_back({p.at("housing"), p.at("tm"), p.at("h"), p.at("tm_stderr"), p.at("h_stderr"), p.at("tm_spectrum"), p.at("h_spectrum")});
  for (const auto& g : j.at("groups")) s.groups.push_back({g.at(0), g.at(1), g.at(2)});
  return s;
}

}  // namespace

/// What must match for a resume to continue the same trace.
nlohmann::json checkpoint_fingerprint(const std::string& mesh_sha, const raytrace::TraceOptions& o, std::size_t sources) {
  return {{"mesh_sha256", mesh_sha}, {"seed", o.seed},           {"photons_per_source", o.photons_per_source},
          {"chunk_photons", o.chunk_photons}, {"polarization", o.polarization}, {"max_bounces", o.max_bounces},
          {"roulette_weight", o.roulette_weight}, {"target_stderr", o.target_stderr}, {"sources", sources},
          {"triangle_tallies", o.triangle_tallies}};
}

std::string checkpoint_json(const raytrace::TraceCheckpoint& c, const nlohmann::json& fp) {
  nlohmann::json j = {{"format", "photocharge.trace-checkpoint/1"}, {"fingerprint", fp}, {"source", c.source}, {"done", c.done},
                      {"surface", c.surface}, {"pair_tm", c.pair_tm}, {"pair_h", c.pair_h}, {"triangle", c.triangle},
                      {"escaped", c.escaped}, {"terminated", c.terminated}, {"rays", c.rays},
                      {"chunk_surface", c.chunk_surface}, {"chunk_pair_tm", c.chunk_pair_tm}, {"chunk_pair_h", c.chunk_pair_h},
                      {"chunk_escaped", c.chunk_escaped}, {"chunk_n", c.chunk_n}, {"finished_triangles", c.finished_triangles},
                      {"finished_rays", c.finished_rays}};
  j["finished"] = nlohmann::json::array();
  for (const auto& s : c.finished) j["finished"].push_back(source_to_json(s));
  return j.dump();
}

raytrace::TraceCheckpoint read_checkpoint(const std::string& path, const nlohmann::json& fp) {
  const nlohmann::json j = io::parse_json_file(path);
  try {
    if (j.at("format") != "photocharge.trace-checkpoint/1") throw InputError(path, 0, 0, "not a photocharge trace checkpoint");
    if (j.at("fingerprint") != fp)
      throw InputError(path, 0, 0, "the checkpoint was written for other inputs (sensor mesh, seed, photons, trace options or --map differ)");
    auto integer = [&](const nlohmann::json& v, const char* key) -> long long {
      if (!v.is_number_integer()) throw InputError(path, 0, 0, std::string(key) + ": expected an integer");
      if (v.is_number_unsigned() && v.get<unsigned long long>() > 1000000000000000ULL)
        throw InputError(path, 0, 0, std::string(key) + ": out of range");
      return v.get<long long>();
    };
    raytrace::TraceCheckpoint c;
    const long long source = integer(j.at("source"), "source");
    if (source < 0 || source > 1000000) throw InputError(path, 0, 0, "source: out of range");
    c.source = static_cast<int>(source);
    c.done = integer(j.at("done"), "done");
    c.surface = j.at("surface").get<std::vector<double>>();
    c.pair_tm = j.at("pair_tm").get<std::vector<double>>();
    c.pair_h = j.at("pair_h").get<std::vector<double>>();
    c.triangle = j.at("triangle").get<std::vector<double>>();
    c.escaped = j.at("escaped");
    c.terminated = j.at("terminated");
    c.rays = integer(j.at("rays"), "rays");
    c.chunk_surface = j.at("chunk_surface").get<std::vector<std::vector<double>>>();
    c.chunk_pair_tm = j.at("chunk_pair_tm").get<std::vector<std::vector<double>>>();
    c.chunk_pair_h = j.at("chunk_pair_h").get<std::vector<std::vector<double>>>();
    c.chunk_escaped = j.at("chunk_escaped").get<std::vector<double>>();
    for (const auto& n : j.at("chunk_n")) c.chunk_n.push_back(integer(n, "chunk_n"));
    c.finished_triangles = j.at("finished_triangles").get<std::vector<std::vector<double>>>();
    c.finished_rays = integer(j.at("finished_rays"), "finished_rays");
    for (const auto& s : j.at("finished")) c.finished.push_back(source_from_json(s));
    return c;
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path, 0, 0, std::string("malformed checkpoint: ") + e.what());
  }
}

}  // namespace photocharge::io
