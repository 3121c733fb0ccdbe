#include "photocharge/io/absorption_io.hpp"

#include <cstdio>

#include <cmath>

#include "photocharge/io/files.hpp"
#include "photocharge/common/error.hpp"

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

namespace {
void check_finite(const json& j, const std::string& where, const std::string& cause) {
  if (j.is_number_float() && !std::isfinite(j.get<double>()))
    throw InputError(cause, 0, 0, "the computed output is not finite at '" + where + "' (an input value out of range?)");
  if (j.is_object())
    for (const auto& [k, v] : j.items()) check_finite(v, where.empty() ? k : where + "." + k, cause);
  if (j.is_array())
    for (std::size_t i = 0; i < j.size(); ++i) check_finite(j[i], where + "[" + std::to_string(i) + "]", cause);
}
}  // namespace

void require_finite(const json& j, const std::string& cause) { check_finite(j, "", cause); }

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
    js["groups"] = json::array();
    for (const auto& g : s.groups) js["groups"].push_back({{"name", g.name}, {"absorbed", g.absorbed}, {"stderr", g.stderr_}});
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

std::vector<std::string> absorption_warnings(const AbsorptionTable& t) {
  std::vector<std::string> w;
  for (const auto& s : t.sources) {
    if (s.escaped > 0.999999) {
      w.push_back("source '" + s.name + "' hits no geometry: everything escaped (is it aimed into its port?)");
    } else if (s.test_mass_absorbed < 1e-4 || s.housing_absorbed < 1e-4) {
      char buf[256];
      std::snprintf(buf, sizeof buf, "source '%s' lights only the %s (TM %.3g %%, housing %.3g %%): its modes can only push one way", s.name.c_str(),
                    s.test_mass_absorbed < 1e-4 ? "housing" : "test mass", 100 * s.test_mass_absorbed, 100 * s.housing_absorbed);
      w.push_back(buf);
    }
  }
  return w;
}

AbsorptionTable read_absorption(const std::string& path) {
  try {
    return read_absorption_json(parse_json_file(path), path);
  } catch (const json::exception& e) {
    throw InputError(path, 0, 0, std::string("unexpected JSON content: ") + e.what());
  }
}

namespace {
/// surfaces[]: name, body, electrode, area (unique names).
void read_surfaces(const Ctx& c, const json& j, AbsorptionTable& t) {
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
    // A sensor lies within +-1 km: its surfaces' areas within 1e9 m^2.
    if (a.area_m2 < 0 || a.area_m2 > 1e9) c.fail(w + ".area_m2", "must be in [0, 1e9] m^2");
    if (t.find_surface(a.name)) c.fail(w + ".name", "duplicate surface '" + a.name + "'");
    t.surfaces.push_back(a);
  }
}

/// pairs[]: the TM-housing pairs' geometry (each of a housing surface, once).
void read_pairs(const Ctx& c, const json& j, AbsorptionTable& t) {
  std::size_t i = 0;
  for (const auto& p : c.array(j, "", "pairs")) {
    const std::string w = "pairs[" + std::to_string(i++) + "]";
    PairGeometry g;
    g.housing = c.string(p, w, "housing");
    g.tm_area_m2 = c.number(p, w, "tm_area_m2");
    g.housing_area_m2 = c.number(p, w, "housing_area_m2");
    g.gap_m = c.number(p, w, "gap_m");
    // A pair's gap is between two separate conductors of a sensor: from 1 um to 1 km.
    if (!(g.gap_m >= 1e-6 && g.gap_m <= 1e3)) c.fail(w + ".gap_m", "must be in [1e-6, 1000] m (1 um to 1 km)");
    if (g.tm_area_m2 < 0 || g.housing_area_m2 < 0 || g.tm_area_m2 > 1e9 || g.housing_area_m2 > 1e9)
      c.fail(w, "areas must be in [0, 1e9] m^2");
    if (!(g.tm_area_m2 > 0)) c.fail(w + ".tm_area_m2", "must be > 0: a pair is made of the TM triangles that face its housing surface");
    const AbsorptionSurface* hs = t.find_surface(g.housing);
    if (!hs) c.fail(w + ".housing", "names no surface");
    if (hs->body != Body::housing) c.fail(w + ".housing", "'" + g.housing + "' is not a housing surface");
    for (const auto& o : t.pairs)
      if (o.housing == g.housing) c.fail(w + ".housing", "duplicate pair '" + g.housing + "'");
    t.pairs.push_back(g);
  }
}

