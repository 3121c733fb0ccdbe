#include "photocharge/io/emission_io.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <sstream>
#include <cstdio>

#include "photocharge/io/absorption_io.hpp"
#include "photocharge/geometry/mesh_io.hpp"
#include "photocharge/io/field_io.hpp"
#include "photocharge/io/files.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/io/toml_reader.hpp"
#include "photocharge/emission/switching.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/names.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::io {

using nlohmann::json;

namespace {
double non_negative(const TomlReader& t, std::string_view key, double fallback) {
  const double v = t.number_or(key, fallback);
  if (v < 0) throw t.error(key, "must be >= 0");
  return v;
}
double positive(const TomlReader& t, std::string_view key, double fallback) {
  const double v = t.number_or(key, fallback);
  if (!(v > 0)) throw t.error(key, "must be positive");
  return v;
}
/// A physical range: beyond it the model's numbers overflow or mean nothing.
double within(const TomlReader& t, std::string_view key, double v, double lo, double hi, const char* range) {
  if (v < lo || v > hi) throw t.error(key, std::string("must be in ") + range);
  return v;
}

emission::EmissionConfig read_emission(const toml::table& doc, const std::string& path, const std::string& base, const AbsorptionTable* table);
}  // namespace

emission::EmissionConfig read_emission_config(const std::string& path, const AbsorptionTable& table) {
  return read_emission(parse_toml_file(path), path, std::filesystem::path(path).parent_path().string(), &table);
}
emission::EmissionConfig read_emission_config(const toml::table& doc, const std::string& name, const std::string& base_dir,
                                              const AbsorptionTable& table) {
  return read_emission(doc, name, base_dir, &table);
}
void validate_emission_config_file(const std::string& path) {
  (void)read_emission(parse_toml_file(path), path, std::filesystem::path(path).parent_path().string(), nullptr);
}

