#include "photocharge/apps/absorption_io.hpp"

#include <cmath>

#include "photocharge/apps/files.hpp"
#include "photocharge/geometry/error.hpp"

namespace photocharge::io {

using nlohmann::json;

json parse_json_file(const std::string& path) {
  const std::string text = read_file(path);
  try {
    return json::parse(text);
  } catch (const json::parse_error& e) {
    // Byte offset to line:col.
    int line = 1, col = 1;
    for (std::size_t i = 0; i + 1 < e.byte && i < text.size(); ++i) {
      if (text[i] == '\n') {
        ++line;
        col = 1;
      } else {
        ++col;
      }
    }
    std::string what = e.what();
    const auto p = what.find("syntax error");
    throw InputError(path, line, col, "invalid JSON: " + (p == std::string::npos ? what : what.substr(p)));
  } catch (const json::exception& e) {
    // e.g. out_of_range: a number that does not fit a double
    std::string what = e.what();
    const auto p = what.find("] ");
    throw InputError(path, 0, 0, "invalid JSON: " + (p == std::string::npos ? what : what.substr(p + 2)));
  }
}

json absorption_json(const AbsorptionTable& t, const json& extra) {
  json j;
  j["format"] = kAbsorptionFormat;
  json prov = {{"version", t.version},           {"sensor", t.sensor},
               {"mesh_sha256", t.mesh_sha256},   {"seed", t.seed},
               {"photons_per_source", t.photons_per_source}, {"threads", t.threads},
               {"wall_time_s", t.wall_time_s}};
  for (const auto& [k, v] : extra.items()) prov[k] = v;
  j["provenance"] = prov;
  j["wavelength_bins_nm"] = t.wavelength_bins_nm;
  j["surfaces"] = json::array();
  for (const auto& s : t.surfaces)
    j["surfaces"].push_back({{"name", s.name},
                             {"body", to_string(s.body)},
                             {"electrode", s.body == Body::test_mass ? json(nullptr) : json(std::string(to_string(s.electrode)))},
                             {"area_m2", s.area_m2}});
  j["pairs"] = json::array();
  for (const auto& p : t.pairs)
    j["pairs"].push_back({{"housing", p.housing}, {"tm_area_m2", p.tm_area_m2}, {"housing_area_m2", p.housing_area_m2}, {"gap_m", p.gap_m}});
  j["sources"] = json::array();
  for (const auto& s : t.sources) {
    json js = {{"name", s.name},
               {"center_nm", s.center_nm},
               {"fwhm_nm", s.fwhm_nm},
               {"photons", s.photons},
               {"escaped", s.escaped},
               {"escaped_stderr", s.escaped_stderr},
               {"terminated", s.terminated},
               {"test_mass_absorbed", s.test_mass_absorbed},
               {"test_mass_stderr", s.test_mass_stderr},
               {"housing_absorbed", s.housing_absorbed},
               {"housing_stderr", s.housing_stderr}};
    double absorbed = 0;
    js["surfaces"] = json::array();
    for (const auto& a : s.surfaces) {
      js["surfaces"].push_back({{"name", a.name}, {"absorbed", a.absorbed}, {"stderr", a.stderr_}});
      absorbed += a.absorbed;
    }
    js["closure"] = absorbed + s.escaped + s.terminated;
    js["pairs"] = json::array();
    for (const auto& p : s.pairs)
      js["pairs"].push_back({{"housing", p.housing},
                             {"tm_absorbed", p.tm_absorbed},
                             {"housing_absorbed", p.housing_absorbed},
                             {"tm_stderr", p.tm_stderr},
                             {"housing_stderr", p.housing_stderr},
                             {"tm_spectrum", p.tm_spectrum},
                             {"housing_spectrum", p.housing_spectrum}});
    j["sources"].push_back(js);
  }
  return j;
}

namespace {

struct Ctx {
  const std::string& file;
  [[noreturn]] void fail(const std::string& where, const std::string& what) const { throw InputError(file, 0, 0, where + ": " + what); }
  const json& member(const json& o, const std::string& where, const char* key) const {
    if (!o.is_object()) fail(where, "expected an object");
    auto it = o.find(key);
    if (it == o.end()) fail(where, std::string("missing key '") + key + "'");
    return *it;
  }
  double number(const json& o, const std::string& where, const char* key) const {
    const json& v = member(o, where, key);
    if (!v.is_number()) fail(where + "." + key, "expected a number");
    const double d = v.get<double>();
    if (!std::isfinite(d)) fail(where + "." + key, "must be finite");
    return d;
  }
  std::string string(const json& o, const std::string& where, const char* key) const {
    const json& v = member(o, where, key);
    if (!v.is_string()) fail(where + "." + key, "expected a string");
    return v.get<std::string>();
  }
  const json& array(const json& o, const std::string& where, const char* key) const {
    const json& v = member(o, where, key);
    if (!v.is_array()) fail(where + "." + key, "expected an array");
    return v;
  }
  std::vector<double> numbers(const json& o, const std::string& where, const char* key) const {
    std::vector<double> out;
    for (const auto& e : array(o, where, key)) {
      if (!e.is_number() || !std::isfinite(e.get<double>())) fail(where + "." + key, "expected finite numbers");
      out.push_back(e.get<double>());
    }
    return out;
  }
};

}  // namespace

AbsorptionTable read_absorption(const std::string& path) {
  try {
    return read_absorption_json(parse_json_file(path), path);
  } catch (const json::exception& e) {
    throw InputError(path, 0, 0, std::string("unexpected JSON content: ") + e.what());
  }
}

AbsorptionTable read_absorption_json(const json& j, const std::string& path) {
  const Ctx c{path};
  if (!j.is_object() || !j.contains("format") || !j["format"].is_string())
    c.fail("format", "not a photocharge absorption table (no \"format\" key)");
  if (j["format"] != kAbsorptionFormat)
    c.fail("format", "expected \"" + std::string(kAbsorptionFormat) + "\", found \"" + j["format"].get<std::string>() + "\"");
  AbsorptionTable t;
  if (j.contains("provenance") && j["provenance"].is_object()) {
    const auto& p = j["provenance"];
    if (p.contains("version") && p["version"].is_string()) t.version = p["version"];
    if (p.contains("sensor") && p["sensor"].is_string()) t.sensor = p["sensor"];
    if (p.contains("mesh_sha256") && p["mesh_sha256"].is_string()) t.mesh_sha256 = p["mesh_sha256"];
    if (p.contains("seed") && p["seed"].is_number_unsigned()) t.seed = p["seed"];
  }
  t.wavelength_bins_nm = c.numbers(j, "", "wavelength_bins_nm");
  if (t.wavelength_bins_nm.empty()) c.fail("wavelength_bins_nm", "empty");
  for (double w : t.wavelength_bins_nm)
    if (!(w > 0)) c.fail("wavelength_bins_nm", "wavelengths must be positive");
  const std::size_t nb = t.wavelength_bins_nm.size();
  std::size_t i = 0;
  for (const auto& s : c.array(j, "", "surfaces")) {
    const std::string w = "surfaces[" + std::to_string(i++) + "]";
    AbsorptionSurface a;
    a.name = c.string(s, w, "name");
    auto b = body_from_string(c.string(s, w, "body"));
    if (!b) c.fail(w + ".body", "unknown body");
    a.body = *b;
    if (s.contains("electrode") && s["electrode"].is_string()) {
      auto e = electrode_from_string(s["electrode"].get<std::string>());
      if (!e) c.fail(w + ".electrode", "unknown electrode role");
      a.electrode = *e;
    }
    a.area_m2 = c.number(s, w, "area_m2");
    t.surfaces.push_back(a);
  }
  i = 0;
  for (const auto& p : c.array(j, "", "pairs")) {
    const std::string w = "pairs[" + std::to_string(i++) + "]";
    PairGeometry g;
    g.housing = c.string(p, w, "housing");
    g.tm_area_m2 = c.number(p, w, "tm_area_m2");
    g.housing_area_m2 = c.number(p, w, "housing_area_m2");
    g.gap_m = c.number(p, w, "gap_m");
    if (!(g.gap_m > 0)) c.fail(w + ".gap_m", "must be positive");
    if (g.tm_area_m2 < 0 || g.housing_area_m2 < 0) c.fail(w, "areas must be >= 0");
    if (!t.find_surface(g.housing)) c.fail(w + ".housing", "names no surface");
    t.pairs.push_back(g);
  }
  i = 0;
  for (const auto& s : c.array(j, "", "sources")) {
    const std::string w = "sources[" + std::to_string(i++) + "]";
    SourceAbsorption a;
    a.name = c.string(s, w, "name");
    a.center_nm = c.number(s, w, "center_nm");
    if (!(a.center_nm > 0)) c.fail(w + ".center_nm", "must be positive");
    a.fwhm_nm = c.number(s, w, "fwhm_nm");
    if (a.fwhm_nm < 0) c.fail(w + ".fwhm_nm", "must be >= 0");
    a.photons = static_cast<long long>(c.number(s, w, "photons"));
    a.escaped = c.number(s, w, "escaped");
    if (s.contains("escaped_stderr")) a.escaped_stderr = c.number(s, w, "escaped_stderr");
    if (s.contains("terminated")) a.terminated = c.number(s, w, "terminated");
    std::size_t k = 0;
    for (const auto& e : c.array(s, w, "surfaces")) {
      const std::string we = w + ".surfaces[" + std::to_string(k++) + "]";
      SurfaceAbsorption sa{c.string(e, we, "name"), c.number(e, we, "absorbed"), e.contains("stderr") ? c.number(e, we, "stderr") : 0.0};
      if (sa.absorbed < 0 || sa.absorbed > 1) c.fail(we + ".absorbed", "must be a fraction in [0, 1]");
      a.surfaces.push_back(sa);
    }
    k = 0;
    for (const auto& e : c.array(s, w, "pairs")) {
      const std::string we = w + ".pairs[" + std::to_string(k++) + "]";
      PairAbsorption pa;
      pa.housing = c.string(e, we, "housing");
      pa.tm_absorbed = c.number(e, we, "tm_absorbed");
      pa.housing_absorbed = c.number(e, we, "housing_absorbed");
      if (pa.tm_absorbed < 0 || pa.housing_absorbed < 0) c.fail(we, "absorbed fractions must be >= 0");
      pa.tm_spectrum = c.numbers(e, we, "tm_spectrum");
      pa.housing_spectrum = c.numbers(e, we, "housing_spectrum");
      if (pa.tm_spectrum.size() != nb || pa.housing_spectrum.size() != nb)
        c.fail(we, "spectra must have one value per wavelength bin (" + std::to_string(nb) + ")");
      for (double v : pa.tm_spectrum)
        if (v < 0) c.fail(we + ".tm_spectrum", "values must be >= 0");
      for (double v : pa.housing_spectrum)
        if (v < 0) c.fail(we + ".housing_spectrum", "values must be >= 0");
      bool known = false;
      for (const auto& g : t.pairs) known |= g.housing == pa.housing;
      if (!known) c.fail(we + ".housing", "names no pair");
      a.pairs.push_back(std::move(pa));
    }
    for (const auto& sf : a.surfaces) {
      const AbsorptionSurface* surf = t.find_surface(sf.name);
      if (!surf) c.fail(w, "surface '" + sf.name + "' is not in the surfaces list");
      (surf->body == Body::test_mass ? a.test_mass_absorbed : a.housing_absorbed) += sf.absorbed;
    }
    t.sources.push_back(std::move(a));
  }
  return t;
}

}  // namespace photocharge::io