/// One sources[] entry as the file states it: fractions, surfaces, pairs with their spectra, groups.
SourceAbsorption read_source(const Ctx& c, const json& s, const std::string& w, const AbsorptionTable& t, std::size_t nb) {
  SourceAbsorption a;
  a.name = c.string(s, w, "name");
  if (t.find_source(a.name)) c.fail(w + ".name", "duplicate source '" + a.name + "'");
  a.center_nm = c.number(s, w, "center_nm");
  if (!(a.center_nm > 0 && a.center_nm <= 1e6)) c.fail(w + ".center_nm", "must be in (0, 1e6] nm");
  a.fwhm_nm = c.number(s, w, "fwhm_nm");
  if (a.fwhm_nm < 0 || a.fwhm_nm > 1e5) c.fail(w + ".fwhm_nm", "must be in [0, 1e5] nm");
  const json& ph = c.member(s, w, "photons");
  if (!ph.is_number_integer() || ph.get<double>() < 1 || ph.get<double>() > 1e15)
    c.fail(w + ".photons", "must be a whole number of photons in 1..1e15");
  a.photons = ph.get<long long>();
  auto fraction = [&](const json& o, const std::string& where, const char* key) {
    const double v = c.number(o, where, key);
    if (v < 0 || v > 1) c.fail(where + "." + key, "must be a fraction in [0, 1]");
    return v;
  };
  a.escaped = fraction(s, w, "escaped");
  if (s.contains("escaped_stderr")) a.escaped_stderr = fraction(s, w, "escaped_stderr");
  if (s.contains("terminated")) a.terminated = fraction(s, w, "terminated");
  if (s.contains("test_mass_stderr")) a.test_mass_stderr = fraction(s, w, "test_mass_stderr");
  if (s.contains("housing_stderr")) a.housing_stderr = fraction(s, w, "housing_stderr");
  std::size_t k = 0;
  for (const auto& e : c.array(s, w, "surfaces")) {
    const std::string we = w + ".surfaces[" + std::to_string(k++) + "]";
    SurfaceAbsorption sa{c.string(e, we, "name"), fraction(e, we, "absorbed"), e.contains("stderr") ? fraction(e, we, "stderr") : 0.0};
    for (const auto& o : a.surfaces)
      if (o.name == sa.name) c.fail(we + ".name", "duplicate surface '" + sa.name + "'");
    a.surfaces.push_back(sa);
  }
  k = 0;
  for (const auto& e : c.array(s, w, "pairs")) {
    const std::string we = w + ".pairs[" + std::to_string(k++) + "]";
    PairAbsorption pa;
    pa.housing = c.string(e, we, "housing");
    pa.tm_absorbed = fraction(e, we, "tm_absorbed");
    pa.housing_absorbed = fraction(e, we, "housing_absorbed");
    if (e.contains("tm_stderr")) pa.tm_stderr = fraction(e, we, "tm_stderr");
    if (e.contains("housing_stderr")) pa.housing_stderr = fraction(e, we, "housing_stderr");
    for (const auto& o : a.pairs)
      if (o.housing == pa.housing) c.fail(we + ".housing", "duplicate pair '" + pa.housing + "'");
    pa.tm_spectrum = c.numbers(e, we, "tm_spectrum");
    pa.housing_spectrum = c.numbers(e, we, "housing_spectrum");
    if (pa.tm_spectrum.size() != nb || pa.housing_spectrum.size() != nb)
      c.fail(we, "spectra must have one value per wavelength bin (" + std::to_string(nb) + ")");
    // Each spectrum is the pair's absorbed fraction per bin: non-negative, summing to its total.
    auto spectrum = [&](const std::vector<double>& sp, double total, const char* key) {
      double sum = 0;
      for (double v : sp) {
        if (v < 0 || v > 1) c.fail(we + "." + key, "values must be fractions in [0, 1]");
        sum += v;
      }
      if (std::abs(sum - total) > 1e-9 + 1e-6 * total)
        c.fail(we + "." + key, "sums to " + std::to_string(sum) + ", not to the pair's absorbed fraction " + std::to_string(total));
    };
    spectrum(pa.tm_spectrum, pa.tm_absorbed, "tm_spectrum");
    spectrum(pa.housing_spectrum, pa.housing_absorbed, "housing_spectrum");
    bool known = false;
    for (const auto& g : t.pairs) known |= g.housing == pa.housing;
    if (!known) c.fail(we + ".housing", "names no pair");
    a.pairs.push_back(std::move(pa));
  }
  if (s.contains("groups")) {
    k = 0;
    for (const auto& e : c.array(s, w, "groups")) {
      const std::string we = w + ".groups[" + std::to_string(k++) + "]";
      GroupAbsorption g{c.string(e, we, "name"), fraction(e, we, "absorbed"), fraction(e, we, "stderr")};
      const bool known = g.name == "housing_paired" || g.name == "housing_unpaired" ||
                         (g.name.rfind("electrode.", 0) == 0 && electrode_from_string(g.name.substr(10)));
      if (!known) c.fail(we + ".name", "unknown group '" + g.name + "' (housing_paired, housing_unpaired, electrode.<role>)");
      if (a.find_group(g.name)) c.fail(we + ".name", "duplicate group '" + g.name + "'");
      a.groups.push_back(std::move(g));
    }
  }
  return a;
}