namespace {
/// yield_model, yield_table, yield_reference_nm of [photoemission] or one of its surfaces, over v.
void read_yield(const TomlReader& t, emission::SurfaceEmission& v, const std::string& base, bool surface = false) {
  if (t.has("yield_model")) {
    const std::string m = t.string("yield_model");
    if (m == "constant") v.yield_model = emission::YieldModel::constant;
    else if (m == "fowler") v.yield_model = emission::YieldModel::fowler;
    else if (m == "table") v.yield_model = emission::YieldModel::table;
    else throw t.error("yield_model", "must be constant, fowler or table, not \"" + m + "\"");
  }
  if (t.has("yield_reference_nm")) v.yield_reference_nm = within(t, "yield_reference_nm", positive(t, "yield_reference_nm", 250), 0, 1e5, "(0, 1e5] nm");
  if (t.has("yield_table")) {
    std::filesystem::path p(t.string("yield_table"));
    if (p.is_relative()) p = std::filesystem::path(base) / p;
    v.yield_table_name = p.string();
    v.yield_table_nm.clear();
    v.yield_table_relative.clear();
    try {
      for (const auto& [line, row] : parse_numeric_csv(read_file(p.string()), p.string(), {"wavelength_nm", "relative_yield"})) {
        if (!(row[0] > 0 && row[0] <= 1e6)) throw InputError(p.string(), line, 1, "wavelength_nm must be in (0, 1e6]");
        if (row[1] < 0) throw InputError(p.string(), line, 1, "relative_yield must be >= 0 (a yield cannot be negative)");
        if (!v.yield_table_nm.empty() && row[0] <= v.yield_table_nm.back()) throw InputError(p.string(), line, 1, "wavelengths must be strictly increasing");
        v.yield_table_nm.push_back(row[0]);
        v.yield_table_relative.push_back(row[1]);
      }
    } catch (const InputError& e) {
      if (e.file().empty()) throw t.error("yield_table", e.what());
      throw;
    }
    if (v.yield_table_nm.size() < 2) throw t.error("yield_table", "a yield table needs at least two rows");
  }
  if (v.yield_model == emission::YieldModel::table && v.yield_table_nm.empty()) throw t.error_here("yield_model = \"table\" needs yield_table = \"file.csv\"");
  if (surface && t.has("yield_table") && v.yield_model != emission::YieldModel::table)
    throw t.error("yield_table", "is used only with yield_model = \"table\" (this surface's yield_model is not): remove it or set the model");
}

/// energy_distribution, angular_distribution, peak_fraction (surfaces), temperature_K over v.
void read_distribution(const TomlReader& t, emission::SurfaceEmission& v, bool surface) {
  if (t.has("energy_distribution")) {
    const std::string d = t.string("energy_distribution");
    if (d == "triangular") v.energy_distribution = emission::EnergyDistribution::triangular;
    else if (d == "uniform") v.energy_distribution = emission::EnergyDistribution::uniform;
    else if (d == "fowler_dubridge") v.energy_distribution = emission::EnergyDistribution::fowler_dubridge;
    else throw t.error("energy_distribution", "must be triangular, uniform or fowler_dubridge, not \"" + d + "\"");
  }
  if (t.has("angular_distribution")) {
    const std::string d = t.string("angular_distribution");
    if (d == "normal") v.angular_distribution = emission::AngularDistribution::normal;
    else if (d == "cosine") v.angular_distribution = emission::AngularDistribution::cosine;
    else throw t.error("angular_distribution", "must be normal or cosine, not \"" + d + "\"");
  }
  if (surface && t.has("peak_fraction")) {
    const double m = t.number("peak_fraction");
    if (!(m > 0 && m < 1)) throw t.error("peak_fraction", "must be in (0, 1)");
    v.peak_fraction = m;
  }
  if (t.has("temperature_K")) {
    v.temperature_K = within(t, "temperature_K", t.number("temperature_K"), 1, 5000, "[1, 5000] K");
    if (v.energy_distribution != emission::EnergyDistribution::fowler_dubridge)
      throw t.error("temperature_K", "is the parameter of energy_distribution = \"fowler_dubridge\" only");
  }
}

emission::TracedRates traced_rates(const std::string& csv_path, const std::string& text, const std::string& json_path, const nlohmann::json& j,
                                   const AbsorptionTable* table);

/// The rates of `photocharge electrons`: DIR/rates.csv and DIR/electrons.json beside it.
emission::TracedRates read_traced_rates(const std::string& csv_path, const AbsorptionTable* table) {
  const std::string json_path = (std::filesystem::path(csv_path).parent_path() / "electrons.json").string();
  const nlohmann::json j = parse_json_file(json_path);
  return traced_rates(csv_path, read_file(csv_path), json_path, j, table);
}

emission::TracedRates traced_rates(const std::string& csv_path, const std::string& text, const std::string& json_path, const nlohmann::json& j,
                                   const AbsorptionTable* table) {
  emission::TracedRates t;
  t.path = csv_path;
  std::map<std::string, double> power_W;
  try {
    if (j.at("schema").get<std::string>() != "photocharge.electrons/1") throw InputError(json_path, 0, 0, "not a photocharge.electrons/1 file");
    const auto& prov = j.at("provenance");
    const std::string sha = prov.at("mesh_sha256").get<std::string>();
    if (table && !table->mesh_sha256.empty() && sha != table->mesh_sha256)
      throw InputError(json_path, 0, 0, "was traced for another mesh than the absorption table's (sha256 " + sha.substr(0, 12) + "...)");
    if (!prov.contains("absorption_sha256") || !prov.contains("emission_sha256") || !prov.contains("field_sha256"))
      throw InputError(json_path, 0, 0, "records no fingerprints of the table, emission settings and field it was traced from: run photocharge electrons again");
    t.absorption_sha256 = prov.at("absorption_sha256").get<std::string>();
    t.emission_sha256 = prov.at("emission_sha256").get<std::string>();
    t.field_sha256 = prov.at("field_sha256").get<std::string>();
    if (table && t.absorption_sha256 != absorption_fingerprint(*table))
      throw InputError(csv_path, 0, 0, "was traced from another absorption table (its numbers differ from this one's: another source direction, power split, "
                                       "seed or photon count): trace the electrons of this table (photocharge electrons)");
    for (const auto& s : j.at("sources")) {
      const std::string name = s.at("source").get<std::string>();
      const double p = s.at("power_nW").get<double>() * units::nW, e = s.at("emission_e_per_s").get<double>(), f = s.at("tm_emission_fraction").get<double>();
      if (!(p > 0) || !std::isfinite(p) || !(e >= 0) || !std::isfinite(e) || !(f >= 0 && f <= 1))
        throw InputError(json_path, 0, 0, "source '" + name + "': power_nW, emission_e_per_s or tm_emission_fraction out of range");
      power_W[name] = p;
      t.tm_emission_per_W[name] = e * f / p;
      t.housing_emission_per_W[name] = e * (1 - f) / p;
    }
  } catch (const nlohmann::json::exception& e) {
    throw InputError(json_path, 0, 0, std::string("a key is missing or of the wrong type: ") + e.what());
  }
  std::istringstream in(text);
  std::string line;
  const bool read = static_cast<bool>(std::getline(in, line));
  if (read && line == "mode,source,bias_V,vtm_V,rate_e_per_s,stderr_e_per_s,planar_rate_e_per_s")
    throw InputError(csv_path, 1, 1, "a rates.csv of an earlier photocharge (its last column planar_rate_e_per_s): run photocharge electrons again");
  const std::string header = "mode,source,bias_V,vtm_V,rate_e_per_s,stderr_e_per_s,planar_field_couplings_rate_e_per_s";
  // With the field's coarse resolution, an eighth column: the rate's discretisation error.
  const bool discretised = read && line == header + ",discretisation_e_per_s";
  if (!read || (line != header && !discretised)) throw InputError(csv_path, 1, 1, "not the rates.csv of photocharge electrons (its header)");
  const std::size_t fields = discretised ? 8 : 7;
  struct Point {
    double vtm_V, rate, stderr_, discretisation;
  };
  std::map<std::string, std::array<std::vector<Point>, 2>> rows;
  int n = 1;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
    if (f.size() != fields) throw InputError(csv_path, n, 1, "expected " + std::to_string(fields) + " fields");
    double v[6] = {0, 0, 0, 0, 0, 0};
    for (int k = 0; k < static_cast<int>(fields) - 2; ++k) {
      std::size_t used = 0;
      try {
        v[k] = std::stod(f[static_cast<std::size_t>(k + 2)], &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != f[static_cast<std::size_t>(k + 2)].size() || !std::isfinite(v[k])) throw InputError(csv_path, n, k + 3, "not a finite number");
    }
    if (!power_W.count(f[1])) throw InputError(csv_path, n, 2, "source '" + f[1] + "' is not in " + json_path);
    if (v[0] == 0 || (t.bias_V != 0 && std::abs(std::abs(v[0]) - t.bias_V) > 1e-12 * t.bias_V))
      throw InputError(csv_path, n, 3, "every mode must be traced at the same nonzero bias magnitude");
    t.bias_V = std::abs(v[0]);
    if (!(v[3] >= 0)) throw InputError(csv_path, n, 6, "a standard error must be >= 0");
    if (!(v[5] >= 0)) throw InputError(csv_path, n, 8, "a discretisation error must be >= 0");
    // The TM's net rate lies between every housing electron arriving (-housing emission) and
    // every TM electron leaving (+TM emission), to the estimate's noise; so does its error.
    const double p = power_W[f[1]], up = t.tm_emission_per_W[f[1]] * p, down = t.housing_emission_per_W[f[1]] * p;
    const double slack = 6 * v[3] + 1e-9 * (up + down);
    if (v[2] > up + slack || v[2] < -down - slack || v[3] > up + down + 1e-9)
      throw InputError(csv_path, n, 5, "a rate of " + std::to_string(v[2]) + " +- " + std::to_string(v[3]) + " e/s is outside what source '" + f[1] +
                                           "' emits (TM " + std::to_string(up) + ", housing " + std::to_string(down) + " e/s in " + json_path + ")");
    if (v[5] > up + down + 1e-9) throw InputError(csv_path, n, 8, "a discretisation error beyond what source '" + f[1] + "' emits");
    rows[f[1]][v[0] > 0 ? 0 : 1].push_back({v[1], v[2] / power_W[f[1]], v[3] / power_W[f[1]], v[5] / power_W[f[1]]});
  }
  if (rows.empty()) throw InputError(csv_path, n, 1, "no rates");
  for (auto& [name, modes] : rows) {
    for (int k = 0; k < 2; ++k) {
      auto& r = modes[static_cast<std::size_t>(k)];
      std::vector<double> grid;
      for (const auto& x : r) grid.push_back(x.vtm_V);
      if (grid.size() < 2) throw InputError(csv_path, 0, 0, "source '" + name + "' needs rates at both bias signs on at least two potentials");
      for (std::size_t i = 1; i < grid.size(); ++i)
        if (!(grid[i] > grid[i - 1])) throw InputError(csv_path, 0, 0, "source '" + name + "': the potentials must increase");
      if (t.vtm_V.empty()) t.vtm_V = grid;
      if (grid != t.vtm_V) throw InputError(csv_path, 0, 0, "every mode must be traced on the same V_TM grid");
      for (const auto& x : r) {
        t.rate_per_W[name][static_cast<std::size_t>(k)].push_back(x.rate);
        t.stderr_per_W[name][static_cast<std::size_t>(k)].push_back(x.stderr_);
        if (discretised) t.discretisation_per_W[name][static_cast<std::size_t>(k)].push_back(x.discretisation);
      }
    }
  }
  if (table)
    for (const auto& s : table->sources)
      if (!t.rate_per_W.count(s.name)) throw InputError(csv_path, 0, 0, "has no rates for source '" + s.name + "' of the absorption table");
  return t;
}

emission::EmissionConfig read_emission(const toml::table& doc, const std::string& path, const std::string& base, const AbsorptionTable* table) {
  const TomlReader root(doc, path);
  emission::EmissionConfig c;
  std::tuple<std::string, int, int> rates_at;  // where photoemission.rates is, for the check at the end
  if (auto pe = root.table("photoemission")) {
    if (pe->has("work_function_eV")) {
      if (auto wt = [&]() -> std::optional<TomlReader> {
            try {
              return pe->table("work_function_eV");
            } catch (const InputError&) {
              return std::nullopt;
            }
          }()) {
        c.test_mass.work_function_eV = within(*wt, "test_mass", positive(*wt, "test_mass", 4.2), 0, 20, "(0, 20] eV");
        c.housing.work_function_eV = within(*wt, "housing", positive(*wt, "housing", 4.2), 0, 20, "(0, 20] eV");
        wt->finish();
      } else {
        c.test_mass.work_function_eV = c.housing.work_function_eV =
            within(*pe, "work_function_eV", positive(*pe, "work_function_eV", 4.2), 0, 20, "(0, 20] eV");
      }
    }
    c.peak_fraction = pe->number_or("peak_fraction", 0.2);
    if (!(c.peak_fraction > 0 && c.peak_fraction < 1)) throw pe->error("peak_fraction", "must be in (0, 1)");
    c.spectral = pe->boolean_or("spectral", true);
    read_yield(*pe, c.test_mass, base);
    read_yield(*pe, c.housing, base);
    read_distribution(*pe, c.test_mass, false);
    read_distribution(*pe, c.housing, false);
    if (auto qy = pe->table("quantum_yield")) {
      c.test_mass.quantum_yield = within(*qy, "test_mass", non_negative(*qy, "test_mass", c.test_mass.quantum_yield), 0, 1, "[0, 1]");
      c.housing.quantum_yield = within(*qy, "housing", non_negative(*qy, "housing", c.housing.quantum_yield), 0, 1, "[0, 1]");
      qy->finish();
    }
    if (auto surfaces = pe->table("surfaces")) {
      for (const auto& name : surfaces->keys()) {
        auto s = surfaces->table(name);
        const AbsorptionSurface* as = table ? table->find_surface(name) : nullptr;
        if (table && !as) throw surfaces->error(name, "names no surface of the absorption table");
        emission::SurfaceEmission v = as && as->body == Body::test_mass ? c.test_mass : c.housing;
        v.quantum_yield = within(*s, "quantum_yield", non_negative(*s, "quantum_yield", v.quantum_yield), 0, 1, "[0, 1]");
        v.work_function_eV = within(*s, "work_function_eV", positive(*s, "work_function_eV", v.work_function_eV), 0, 20, "(0, 20] eV");
        read_yield(*s, v, base, true);
        read_distribution(*s, v, true);
        s->finish();
        c.surfaces[name] = v;
      }
    }
    if (pe->has("yield_table")) {
      bool used = c.test_mass.yield_model == emission::YieldModel::table || c.housing.yield_model == emission::YieldModel::table;
      for (const auto& [name, v] : c.surfaces) used |= v.yield_model == emission::YieldModel::table;
      if (!used) throw pe->error("yield_table", "is used only with yield_model = \"table\", which no surface has: remove it or set the model");
    }
    const std::string transport = pe->string_or("transport", "planar");
    if (transport != "planar" && transport != "field") throw pe->error("transport", "must be \"planar\" or \"field\", not \"" + transport + "\"");
    if (pe->has("rates") && transport != "field") throw pe->error("rates", "is used only with transport = \"field\"");
    if (transport == "field" && !pe->has("rates")) {
      // The photoelectrons of the plant's own table through this field, flown by the command
      // that builds the plant (emission, linearize).
      if (!pe->has("field"))
        throw pe->error("transport", "= \"field\" needs rates = \"DIR/rates.csv\" (photocharge electrons) or field = \"FIELD.json\" (photocharge "
                                     "field: the plant flies the photoelectrons of its own table)");
      std::filesystem::path fp(pe->string("field"));
      if (fp.is_relative()) fp = std::filesystem::path(base) / fp;
      if (!std::filesystem::is_regular_file(fp)) throw pe->error("field", "'" + fp.string() + "' is not a file");
      c.traced_field = fp.string();
    } else if (transport == "field") {
      std::filesystem::path f(pe->string("rates"));
      if (f.is_relative()) f = std::filesystem::path(base) / f;
      c.traced = read_traced_rates(f.string(), table);
      const InputError at = pe->error("rates", "");
      rates_at = {at.file(), at.line(), at.column()};
      if (pe->has("field")) {
        std::filesystem::path fp(pe->string("field"));
        if (fp.is_relative()) fp = std::filesystem::path(base) / fp;
        if (field_fingerprint(fp.string()) != c.traced->field_sha256)
          throw pe->error("field", "'" + fp.string() + "' is not the field " + f.string() + " was traced through (its SHA-256 differs)");
      }
    } else if (pe->has("field")) {
      throw pe->error("field", "is used only with transport = \"field\"");
    }
    pe->finish();
  }
  if (auto ec = root.table("electrons")) {
    const double n = within(*ec, "electrons", ec->number_or("electrons", 200000.0), 100, 1e9, "[100, 1e9] per source");
    if (n != std::floor(n)) throw ec->error("electrons", "must be a whole number");
    c.electrons.electrons = static_cast<long long>(n);
    const double ph = within(*ec, "phases", ec->number_or("phases", 16.0), 16, 4096, "[16, 4096]");
    if (ph != std::floor(ph)) throw ec->error("phases", "must be a whole number");
    c.electrons.phases = static_cast<int>(ph);
    c.electrons.drive_frequency_Hz = within(*ec, "drive_frequency_Hz", ec->number_or("drive_frequency_Hz", 1e5), 1, 1e9, "[1, 1e9] Hz");
    const double seed = within(*ec, "seed", ec->number_or("seed", 1.0), 0, 9007199254740992.0, "[0, 2^53]");
    if (seed != std::floor(seed)) throw ec->error("seed", "must be a whole number");
    c.electrons.seed = static_cast<unsigned long long>(seed);
    const double sp = within(*ec, "site_photons", ec->number_or("site_photons", 200000.0), 0, 1e12, "[0, 1e12] (0: every photon of the table)");
    if (sp != std::floor(sp)) throw ec->error("site_photons", "must be a whole number");
    c.electrons.site_photons = static_cast<long long>(sp);
    const std::string control = ec->string_or("control", "planar");
    if (control != "planar" && control != "none") throw ec->error("control", "must be \"planar\" or \"none\", not \"" + control + "\"");
    c.electrons.planar_control = control == "planar";
    const std::string in_time = ec->string_or("field_in_time", "quasi-static");
    if (in_time != "quasi-static" && in_time != "changing")
      throw ec->error("field_in_time", "must be \"quasi-static\" or \"changing\", not \"" + printable(in_time) + "\"");
    c.electrons.changing_field = in_time == "changing";
    if (auto rt = ec->table("reflection")) {
      // One law for every surface, and per-surface laws under surfaces.NAME (the sensor's surface
      // names; checked against the sensor where the electrons fly).
      auto law = [](const TomlReader& t, emission::ElectronReflection r) {
        r.model = t.string_or("model", r.model);
        if (r.model != "none" && r.model != "constant" && r.model != "furman_pivi" && r.model != "clean" && r.model != "step")
          throw t.error("model", "must be \"none\", \"constant\", \"furman_pivi\", \"clean\" or \"step\", not \"" + r.model + "\"");
        if (r.model != "constant")
          for (const char* k : {"elastic", "rediffused", "secondary_yield"})
            if (t.has(k)) throw t.error(k, "is the constant law's (model = \"constant\"), not " + r.model + "'s");
        r.elastic = within(t, "elastic", t.number_or("elastic", r.model == "constant" ? r.elastic : 0.0), 0, 1, "[0, 1]");
        r.rediffused = within(t, "rediffused", t.number_or("rediffused", r.model == "constant" ? r.rediffused : 0.0), 0, 1, "[0, 1]");
        if (r.elastic + r.rediffused > 1) throw t.error("rediffused", "elastic + rediffused must be at most 1 (the rest is absorbed)");
        r.secondary_yield =
            within(t, "secondary_yield", t.number_or("secondary_yield", r.model == "constant" ? r.secondary_yield : 0.0), 0, 10, "[0, 10]");
        if (r.secondary_yield > 0 && r.elastic + r.rediffused >= 1)
          throw t.error("secondary_yield", "needs absorbed impacts: elastic + rediffused must stay below 1");
        const std::string dir = t.string_or("elastic_direction", r.specular ? "specular" : "lambertian");
        if (dir != "specular" && dir != "lambertian") throw t.error("elastic_direction", "must be \"specular\" or \"lambertian\", not \"" + dir + "\"");
        r.specular = dir == "specular";
        return r;
      };
      c.electrons.reflection = law(*rt, {});
      const double cap = within(*rt, "max_reflections", rt->number_or("max_reflections", 100.0), 1, 10000, "[1, 10000]");
      if (cap != std::floor(cap)) throw rt->error("max_reflections", "must be a whole number");
      c.electrons.max_reflections = static_cast<int>(cap);
      if (auto st = rt->table("surfaces"))
        for (const std::string& name : st->keys()) {
          const auto one = st->table(name);
          if (!one) throw st->error(name, "must be a table of a surface's reflection law");
          if (table && !table->find_surface(name)) throw st->error(name, "names no surface of the absorption table");
          c.electrons.reflection_surfaces.emplace_back(name, law(*one, c.electrons.reflection));
          one->finish();
        }
      rt->finish();
    }
    ec->finish();
  }
  if (auto el = root.table("electrodes")) {
    c.bias_V = within(*el, "bias_V", el->number_or("bias_V", 1.0), -1e4, 1e4, "[-1e4, 1e4] V");
    c.injection_amplitude_V = within(*el, "injection_amplitude_V", non_negative(*el, "injection_amplitude_V", 5.0), 0, 1e4, "[0, 1e4] V");
    c.injection_dc_V = within(*el, "injection_dc_V", el->number_or("injection_dc_V", 0.0), -1e4, 1e4, "[-1e4, 1e4] V");
    if (el->has("tm_ac_coupling"))
      throw el->error("tm_ac_coupling", "replaced by tm_coupling = \"capacitive\" (the TM follows the electrodes through its capacitances) or \"none\" (seed eq. 12)");
    const std::string coupling = el->string_or("tm_coupling", "capacitive");
    if (coupling == "capacitive") c.tm_coupling = emission::TmCoupling::capacitive;
    else if (coupling == "none") c.tm_coupling = emission::TmCoupling::none;
    else throw el->error("tm_coupling", "must be \"capacitive\" or \"none\", not \"" + coupling + "\"");
    if (el->has("tm_capacitance_pF"))
      c.tm_capacitance_F = within(*el, "tm_capacitance_pF", el->number("tm_capacitance_pF"), 1e-3, 1e6, "[1e-3, 1e6] pF") * units::pF;
    el->finish();
  }
  if (auto src = root.table("sources")) {
    for (const auto& name : src->keys()) {
      auto s = src->table(name);
      if (table && !table->find_source(name)) throw src->error(name, "names no source of the absorption table");
      c.source_power_W[name] = within(*s, "power_nW", non_negative(*s, "power_nW", 0.0), 0, 1e9, "[0, 1e9] nW (1 W)") * units::nW;
      if (!s->has("power_nW")) throw s->error_here("sources." + name + ": missing required key 'power_nW'");
      if (auto pulse = s->table("pulse")) {
        emission::PhaseWindow w;
        if (!pulse->has("phase_deg")) throw pulse->error_here("sources." + name + ".pulse: missing required key 'phase_deg' (the window's start in the drive's cycle)");
        w.phase_deg = within(*pulse, "phase_deg", pulse->number("phase_deg"), -3600, 3600, "[-3600, 3600] degrees");
        if (!pulse->has("duty")) throw pulse->error_here("sources." + name + ".pulse: missing required key 'duty'");
        w.duty = pulse->number("duty");
        if (!(w.duty > 0 && w.duty <= 1)) throw pulse->error("duty", "must be in (0, 1] (the lit fraction of the injection cycle)");
        pulse->finish();
        c.source_pulse[name] = w;
      }
      s->finish();
    }
  }
  if (auto comb = root.table("combinations")) {
    // Modes of several sources: their relative powers (shares of the mode's power_nW).
    for (const auto& name : comb->keys()) {
      auto m = comb->table(name);
      if (c.source_power_W.count(name) || (table && table->find_source(name))) throw comb->error(name, "is the name of a source: a combination needs its own");
      if (!m->has("power_nW")) throw m->error_here("combinations." + name + ": missing required key 'power_nW' (the mode's total power)");
      const double P = within(*m, "power_nW", non_negative(*m, "power_nW", 0.0), 0, 1e9, "[0, 1e9] nW (1 W)") * units::nW;
      auto srcs = m->table("sources");
      if (!srcs) throw m->error_here("combinations." + name + ": missing required key 'sources' (e.g. sources = { led_a = 1.0, led_b = 0.5 }, relative powers)");
      emission::SourceCombination sc{name, {}};
      double total = 0;
      for (const auto& sname : srcs->keys()) {
        if (table && !table->find_source(sname)) throw srcs->error(sname, "names no source of the absorption table");
        const double w = within(*srcs, sname, srcs->number(sname), 0, 1e6, "(0, 1e6] (a relative power)");
        if (!(w > 0)) throw srcs->error(sname, "must be > 0 (leave the source out instead)");
        sc.fractions.push_back({sname, w});
        total += w;
      }
      srcs->finish();
      if (sc.fractions.size() < 2) throw m->error("sources", "a combination lights at least two sources");
      for (auto& [sname, w] : sc.fractions) w /= total;
      m->finish();
      c.source_power_W[name] = P;
      c.combinations.push_back(std::move(sc));
    }
  }
  root.finish();
  // Rates traced with other emission settings are another configuration's: never this plant's.
  if (c.traced && c.traced->emission_sha256 != emission_fingerprint(c))
    throw InputError(std::get<0>(rates_at), std::get<1>(rates_at), std::get<2>(rates_at),
                     "photoemission.rates: " + c.traced->path +
                         " was traced with other emission settings (yields, work functions, energy or angular laws, injection drive, TM coupling, "
                         "pulses, [electrons] phases or [electrons.reflection]): trace the electrons with this configuration");
  return c;
}
}  // namespace

