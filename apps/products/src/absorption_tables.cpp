#include "photocharge/products/markup.hpp"
#include "photocharge/products/absorption_tables.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <sstream>
#include <vector>

#include "photocharge/common/units.hpp"

namespace photocharge::products {

namespace {

constexpr double kUnknown = std::numeric_limits<double>::quiet_NaN();

struct Entry {
  std::string name;
  double absorbed, stderr_;
};

/// The split of one source's power: TM, housing, the housing's paired and unpaired parts,
/// escaped, terminated. The groups' own errors where the table has them.
std::vector<Entry> split(const SourceAbsorption& s) {
  double paired = 0;
  for (const auto& p : s.pairs) paired += p.housing_absorbed;
  const GroupAbsorption* gp = s.find_group("housing_paired");
  const GroupAbsorption* gu = s.find_group("housing_unpaired");
  return {{"test_mass", s.test_mass_absorbed, s.test_mass_stderr},
          {"housing", s.housing_absorbed, s.housing_stderr},
          {"housing_paired", gp ? gp->absorbed : paired, gp ? gp->stderr_ : kUnknown},
          {"housing_unpaired", gu ? gu->absorbed : std::max(0.0, s.housing_absorbed - paired), gu ? gu->stderr_ : kUnknown},
          {"escaped", s.escaped, s.escaped_stderr},
          {"terminated", s.terminated, kUnknown}};
}

/// The housing by electrode role; from the groups, else summed from the surfaces (no error).
std::vector<Entry> roles(const AbsorptionTable& t, const SourceAbsorption& s) {
  std::vector<Entry> out;
  for (Electrode e : {Electrode::bias_pos, Electrode::bias_neg, Electrode::injection, Electrode::sensing, Electrode::ground}) {
    const std::string name(to_string(e));
    if (const GroupAbsorption* g = s.find_group("electrode." + name)) {
      out.push_back({name, g->absorbed, g->stderr_});
      continue;
    }
    double sum = 0;
    bool any = false;
    for (const auto& sf : s.surfaces) {
      const AbsorptionSurface* a = t.find_surface(sf.name);
      if (a && a->body == Body::housing && a->electrode == e) {
        sum += sf.absorbed;
        any = true;
      }
    }
    if (any) out.push_back({name, sum, kUnknown});
  }
  return out;
}

std::string num(double v, const char* fmt = "%.15g") {
  if (!std::isfinite(v)) return "";
  char b[64];
  std::snprintf(b, sizeof b, fmt, v);
  return b;
}

/// Pads to `width` characters on a terminal (UTF-8: continuation bytes take no column).
std::string pad(const std::string& s, std::size_t width) {
  std::size_t cols = 0;
  for (unsigned char ch : s) cols += (ch & 0xC0) != 0x80;
  return s + std::string(width > cols ? width - cols : 0, ' ');
}

std::string md_pm(double v, double e) {
  if (std::isfinite(e)) return pm(v, e);
  return pm(v, 0) + " ± n/a";
}

const PairGeometry* pair_geometry(const AbsorptionTable& t, const std::string& housing) {
  for (const auto& p : t.pairs)
    if (p.housing == housing) return &p;
  return nullptr;
}

}  // namespace

std::string sibling_path(const std::string& json_path, const std::string& extension) {
  std::filesystem::path p(json_path);
  if (p.has_extension()) return p.replace_extension(extension).string();
  return json_path + extension;
}

std::string absorption_csv(const AbsorptionTable& t) {
  std::ostringstream o;
  o << "source,table,name,body,electrode,area_mm2,gap_mm,absorbed_fraction,stderr_fraction\n";
  auto row = [&](const std::string& src, const char* table, const std::string& name, const std::string& body, const std::string& el,
                 double area_m2, double gap_m, double a, double e) {
    o << src << "," << table << "," << name << "," << body << "," << el << "," << num(area_m2 / (units::mm * units::mm)) << ","
      << num(gap_m / units::mm) << "," << num(a) << "," << num(e) << "\n";
  };
  for (const auto& s : t.sources) {
    for (const auto& e : split(s)) row(s.name, "split", e.name, "", "", kUnknown, kUnknown, e.absorbed, e.stderr_);
    for (const auto& e : roles(t, s)) row(s.name, "electrode", e.name, "housing", e.name, kUnknown, kUnknown, e.absorbed, e.stderr_);
    for (const auto& sf : s.surfaces) {
      const AbsorptionSurface* a = t.find_surface(sf.name);
      const bool tm = a && a->body == Body::test_mass;
      row(s.name, "surface", sf.name, tm ? "test_mass" : "housing", tm || !a ? "" : std::string(to_string(a->electrode)), a ? a->area_m2 : kUnknown,
          kUnknown, sf.absorbed, sf.stderr_);
    }
    for (const auto& p : s.pairs) {
      const PairGeometry* g = pair_geometry(t, p.housing);
      const AbsorptionSurface* a = t.find_surface(p.housing);
      const std::string el = a ? std::string(to_string(a->electrode)) : "";
      row(s.name, "pair_tm", p.housing, "test_mass", el, g ? g->tm_area_m2 : kUnknown, g ? g->gap_m : kUnknown, p.tm_absorbed, p.tm_stderr);
      row(s.name, "pair_housing", p.housing, "housing", el, g ? g->housing_area_m2 : kUnknown, g ? g->gap_m : kUnknown, p.housing_absorbed,
          p.housing_stderr);
    }
  }
  return o.str();
}

std::string absorption_markdown(const AbsorptionTable& t) {
  std::ostringstream o;
  o << "# Absorption table\n\n";
  o << "Sensor " << md_code(t.sensor.empty() ? "?" : t.sensor) << ", photocharge " << (t.version.empty() ? "?" : t.version) << ", seed " << t.seed
    << ", up to " << t.photons_per_source << " photons per source";
  if (!t.mesh_sha256.empty()) o << ", mesh sha256 `" << t.mesh_sha256.substr(0, 16) << "…`";
  o << ".\nFractions of each source's emitted power, ± one standard error (batch means over the trace's photon chunks;"
       " statistical only: see `--systematics` for the model's own uncertainty).\n";
  for (const auto& s : t.sources) {
    o << "\n## " << s.name << " (" << num(s.center_nm, "%.4g") << " nm";
    if (s.fwhm_nm > 0) o << ", FWHM " << num(s.fwhm_nm, "%.3g") << " nm";
    o << ", " << s.photons << " photons)\n\n";
    o << "| where | absorbed fraction |\n|---|---:|\n";
    const char* label[] = {"test mass", "housing", "housing, paired (faces the TM)", "housing, unpaired (faces no TM: grooves, port walls, beyond the TM's footprint)", "escaped",
                           "cut at the bounce limit"};
    int i = 0;
    for (const auto& e : split(s)) o << "| " << label[i++] << " | " << md_pm(e.absorbed, e.stderr_) << " |\n";
    o << "\nHousing by electrode role:\n\n| role | absorbed fraction |\n|---|---:|\n";
    for (const auto& e : roles(t, s)) o << "| " << e.name << " | " << md_pm(e.absorbed, e.stderr_) << " |\n";
    o << "\nPer surface:\n\n| surface | body | electrode | area (mm²) | absorbed fraction |\n|---|---|---|---:|---:|\n";
    for (const auto& sf : s.surfaces) {
      const AbsorptionSurface* a = t.find_surface(sf.name);
      const bool tm = a && a->body == Body::test_mass;
      o << "| " << md_text(sf.name) << " | " << (tm ? "test mass" : "housing") << " | " << (tm || !a ? "" : std::string(to_string(a->electrode))) << " | "
        << (a ? num(a->area_m2 / (units::mm * units::mm), "%.6g") : "") << " | " << md_pm(sf.absorbed, sf.stderr_) << " |\n";
    }
    o << "\nPer pair (the TM and the housing surface facing each other):\n\n"
         "| housing surface | electrode | gap (mm) | TM area (mm²) | TM side | housing side |\n|---|---|---:|---:|---:|---:|\n";
    for (const auto& p : s.pairs) {
      const PairGeometry* g = pair_geometry(t, p.housing);
      const AbsorptionSurface* a = t.find_surface(p.housing);
      o << "| " << md_text(p.housing) << " | " << (a ? std::string(to_string(a->electrode)) : "") << " | " << (g ? num(g->gap_m / units::mm, "%.4g") : "")
        << " | " << (g ? num(g->tm_area_m2 / (units::mm * units::mm), "%.4g") : "") << " | " << md_pm(p.tm_absorbed, p.tm_stderr) << " | "
        << md_pm(p.housing_absorbed, p.housing_stderr) << " |\n";
    }
  }
  return o.str();
}

std::string absorption_split_summary(const AbsorptionTable& t) {
  std::size_t w = 6;
  for (const auto& s : t.sources) w = std::max(w, s.name.size());
  std::ostringstream o;
  o << pad("source", w + 2);
  for (const char* h : {"test mass", "housing", "housing paired", "housing unpaired", "escaped"}) o << pad(h, 24);
  o << "\n";
  for (const auto& s : t.sources) {
    o << pad(s.name, w + 2);
    const auto e = split(s);
    for (int i = 0; i < 5; ++i) o << pad(pm(e[i].absorbed, e[i].stderr_), 24);
    o << "\n";
  }
  return o.str();
}

}  // namespace photocharge::products