/// A source's totals from its surfaces, and the checks that tie its numbers together: energy
/// closure within the statistics, pairs within their surfaces, groups partitioning the housing.
void check_source(const Ctx& c, SourceAbsorption& a, const std::string& w, const AbsorptionTable& t) {
  double var = a.escaped_stderr * a.escaped_stderr;
  for (const auto& sf : a.surfaces) {
    const AbsorptionSurface* surf = t.find_surface(sf.name);
    if (!surf) c.fail(w, "surface '" + sf.name + "' is not in the surfaces list");
    (surf->body == Body::test_mass ? a.test_mass_absorbed : a.housing_absorbed) += sf.absorbed;
    var += sf.stderr_ * sf.stderr_;
  }
  // Energy: what is absorbed, escapes or is cut off cannot exceed the emitted power by more
  // than the statistics allow (Russian roulette conserves it only on average).
  const double closure = a.test_mass_absorbed + a.housing_absorbed + a.escaped + a.terminated;
  const double tol = 1e-6 + 6 * std::sqrt(var);
  if (closure > 1 + tol)
    c.fail(w, "absorbed + escaped + terminated = " + std::to_string(closure) + " exceeds the emitted power (1) by more than 6 standard errors");
  double tm_paired = 0;
  for (const auto& pa : a.pairs) {
    tm_paired += pa.tm_absorbed;
    for (const auto& sf : a.surfaces)
      if (sf.name == pa.housing && pa.housing_absorbed > sf.absorbed * (1 + 1e-9) + 1e-12)
        c.fail(w + ".pairs", "pair '" + pa.housing + "' absorbs more on the housing than its surface does");
  }
  if (tm_paired > a.test_mass_absorbed * (1 + 1e-9) + 1e-12) c.fail(w + ".pairs", "the pairs' TM fractions exceed the TM's absorbed fraction");
  // The groups partition the housing twice over: paired + unpaired, and by electrode role.
  if (!a.groups.empty()) {
    double split = 0, roles = 0;
    for (const auto& g : a.groups) (g.name.rfind("electrode.", 0) == 0 ? roles : split) += g.absorbed;
    const double tol = 1e-9 + 1e-9 * a.housing_absorbed;
    if (std::abs(split - a.housing_absorbed) > tol) c.fail(w + ".groups", "housing_paired + housing_unpaired differ from the housing's absorbed fraction");
    if (std::abs(roles - a.housing_absorbed) > tol) c.fail(w + ".groups", "the electrode groups do not sum to the housing's absorbed fraction");
  }
}
}  // namespace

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
    if (p.contains("photons_per_source") && p["photons_per_source"].is_number_integer()) t.photons_per_source = p["photons_per_source"];
    if (p.contains("threads") && p["threads"].is_number_integer()) t.threads = p["threads"];
  }
  t.wavelength_bins_nm = c.numbers(j, "", "wavelength_bins_nm");
  if (t.wavelength_bins_nm.empty()) c.fail("wavelength_bins_nm", "empty");
  for (double w : t.wavelength_bins_nm)
    if (!(w > 0)) c.fail("wavelength_bins_nm", "wavelengths must be positive");
  const std::size_t nb = t.wavelength_bins_nm.size();
  read_surfaces(c, j, t);
  read_pairs(c, j, t);
  std::size_t i = 0;
  for (const auto& s : c.array(j, "", "sources")) {
    const std::string w = "sources[" + std::to_string(i++) + "]";
    SourceAbsorption a = read_source(c, s, w, t, nb);
    check_source(c, a, w, t);
    t.sources.push_back(std::move(a));
  }
  return t;
}

}  // namespace photocharge::io