namespace {
void fingerprint_surface(std::string& o, const emission::SurfaceEmission& e) {
  char b[256];
  std::snprintf(b, sizeof b, "qy=%.17g wf=%.17g ym=%d ref=%.17g e=%d a=%d m=%.17g T=%.17g tab=", e.quantum_yield, e.work_function_eV,
                static_cast<int>(e.yield_model), e.yield_reference_nm.value_or(-1.0), static_cast<int>(e.energy_distribution),
                static_cast<int>(e.angular_distribution), e.peak_fraction.value_or(-1.0), e.temperature_K);
  o += b;
  for (std::size_t i = 0; i < e.yield_table_nm.size(); ++i) {
    std::snprintf(b, sizeof b, "%.17g:%.17g,", e.yield_table_nm[i], i < e.yield_table_relative.size() ? e.yield_table_relative[i] : -1.0);
    o += b;
  }
  o += "\n";
}
}  // namespace

std::string emission_fingerprint(const emission::EmissionConfig& c) {
  std::string o = "photocharge.emission-fingerprint/1\n";
  char b[256];
  std::snprintf(b, sizeof b, "m=%.17g spectral=%d inj=%.17g dc=%.17g coupling=%d phases=%d\n", c.peak_fraction, c.spectral ? 1 : 0,
                c.injection_amplitude_V, c.injection_dc_V, static_cast<int>(c.tm_coupling), c.electrons.phases);
  o += b;
  o += "test_mass ";
  fingerprint_surface(o, c.test_mass);
  o += "housing ";
  fingerprint_surface(o, c.housing);
  for (const auto& [name, e] : c.surfaces) {
    o += "surface " + name + " ";
    fingerprint_surface(o, e);
  }
  for (const auto& [name, w] : c.source_pulse) {
    std::snprintf(b, sizeof b, " %.17g %.17g\n", w.phase_deg, w.duty);
    o += "pulse " + name + b;
  }
  // Reflection at the surfaces, where any surface reflects (a config without it keeps the
  // fingerprint it had before the key existed).
  if (c.electrons.reflects()) {
    auto law = [&](const std::string& who, const emission::ElectronReflection& r) {
      std::snprintf(b, sizeof b, " %s %.17g %.17g %d %.17g\n", r.model.c_str(), r.elastic, r.rediffused, r.specular ? 1 : 0, r.secondary_yield);
      o += "reflection " + who + b;
    };
    law("*", c.electrons.reflection);
    for (const auto& [name, r] : c.electrons.reflection_surfaces) law(name, r);
    std::snprintf(b, sizeof b, "max_reflections %d\n", c.electrons.max_reflections);
    o += b;
  }
  // Flights through the changing field: the drive's frequency sets what an electron sees.
  if (c.electrons.changing_field) {
    std::snprintf(b, sizeof b, "field_in_time changing %.17g\n", c.electrons.drive_frequency_Hz);
    o += b;
  }
  return sha256_hex(o);
}

