#include "photocharge/products/systematics.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <cstdio>
#include <sstream>

#include "photocharge/io/absorption_io.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/raytrace/sampling.hpp"

namespace photocharge::products {

using nlohmann::json;

std::vector<Perturbation> perturbations(const SensorModel& m0, const SystematicsSpec& s) {
  std::vector<Perturbation> out;
  auto add = [&](const char* name, const char* variant, double value, auto&& edit) {
    Perturbation p{name, variant, value, m0, std::nullopt};
    edit(p.model);
    out.push_back(std::move(p));
  };
  if (s.optical_constants_scale >= 0)
    for (int sg : {1, -1})
      add("optical_constants_scale", sg > 0 ? "+" : "-", sg * s.optical_constants_scale, [&](SensorModel& m) {
        for (auto& mat : m.materials)
          if (mat.reflection == Reflection::fresnel) {
            for (double& n : mat.optical_constants.n) n *= 1 + sg * s.optical_constants_scale;
            for (double& k : mat.optical_constants.k) k *= 1 + sg * s.optical_constants_scale;
          }
      });
  if (s.diffuse_fraction >= 0)
    add("diffuse_fraction", "+", s.diffuse_fraction, [&](SensorModel& m) {
      for (auto& mat : m.materials)
        if (mat.scattering == Scattering::specular) {
          mat.scattering = Scattering::mixed;
          mat.specular_fraction = 1 - s.diffuse_fraction;
        }
    });
  if (s.roughness > 0)  // alpha = 0 is the specular surface itself: nothing to run
    add("roughness", "+", s.roughness, [&](SensorModel& m) {
      for (auto& mat : m.materials)
        if (mat.scattering == Scattering::specular) {
          mat.scattering = Scattering::ggx;
          mat.roughness = s.roughness;
        }
    });
  if (s.reflectance_delta >= 0)
    for (int sg : {1, -1})
      add("reflectance_delta", sg > 0 ? "+" : "-", sg * s.reflectance_delta, [&](SensorModel& m) {
        for (auto& mat : m.materials)
          if (mat.reflection == Reflection::constant) mat.reflectance = std::clamp(mat.reflectance + sg * s.reflectance_delta, 0.0, 1.0);
      });
  const char* dirs[4] = {"+u", "-u", "+v", "-v"};
  if (s.source_aim_deg >= 0)
    for (int k = 0; k < 4; ++k)
      add("source_aim_deg", dirs[k], (k % 2 ? -1 : 1) * s.source_aim_deg, [&](SensorModel& m) {
        const double a = (k % 2 ? -1 : 1) * s.source_aim_deg * units::pi / 180;
        for (auto& src : m.sources) {
          const raytrace::Frame f(src.direction);
          const Eigen::Vector3d across = k < 2 ? f.t : f.b;
          src.direction = (std::cos(a) * src.direction + std::sin(a) * across).normalized();
        }
      });
  if (s.source_position_mm >= 0)
    for (int k = 0; k < 4; ++k)
      add("source_position_mm", dirs[k], (k % 2 ? -1 : 1) * s.source_position_mm, [&](SensorModel& m) {
        const double d = (k % 2 ? -1 : 1) * s.source_position_mm * units::mm;
        for (auto& src : m.sources) {
          const raytrace::Frame f(src.direction);
          src.position_m += d * (k < 2 ? f.t : f.b);
        }
      });
  return out;
}

namespace {
const char* kFractions[5] = {"test_mass", "housing", "housing_paired", "housing_unpaired", "escaped"};

std::array<double, 5> fractions(const SourceAbsorption& s) {
  const GroupAbsorption* p = s.find_group("housing_paired");
  const GroupAbsorption* u = s.find_group("housing_unpaired");
  return {s.test_mass_absorbed, s.housing_absorbed, p ? p->absorbed : 0.0, u ? u->absorbed : 0.0, s.escaped};
}
std::array<double, 5> stat_errors(const SourceAbsorption& s) {
  const GroupAbsorption* p = s.find_group("housing_paired");
  const GroupAbsorption* u = s.find_group("housing_unpaired");
  return {s.test_mass_stderr, s.housing_stderr, p ? p->stderr_ : 0.0, u ? u->stderr_ : 0.0, s.escaped_stderr};
}
}  // namespace

json run_systematics(const SensorModel& m0, const Pairing& pairing, const raytrace::TraceOptions& o, const AbsorptionTable& nominal,
                     const SystematicsSpec& spec, std::vector<Perturbation> extra, const PerturbedTrace& each) {
  json j;
  j["method"] = "each perturbation traced with the nominal's seed and photons (correlated sampling); shift = perturbed - nominal";
  j["photons_per_source"] = o.photons_per_source;
  j["runs"] = json::array();
  // per source, fraction, perturbation: the largest |shift| over its variants
  std::map<std::string, std::map<std::string, std::map<std::string, double>>> worst;
  std::vector<Perturbation> all = perturbations(m0, spec);
  for (auto& e : extra) all.push_back(std::move(e));
  for (const Perturbation& p : all) {
    try {
      raytrace::validate_for_trace(p.model, o);
    } catch (const InputError& e) {
      throw InputError(std::string("systematics ") + p.name + " " + p.variant + ": " + e.what());
    }
    raytrace::TraceResult r = raytrace::trace(p.model, p.pairing ? *p.pairing : pairing, o);
    json run = {{"perturbation", p.name}, {"variant", p.variant}, {"value", p.value}, {"sources", json::array()}};
    for (std::size_t s = 0; s < r.table.sources.size(); ++s) {
      const auto& ps = r.table.sources[s];
      const SourceAbsorption* ns = nominal.find_source(ps.name);
      if (!ns) continue;
      const auto a = fractions(*ns), b = fractions(ps), ea = stat_errors(*ns), eb = stat_errors(ps);
      json src = {{"name", ps.name}};
      for (int f = 0; f < 5; ++f) {
        const double shift = b[f] - a[f];
        src[kFractions[f]] = {{"value", b[f]}, {"shift", shift}, {"shift_stat_bound", std::hypot(ea[f], eb[f])}};
        double& w = worst[ps.name][kFractions[f]][p.name];
        w = std::max(w, std::abs(shift));
      }
      run["sources"].push_back(src);
    }
    j["runs"].push_back(run);
    if (each) each(p, std::move(r));
  }
  j["summary"] = json::array();
  for (const auto& ns : nominal.sources) {
    const auto a = fractions(ns), ea = stat_errors(ns);
    json src = {{"name", ns.name}, {"fractions", json::array()}};
    for (int f = 0; f < 5; ++f) {
      json by = json::object();
      double q = 0;
      for (const auto& [pert, w] : worst[ns.name][kFractions[f]]) {
        by[pert] = w;
        q += w * w;
      }
      src["fractions"].push_back({{"fraction", kFractions[f]}, {"nominal", a[f]}, {"stat_stderr", ea[f]}, {"max_shift", by},
                                  {"systematic_quadrature", std::sqrt(q)}});
    }
    j["summary"].push_back(src);
  }
  return j;
}

std::string systematics_markdown(const json& sy) {
  std::ostringstream o;
  char b0[160];
  if (!sy.is_object() || !sy.contains("summary")) return "";
  std::vector<std::string> perts;
  for (const auto& r : sy["runs"])
    if (std::find(perts.begin(), perts.end(), r["perturbation"].get<std::string>()) == perts.end()) perts.push_back(r["perturbation"]);
  o << "\n## Systematic uncertainty\n\nThe trace rerun with each perturbation (same seed and photons, "
    << sy.value("photons_per_source", 0LL) << " per source); the largest |shift| of each fraction over a perturbation's variants, "
       "beside the fraction's statistical error. Values:";
  std::map<std::string, std::pair<double, int>> seen;
  for (const auto& r : sy["runs"]) {
    auto& x = seen[r["perturbation"].get<std::string>()];
    x.first = std::abs(r["value"].get<double>());
    ++x.second;
  }
  bool first = true;
  for (const auto& p : perts) {
    std::snprintf(b0, sizeof b0, " %s%g (%d trace%s)", seen[p].second > 1 ? "±" : "", seen[p].first, seen[p].second, seen[p].second > 1 ? "s" : "");
    o << (first ? " " : "; ") << p << b0;
    first = false;
  }
  o << ". `source_position_mm` moves each source across its axis with its port in place, `port_position_mm` moves each "
       "port with its source in its wall (regenerated sensor); `source_aim_deg` tilts each source about two perpendicular axes.\n";
  char b[64];
  for (const auto& s : sy["summary"]) {
    o << "\n### " << s["name"].get<std::string>() << "\n\n| fraction | nominal | statistical | ";
    for (const auto& p : perts) o << p << " | ";
    o << "systematic (quadrature) | systematic / statistical |\n|---|---:|---:|";
    for (std::size_t i = 0; i < perts.size() + 2; ++i) o << "---:|";
    o << "\n";
    for (const auto& f : s["fractions"]) {
      std::snprintf(b, sizeof b, "%.6g", f["nominal"].get<double>());
      o << "| " << f["fraction"].get<std::string>() << " | " << b << " | ";
      std::snprintf(b, sizeof b, "%.2g", f["stat_stderr"].get<double>());
      o << b << " | ";
      for (const auto& p : perts) {
        std::snprintf(b, sizeof b, "%.2g", f["max_shift"].value(p, 0.0));
        o << b << " | ";
      }
      const double sys = f["systematic_quadrature"], st = f["stat_stderr"];
      std::snprintf(b, sizeof b, "%.2g", sys);
      o << b << " | ";
      if (st > 0) std::snprintf(b, sizeof b, "%.3g", sys / st);
      else std::snprintf(b, sizeof b, "-");
      o << b << " |\n";
    }
  }
  return o.str();
}

std::string systematics_csv(const json& sy) {
  std::ostringstream o;
  o << "source,fraction,nominal,stat_stderr,perturbation,variant,value,perturbed,shift,shift_stat_bound\n";
  std::map<std::string, std::map<std::string, std::pair<double, double>>> nom;
  for (const auto& s : sy["summary"])
    for (const auto& f : s["fractions"]) nom[s["name"]][f["fraction"]] = {f["nominal"], f["stat_stderr"]};
  o.precision(12);
  for (const auto& r : sy["runs"])
    for (const auto& s : r["sources"])
      for (const char* f : kFractions) {
        const auto& x = s[f];
        const auto [n, e] = nom[s["name"]][f];
        o << s["name"].get<std::string>() << "," << f << "," << n << "," << e << "," << r["perturbation"].get<std::string>() << ","
          << r["variant"].get<std::string>() << "," << r["value"].get<double>() << "," << x["value"].get<double>() << ","
          << x["shift"].get<double>() << "," << x["shift_stat_bound"].get<double>() << "\n";
      }
  return o.str();
}

}  // namespace photocharge::products
