#include "photocharge/io/systematics_io.hpp"

#include <cstdio>

#include "photocharge/common/error.hpp"

namespace photocharge::io {

bool SystematicsSpec::empty() const {
  return optical_constants_scale < 0 && diffuse_fraction < 0 && roughness < 0 && reflectance_delta < 0 && source_aim_deg < 0 &&
         source_position_mm < 0 && port_position_mm < 0;
}

SystematicsSpec read_systematics(const TomlReader& t) {
  SystematicsSpec s;
  auto key = [&](const char* k, double hi, double& out) {
    if (!t.has(k)) return;
    out = t.number(k);
    char range[48];
    std::snprintf(range, sizeof range, "must be in [0, %g]", hi);
    if (!(out >= 0 && out <= hi)) throw t.error(k, range);
  };
  key("optical_constants_scale", 0.5, s.optical_constants_scale);
  key("diffuse_fraction", 1.0, s.diffuse_fraction);
  key("roughness", 1.0, s.roughness);
  key("reflectance_delta", 1.0, s.reflectance_delta);
  key("source_aim_deg", 45.0, s.source_aim_deg);
  key("source_position_mm", 100.0, s.source_position_mm);
  key("port_position_mm", 100.0, s.port_position_mm);
  s.photons = t.integer_or("photons", 0);
  if (s.photons < 0 || s.photons > 1000000000000LL) throw t.error("photons", "must be in 1..1e12 (0 or absent: the nominal trace's)");
  t.finish();
  if (s.empty()) throw t.error_here("[systematics] names no perturbation (optical_constants_scale, diffuse_fraction, roughness, "
                                    "reflectance_delta, source_aim_deg, source_position_mm)");
  return s;
}

SystematicsSpec read_systematics_file(const std::string& path) {
  const toml::table doc = parse_toml_file(path);
  const TomlReader root(doc, path);
  auto t = root.table("systematics");
  if (!t) throw InputError(path, 0, 0, "no [systematics] table");
  SystematicsSpec s = read_systematics(*t);
  root.finish();
  return s;
}

}  // namespace photocharge::io