std::string absorption_fingerprint(const AbsorptionTable& table) {
  // The table as its file reads back (a table in memory may carry more than its file holds):
  // written, read and written again, so that a trace's table and its ABSORPTION.json agree.
  nlohmann::json j = absorption_json(read_absorption_json(absorption_json(table), "the absorption table"));
  j.erase("provenance");
  j["mesh_sha256"] = table.mesh_sha256;
  j["seed"] = table.seed;
  return sha256_hex(j.dump());
}

Curves discharge_curves(const emission::PhotoemissionModel& model, const emission::EmissionConfig& config, const std::vector<int>& sources,
                        const std::vector<double>& biases, double vmin, double step, double vmax) {
  Curves c;
  if (!(step > 0) || !(vmax >= vmin) || !std::isfinite(vmin) || !std::isfinite(vmax))
    throw InputError("discharge curves: need a finite V_TM range with step > 0 and vmax >= vmin");
  if (biases.size() > kMaxCurveBiases) throw InputError("discharge curves: " + std::to_string(biases.size()) + " biases; at most 1000");
  const double points = std::floor((vmax - vmin) / step + 1e-9) + 1;
  const double rows = static_cast<double>(sources.size()) * static_cast<double>(biases.size()) * points;
  if (rows > kMaxCurveRows)
    throw InputError("discharge curves: " + std::to_string(static_cast<long long>(std::min(rows, 9e18))) +
                     " rows (sources x biases x V_TM points) exceed the limit of 5e6 (fewer biases or a coarser step)");
  c.csv = "source,bias_V,vtm_V,rate_e_per_s,dvdt_V_per_s\n";
  c.equilibria = json::array();
  const long n = static_cast<long>(points) - 1;
  const double k = units::elementary_charge_C / model.capacitance_F();
  char line[256];
  for (int s : sources) {
    const std::string& name = model.source_name(s);
    const double P = config.source_power_W.at(name);
    for (double b : biases) {
      for (long i = 0; i <= n; ++i) {
        const double v = i == n ? std::min(vmax, vmin + static_cast<double>(i) * step) : vmin + static_cast<double>(i) * step;
        const double rate = model.rate_e_per_s(s, P, b, v);
        if (!std::isfinite(rate) || !std::isfinite(rate * k))
          throw InputError("the discharge rate of source '" + name + "' is not finite at bias " + std::to_string(b) + " V, V_TM " +
                           std::to_string(v) + " V: an input value is out of range");
        std::snprintf(line, sizeof line, "%s,%.9g,%.9g,%.10g,%.10g\n", name.c_str(), b, v, rate, rate * k);
        c.csv += line;
      }
      const auto roots = emission::find_roots([&](double v) { return model.rate_e_per_s(s, P, b, v); },
                                              [&](double v) { return model.rate_slope_vtm(s, P, b, v) * k; }, vmin, step, vmax);
      if (roots.empty())
        c.equilibria.push_back({{"source", name}, {"bias_V", b}, {"equilibrium_V", nullptr}, {"slope_per_s", nullptr}, {"stable", nullptr}});
      for (const auto& r : roots)
        c.equilibria.push_back({{"source", name}, {"bias_V", b}, {"equilibrium_V", r.v_V}, {"slope_per_s", r.slope_per_s}, {"stable", r.stable}});
    }
  }
  return c;
}

std::optional<std::string> apply_capacitance(emission::EmissionConfig& c, const SensorCapacitance& cap, const std::string& config_path) {
  c.sensor_capacitance_F = cap.C_T_F;
  c.surface_capacitance_F = cap.surface_C_F;
  // A pinned C_T farther from the sensor's than three of its standard errors is not the sensor's.
  if (c.tm_capacitance_F && std::abs(*c.tm_capacitance_F - cap.C_T_F) > std::max(3 * cap.C_T_stderr_F, 1e-9 * cap.C_T_F)) {
    char buf[320];
    std::snprintf(buf, sizeof buf, "%s pins tm_capacitance_pF = %.4g pF, %+.2g %% from this sensor's %.4g +- %.2g pF (%s), more than three standard errors; the pinned value is used",
                  config_path.c_str(), *c.tm_capacitance_F / units::pF, 100 * (*c.tm_capacitance_F / cap.C_T_F - 1), cap.C_T_F / units::pF,
                  cap.C_T_stderr_F / units::pF, cap.path.empty() ? "computed" : cap.path.c_str());
    return std::string(buf);
  }
  return std::nullopt;
}

json coupling_json(const emission::CouplingSummary& c) {
  json e = json::array();
  for (const auto& x : c.electrodes)
    e.push_back({{"surface", x.surface},
                 {"electrode", std::string(to_string(x.role))},
                 {"C_pF", x.C_F / units::pF},
                 {"fraction", x.fraction},
                 {"ac_amplitude_V", x.ac_amplitude_V},
                 {"ac_phase_deg", 0.0}});
  return {{"mode", c.mode == emission::TmCoupling::capacitive ? "capacitive" : "none"},
          {"C_T_pF", c.C_T_F / units::pF},
          {"C_T_source", c.capacitance_source},
          {"coupling_source", c.coupling_source},
          {"kappa_bias_pos", c.kappa_pos},
          {"kappa_bias_neg", c.kappa_neg},
          {"kappa_injection", c.kappa_injection},
          {"offset_V_per_bias_V", c.offset_V_per_bias_V},
          {"dc_offset_V", c.dc_offset_V},
          {"ac_amplitude_V", c.ac_amplitude_V},
          {"electrodes", e}};
}

json plant_json(const Plant& p, const json& provenance) {
  json j;
  j["format"] = kPlantFormat;
  j["provenance"] = provenance;
  j["capacitance_pF"] = p.capacitance_pF;
  j["tm_coupling"] = coupling_json(p.coupling);
  j["operating_point_V"] = p.operating_point_V;
  j["modes"] = json::array();
  for (const auto& m : p.modes)
    j["modes"].push_back({{"source", m.source},
                          {"bias_V", m.bias_V},
                          {"power_nW", m.power_nW},
                          {"rate_e_per_s", m.lin.rate_e_per_s},
                          {"rate_e_per_s_per_nW", m.rate_e_per_s_per_nW},
                          {"dvdt_V_per_s", m.lin.dvdt_V_per_s},
                          {"A_TM_per_s", m.lin.A_TM_per_s},
                          {"k_bias_per_s", m.lin.k_bias_per_s},
                          {"equilibrium_V", m.equilibrium_V ? json(*m.equilibrium_V) : json(nullptr)},
                          {"A_TM_seed_per_s", m.lin.A_TM_seed_per_s},
                          {"A_bias_per_s", m.lin.A_bias_per_s},
                          {"B_bias_per_V_s", m.lin.B_bias_per_V_s},
                          {"C_V_per_s", m.lin.C_V_per_s}});
  auto mode_ref = [&](int i) -> json {
    if (i < 0) return nullptr;
    return {{"source", p.modes[i].source}, {"bias_V", p.modes[i].bias_V}};
  };
  // What the chosen modes can cancel at these powers (e/s of charging at the operating point).
  j["authority"] = {{"at", "configured powers"},
                    {"charging_e_per_s", p.positive_mode >= 0 ? json(p.modes[p.positive_mode].lin.rate_e_per_s) : json(nullptr)},
                    {"discharging_e_per_s", p.negative_mode >= 0 ? json(p.modes[p.negative_mode].lin.rate_e_per_s) : json(nullptr)}};
  j["actuator"] = {{"positive_mode", mode_ref(p.positive_mode)},
                   {"rho_pos_mV_per_s", p.rho_pos_mV_per_s},
                   {"negative_mode", mode_ref(p.negative_mode)},
                   {"rho_neg_mV_per_s", p.rho_neg_mV_per_s},
                   {"k_p_per_s", p.k_p_per_s},
                   {"combination", "k_p = mean of -A_TM over the positive and negative modes"}};
  return j;
}

Plant read_plant_json(const json& j, const std::string& path);

Plant read_plant(const std::string& path) {
  try {
    return read_plant_json(parse_json_file(path), path);
  } catch (const json::exception& e) {
    throw InputError(path, 0, 0, std::string("unexpected JSON content: ") + e.what());
  }
}

Plant read_plant_json(const json& j, const std::string& path) {
  auto fail = [&](const std::string& what) -> InputError { return InputError(path, 0, 0, what); };
  if (!j.is_object() || !j.contains("format") || !j["format"].is_string()) throw fail("format: not a photocharge plant file");
  if (j["format"] != kPlantFormat) throw fail("format: expected \"" + std::string(kPlantFormat) + "\", found \"" + j["format"].get<std::string>() + "\"");
  auto num = [&](const json& o, const char* k, const std::string& where) {
    if (!o.is_object() || !o.contains(k) || !o[k].is_number()) throw fail(where + "." + k + ": expected a number");
    const double v = o[k].get<double>();
    if (!std::isfinite(v)) throw fail(where + "." + k + ": must be finite");
    return v;
  };
  Plant p;
  p.capacitance_pF = num(j, "capacitance_pF", "");
  if (!(p.capacitance_pF > 0)) throw fail("capacitance_pF: must be positive");
  p.operating_point_V = num(j, "operating_point_V", "");
  if (!j.contains("modes") || !j["modes"].is_array()) throw fail("modes: expected an array");
  int i = 0;
  for (const auto& m : j["modes"]) {
    const std::string w = "modes[" + std::to_string(i++) + "]";
    PlantMode pm;
    if (!m.is_object() || !m.contains("source") || !m["source"].is_string()) throw fail(w + ".source: expected a string");
    pm.source = m["source"];
    pm.bias_V = num(m, "bias_V", w);
    pm.power_nW = num(m, "power_nW", w);
    pm.lin.rate_e_per_s = num(m, "rate_e_per_s", w);
    pm.rate_e_per_s_per_nW = num(m, "rate_e_per_s_per_nW", w);
    pm.lin.dvdt_V_per_s = num(m, "dvdt_V_per_s", w);
    pm.lin.A_TM_per_s = num(m, "A_TM_per_s", w);
    pm.lin.k_bias_per_s = num(m, "k_bias_per_s", w);
    if (m.contains("equilibrium_V") && m["equilibrium_V"].is_number()) pm.equilibrium_V = m["equilibrium_V"].get<double>();
    p.modes.push_back(pm);
  }
  if (!j.contains("actuator") || !j["actuator"].is_object()) throw fail("actuator: expected an object");
  const auto& a = j["actuator"];
  p.rho_pos_mV_per_s = num(a, "rho_pos_mV_per_s", "actuator");
  p.rho_neg_mV_per_s = num(a, "rho_neg_mV_per_s", "actuator");
  p.k_p_per_s = num(a, "k_p_per_s", "actuator");
  auto find = [&](const char* key) {
    if (!a.contains(key) || a[key].is_null()) return -1;
    const auto& r = a[key];
    if (!r.is_object() || !r.contains("source") || !r["source"].is_string()) throw fail(std::string("actuator.") + key + ": expected {source, bias_V}");
    const double b = num(r, "bias_V", std::string("actuator.") + key);
    for (std::size_t k = 0; k < p.modes.size(); ++k)
      if (p.modes[k].source == r["source"] && p.modes[k].bias_V == b) return static_cast<int>(k);
    throw fail(std::string("actuator.") + key + ": names no mode");
  };
  p.positive_mode = find("positive_mode");
  p.negative_mode = find("negative_mode");
  return p;
}

emission::TracedRates traced_rates_of(const std::string& csv_name, const std::string& csv_text, const std::string& json_name,
                                      const nlohmann::json& electrons_json, const AbsorptionTable* table) {
  return traced_rates(csv_name, csv_text, json_name, electrons_json, table);
}

}  // namespace photocharge::io
